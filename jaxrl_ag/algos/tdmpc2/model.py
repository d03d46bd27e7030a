"""The TD-MPC2 world model (Hansen, Su & Wang 2024, "TD-MPC2: Scalable, Robust World Models for
Continuous Control", ICLR, sec. 3 and appendix A) as pure functions of a parameter dict.

Architecture, initialisation and the policy's squashed Gaussian follow the official code
(nicklashansen/tdmpc2: `tdmpc2/common/world_model.py`, `layers.py`, `math.py`, `init.py`):

- every hidden layer is `NormedLinear`: Linear -> (dropout) -> LayerNorm -> Mish;
- encoder: state MLP `obs -> [enc_dim] * max(num_enc_layers - 1, 1) -> latent_dim`, whose last layer
  is a NormedLinear with SimNorm in place of Mish; or, for long range scans (a 1081-beam LiDAR), a
  1-D convolution stack (the official image encoder's four layers, kernel 7/5/3/3, stride 2/2/2/1,
  ReLU, made 1-D) followed by a NormedLinear with SimNorm to `latent_dim` (the official image
  encoder's flattened output is the latent itself; for a scan of any length a projection is needed);
- dynamics `[z, a] -> 2 x mlp_dim -> latent_dim` (SimNorm last), reward
  `[z, a] -> 2 x mlp_dim -> num_bins`, policy prior `z -> 2 x mlp_dim -> 2 * action_dim`, optional
  termination `z -> 2 x mlp_dim -> 1`;
- `num_q` Q heads `[z, a] -> 2 x mlp_dim -> num_bins`, dropout (rate 0.01) after the first Linear of
  each;
- optionally (ours, `obs_proximity` > 0), the encoder's input is a range scan's proximities
  exp(-obs / obs_proximity) rather than its ranges, so that the few near returns (a row's stalks beside
  the robot) are the large inputs and the many long or missed beams are near 0;
- weights ~ N(0, 0.02^2) (`trunc_normal_(std=0.02)` truncates at +-2 absolute, i.e. at 100 std: a
  plain normal), biases 0, LayerNorm scale 1 and bias 0 (epsilon 1e-5, torch's); the reward head's
  and every Q head's last weight matrix zero;
- reward and Q are logits over `num_bins` bins evenly spaced in symlog space on [vmin, vmax]
  (two-hot discrete regression, DreamerV3's symlog).

Matmuls run in `dtype` (float32, or bfloat16 for planning) with float32 accumulation and output;
every other operation is float32.

Shapes: observations (..., obs_dim); latents (..., latent_dim); actions (..., action_dim) in
[-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

Params = dict[str, Any]

# The official log-density constant 0.5 * log(2 pi) (`common/math.py: gaussian_logprob`).
_HALF_LOG_2PI = 0.9189385175704956
LAYER_NORM_EPS = 1e-5  # torch.nn.LayerNorm's default


# --- discrete regression (official `common/math.py`) ----------------------------------------------

def symlog(x: jax.Array) -> jax.Array:
    """sign(x) log(1 + |x|) (Hafner et al. 2023, DreamerV3, eq. 9)."""
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x: jax.Array) -> jax.Array:
    """The inverse of `symlog`: sign(x) (exp|x| - 1)."""
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


def bin_centres(num_bins: int, vmin: float, vmax: float) -> jax.Array:
    """The support (num_bins,) in symlog space."""
    return jnp.linspace(vmin, vmax, num_bins, dtype=jnp.float32)


def two_hot(x: jax.Array, num_bins: int, vmin: float, vmax: float) -> jax.Array:
    """Scalars (...) -> soft two-hot targets (..., num_bins) over the symlog support.

    As the official `two_hot`: clamp symlog(x) to [vmin, vmax], put 1 - offset on the bin below and
    offset on the next one (wrapping to bin 0 at the top, where offset is 0)."""
    bin_size = (vmax - vmin) / (num_bins - 1)
    s = jnp.clip(symlog(x), vmin, vmax)
    pos = (s - vmin) / bin_size
    idx = jnp.floor(pos)
    offset = pos - idx
    idx = idx.astype(jnp.int32)
    lower = jax.nn.one_hot(idx, num_bins, dtype=x.dtype)
    upper = jax.nn.one_hot((idx + 1) % num_bins, num_bins, dtype=x.dtype)
    return lower * (1.0 - offset)[..., None] + upper * offset[..., None]


def two_hot_inv(logits: jax.Array, num_bins: int, vmin: float, vmax: float) -> jax.Array:
    """Logits (..., num_bins) -> scalars (...): symexp of the softmax-weighted mean bin."""
    p = jax.nn.softmax(logits.astype(jnp.float32), axis=-1)
    return symexp(jnp.sum(p * bin_centres(num_bins, vmin, vmax), axis=-1))


def soft_ce(logits: jax.Array, target: jax.Array, num_bins: int, vmin: float,
            vmax: float) -> jax.Array:
    """Cross-entropy (...) between logits (..., num_bins) and the two-hot encoding of scalars (...):
    -sum(two_hot(target) * log_softmax(logits)), as the official `soft_ce`."""
    target = jnp.broadcast_to(target, logits.shape[:-1])
    logp = jax.nn.log_softmax(logits, axis=-1)
    return -jnp.sum(two_hot(target, num_bins, vmin, vmax) * logp, axis=-1)


def simnorm(x: jax.Array, group: int) -> jax.Array:
    """Simplicial normalisation (Lavoie et al. 2022): softmax over consecutive groups of `group`
    units."""
    shape = x.shape
    x = x.reshape(*shape[:-1], shape[-1] // group, group)
    return jax.nn.softmax(x, axis=-1).reshape(shape)


def mish(x: jax.Array) -> jax.Array:
    """Mish, x tanh(softplus(x)) (Misra 2019), with one exponential: for n = e^x,
    tanh(log(1 + n)) = n (n + 2) / (n (n + 2) + 2). Equal to `jax.nn.mish` to float32 rounding (the
    tests check it), with one transcendental instead of the textbook form's three (exp, log1p,
    tanh), which dominate a small model's forward pass on a CPU. Above x = 20 the ratio is 1 in
    float32, so x is returned."""
    n = jnp.exp(jnp.minimum(x, 20.0))
    m = n * (n + 2.0)
    return jnp.where(x > 20.0, x, x * m / (m + 2.0))


# --- layers ---------------------------------------------------------------------------------------

@jax.custom_vjp
def layer_norm(x: jax.Array, scale: jax.Array, bias: jax.Array) -> jax.Array:
    """LayerNorm over the last axis, torch's formula: (x - mean) / sqrt(var + 1e-5) * scale + bias
    with the biased variance. Its gradient is written out (a custom VJP) because autodiff's one
    takes twice the kernels, and a small model's update is a few hundred kernels of which the
    LayerNorms are the most; the tests check both against autodiff of the plain formula. `scale`,
    `bias`: (features,)."""
    return _layer_norm_fwd(x, scale, bias)[0]


def _layer_norm_fwd(x, scale, bias):
    mean = jnp.mean(x, axis=-1, keepdims=True)
    centred = x - mean
    rstd = jax.lax.rsqrt(jnp.mean(centred * centred, axis=-1, keepdims=True) + LAYER_NORM_EPS)
    xhat = centred * rstd
    return xhat * scale + bias, (xhat, rstd, scale)


def _layer_norm_bwd(res, dy):
    xhat, rstd, scale = res
    g = dy * scale
    dx = rstd * (g - jnp.mean(g, axis=-1, keepdims=True)
                 - xhat * jnp.mean(g * xhat, axis=-1, keepdims=True))
    batch = tuple(range(dy.ndim - 1))
    return dx, jnp.sum(dy * xhat, axis=batch), jnp.sum(dy, axis=batch)


layer_norm.defvjp(_layer_norm_fwd, _layer_norm_bwd)


class LayerNorm(nn.Module):
    """`layer_norm` with learned `scale` (ones) and `bias` (zeros), named as flax's LayerNorm."""

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        scale = self.param("scale", nn.initializers.ones, (x.shape[-1],), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros, (x.shape[-1],), jnp.float32)
        return layer_norm(x, scale, bias)


_weight_init = nn.initializers.normal(0.02)


class Linear(nn.Module):
    """y = x W + b with W ~ N(0, 0.02^2) (or zero), the matmul in `dtype` accumulated in float32."""

    features: int
    dtype: Any = jnp.float32
    zero_init: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        init = nn.initializers.zeros if self.zero_init else _weight_init
        kernel = self.param("kernel", init, (x.shape[-1], self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros, (self.features,), jnp.float32)
        y = jax.lax.dot_general(x.astype(self.dtype), kernel.astype(self.dtype),
                                (((x.ndim - 1,), (0,)), ((), ())),
                                preferred_element_type=jnp.float32)
        return y + bias


class NormedLinear(nn.Module):
    """Linear -> dropout (where a keep-mask is given) -> LayerNorm -> Mish, or SimNorm if
    `simnorm > 0`."""

    features: int
    dtype: Any = jnp.float32
    simnorm: int = 0
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array, keep: jax.Array | None = None) -> jax.Array:
        x = Linear(self.features, self.dtype, name="linear")(x)
        if keep is not None and self.dropout > 0:
            x = jnp.where(keep, x / (1.0 - self.dropout), 0.0)
        x = LayerNorm(name="ln")(x)
        return simnorm(x, self.simnorm) if self.simnorm else mish(x)


class MLP(nn.Module):
    """The official `layers.mlp`: NormedLinear hidden layers, then a NormedLinear with SimNorm
    (`simnorm > 0`) or a plain Linear (optionally zero-initialised) to `out`. `dropout` applies
    after the first Linear only, where `keep` (a boolean mask shaped like that layer's output) is
    given."""

    hidden: tuple[int, ...]
    out: int
    dtype: Any = jnp.float32
    simnorm: int = 0
    zero_last: bool = False
    dropout: float = 0.0

    @nn.compact
    def __call__(self, x: jax.Array, keep: jax.Array | None = None) -> jax.Array:
        for i, width in enumerate(self.hidden):
            x = NormedLinear(width, self.dtype, dropout=self.dropout if i == 0 else 0.0,
                             name=f"layer_{i}")(
                x, keep if i == 0 else None)
        name = f"layer_{len(self.hidden)}"
        if self.simnorm:
            return NormedLinear(self.out, self.dtype, simnorm=self.simnorm, name=name)(x)
        return Linear(self.out, self.dtype, zero_init=self.zero_last, name=name)(x)


# torch's default Conv weight init, kaiming_uniform(a=sqrt(5)) = U(+-1/sqrt(fan_in)): the official
# init (`init.weight_init`) re-initialises only Linear layers, so its image encoder's convolutions
# keep it.
_torch_conv_init = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")

# (features, kernel, stride) of the official image encoder (`layers.conv`), applied along the scan.
CONV1D_LAYERS = ((1, 7, 2), (1, 5, 2), (1, 3, 2), (1, 3, 1))


def conv1d_output_length(length: int) -> int:
    """Length of a scan of `length` samples after the convolution stack (VALID padding)."""
    for _, k, s in CONV1D_LAYERS:
        length = (length - k) // s + 1
    return length


class Conv1DEncoder(nn.Module):
    """Scan (..., length) -> latent: four 1-D convolutions (`channels` each, ReLU between; biases
    start at 0), flatten, then a NormedLinear with SimNorm to `latent_dim`."""

    channels: int
    latent_dim: int
    simnorm_dim: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        batch = x.shape[:-1]
        h = x.reshape(-1, x.shape[-1], 1)
        for i, (_, k, s) in enumerate(CONV1D_LAYERS):
            h = nn.Conv(self.channels, (k,), (s,), padding="VALID", kernel_init=_torch_conv_init,
                        name=f"conv_{i}")(h)
            if i < len(CONV1D_LAYERS) - 1:
                h = jax.nn.relu(h)
        h = h.reshape(*batch, -1)
        return NormedLinear(self.latent_dim, simnorm=self.simnorm_dim, name="proj")(h)


# --- the world model ------------------------------------------------------------------------------

class PolicyInfo(NamedTuple):
    """What the policy prior returns beside its sampled action (official `WorldModel.pi`'s info)."""

    mean: jax.Array  # tanh of the Gaussian mean (..., action_dim)
    log_std: jax.Array  # (..., action_dim)
    entropy: jax.Array  # -log pi(a|z) of the squashed sample (...)
    scaled_entropy: jax.Array  # the official entropy term of the policy loss (...)


@dataclass(frozen=True)
class ModelDims:
    """Sizes of the world model (official `config.yaml` / `MODEL_SIZE`)."""

    obs_dim: int
    action_dim: int
    latent_dim: int = 512
    mlp_dim: int = 512
    enc_dim: int = 256
    num_enc_layers: int = 2
    num_q: int = 5
    num_bins: int = 101
    vmin: float = -10.0
    vmax: float = 10.0
    simnorm_dim: int = 8
    dropout: float = 0.01
    log_std_min: float = -10.0
    log_std_max: float = 2.0
    encoder: str = "mlp"  # "mlp" or "conv1d"
    num_channels: int = 32
    episodic: bool = False  # with a termination head
    obs_proximity: float = 0.0  # > 0: the encoder sees exp(-obs / obs_proximity) (range scans; ours)


def _init_kind(path: tuple[str, ...]) -> str:
    """How the parameter at `path` (e.g. ("reward", "layer_2", "kernel")) starts: "normal"
    (N(0, 0.02^2)), "conv" (torch's default convolution init), "zeros" or "ones" (the official
    `init.weight_init` and `init.zero_` of the reward head's and the Q heads' last weights)."""
    name, parent = path[-1], path[-2]
    if name == "bias":
        return "zeros"
    if parent == "ln":
        return "ones"  # LayerNorm scale
    if parent.startswith("conv_"):
        return "conv"
    last_linear = parent.startswith("layer_") and name == "kernel"  # an MLP's plain last Linear
    return "zeros" if last_linear and path[0] in ("reward", "qs") else "normal"


def _total(shapes: list[tuple[int, ...]], kinds: list[str], kind: str) -> int:
    return int(sum(np.prod(s) for s, k in zip(shapes, kinds, strict=True) if k == kind))


class WorldModel:
    """The networks and their pure forward functions. `dtype` is the matmul dtype (float32 or
    bfloat16); two instances with different dtypes share the same parameters."""

    def __init__(self, dims: ModelDims, dtype: Any = jnp.float32):
        self.dims, self.dtype = dims, dtype
        d = dims
        two = (d.mlp_dim, d.mlp_dim)
        if d.encoder == "conv1d":
            self.encoder = Conv1DEncoder(d.num_channels, d.latent_dim, d.simnorm_dim)
        else:
            self.encoder = MLP((d.enc_dim,) * max(d.num_enc_layers - 1, 1), d.latent_dim,
                               simnorm=d.simnorm_dim)
        self.dynamics = MLP(two, d.latent_dim, dtype, simnorm=d.simnorm_dim)
        self.reward_net = MLP(two, d.num_bins, dtype, zero_last=True)
        self.pi_net = MLP(two, 2 * d.action_dim, dtype)
        self.q_net = MLP(two, d.num_bins, dtype, zero_last=True, dropout=d.dropout)
        self.termination_net = MLP(two, 1, dtype) if d.episodic else None

    def with_dtype(self, dtype: Any) -> WorldModel:
        return WorldModel(self.dims, dtype)

    def init(self, key: jax.Array) -> Params:
        """Fresh parameters: {"encoder", "dynamics", "reward", "pi", "qs" (leading num_q axis),
        ["termination"]}, initialised as the official `init.weight_init` (see the module docstring).

        The values come from two draws for the whole model (the Linear kernels' normals, the
        convolutions' uniforms) cut into the parameters' shapes, rather than one draw per parameter
        as flax's initialisers make: each draw is a few compiled kernels, and a model of 40
        parameters then took longer to compile than its update. The shapes and names are flax's
        (`nn.Module.init`, run abstractly)."""
        abstract = jax.eval_shape(self._flax_init, key)
        leaves, tree = jax.tree_util.tree_flatten_with_path(abstract)
        kinds = [_init_kind(tuple(getattr(k, "key", k) for k in path)) for path, _ in leaves]
        shapes = [leaf.shape for _, leaf in leaves]
        k_normal, k_conv = jax.random.split(key)
        draws = {"normal": jax.random.normal(k_normal, (_total(shapes, kinds, "normal"),)) * 0.02,
                 "conv": jax.random.uniform(k_conv, (_total(shapes, kinds, "conv"),), minval=-1.0,
                                            maxval=1.0)}
        used = {"normal": 0, "conv": 0}
        out = []
        for shape, kind in zip(shapes, kinds, strict=True):
            if kind in draws:
                size = int(np.prod(shape))
                x = draws[kind][used[kind]: used[kind] + size].reshape(shape)
                used[kind] += size
                # torch's default U(+-1/sqrt(fan_in)); flax kernels are (k, in, out)
                if kind == "conv":
                    x = x / np.sqrt(np.prod(shape[-3:-1]))
            else:
                x = jnp.full(shape, 1.0 if kind == "ones" else 0.0, jnp.float32)
            out.append(x)
        return jax.tree_util.tree_unflatten(tree, out)

    def _flax_init(self, key: jax.Array) -> Params:
        """The parameter tree as flax builds it (only its shapes are used)."""
        d = self.dims
        keys = jax.random.split(key, 6)
        obs = jnp.zeros((1, d.obs_dim))
        z = jnp.zeros((1, d.latent_dim))
        za = jnp.zeros((1, d.latent_dim + d.action_dim))
        params = {
            "encoder": self.encoder.init(keys[0], obs)["params"],
            "dynamics": self.dynamics.init(keys[1], za)["params"],
            "reward": self.reward_net.init(keys[2], za)["params"],
            "pi": self.pi_net.init(keys[3], z)["params"],
            "qs": jax.vmap(lambda k: self.q_net.init(k, za)["params"])(
                jax.random.split(keys[4], d.num_q)),
        }
        if self.termination_net is not None:
            params["termination"] = self.termination_net.init(keys[5], z)["params"]
        return params

    # Forward functions; each takes the full parameter dict.
    def encode(self, params: Params, obs: jax.Array) -> jax.Array:
        if self.dims.obs_proximity > 0:  # ranges -> proximities: near returns large, misses ~0
            obs = jnp.exp(-obs / self.dims.obs_proximity)
        return self.encoder.apply({"params": params["encoder"]}, obs)

    def next(self, params: Params, z: jax.Array, a: jax.Array) -> jax.Array:
        return self.dynamics.apply({"params": params["dynamics"]}, jnp.concatenate([z, a], -1))

    def reward_logits(self, params: Params, z: jax.Array, a: jax.Array) -> jax.Array:
        return self.reward_net.apply({"params": params["reward"]}, jnp.concatenate([z, a], -1))

    def reward(self, params: Params, z: jax.Array, a: jax.Array) -> jax.Array:
        d = self.dims
        return two_hot_inv(self.reward_logits(params, z, a), d.num_bins, d.vmin, d.vmax)

    def termination_logit(self, params: Params, z: jax.Array) -> jax.Array:
        """(...) logits of termination after arriving in z."""
        return self.termination_net.apply({"params": params["termination"]}, z)[..., 0]

    def pi(self, params: Params, z: jax.Array, eps: jax.Array) -> tuple[jax.Array, PolicyInfo]:
        """A squashed-Gaussian sample a = tanh(mu + eps * std) for standard-normal `eps` (...,
        action_dim), with the official log-probability and entropy terms (`WorldModel.pi`, single
        task)."""
        d = self.dims
        out = self.pi_net.apply({"params": params["pi"]}, z)
        mu, raw_log_std = jnp.split(out, 2, axis=-1)
        log_std = (d.log_std_min
                   + 0.5 * (d.log_std_max - d.log_std_min) * (jnp.tanh(raw_log_std) + 1.0))
        log_prob = jnp.sum(-0.5 * eps**2 - log_std - _HALF_LOG_2PI, axis=-1)
        scaled_log_prob = log_prob * d.action_dim
        action = jnp.tanh(mu + eps * jnp.exp(log_std))
        log_prob = log_prob - jnp.sum(jnp.log(jax.nn.relu(1.0 - action**2) + 1e-6), axis=-1)
        # Official: entropy_scale = scaled_log_prob / (log_prob + 1e-8); scaled_entropy =
        # -log_prob * scale.
        entropy_scale = scaled_log_prob / (log_prob + 1e-8)
        return action, PolicyInfo(jnp.tanh(mu), log_std, -log_prob, -log_prob * entropy_scale)

    def q_logits(self, qs: Params, z: jax.Array, a: jax.Array,
                 keep: jax.Array | None = None) -> jax.Array:
        """Logits (heads, ..., num_bins) of every head of `qs` (leading head axis), with dropout
        where `keep` (heads, ..., mlp_dim) is given (training) and none otherwise."""
        za = jnp.concatenate([z, a], -1)
        if keep is None:
            return jax.vmap(lambda p: self.q_net.apply({"params": p}, za))(qs)
        return jax.vmap(lambda p, k: self.q_net.apply({"params": p}, za, k))(qs, keep)

    def q_values(self, qs: Params, heads: jax.Array, z: jax.Array, a: jax.Array,
                 keep: jax.Array | None = None) -> jax.Array:
        """Decoded Q-values (len(heads), ...) of the heads `heads` (int32 indices) only."""
        d = self.dims
        sub = jax.tree.map(lambda p: p[heads], qs)
        return two_hot_inv(self.q_logits(sub, z, a, keep), d.num_bins, d.vmin, d.vmax)


def random_heads(key: jax.Array, num_q: int, pairs: int | None = None) -> jax.Array:
    """Two distinct Q-head indices (2,) int32, uniformly over ordered pairs, as the official
    `torch.randperm(num_q)[:2]`: the first uniform over the heads, the second over the others. With
    `pairs=k`, k independent pairs (k, 2)."""
    shape = (2,) if pairs is None else (pairs, 2)
    ij = jax.random.randint(key, shape, 0, jnp.array([num_q, num_q - 1], jnp.int32))
    first, second = ij[..., 0], ij[..., 1]
    return jnp.stack([first, second + (second >= first)], axis=-1).astype(jnp.int32)


def param_count(params: Params) -> int:
    return int(sum(np.prod(x.shape) for x in jax.tree.leaves(params)))


def mlp_matmul_flops(sizes: tuple[int, ...]) -> int:
    """Multiply-add FLOPs (2 per MAC) of one row through dense layers of widths `sizes` (in, h...,
    out)."""
    return int(sum(2 * a * b for a, b in zip(sizes[:-1], sizes[1:], strict=False)))
