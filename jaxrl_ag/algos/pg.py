"""Policy gradient as one jitted scan: REINFORCE with a learned baseline, and PPO.

- `ReinforceConfig`: Williams (1992) REINFORCE with a state-value baseline, the seed's method
  (`../shared/reference/seeds/002_*`, sec. 3.1), batched over `num_envs` environments. Each update uses the
  Monte-Carlo return-to-go of every step whose episode ended inside the rollout; steps of episodes still
  running at the rollout's end are masked out (their returns are unknown), so the estimate stays unbiased.
- `PPOConfig`: Schulman et al. (2017) clipped surrogate with GAE (Schulman et al. 2016), in the PureJaxRL
  layout (Lu et al. 2022). Truncated episodes bootstrap from V(final_obs) (Pardo et al. 2018, "Time Limits
  in Reinforcement Learning").

Both handle discrete (categorical) and continuous (diagonal Gaussian; the env clips to its box) actions.

    cfg = pg.PPOConfig(env="cartpole")
    result = jax.jit(jax.vmap(pg.make_train(cfg)))(jax.random.split(jax.random.key(0), 16))
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import optim
from jaxrl_ag.algos.common.loop import Loop, episode_metrics, make_finish, make_train_fn
from jaxrl_ag.algos.common.networks import (
    CategoricalActor,
    GaussianActor,
    ValueNetwork,
    gaussian_entropy,
    gaussian_log_prob,
)
from jaxrl_ag.core.spaces import Discrete
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats


@dataclass(frozen=True)
class _Common:
    env: str = "cartpole"
    env_params: dict[str, Any] = field(default_factory=dict)
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    gamma: float = 0.99
    max_grad_norm: float = 0.5
    lr_anneal: bool = True
    num_logs: int = 50
    eval_episodes: int = 128
    progress: bool = False

    def _validate_common(self, algo: str) -> None:
        C.positive(self, "num_envs", "num_steps", "total_steps", "learning_rate", "max_grad_norm", "num_logs",
                   "eval_episodes")
        C.in_unit_interval(self, "gamma")
        C.require(self.num_updates >= 1, f"total_steps={self.total_steps} is less than one log interval of "
                  f"num_envs*num_steps*num_logs = {self.num_envs * self.num_steps * self.num_logs}")
        C.make_env_for(self, algo, discrete=None)

    @property
    def updates_per_log(self) -> int:
        return self.total_steps // (self.num_envs * self.num_steps * self.num_logs)

    @property
    def num_updates(self) -> int:
        return self.updates_per_log * self.num_logs

    @property
    def env_steps(self) -> int:
        return self.num_updates * self.num_envs * self.num_steps

    def hparams(self) -> HParams:
        return HParams(**{f.name: jnp.asarray(getattr(self, f.name), jnp.float32) for f in dataclasses.fields(HParams)})


@dataclass(frozen=True)
class ReinforceConfig(_Common):
    """REINFORCE with baseline. Defaults tuned for CartPole-v1 (benchmarks/cartpole_table.py)."""

    num_envs: int = 64
    num_steps: int = 500  # rollout length; CartPole-v1 episodes are at most 500 steps
    total_steps: int = 3_200_000
    learning_rate: float = 1e-2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    gae_lambda: float = 1.0  # unused by REINFORCE (Monte-Carlo returns); kept so HParams are shared
    clip_eps: float = 0.0  # unused by REINFORCE
    normalize_advantages: bool = True

    def __post_init__(self):
        self._validate_common("REINFORCE")


@dataclass(frozen=True)
class PPOConfig(_Common):
    """PPO. Defaults from PureJaxRL's CartPole config (`purejaxrl/ppo.py`: 4 epochs x 4 minibatches, clip
    0.2, GAE 0.95, entropy 0.01, grad norm 0.5, annealed lr) with 64 envs x 32-step rollouts, 307,200 env
    steps and a larger lr. Wall-clock follows the sequential steps (150 rollouts of 32 steps, 2,400 gradient
    steps), not the env steps. 16 seeds: all 16 >= 475 on the 2-core CPU (mean 499.9) and on an H200 (500.0,
    run 0.71 s against 1.57 s for the earlier 32 x 64 at 512k and lr 3e-3, which also gave 16/16;
    benchmarks/results/training_NVIDIA_H200-session5a.json); 204,800 steps gave 15/16 at best (CPU)."""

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
        self._validate_common("PPO")
        C.positive(self, "update_epochs", "num_minibatches", "clip_eps")
        C.in_unit_interval(self, "gae_lambda")
        C.require((self.num_envs * self.num_steps) % self.num_minibatches == 0,
                  f"num_envs*num_steps ({self.num_envs * self.num_steps}) must divide into "
                  f"num_minibatches ({self.num_minibatches})")


Config = PPOConfig


@struct.dataclass
class HParams:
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
    updates: jax.Array
    hp: HParams


class _Policy:
    """Actor + critic networks for an action space, with sample / log_prob / entropy / greedy action."""

    def __init__(self, cfg: _Common, space: Any):
        self.discrete = isinstance(space, Discrete)
        if self.discrete:
            self.actor = CategoricalActor(space.n, cfg.hidden, cfg.activation)
        else:
            self.actor = GaussianActor(space.shape[0], cfg.hidden, cfg.activation)
        self.critic = ValueNetwork(cfg.hidden, cfg.activation)

    def init(self, key: jax.Array, obs: jax.Array) -> dict[str, Any]:
        ka, kc = jax.random.split(key)
        return {"actor": self.actor.init(ka, obs), "critic": self.critic.init(kc, obs)}

    def dist(self, params, obs):
        return self.actor.apply(params["actor"], obs)

    def value(self, params, obs):
        return self.critic.apply(params["critic"], obs)

    def sample(self, dist, key):
        if self.discrete:
            return jax.random.categorical(key, dist).astype(jnp.int32)
        mean, log_std = dist
        return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)

    def log_prob(self, dist, action):
        if self.discrete:
            return jnp.take_along_axis(jax.nn.log_softmax(dist), action[..., None], axis=-1)[..., 0]
        return gaussian_log_prob(*dist, action)

    def entropy(self, dist):
        if self.discrete:
            logp = jax.nn.log_softmax(dist)
            return -jnp.sum(jnp.exp(logp) * logp, axis=-1)
        mean, log_std = dist
        return jnp.broadcast_to(gaussian_entropy(log_std), mean.shape[:-1])

    def greedy(self, dist):
        if self.discrete:
            return jnp.argmax(dist, axis=-1).astype(jnp.int32)
        return dist[0]


def make_act(cfg: _Common, deterministic: bool = True):
    """`act(params, obs, key) -> action` for one observation: the mode, or a sample if not deterministic."""
    env, env_params = C.make_env_for(cfg, "policy gradient", discrete=None)
    policy = _Policy(cfg, env.action_space(env_params))

    def act(params, obs, key):
        dist = policy.dist(params, obs)
        return policy.greedy(dist) if deterministic else policy.sample(dist, key)

    return act


def _gae(rewards, values, next_values, terminated, done, gamma, lam):
    """Generalised advantage estimates over a (T, N) rollout; traces cut at episode ends."""

    def step(adv, x):
        r, v, nv, term, d = x
        delta = r + gamma * (1.0 - term) * nv - v
        adv = delta + gamma * lam * (1.0 - d) * adv
        return adv, adv

    _, adv = jax.lax.scan(step, jnp.zeros_like(rewards[0]), (rewards, values, next_values, terminated, done),
                          reverse=True)
    return adv


def _returns_to_go(rewards, done, gamma):
    """Monte-Carlo discounted returns within episodes, and the mask of steps whose episode ended in the
    rollout (only those returns are complete)."""

    def step(carry, x):
        g, ended = carry
        r, d = x
        g = r + gamma * (1.0 - d) * g
        ended = (d > 0) | ended
        return (g, ended), (g, ended)

    init = (jnp.zeros_like(rewards[0]), jnp.zeros(done.shape[1:], bool))
    _, (g, ended) = jax.lax.scan(step, init, (rewards, done), reverse=True)
    return g, ended


def make_loop(cfg: _Common) -> tuple[Loop, Any]:
    reinforce = isinstance(cfg, ReinforceConfig)
    base_env, env_params = C.make_env_for(cfg, "REINFORCE" if reinforce else "PPO", discrete=None)
    env = EpisodeStats(AutoReset(base_env))
    policy = _Policy(cfg, env.action_space(env_params))
    obs_shape = env.observation_space(env_params).shape
    tx = optim.clipped_adam(cfg.max_grad_norm, eps=1e-5)
    n, T = cfg.num_envs, cfg.num_steps
    total_grad_steps = cfg.num_updates * (1 if reinforce else cfg.update_epochs * cfg.num_minibatches)

    def init(key: jax.Array, hp: HParams | None = None) -> TrainState:
        hp = cfg.hparams() if hp is None else hp
        k_net, k_env, key = jax.random.split(key, 3)
        params = policy.init(k_net, jnp.zeros(obs_shape))
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, n), env_params)
        return TrainState(params, tx.init(params), env_state, obs, key, jnp.zeros((), jnp.int32), hp)

    def rollout(state: TrainState):
        def step(carry, key):
            env_state, obs = carry
            k_act, k_env = jax.random.split(key)
            dist = policy.dist(state.params, obs)
            action = policy.sample(dist, k_act)
            logp = policy.log_prob(dist, action)
            ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_env, n), env_state, action,
                                                              env_params)
            tr = {
                "obs": obs,
                "action": action,
                "logp": logp,
                "reward": ts.reward,
                "terminated": ts.terminated.astype(jnp.float32),
                "done": ts.done.astype(jnp.float32),
                "final_obs": ts.info["final_obs"],
                "episode_done": ts.info["episode_done"],
                "episode_return": ts.info["episode_return"],
                "episode_length": ts.info["episode_length"],
            }
            return (ts.state, ts.obs), tr

        key, k_roll = jax.random.split(state.key)
        (env_state, obs), traj = jax.lax.scan(step, (state.env_state, state.obs), jax.random.split(k_roll, T))
        return state.replace(env_state=env_state, obs=obs, key=key), traj

    def apply_grads(state: TrainState, grads):
        frac = state.updates / total_grad_steps
        lr = state.hp.learning_rate * (1.0 - frac if cfg.lr_anneal else 1.0)
        params, opt_state = optim.step(tx, state.params, grads, state.opt_state, lr)
        return state.replace(params=params, opt_state=opt_state, updates=state.updates + 1)

    def normalize(adv, mask=None):
        if not cfg.normalize_advantages:
            return adv
        if mask is None:
            return (adv - adv.mean()) / (adv.std() + 1e-8)
        cnt = jnp.maximum(mask.sum(), 1.0)
        mean = jnp.sum(adv * mask) / cnt
        std = jnp.sqrt(jnp.sum(((adv - mean) ** 2) * mask) / cnt)
        return (adv - mean) / (std + 1e-8)

    def reinforce_update(state: TrainState, traj):
        hp = state.hp
        returns, valid = _returns_to_go(traj["reward"], traj["done"], hp.gamma)
        mask = valid.astype(jnp.float32)

        def loss_fn(params):
            dist = policy.dist(params, traj["obs"])
            logp = policy.log_prob(dist, traj["action"])
            value = policy.value(params, traj["obs"])
            adv = normalize(jax.lax.stop_gradient(returns - value), mask)
            cnt = jnp.maximum(mask.sum(), 1.0)
            pg_loss = -jnp.sum(logp * adv * mask) / cnt
            v_loss = 0.5 * jnp.sum(((value - returns) ** 2) * mask) / cnt
            entropy = jnp.sum(policy.entropy(dist) * mask) / cnt
            return pg_loss + hp.vf_coef * v_loss - hp.ent_coef * entropy, (pg_loss, v_loss, entropy)

        (loss, (pg_loss, v_loss, entropy)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        return apply_grads(state, grads), {"pg_loss": pg_loss, "v_loss": v_loss, "entropy": entropy}

    def ppo_update(state: TrainState, traj):
        hp = state.hp
        values = policy.value(state.params, traj["obs"])
        next_values = policy.value(state.params, traj["final_obs"])
        adv = _gae(traj["reward"], values, next_values, traj["terminated"], traj["done"], hp.gamma,
                   hp.gae_lambda)
        batch = {"obs": traj["obs"], "action": traj["action"], "logp": traj["logp"], "value": values,
                 "adv": adv, "ret": adv + values}
        batch = jax.tree.map(lambda x: x.reshape((n * T,) + x.shape[2:]), batch)

        def minibatch_step(state, mb):
            def loss_fn(params):
                dist = policy.dist(params, mb["obs"])
                logp = policy.log_prob(dist, mb["action"])
                value = policy.value(params, mb["obs"])
                ratio = jnp.exp(logp - mb["logp"])
                a = normalize(mb["adv"])
                pg_loss = -jnp.minimum(ratio * a, jnp.clip(ratio, 1 - hp.clip_eps, 1 + hp.clip_eps) * a).mean()
                v_clipped = mb["value"] + jnp.clip(value - mb["value"], -hp.clip_eps, hp.clip_eps)
                v_loss = 0.5 * jnp.maximum((value - mb["ret"]) ** 2, (v_clipped - mb["ret"]) ** 2).mean()
                entropy = policy.entropy(dist).mean()
                return pg_loss + hp.vf_coef * v_loss - hp.ent_coef * entropy, (pg_loss, v_loss, entropy)

            (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
            return apply_grads(state, grads), aux

        def epoch(state, key):
            perm = jax.random.permutation(key, n * T)
            mbs = jax.tree.map(lambda x: x[perm].reshape((cfg.num_minibatches, -1) + x.shape[1:]), batch)
            return jax.lax.scan(minibatch_step, state, mbs)

        key, k_epochs = jax.random.split(state.key)
        state, (pg_loss, v_loss, entropy) = jax.lax.scan(
            epoch, state.replace(key=key), jax.random.split(k_epochs, cfg.update_epochs)
        )
        return state, {"pg_loss": pg_loss.mean(), "v_loss": v_loss.mean(), "entropy": entropy.mean()}

    def iteration(state: TrainState, it: jax.Array):
        state, traj = rollout(state)
        state, losses = (reinforce_update if reinforce else ppo_update)(state, traj)
        metrics = {
            **episode_metrics(traj),
            **losses,
        }
        return state, metrics

    act = make_act(cfg)
    loop = Loop(init, iteration, cfg.num_logs, cfg.updates_per_log, cfg.progress, "reinforce" if reinforce else "ppo")

    finish = make_finish(base_env, env_params, act, cfg.eval_episodes, cfg.updates_per_log * n * T, cfg.num_logs)
    return loop, finish


def make_train(cfg: _Common):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and hparams)."""
    return make_train_fn(*make_loop(cfg))
