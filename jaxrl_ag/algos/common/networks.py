"""Flax (linen) networks shared by the algorithms. Parameters are plain pytrees, so seeds vmap."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

ACTIVATIONS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "relu": nn.relu,
    "tanh": nn.tanh,
    "elu": nn.elu,
    "gelu": nn.gelu,
    "silu": nn.silu,
}


def activation(name: str) -> Callable[[jax.Array], jax.Array]:
    if name not in ACTIVATIONS:
        raise ValueError(f"unknown activation {name!r}; valid: {', '.join(ACTIVATIONS)}")
    return ACTIVATIONS[name]


def orthogonal(scale: float = 1.0) -> Callable[..., jax.Array]:
    """`flax.linen.initializers.orthogonal(scale)` with the same values, drawn one matrix at a time
    under `vmap` (over seeds or stacked critics) instead of as one batched QR.

    On the CPU, jaxlib's LAPACK QR kernel spreads a batch over the thread pool that also runs the
    devices of a run split across several CPU devices; devices inside that kernel then wait for pool
    threads that the other devices hold in an all-reduce, and the run never returns (jax 0.10.2: TD3's
    two critics split over 8 devices). One matrix at a time runs inside the calling thread.
    """
    base = nn.initializers.orthogonal(scale)

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        @jax.custom_batching.custom_vmap
        def draw(key):
            return base(key, shape, dtype)

        @draw.def_vmap
        def _draw_each(axis_size, in_batched, key):
            return jax.lax.map(draw, key), True

        return draw(key)

    return init


def _dense(features: int, scale: float = np.sqrt(2)) -> nn.Dense:
    # Orthogonal init with gain sqrt(2) for hidden layers (Engstrom et al. 2020, "Implementation
    # Matters in Deep Policy Gradients", sec. 3; the PureJaxRL/CleanRL default).
    return nn.Dense(features, kernel_init=orthogonal(scale), bias_init=nn.initializers.zeros)


class MLP(nn.Module):
    """Dense layers with an activation after each, optional LayerNorm before the activation.

    Input (..., d_in) -> output (..., hidden[-1]) (no output layer).
    """

    hidden: Sequence[int] = (64, 64)
    act: str = "tanh"
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        f = activation(self.act)
        for width in self.hidden:
            x = _dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = f(x)
        return x


class QNetwork(nn.Module):
    """Q-values for a discrete action space: obs (..., d) -> (..., num_actions).

    `dueling=True` uses the dueling head of Wang et al. 2016 (eq. 9): Q = V + A - mean(A).
    """

    num_actions: int
    hidden: Sequence[int] = (64, 64)
    act: str = "relu"
    layer_norm: bool = False
    dueling: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        h = MLP(self.hidden, self.act, self.layer_norm)(obs)
        if not self.dueling:
            return _dense(self.num_actions, 1.0)(h)
        value = _dense(1, 1.0)(h)
        adv = _dense(self.num_actions, 1.0)(h)
        return value + adv - adv.mean(axis=-1, keepdims=True)


class CategoricalActor(nn.Module):
    """Logits of a categorical policy: obs (..., d) -> (..., num_actions)."""

    num_actions: int
    hidden: Sequence[int] = (64, 64)
    act: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        # Small last-layer gain keeps the initial policy close to uniform (Andrychowicz et al. 2021,
        # sec. 3.2).
        return _dense(self.num_actions, 0.01)(MLP(self.hidden, self.act)(obs))


class GaussianActor(nn.Module):
    """Mean and log-std of a diagonal Gaussian policy: obs (..., d) -> ((..., k), (k,)).

    The log-std is a state-independent parameter, initialised to `log_std_init`.
    """

    action_dim: int
    hidden: Sequence[int] = (64, 64)
    act: str = "tanh"
    log_std_init: float = 0.0

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean = _dense(self.action_dim, 0.01)(MLP(self.hidden, self.act)(obs))
        log_std = self.param("log_std", nn.initializers.constant(self.log_std_init),
                             (self.action_dim,))
        return mean, log_std


class ValueNetwork(nn.Module):
    """State value: obs (..., d) -> (...)."""

    hidden: Sequence[int] = (64, 64)
    act: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.squeeze(_dense(1, 1.0)(MLP(self.hidden, self.act)(obs)), -1)


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, x: jax.Array) -> jax.Array:
    """Log-density of a diagonal Gaussian, summed over the last axis."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1)


def _symmetric_uniform(scale: float):
    """Initialiser drawing from U[-scale, scale]."""

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        return jax.random.uniform(key, shape, dtype, -scale, scale)

    return init


def _final_dense(features: int, scale: float) -> nn.Dense:
    # Output layer of a DDPG actor or critic: weights and biases from U[-3e-3, 3e-3] (Lillicrap et
    # al. 2016, "Continuous control with deep reinforcement learning", sec. 7), so the initial
    # policy is near the centre of the action box and the initial Q near 0.
    return nn.Dense(features, kernel_init=_symmetric_uniform(scale),
                    bias_init=_symmetric_uniform(scale))


class DeterministicActor(nn.Module):
    """Deterministic policy for a box: obs (..., d) -> action (..., action_dim) in [-1, 1] (tanh).

    The caller maps [-1, 1] to the env's [low, high] (`scale_action`)."""

    action_dim: int
    hidden: Sequence[int] = (256, 256)
    act: str = "relu"
    final_init: float = 3e-3

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        h = MLP(self.hidden, self.act)(obs)
        return jnp.tanh(_final_dense(self.action_dim, self.final_init)(h))


class ContinuousQNetwork(nn.Module):
    """Q(s, a) for a continuous action: obs (..., d), action (..., k) -> (...).

    With empty `obs_hidden` and `action_hidden` the input is concat(obs, action) (Fujimoto et al.
    2018; CleanRL).
    Otherwise obs and action first pass through their own layers, and the two branches are
    concatenated ("merged") before `hidden`: the critic that starts as two networks merging in a
    later hidden layer.
    `layer_norm` puts a LayerNorm before every hidden activation."""

    hidden: Sequence[int] = (256, 256)
    act: str = "relu"
    obs_hidden: Sequence[int] = ()
    action_hidden: Sequence[int] = ()
    final_init: float = 3e-3
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        s = MLP(self.obs_hidden, self.act, self.layer_norm)(obs)
        a = MLP(self.action_hidden, self.act, self.layer_norm)(action)
        h = MLP(self.hidden, self.act, self.layer_norm)(jnp.concatenate([s, a], axis=-1))
        return jnp.squeeze(_final_dense(1, self.final_init)(h), -1)


def scale_action(unit: jax.Array, low: np.ndarray, high: np.ndarray) -> jax.Array:
    """Map an action in [-1, 1] (per axis) to the box [low, high]:
    low + (unit + 1) (high - low) / 2."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return low + (unit + 1.0) * (0.5 * (high - low))
