"""PPO (Schulman et al. 2017, clipped surrogate) with GAE (Schulman et al. 2016) as one jitted scan,
in the PureJaxRL layout (Lu et al. 2022): rollout, advantages, epochs of shuffled minibatches.

Truncated episodes bootstrap from V(final_obs) (Pardo et al. 2018, "Time Limits in Reinforcement
Learning"); terminated ones do not. Discrete (categorical) and continuous (diagonal Gaussian)
actions.

    cfg = ppo.Config(env="cartpole")
    result = jax.jit(jax.vmap(ppo.make_train(cfg)))(jax.random.split(jax.random.key(0), 16))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import optim, sharding
from jaxrl_ag.algos.common.loop import Loop, episode_metrics, make_finish, make_train_fn
from jaxrl_ag.algos.common.policy import ActorCritic, rollout
from jaxrl_ag.algos.common.policy import make_act as policy_act
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats


@dataclass(frozen=True)
class Config(C.OnPolicyConfig):
    """PPO settings. Defaults from PureJaxRL's CartPole config (`purejaxrl/ppo.py`: 4 epochs x 4
    minibatches, clip 0.2, GAE 0.95, entropy 0.01, grad norm 0.5, annealed lr) with 64 envs x
    32-step rollouts, 307,200 env steps and a larger lr, picked on 16 seeds (all >= 475 on CPU and
    on an H200: `benchmarks/results/training_h200_flat_optimiser_variants_2026-12-13.json`)."""

    # `tiny`: the smallest run that exercises every piece (a smoke test of an env, seconds on a
    # CPU).
    # `aircraft` (applied by `jaxrl-ag train aircraft ppo`): a correction to the lead-pursuit pilot
    # (the env's `pursuit_assist`: residual policy learning, Silver et al. 2018) with the reward in
    # hundredths of the pilot-model cost (the 5,000 crash penalty would swamp the clipped value loss),
    # a small initial exploration (std e^-1.5 = 0.22 around the pilot) and a low lr so the first
    # updates do not undo the pilot; 64 envs x 64-step rollouts, 1M env steps [design, CPU runs
    # against the eight scenarios: docs/envs/aircraft.md].
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "tiny": {"num_envs": 2, "num_steps": 8, "total_steps": 32, "update_epochs": 1,
                 "num_minibatches": 2, "num_logs": 2, "eval_episodes": 2},
        "aircraft": {"env_params": {"pursuit_assist": 1.0, "reward_scale": 0.01},
                     "num_envs": 64, "num_steps": 64, "total_steps": 1_024_000,
                     "learning_rate": 1e-4, "num_minibatches": 8, "ent_coef": 0.0,
                     "hidden": (256, 256), "log_std_init": -1.5, "num_logs": 25,
                     "eval_episodes": 16},
    }

    num_envs: int = 64
    num_steps: int = 32
    total_steps: int = 307_200  # 50 log intervals of 3 rollouts of 64 x 32
    learning_rate: float = 5e-3
    update_epochs: int = 4
    num_minibatches: int = 4
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    normalize_advantages: bool = True

    def __post_init__(self):
        self._validate_on_policy("PPO")
        C.positive(self, "update_epochs", "num_minibatches", "clip_eps")
        C.in_unit_interval(self, "gae_lambda")
        C.require((self.num_envs * self.num_steps) % self.num_minibatches == 0,
                  f"num_envs*num_steps ({self.num_envs * self.num_steps}) must divide into "
                  f"num_minibatches ({self.num_minibatches})")

    def hparams(self) -> HParams:
        return C.hparams_from(self, HParams)


@struct.dataclass
class HParams:
    """The hyperparameters that may be arrays (vmapped over)."""

    learning_rate: jax.Array
    gamma: jax.Array
    gae_lambda: jax.Array
    clip_eps: jax.Array
    ent_coef: jax.Array
    vf_coef: jax.Array


@struct.dataclass
class TrainState:
    params: Any  # {"actor": ..., "critic": ...}
    opt_state: Any
    env_state: Any
    obs: jax.Array
    key: jax.Array
    updates: jax.Array  # int32, gradient steps so far
    hp: HParams


class Batch(NamedTuple):
    """One rollout flattened for minibatching; leaves (num_envs * num_steps, ...)."""

    obs: jax.Array
    action: jax.Array
    logp: jax.Array  # under the acting policy
    value: jax.Array  # V(obs) under the acting critic
    adv: jax.Array  # GAE advantage
    ret: jax.Array  # adv + value, the critic's target


def gae(rewards, values, next_values, terminated, done, gamma, lam):
    """Generalised advantage estimates over a (T, N) rollout; traces cut at episode ends,
    bootstrapped from `next_values` (V of each step's s') unless terminated."""

    def step(adv, x):
        r, v, nv, term, d = x
        delta = r + gamma * (1.0 - term) * nv - v
        adv = delta + gamma * lam * (1.0 - d) * adv
        return adv, adv

    _, adv = jax.lax.scan(step, jnp.zeros_like(rewards[0]),
                          (rewards, values, next_values, terminated, done), reverse=True)
    return adv


def make_act(cfg: Config, deterministic: bool = True):
    """`act(params, obs, key) -> action` for one observation: the mode, or a sample if not
    deterministic."""
    env, env_params = C.make_env_for(cfg, "PPO", discrete=None)
    policy = ActorCritic(env.action_space(env_params), cfg.hidden, cfg.activation,
                         cfg.log_std_init)
    return policy_act(policy, deterministic)


def make_loop(cfg: Config) -> tuple[Loop, Any]:
    base_env, env_params = C.make_env_for(cfg, "PPO", discrete=None)
    env = EpisodeStats(AutoReset(base_env))
    policy = ActorCritic(env.action_space(env_params), cfg.hidden, cfg.activation,
                         cfg.log_std_init)
    obs_shape = env.observation_space(env_params).shape
    tx = optim.clipped_adam(cfg.max_grad_norm, eps=1e-5)
    n, T = cfg.num_envs, cfg.num_steps
    total_grad_steps = cfg.num_updates * cfg.update_epochs * cfg.num_minibatches
    mesh = sharding.mesh(cfg.devices)

    def init(key: jax.Array, hp: HParams | None = None) -> TrainState:
        hp = cfg.hparams() if hp is None else hp
        k_net, k_env, key = jax.random.split(key, 3)
        params = policy.init(k_net, jnp.zeros(obs_shape))
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, n),
                                                                env_params)
        obs, env_state = sharding.split_batch((obs, env_state), mesh, n)
        return TrainState(params, tx.init(params), env_state, obs, key, jnp.zeros((), jnp.int32),
                          hp)

    def normalize(adv):
        return (adv - adv.mean()) / (adv.std() + 1e-8) if cfg.normalize_advantages else adv

    def minibatch_step(state: TrainState, mb: Batch):
        hp = state.hp

        def loss_fn(params):
            dist = policy.dist(params, mb.obs)
            logp = policy.log_prob(dist, mb.action)
            value = policy.value(params, mb.obs)
            ratio = jnp.exp(logp - mb.logp)
            a = normalize(mb.adv)
            pg_loss = -jnp.minimum(ratio * a,
                                   jnp.clip(ratio, 1 - hp.clip_eps, 1 + hp.clip_eps) * a).mean()
            v_clipped = mb.value + jnp.clip(value - mb.value, -hp.clip_eps, hp.clip_eps)
            v_loss = 0.5 * jnp.maximum((value - mb.ret) ** 2, (v_clipped - mb.ret) ** 2).mean()
            entropy = policy.entropy(dist).mean()
            return pg_loss + hp.vf_coef * v_loss - hp.ent_coef * entropy, (pg_loss, v_loss, entropy)

        (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        lr = hp.learning_rate * (1.0 - state.updates / total_grad_steps if cfg.lr_anneal else 1.0)
        params, opt_state = optim.step(tx, state.params, grads, state.opt_state, lr)
        return state.replace(params=params, opt_state=opt_state, updates=state.updates + 1), aux

    def iteration(state: TrainState, it: jax.Array):
        hp = state.hp
        key, k_roll = jax.random.split(state.key)
        key, k_epochs = jax.random.split(key)
        (env_state, obs), traj = rollout(env, env_params, policy, state.params, state.env_state,
                                         state.obs, k_roll, T)
        env_state, obs = sharding.split_batch((env_state, obs), mesh, n)
        traj = sharding.split_batch(traj, mesh, n, axis=1)
        values = policy.value(state.params, traj.obs)
        next_values = policy.value(state.params, traj.final_obs)
        adv = gae(traj.reward, values, next_values, traj.terminated, traj.done, hp.gamma,
                  hp.gae_lambda)
        batch = Batch(traj.obs, traj.action, traj.logp, values, adv, adv + values)
        batch = jax.tree.map(lambda x: x.reshape((n * T,) + x.shape[2:]), batch)

        def epoch(state, k):
            perm = jax.random.permutation(k, n * T)
            mbs = jax.tree.map(lambda x: x[perm].reshape((cfg.num_minibatches, -1) + x.shape[1:]),
                               batch)
            return jax.lax.scan(minibatch_step, state, mbs)

        state = state.replace(env_state=env_state, obs=obs, key=key)
        state, (pg_loss, v_loss, entropy) = jax.lax.scan(
            epoch, state, jax.random.split(k_epochs, cfg.update_epochs))
        metrics = {**episode_metrics(traj), "pg_loss": pg_loss.mean(), "v_loss": v_loss.mean(),
                   "entropy": entropy.mean()}
        return state, metrics

    act = make_act(cfg)
    loop = Loop(init, iteration, cfg.num_logs, cfg.updates_per_log, cfg.progress, "ppo")
    finish = make_finish(base_env, env_params, act, cfg.eval_episodes, cfg.updates_per_log * n * T,
                         cfg.num_logs)
    return loop, finish


def make_train(cfg: Config):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and
    hparams)."""
    return make_train_fn(*make_loop(cfg))
