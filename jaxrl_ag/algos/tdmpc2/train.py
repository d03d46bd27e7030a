"""TD-MPC2's training run as one `lax.scan` (`algos/common/loop.py`): acting, replay and updates for
`num_envs` envs in lockstep, the official online trainer's schedule (nicklashansen/tdmpc2:
`tdmpc2/trainer/online_trainer.py`) made vectorised:

- seeding: the first ceil(seed_steps / num_envs) vector steps act uniformly at random;
- at the end of the last seeding step, `pretrain_updates` updates back to back (the official
  "pretraining on seed data");
- then every vector step plans each env's action with MPPI (warm-started from that env's previous
  plan, reset where its episode ended), steps the envs, stores the transitions and makes
  `utd_ratio * num_envs` updates.

An update: sample B sub-trajectories (`buffer.py`), one Adam step of the world model (clip 20; the
encoder at lr * enc_lr_scale), one Adam step of the policy prior (eps 1e-5, clip 20) with the Q
heads just updated, then the target Qs <- lerp(target, Q, tau).

Actions are planned in [-1, 1] and mapped affinely onto the env's Box.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.flatten_util
import jax.numpy as jnp
import optax
from flax import struct

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import optim
from jaxrl_ag.algos.common.evaluate import EvalResult, max_episode_steps
from jaxrl_ag.algos.common.loop import Loop, episode_metrics, make_finish, make_train_fn
from jaxrl_ag.algos.tdmpc2 import buffer as replay
from jaxrl_ag.algos.tdmpc2.config import Config
from jaxrl_ag.algos.tdmpc2.loss import LossCoefs, draw_noise, policy_loss, world_model_loss
from jaxrl_ag.algos.tdmpc2.model import WorldModel
from jaxrl_ag.algos.tdmpc2.planner import latent_model, plan
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats

_WORLD_METRICS = ("consistency_loss", "reward_loss", "value_loss", "termination_loss", "total_loss",
                  "td_target", "grad_norm")
_PI_METRICS = ("pi_loss", "pi_entropy", "pi_scale", "bc_loss", "q_mean", "pi_grad_norm")


@struct.dataclass
class HParams:
    """The settings that may be arrays (vmapped over)."""

    lr: jax.Array
    tau: jax.Array
    entropy_coef: jax.Array
    prior_coef: jax.Array
    consistency_coef: jax.Array
    reward_coef: jax.Array
    value_coef: jax.Array
    termination_coef: jax.Array


@struct.dataclass
class TrainState:
    params: Any  # the world model's parameters (encoder, dynamics, reward, pi, qs[, termination])
    target_qs: Any
    opt_state: Any  # Adam of everything but pi
    pi_opt_state: Any
    scale: jax.Array  # RunningScale of the policy loss
    buffer: replay.SequenceReplay
    env_state: Any
    obs: jax.Array  # (N, obs_dim)
    plan_mean: jax.Array  # (N, horizon, action_dim), each env's last plan (zeros after a reset)
    ep_step: jax.Array  # (N,) int32, steps taken in each env's current episode
    key: jax.Array
    updates: jax.Array  # int32
    hp: HParams


class _Setup:
    """Everything static a run needs, built once from the config."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.base_env, self.env_params = C.make_env_for(cfg, "TD-MPC2", discrete=False)
        space = self.base_env.action_space(self.env_params)
        self.low = jnp.asarray(space.low, jnp.float32)
        self.high = jnp.asarray(space.high, jnp.float32)
        self.obs_dim = self.base_env.observation_space(self.env_params).shape[0]
        self.action_dim = space.shape[0]
        self.model = WorldModel(cfg.model_dims(self.obs_dim, self.action_dim))
        self.plan_model = self.model.with_dtype(jnp.bfloat16 if cfg.plan_dtype == "bfloat16"
                                                else jnp.float32)
        self.discount = cfg.resolved_discount(self.env_params)
        self.mppi = cfg.mppi(self.action_dim, self.discount)
        self.seed_iters = cfg.seed_iters_for(cfg.episode_length_of(self.env_params))
        self.pretrain_updates = cfg.resolved_pretrain_updates(self.env_params)
        self.reference = (None if cfg.seed_policy == "random"
                          else cfg.reference(self.base_env, self.env_params))

    def from_env(self, action: jax.Array) -> jax.Array:
        """The env's Box -> [-1, 1] (the inverse of `to_env`), clipped."""
        return jnp.clip(2.0 * (action - self.low) / (self.high - self.low) - 1.0, -1.0, 1.0)

    def reference_act(self, obs: jax.Array, keys: jax.Array) -> jax.Array:
        """The seed policy's actions (N, action_dim) in [-1, 1] for observations (N, obs_dim)."""
        ref = self.reference
        return self.from_env(jax.vmap(lambda o, k: ref.act(ref.act_params, o, k))(obs, keys))

    def to_env(self, action: jax.Array) -> jax.Array:
        """[-1, 1] -> the env's Box."""
        return self.low + 0.5 * (action + 1.0) * (self.high - self.low)

    def act_one(self, params: Any, obs: jax.Array, prev_mean: jax.Array, key: jax.Array,
                eval_mode: bool) -> tuple[jax.Array, jax.Array]:
        """One env's action in [-1, 1] and its new plan mean (official `act`)."""
        if not self.cfg.mpc:
            z = self.model.encode(params, obs)
            eps = jax.random.normal(key, (self.action_dim,))
            a, info = self.model.pi(params, z, eps)
            return (info.mean if eval_mode else a), prev_mean
        z = self.plan_model.encode(params, obs)
        p = plan(latent_model(self.plan_model, params), self.mppi, z, prev_mean, key, eval_mode)
        return p.action, p.mean

    def act_batch(self, params, obs, means, keys, eval_mode):
        fn = jax.vmap(lambda o, m, k: self.act_one(params, o, m, k, eval_mode))
        b = self.cfg.plan_batch
        if b and b < obs.shape[0]:
            return jax.lax.map(lambda x: fn(*x), (obs, means, keys), batch_size=b)
        return fn(obs, means, keys)


def make_act(cfg: Config):
    """Greedy policy `act(params, obs, key) -> action` (env units) for one observation: a plan from
    a cold start (no previous plan to shift) without exploration noise; the policy prior's mean when
    mpc=False.
    `make_evaluate` evaluates with warm-started plans, as the official evaluation does."""
    s = _Setup(cfg)
    zero = jnp.zeros((cfg.horizon, s.action_dim), jnp.float32)

    def act(params, obs, key):
        return s.to_env(s.act_one(params, obs, zero, key, eval_mode=True)[0])

    return act


def make_evaluate(cfg: Config):
    """`evaluate(params, key, num_episodes) -> EvalResult`: the official evaluation protocol: each
    episode plans with the previous step's plan as warm start (zeros at its first step), no
    exploration noise."""
    s = _Setup(cfg)
    env = s.base_env
    limit = max_episode_steps(s.env_params)

    def evaluate(params, key, num_episodes: int) -> EvalResult:
        k_reset, k_run = jax.random.split(key)
        obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, num_episodes),
                                                             s.env_params)
        zf = jnp.zeros((num_episodes,), jnp.float32)
        means = jnp.zeros((num_episodes, cfg.horizon, s.action_dim), jnp.float32)
        carry = (0, obs, state, means, zf, jnp.zeros((num_episodes,), jnp.int32),
                 jnp.zeros((num_episodes,), bool))

        def cond(c):
            return (c[0] < limit) & ~jnp.all(c[-1])

        def body(c):
            t, obs, state, means, ret, length, done = c
            k_act, k_step = jax.random.split(jax.random.fold_in(k_run, t))
            a, means = s.act_batch(params, obs, means, jax.random.split(k_act, num_episodes), True)
            ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, num_episodes),
                                                             state, s.to_env(a), s.env_params)
            live = ~done
            return (t + 1, ts.obs, ts.state, means, ret + jnp.where(live, ts.reward, 0.0),
                    length + live.astype(jnp.int32), done | ts.done)

        _, _, _, _, ret, length, done = jax.lax.while_loop(cond, body, carry)
        return EvalResult(ret, length, done)

    return evaluate


def _global_norm(tree: Any) -> jax.Array:
    """The gradient norm before clipping, over the parameters as one vector: one reduction, not one
    per leaf (`optax.global_norm` sums a square per leaf, a few kernels each)."""
    return jnp.linalg.norm(jax.flatten_util.ravel_pytree(tree)[0])


def make_update(cfg: Config, s: _Setup, tx: optax.GradientTransformation,
                tx_pi: optax.GradientTransformation):
    """`update(state, key, counts) -> (state, metrics)`: one gradient update of the world model, the
    policy prior and the target Qs from a batch drawn with `counts` (`buffer.start_index`)."""
    model, h = s.model, cfg.horizon

    def update(state: TrainState, key: jax.Array, counts: jax.Array):
        hp = state.hp
        coefs = LossCoefs(hp.consistency_coef, hp.reward_coef, hp.value_coef, hp.termination_coef,
                          hp.entropy_coef, hp.prior_coef)
        k_batch, k_noise = jax.random.split(key)
        batch, _ = replay.sample(state.buffer, k_batch, cfg.batch_size, h, counts)
        noise = draw_noise(k_noise, model, h, cfg.batch_size)
        params = state.params
        world = {k: v for k, v in params.items() if k != "pi"}

        def wm_loss(world):
            return world_model_loss({**world, "pi": params["pi"]}, state.target_qs, model, batch,
                                    noise, s.discount, cfg.rho, coefs)

        (_, (wm_metrics, zs)), grads = jax.value_and_grad(wm_loss, has_aux=True)(world)
        upd, opt_state = tx.update(grads, state.opt_state, world)
        upd = {**upd, "encoder": jax.tree.map(lambda u: cfg.enc_lr_scale * u, upd["encoder"])}
        world = optax.apply_updates(world, jax.tree.map(lambda u: -hp.lr * u, upd))
        params = {**world, "pi": params["pi"]}

        def pi_loss(pi_params):
            return policy_loss(pi_params, params, model, zs, batch.action, state.scale, noise,
                               cfg.rho, hp.tau, coefs)

        (_, (pi_metrics, scale)), pi_grads = jax.value_and_grad(pi_loss, has_aux=True)(params["pi"])
        pi_params, pi_opt_state = optim.step(tx_pi, params["pi"], pi_grads, state.pi_opt_state,
                                             hp.lr)
        params = {**params, "pi": pi_params}
        target_qs = optax.incremental_update(params["qs"], state.target_qs, hp.tau)
        metrics = {**wm_metrics, "grad_norm": _global_norm(grads), **pi_metrics,
                   "pi_grad_norm": _global_norm(pi_grads)}
        state = state.replace(params=params, target_qs=target_qs, opt_state=opt_state,
                              pi_opt_state=pi_opt_state, scale=scale, updates=state.updates + 1)
        return state, metrics

    return update


def make_loop(cfg: Config) -> tuple[Loop, Any]:
    """The pieces of a run: the `Loop` (init + iteration) and a
    `finish(state, metrics) -> Result`."""
    s = _Setup(cfg)
    env = EpisodeStats(AutoReset(s.base_env))
    model, n, h = s.model, cfg.num_envs, cfg.horizon
    tx = optim.clipped_adam(cfg.grad_clip_norm)  # torch Adam: eps 1e-8
    tx_pi = optim.clipped_adam(cfg.grad_clip_norm, eps=1e-5)  # official pi_optim eps
    upi, burst, seed_iters = cfg.updates_per_iter, s.pretrain_updates, s.seed_iters
    update = make_update(cfg, s, tx, tx_pi)

    def init(key: jax.Array, hp: HParams | None = None) -> TrainState:
        hp = cfg.hparams() if hp is None else hp
        k_model, k_env, key = jax.random.split(key, 3)
        params = model.init(k_model)
        world = {k: v for k, v in params.items() if k != "pi"}
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, n),
                                                                s.env_params)
        buf = replay.init(n, cfg.capacity_per_env, s.obs_dim, s.action_dim)
        return TrainState(params, params["qs"], tx.init(world), tx_pi.init(params["pi"]),
                          jnp.ones((), jnp.float32), buf, env_state, obs,
                          jnp.zeros((n, h, s.action_dim), jnp.float32), jnp.zeros((n,), jnp.int32),
                          key, jnp.zeros((), jnp.int32), hp)

    def iteration(state: TrainState, it: jax.Array):
        key, k_act, k_step, k_upd = jax.random.split(state.key, 4)

        def with_reference(a: jax.Array, first_n: int) -> jax.Array:
            """`a` (n, action_dim) with the first `first_n` envs' actions the reference's."""
            ref_a = s.reference_act(state.obs, jax.random.split(jax.random.fold_in(k_act, 1), n))
            return jnp.where((jnp.arange(n) < first_n)[:, None], ref_a, a)

        def seed_act(_):
            a = jax.random.uniform(k_act, (n, s.action_dim), minval=-1.0, maxval=1.0)
            if s.reference is not None:  # the first num_seed_policy_envs envs act with it
                a = with_reference(a, cfg.num_seed_policy_envs)
            return a, state.plan_mean

        def planned_act(_):
            a, mean = s.act_batch(state.params, state.obs, state.plan_mean,
                                  jax.random.split(k_act, n), False)
            if cfg.num_demo_envs:  # the first num_demo_envs envs keep demonstrating
                a = with_reference(a, cfg.num_demo_envs)
            return a, mean

        action, plan_mean = jax.lax.cond(it < seed_iters, seed_act, planned_act, None)
        ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, n),
                                                         state.env_state, s.to_env(action),
                                                         s.env_params)
        buf = replay.add(state.buffer, state.obs, action, ts.reward, ts.info["final_obs"],
                         ts.terminated, state.ep_step)
        done = ts.done
        state = state.replace(
            buffer=buf, env_state=ts.state, obs=ts.obs, key=key,
            plan_mean=jnp.where(done[:, None, None], 0.0, plan_mean),
            ep_step=jnp.where(done, 0, state.ep_step + 1),
        )

        # The pretraining burst at the end of seeding, then upi updates per vector step (while_loop:
        # the count depends only on the unbatched `it`, so it stays one loop under a vmap over
        # seeds).
        num_updates = jnp.where(it == seed_iters - 1, burst, jnp.where(it >= seed_iters, upi, 0))
        counts = replay.start_index(replay.valid_starts(buf, h))
        num_updates = jnp.where(counts[-1] > 0, num_updates, 0)
        names = _WORLD_METRICS + _PI_METRICS
        sums0 = {k: jnp.zeros((), jnp.float32) for k in names}

        def body(i, carry):
            st, sums = carry
            st, m = update(st, jax.random.fold_in(k_upd, i), counts)
            return st, {k: sums[k] + m[k] for k in names}

        state, sums = jax.lax.fori_loop(0, num_updates, body, (state, sums0))
        denom = jnp.maximum(num_updates, 1).astype(jnp.float32)
        # each loss-like metric: the mean over this vector step's updates, 0 where none ran
        metrics = {
            **episode_metrics(ts.info),
            **{f"{k}_sum": sums[k] / denom for k in names},
            "update_iters": (num_updates > 0).astype(jnp.int32),
            "updates_per_step": num_updates.astype(jnp.float32),
            "termination_rate": jnp.mean(ts.terminated.astype(jnp.float32)),
        }
        return state, metrics

    act = make_act(cfg)
    loop = Loop(init, iteration, cfg.num_logs, cfg.iters_per_log, cfg.progress, "tdmpc2")
    finish = make_finish(s.base_env, s.env_params, act, cfg.eval_episodes, cfg.iters_per_log * n,
                         cfg.num_logs)
    return loop, finish


def make_train(cfg: Config):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and
    hparams)."""
    return make_train_fn(*make_loop(cfg))
