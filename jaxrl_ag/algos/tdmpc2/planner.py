"""MPPI in the latent space of a world model, as the official TD-MPC2 plans (nicklashansen/tdmpc2:
`tdmpc2/tdmpc2.py`, `_plan` and `_estimate_value`; the paper's sec. 3.2 and Algorithm 1 of appendix A).

One decision, for one latent state z:
1. `num_pi_trajs` action sequences from the policy prior, rolled through the latent dynamics;
2. a Gaussian over sequences (horizon, action_dim): mean = the previous plan shifted by one step (zeros
   at an episode's start), std = max_std;
3. `iterations` times: `num_samples - num_pi_trajs` sequences from the Gaussian (clipped to [-1, 1]) beside
   the policy's; each sequence's value = sum_t gamma^t r(z_t, a_t) + gamma^H Q(z_H, pi(z_H)) (Q: the mean
   of two random heads; after a predicted termination, nothing more), the `num_elites` best kept, weights
   exp(temperature * (value - max)), the mean and std refitted to the elites (std clipped to
   [min_std, max_std]);
4. the action: the first step of one elite drawn with probability equal to its weight, plus std[0] times
   standard-normal noise while training (none when evaluating), clipped to [-1, 1].

The planner only sees a `LatentModel` (functions of latent states), so it plans with the learned model or
with any known one (the quadratic check in the tests). `plan` is for one environment; vmap it over envs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxrl_ag.algos.tdmpc2.model import Params, WorldModel, mlp_matmul_flops, random_heads


class LatentModel(NamedTuple):
    """What MPPI needs of a model; z is (S, latent), a is (S, action_dim)."""

    next: Callable[[jax.Array, jax.Array], jax.Array]  # (z, a) -> z'
    reward: Callable[[jax.Array, jax.Array], jax.Array]  # (z, a) -> r (S,)
    policy: Callable[[jax.Array, jax.Array], jax.Array]  # (z, key) -> a sampled from the prior
    value: Callable[[jax.Array, jax.Array, jax.Array], jax.Array]  # (z, a, key) -> Q (S,)
    terminated: Callable[[jax.Array], jax.Array] | None = None  # z -> bool (S,), the episode ended on arrival


@dataclass(frozen=True)
class MPPISettings:
    """Planner constants; the defaults are the official `config.yaml`."""

    horizon: int = 3
    iterations: int = 6
    num_samples: int = 512
    num_elites: int = 64
    num_pi_trajs: int = 24
    min_std: float = 0.05
    max_std: float = 2.0
    temperature: float = 0.5
    discount: float = 0.99


class Plan(NamedTuple):
    action: jax.Array  # (action_dim,) in [-1, 1]
    mean: jax.Array  # (horizon, action_dim): the refitted mean, next decision's warm start once shifted
    std: jax.Array  # (horizon, action_dim)


def latent_model(model: WorldModel, params: Params) -> LatentModel:
    """The learned world model as MPPI sees it: Q is the mean of two random online heads of Q(z, pi(z))
    (official `Q(..., return_type='avg')`), without dropout."""
    d = model.dims

    def policy(z, key):
        eps = jax.random.normal(key, z.shape[:-1] + (d.action_dim,))
        return model.pi(params, z, eps)[0]

    def value(z, a, key):
        return model.q_values(params["qs"], random_heads(key, d.num_q), z, a).mean(0)

    terminated = None
    if d.episodic:
        terminated = lambda z: model.termination_logit(params, z) > 0.0  # noqa: E731  sigmoid > 0.5
    return LatentModel(lambda z, a: model.next(params, z, a), lambda z, a: model.reward(params, z, a), policy,
                       value, terminated)


def estimate_value(m: LatentModel, z: jax.Array, actions: jax.Array, discount: float, key: jax.Array) -> jax.Array:
    """Value (S,) of action sequences `actions` (horizon, S, action_dim) from latents z (S, latent)."""

    def step(carry, a):
        z, g, disc, term = carry
        r = m.reward(z, a)
        z = m.next(z, a)
        g = g + disc * (1.0 - term) * r
        if m.terminated is not None:
            term = jnp.minimum(term + m.terminated(z).astype(jnp.float32), 1.0)
        return (z, g, disc * discount, term), None

    zeros = jnp.zeros(z.shape[:-1], jnp.float32)
    (z, g, disc, term), _ = jax.lax.scan(step, (z, zeros, jnp.ones((), jnp.float32), zeros), actions)
    k_pi, k_q = jax.random.split(key)
    return g + disc * (1.0 - term) * m.value(z, m.policy(z, k_pi), k_q)


def policy_rollout(m: LatentModel, z: jax.Array, horizon: int, key: jax.Array) -> jax.Array:
    """Action sequences (horizon, P, action_dim) of the policy prior from latents z (P, latent)."""
    actions = []
    for t, k in enumerate(jax.random.split(key, horizon)):
        a = m.policy(z, k)
        actions.append(a)
        if t < horizon - 1:
            z = m.next(z, a)
    return jnp.stack(actions)


def plan(m: LatentModel, s: MPPISettings, z: jax.Array, prev_mean: jax.Array, key: jax.Array,
         eval_mode: bool = False) -> Plan:
    """One MPPI decision from the latent z (latent,); `prev_mean` (horizon, action_dim) is the previous
    decision's `Plan.mean` (zeros at an episode's start)."""
    h, a_dim = prev_mean.shape
    n_pi, n_rand = s.num_pi_trajs, s.num_samples - s.num_pi_trajs
    k_pi, k_iter, k_pick, k_noise = jax.random.split(key, 4)
    zs = jnp.broadcast_to(z, (s.num_samples,) + z.shape)
    pi_actions = policy_rollout(m, zs[:n_pi], h, k_pi) if n_pi > 0 else jnp.zeros((h, 0, a_dim))
    mean = jnp.concatenate([prev_mean[1:], jnp.zeros((1, a_dim), prev_mean.dtype)], 0)
    std = jnp.full((h, a_dim), s.max_std, jnp.float32)

    def iteration(carry, k):
        mean, std, _, _ = carry
        k_r, k_v = jax.random.split(k)
        r = jax.random.normal(k_r, (h, n_rand, a_dim))
        sampled = jnp.clip(mean[:, None] + std[:, None] * r, -1.0, 1.0)
        actions = jnp.concatenate([pi_actions, sampled], axis=1)
        value = jnp.nan_to_num(estimate_value(m, zs, actions, s.discount, k_v), nan=0.0)
        elite_value, idx = jax.lax.top_k(value, s.num_elites)
        elites = actions[:, idx]  # (h, E, a_dim)
        score = jnp.exp(s.temperature * (elite_value - elite_value.max()))
        score = score / score.sum()
        w = score[None, :, None]
        mean = jnp.sum(w * elites, axis=1) / (score.sum() + 1e-9)
        std = jnp.sqrt(jnp.sum(w * (elites - mean[:, None]) ** 2, axis=1) / (score.sum() + 1e-9))
        std = jnp.clip(std, s.min_std, s.max_std)
        return (mean, std, elites, score), None

    init = (mean, std, jnp.zeros((h, s.num_elites, a_dim)), jnp.zeros((s.num_elites,)))
    (mean, std, elites, score), _ = jax.lax.scan(iteration, init, jax.random.split(k_iter, s.iterations))
    # Official: a Gumbel-softmax sample of the elites by score, i.e. a categorical draw.
    pick = jax.random.categorical(k_pick, jnp.log(score))
    action = elites[0, pick]
    if not eval_mode:
        action = action + std[0] * jax.random.normal(k_noise, (a_dim,))
    return Plan(jnp.clip(action, -1.0, 1.0), mean, std)


def plan_matmul_flops(dims: Any, s: MPPISettings) -> dict[str, int]:
    """Multiply-add FLOPs of one `plan` with the learned model, counted layer by layer (bias adds,
    LayerNorm, activations, sampling and sorting excluded): the encoder's pass on the observation is
    counted apart from the planning proper.

    Per sampled sequence and iteration: `horizon` x (reward + dynamics), then one policy pass and two Q
    heads at the last latent; the policy trajectories add `horizon` policy and `horizon - 1` dynamics passes
    per trajectory, once per decision."""
    L, M, A, B = dims.latent_dim, dims.mlp_dim, dims.action_dim, dims.num_bins
    dyn = mlp_matmul_flops((L + A, M, M, L))
    rew = mlp_matmul_flops((L + A, M, M, B))
    pi = mlp_matmul_flops((L, M, M, 2 * A))
    q = mlp_matmul_flops((L + A, M, M, B))
    term = mlp_matmul_flops((L, M, M, 1)) if dims.episodic else 0
    per_seq = s.horizon * (rew + dyn + term) + pi + 2 * q
    if dims.encoder == "conv1d":
        enc = _conv1d_flops(dims)
    else:
        widths = (dims.obs_dim,) + (dims.enc_dim,) * max(dims.num_enc_layers - 1, 1) + (L,)
        enc = mlp_matmul_flops(widths)
    prior = s.num_pi_trajs * (s.horizon * pi + (s.horizon - 1) * dyn)
    planning = s.iterations * s.num_samples * per_seq + prior
    return {"planning": int(planning), "encoder": int(enc), "total": int(planning + enc)}


def _conv1d_flops(dims: Any) -> int:
    from jaxrl_ag.algos.tdmpc2.model import CONV1D_LAYERS

    length, ch_in, flops = dims.obs_dim, 1, 0
    for _, k, st in CONV1D_LAYERS:
        length = (length - k) // st + 1
        flops += 2 * length * k * ch_in * dims.num_channels
        ch_in = dims.num_channels
    return flops + 2 * length * ch_in * dims.latent_dim
