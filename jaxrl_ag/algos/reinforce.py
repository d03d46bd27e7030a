"""REINFORCE with a learned state-value baseline (Williams 1992), the cartpole seed's policy
gradient (`../shared/reference/seeds/002_*`, sec. 3.1: the gradient of (1/N) sum_i sum_t R over N
sampled episodes), batched over `num_envs` environments as one jitted scan.

The estimator is unbiased: every rollout starts each env on a fresh episode and keeps whole episodes
only, chosen without looking at how they end. An episode is kept when it *starts* within the first
`num_steps - max_steps + 1` steps of the rollout; it then ends inside the rollout whatever its
length, and whether it is kept depends only on the episodes before it, so each kept episode is a
fair draw from the current policy. (Keeping "the steps whose episode ended in the rollout" instead
would favour short episodes and the actions that end them.) Per-step terms are summed and divided by
the fixed `num_envs * num_steps`, so that a constant baseline leaves the expected gradient
unchanged.

    cfg = reinforce.Config(env="cartpole")
    result = jax.jit(jax.vmap(reinforce.make_train(cfg)))(jax.random.split(jax.random.key(0), 16))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import optim, sharding
from jaxrl_ag.algos.common.evaluate import max_episode_steps
from jaxrl_ag.algos.common.loop import Loop, episode_metrics, make_finish, make_train_fn
from jaxrl_ag.algos.common.policy import ActorCritic, rollout
from jaxrl_ag.algos.common.policy import make_act as policy_act
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats


@dataclass(frozen=True)
class Config(C.OnPolicyConfig):
    """REINFORCE settings. `num_steps` must cover at least one whole episode (>= the env's
    `max_steps`).
    Defaults for CartPole-v1: rollouts of exactly one episode in each of 64 envs (the seed's average
    over N sampled episodes), 100 of them, an annealed lr of 1e-2, normalised advantages
    (`benchmarks/cartpole/table.py` regenerates the seed's table with them)."""

    # `tiny`: the smallest run that exercises every piece, for episodes of up to 500 steps
    # (CartPole).
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "tiny": {"num_envs": 2, "num_steps": 500, "total_steps": 2_000, "num_logs": 2,
                 "eval_episodes": 2},
    }

    num_envs: int = 64
    # rollout length; episodes starting in its first num_steps - max_steps + 1 count
    num_steps: int = 500
    total_steps: int = 3_200_000  # 100 rollouts of 64 x 500
    learning_rate: float = 1e-2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    normalize_advantages: bool = True

    def __post_init__(self):
        _, params = self._validate_on_policy("REINFORCE")
        limit = max_episode_steps(params)
        C.require(self.num_steps >= limit,
                  f"Config.num_steps ({self.num_steps}) must be >= the env's max_steps "
                  f"({limit}): REINFORCE learns from whole episodes only")

    def hparams(self) -> HParams:
        return C.hparams_from(self, HParams)


@struct.dataclass
class HParams:
    """The hyperparameters that may be arrays (vmapped over)."""

    learning_rate: jax.Array
    gamma: jax.Array
    ent_coef: jax.Array
    vf_coef: jax.Array


@struct.dataclass
class TrainState:
    params: Any  # {"actor": ..., "critic": ...}
    opt_state: Any
    env_state: Any
    obs: jax.Array
    key: jax.Array
    updates: jax.Array
    hp: HParams


def returns_to_go(rewards: jax.Array, done: jax.Array, gamma: jax.Array) -> jax.Array:
    """Discounted Monte-Carlo returns within episodes over a (T, N) rollout (cut where `done`)."""

    def step(g, x):
        r, d = x
        g = r + gamma * (1.0 - d) * g
        return g, g

    _, g = jax.lax.scan(step, jnp.zeros_like(rewards[0]), (rewards, done), reverse=True)
    return g


def whole_episode_mask(done: jax.Array, last_start: int) -> jax.Array:
    """(T, N) bool: the step belongs to an episode that started at rollout step <= `last_start`.

    The rollout's first step starts an episode in every env; after a `done` at step t the next
    starts at t + 1. With `last_start = T - max_steps`, every masked-in episode ends inside the
    rollout.
    """
    num_steps = done.shape[0]

    def step(start, x):
        t, d = x
        keep = start <= last_start
        return jnp.where(d > 0, t + 1, start), keep

    _, keep = jax.lax.scan(step, jnp.zeros(done.shape[1:], jnp.int32),
                           (jnp.arange(num_steps, dtype=jnp.int32), done))
    return keep


def make_act(cfg: Config, deterministic: bool = True):
    """`act(params, obs, key) -> action` for one observation: the mode, or a sample if not
    deterministic."""
    env, env_params = C.make_env_for(cfg, "REINFORCE", discrete=None)
    policy = ActorCritic(env.action_space(env_params), cfg.hidden, cfg.activation,
                         cfg.log_std_init)
    return policy_act(policy, deterministic)


def make_loop(cfg: Config) -> tuple[Loop, Any]:
    base_env, env_params = C.make_env_for(cfg, "REINFORCE", discrete=None)
    env = EpisodeStats(AutoReset(base_env))
    policy = ActorCritic(env.action_space(env_params), cfg.hidden, cfg.activation,
                         cfg.log_std_init)
    obs_shape = env.observation_space(env_params).shape
    tx = optim.clipped_adam(cfg.max_grad_norm, eps=1e-5)
    n, T = cfg.num_envs, cfg.num_steps
    last_start = T - max_episode_steps(env_params)
    scale = 1.0 / (n * T)
    mesh = sharding.mesh(cfg.devices)

    def reset(key):
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, n),
                                                                env_params)
        return sharding.split_batch((obs, env_state), mesh, n)

    def init(key: jax.Array, hp: HParams | None = None) -> TrainState:
        hp = cfg.hparams() if hp is None else hp
        k_net, k_env, key = jax.random.split(key, 3)
        params = policy.init(k_net, jnp.zeros(obs_shape))
        obs, env_state = reset(k_env)
        return TrainState(params, tx.init(params), env_state, obs, key, jnp.zeros((), jnp.int32),
                          hp)

    def normalize(adv, mask):
        if not cfg.normalize_advantages:
            return adv
        cnt = jnp.maximum(mask.sum(), 1.0)
        mean = jnp.sum(adv * mask) / cnt
        std = jnp.sqrt(jnp.sum(((adv - mean) ** 2) * mask) / cnt)
        return (adv - mean) / (std + 1e-8)

    def iteration(state: TrainState, it: jax.Array):
        hp = state.hp
        key, k_reset, k_roll = jax.random.split(state.key, 3)
        # every rollout starts fresh episodes (see the module docstring)
        obs, env_state = reset(k_reset)
        (env_state, obs), traj = rollout(env, env_params, policy, state.params, env_state, obs,
                                         k_roll, T)
        traj = sharding.split_batch(traj, mesh, n, axis=1)
        returns = returns_to_go(traj.reward, traj.done, hp.gamma)
        mask = whole_episode_mask(traj.done, last_start).astype(jnp.float32)

        def loss_fn(params):
            dist = policy.dist(params, traj.obs)
            logp = policy.log_prob(dist, traj.action)
            value = policy.value(params, traj.obs)
            adv = normalize(jax.lax.stop_gradient(returns - value), mask)
            pg_loss = -jnp.sum(logp * adv * mask) * scale
            v_loss = 0.5 * jnp.sum(((value - returns) ** 2) * mask) * scale
            entropy = jnp.sum(policy.entropy(dist) * mask) * scale
            return pg_loss + hp.vf_coef * v_loss - hp.ent_coef * entropy, (pg_loss, v_loss, entropy)

        (_, (pg_loss, v_loss, entropy)), grads = jax.value_and_grad(loss_fn,
                                                                    has_aux=True)(state.params)
        lr = hp.learning_rate * (1.0 - state.updates / cfg.num_updates if cfg.lr_anneal else 1.0)
        params, opt_state = optim.step(tx, state.params, grads, state.opt_state, lr)
        state = state.replace(params=params, opt_state=opt_state, env_state=env_state, obs=obs,
                              key=key, updates=state.updates + 1)
        kept = traj.episode_done & (mask > 0)  # the training curve shows the episodes learned from
        metrics = {**episode_metrics(traj._replace(episode_done=kept)), "pg_loss": pg_loss,
                   "v_loss": v_loss, "entropy": entropy, "kept_fraction": mask.mean()}
        return state, metrics

    act = make_act(cfg)
    loop = Loop(init, iteration, cfg.num_logs, cfg.updates_per_log, cfg.progress, "reinforce")
    finish = make_finish(base_env, env_params, act, cfg.eval_episodes, cfg.updates_per_log * n * T,
                         cfg.num_logs)
    return loop, finish


def make_train(cfg: Config):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and
    hparams)."""
    return make_train_fn(*make_loop(cfg))
