"""DDPG (Lillicrap et al. 2016, "Continuous control with deep reinforcement learning") and TD3
(Fujimoto et al. 2018, "Addressing Function Approximation Error in Actor-Critic Methods",
Algorithm 1) as one jitted scan.

A deterministic tanh actor mapped onto the env's action box, a Q critic on (obs, action), target
networks with Polyak updates, a replay ring buffer on device (`algos/common/replay.py`), Gaussian or
Ornstein-Uhlenbeck exploration (`algos/common/noise.py`; the OU state is carried per env and set
back to 0 where that env's episode ended). TD3 is the same loop with three flags: `twin_critics`
(two critics, the target is the min of the two target critics), `policy_delay` (the actor and the
targets are updated once every `policy_delay` critic updates) and `target_noise` (target policy
smoothing: clipped Gaussian noise on the target action).

Actions inside the learner (actor output, noise, replay, critic input) are in units of the box:
[-1, 1] per axis, mapped to [low, high] only where the env receives them. Noise scales are
therefore fractions of half the action range on every axis, as in CleanRL
(`exploration_noise * action_scale`).

`num_envs` environments step together through `AutoReset` (or `BatchAutoReset` with
`max_resets > 0`); s' is `info["final_obs"]`, so truncated transitions bootstrap and terminated ones
do not. The first `learning_starts` env steps take uniform random actions and make no update; after
that, every vector-env step (`num_envs` transitions) is followed by `updates_per_iter` critic
updates, an integer: the update-to-data ratio is `updates_per_iter / num_envs` gradient steps per
transition.

With `obs_norm=True` a running mean/variance of the observations lives in the train state and in the
policy parameters (`PolicyParams.obs_stats`), so `act(params, obs, key)` normalises exactly as the
learner does.

    cfg = ddpg.TD3Config(env="cartpole-continuous")
    result = jax.jit(jax.vmap(ddpg.make_train(cfg)))(jax.random.split(jax.random.key(0), 8))   # 8 seeds

Learning rates, gamma, tau and the noise scales are `HParams` fields: pass a batch of them as the
second argument of `train` to vmap over hyperparameters too.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import noise, optim, replay, sharding
from jaxrl_ag.algos.common import running_stats as rs
from jaxrl_ag.algos.common.loop import Loop, episode_metrics, make_finish, make_train_fn
from jaxrl_ag.algos.common.networks import ContinuousQNetwork, DeterministicActor, activation, scale_action
from jaxrl_ag.core.batch import BatchAutoReset
from jaxrl_ag.core.spaces import Box
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats

# Settings of CleanRL's MuJoCo runs (vwxyzjn/cleanrl: cleanrl/td3_continuous_action_jax.py and
# ddpg_continuous_action_jax.py, their argparse defaults; both update the actor every 2nd critic
# step): 256-256 ReLU networks, Adam 3e-4, batch 256, Gaussian exploration 0.1, tau 0.005, gamma
# 0.99, 1M replay, 25k random steps, 1M env steps, one gradient step per env step (here 16 envs x 16
# updates per vector step; with more envs on an accelerator the ratio becomes updates_per_iter /
# num_envs).
_MUJOCO = {
    "actor_hidden": (256, 256),
    "critic_hidden": (256, 256),
    "critic_obs_hidden": (),
    "critic_action_hidden": (),
    "activation": "relu",
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
    "batch_size": 256,
    "exploration": "gaussian",
    "exploration_noise": 0.1,
    "tau": 0.005,
    "gamma": 0.99,
    "buffer_size": 1_000_000,
    "learning_starts": 25_000,
    "total_steps": 1_000_000,
    "num_envs": 16,
    "updates_per_iter": 16,
    "policy_delay": 2,
    "max_grad_norm": 0.0,
    "lr_anneal": False,
    "obs_norm": False,
}

# The walker of ../shared/reference/seeds/003_* (BipedalWalker-v2 with DDPG): sec. 3.3 gives the
# actor (three ReLU hidden layers 256, 128, 64, tanh output) and the critic (three hidden layers,
# starting as two networks, one for the state and one for the action, that merge in the third; the
# branch widths are not given, so each branch takes the actor's first two widths and the merged
# layer its third); sec. 4 gives gamma 0.999, tau 0.001, a replay of 100,000, batch 128, output
# weights in (-0.003, 0.003), and learning rates of 1e-3 and 1e-5, the lower one (its Figure 3)
# being the stable setting kept here for both networks.
# The seed names Ornstein-Uhlenbeck noise after Lillicrap et al. without giving its constants: theta
# 0.15, sigma 0.2 are Lillicrap et al. 2016, sec. 7 (their Euler form, dt = 1). Batch normalisation
# is not used (sec. 4: "the only optimization which was not applied").
_SEED_003 = {
    "actor_hidden": (256, 128, 64),
    "critic_obs_hidden": (256, 128),
    "critic_action_hidden": (256, 128),
    "critic_hidden": (64,),
    "activation": "relu",
    "final_init": 3e-3,
    "gamma": 0.999,
    "tau": 0.001,
    "buffer_size": 100_000,
    "batch_size": 128,
    "actor_lr": 1e-5,
    "critic_lr": 1e-5,
    "exploration": "ou",
    "exploration_noise": 0.2,
    "ou_theta": 0.15,
    "ou_dt": 1.0,
    "twin_critics": False,
    "policy_delay": 1,
    "target_noise": 0.0,
    "max_grad_norm": 0.0,
    "lr_anneal": False,
    "obs_norm": False,
}


# The greenhouse (`../shared/reference/seeds/000_*`: a DDPG setting hourly CO2/T/RH setpoints over a
# 4-month season; its hyperparameters are not given). Env side, inside its contract
# (docs/envs/greenhouse.md): every reset draws a training season (weather year 0-9999, prices,
# planted crop: `domain_randomization`); the actions are offsets on the climate computer's base
# schedule (`offset_actions`: action 0 is the grower recipe, so the untrained tanh actor starts
# there); the reward credits the crop's growth when it happens (`reward_crop_value` 1,
# potential-based), in EUR per 100 m^2 (`reward_scale` 100: hourly rewards O(0.1-1)).
# Algorithm side [design, short CPU runs]: a season is 2880 steps, so 16 envs x 4 updates per vector
# step (update-to-data 0.25) to see many seasons; gamma 0.95 (a 20-h horizon: growth is credited
# when it happens, what is left is the climate's inertia over a day); a 100,000-transition replay
# (35 seasons), 30 days of random actions first, tau 0.005 and Adam 3e-4 / 1e-3 (Fujimoto et al.
# 2018, sec. 6.1), exploration 0.2; 16 evaluation seasons at the end.
_GREENHOUSE = {
    "env_params": {"domain_randomization": True, "offset_actions": True, "reward_crop_value": 1.0,
                   "reward_scale": 100.0},
    "num_envs": 16,
    "total_steps": 300_000,
    "buffer_size": 100_000,
    "batch_size": 256,
    "learning_starts": 11_520,
    "updates_per_iter": 4,
    "actor_lr": 3e-4,
    "critic_lr": 1e-3,
    "tau": 0.005,
    "gamma": 0.95,
    "exploration_noise": 0.2,
    "actor_hidden": (128, 128),
    "critic_hidden": (128, 128),
    "num_logs": 50,
    "eval_episodes": 16,
}


# The aircraft (`../shared/reference/seeds/001_*`, Seppälä 2021: a DDPG pilot; our copy of the
# thesis lacks its hyperparameters except the best actor's size, about 100,000 parameters, ch.
# 6.1.1): the actor 256-256-128 (104k parameters, the MLP that benchmarks/aircraft/capacity.py
# times), critics 256-256; CleanRL's MuJoCo TD3 settings otherwise (Adam 3e-4, batch 256, tau 0.005,
# exploration 0.1), 16 envs x 8 updates per vector step (update-to-data 0.5), a 300,000-transition
# replay, 10,000 random steps [design].
_AIRCRAFT = {
    "num_envs": 16,
    "total_steps": 300_000,
    "buffer_size": 300_000,
    "batch_size": 256,
    "learning_starts": 10_000,
    "updates_per_iter": 8,
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
    "tau": 0.005,
    "gamma": 0.99,
    "exploration_noise": 0.1,
    "actor_hidden": (256, 256, 128),
    "critic_hidden": (256, 256),
    "num_logs": 50,
    "eval_episodes": 64,
}


# `tiny`: the smallest run that exercises every piece (random steps, updates with an actor step in
# each vector step also for TD3's policy_delay 2, evaluation), seconds on a CPU.
_TINY = {"num_envs": 2, "total_steps": 200, "learning_starts": 20, "buffer_size": 200,
         "batch_size": 8, "updates_per_iter": 2, "num_logs": 2, "eval_episodes": 2}


@dataclass(frozen=True)
class DDPGConfig(C.VectorStepSchedule):
    """DDPG settings. The defaults are for `cartpole-continuous` (CartPole-v1 with a continuous
    force) on a 2-core CPU: rejax's published TD3 config for gymnax's Pendulum-v1 (keraJLi/rejax
    `configs/gymnax/pendulum.yaml`: 64-64 networks, Adam 1e-3, batch 100, a 10,000-transition
    replay, 1,000 random steps, Gaussian exploration 0.3, Polyak 0.95 (tau 0.05), observation
    normalisation, one critic update per env step), as 16 envs x 16 updates per vector step, and
    100,000 env steps. For DDPG (not TD3) tau 0.02 and learning rates decaying to 0, which over 16
    seeds left 14 final policies at 500 against 9 with tau 0.05 and constant rates
    (docs/algos/ddpg.md). Lillicrap et al.'s output-layer init U(+-3e-3) (sec. 7), ReLU, no gradient
    clipping, one critic, the actor updated at every critic update."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"tiny": _TINY, "seed-003": _SEED_003,
                                                    "mujoco": _MUJOCO}

    env: str = "cartpole-continuous"
    env_params: dict[str, Any] = field(default_factory=dict)
    # 16 envs share each vector step's fixed cost (1.4 against 2.0 ms per update at 4 envs, 2-core
    # CPU).
    num_envs: int = 16
    # 3 of 3 seeds at 500 on 2 cores, DDPG in 70-138 s and TD3 in 64-75 s; at 40,000 steps DDPG
    # passed 1 of 3, TD3 2 or 3 of 3 (a change in the last bits of the critics' sums moved one seed
    # from 476 to 152).
    total_steps: int = 100_000
    buffer_size: int = 10_000  # rejax (Pendulum): 10,000 recent transitions
    batch_size: int = 100  # rejax (Pendulum) and Fujimoto et al. 2018, sec. 6.1
    # env steps of uniform random actions before the first update (rejax)
    learning_starts: int = 1_000
    # critic updates per vector-env step: one per transition, as rejax and TD3
    updates_per_iter: int = 16
    actor_lr: float = 1e-3  # rejax (Pendulum) and Fujimoto et al. 2018, sec. 6.1
    critic_lr: float = 1e-3
    gamma: float = 0.99
    # target <- tau * online + (1 - tau) * target, at every actor update (TD3: 0.05)
    tau: float = 0.02
    exploration: str = "gaussian"  # "gaussian" or "ou" (Ornstein-Uhlenbeck)
    # Gaussian std, or OU sigma, in units of half the action range (rejax)
    exploration_noise: float = 0.3
    ou_theta: float = 0.15  # OU mean reversion per unit time (Lillicrap et al. 2016, sec. 7)
    # OU time step per env step (Lillicrap's form x += theta (mu - x) + sigma eps)
    ou_dt: float = 1.0
    twin_critics: bool = False  # TD3: two critics, target = min of the target critics
    policy_delay: int = 1  # critic updates per actor (and target) update; TD3: 2
    target_noise: float = 0.0  # TD3 target policy smoothing std (units of half the range); 0 = off
    target_noise_clip: float = 0.5  # the smoothing noise is clipped to +-this
    actor_hidden: tuple[int, ...] = (64, 64)  # rejax's default widths
    critic_hidden: tuple[int, ...] = (64, 64)  # layers on concat(obs branch, action branch)
    # layers on the obs alone before the merge (empty: raw obs)
    critic_obs_hidden: tuple[int, ...] = ()
    critic_action_hidden: tuple[int, ...] = ()  # layers on the action alone before the merge
    activation: str = "relu"  # Fujimoto et al. 2018 and CleanRL (rejax uses swish)
    # LayerNorm before each critic hidden activation (Ball et al. 2023)
    critic_layer_norm: bool = False
    final_init: float = 3e-3  # output layers' weights and biases from U(-final_init, final_init)
    # both learning rates decay linearly to 0 over the run's updates (TD3: off)
    lr_anneal: bool = True
    # clip gradients to this global norm; 0 = no clipping (DDPG and TD3 clip none)
    max_grad_norm: float = 0.0
    # running mean/var normalisation of observations (rejax: normalize_observations)
    obs_norm: bool = True
    obs_clip: float = 10.0  # normalised observations are clipped to +-obs_clip
    max_resets: int = 0  # > 0: BatchAutoReset computing at most this many env resets per step
    num_logs: int = 50  # metric points along the run
    eval_episodes: int = 128  # deterministic-policy episodes at the end of training
    # a progress bar through jax.debug.callback (leave off when vmapping seeds)
    progress: bool = False
    # split the env batch and each update's batch across devices (algos/common/sharding.py)
    devices: int = 1

    _name: ClassVar[str] = "DDPG"

    def __post_init__(self):
        name = type(self).__qualname__
        C.positive(self, "num_envs", "total_steps", "buffer_size", "batch_size", "updates_per_iter",
                   "actor_lr", "critic_lr", "policy_delay", "num_logs", "eval_episodes",
                   "final_init", "obs_clip", "ou_theta", "ou_dt", "tau")
        C.in_unit_interval(self, "gamma", "tau")
        for f in ("exploration_noise", "target_noise", "target_noise_clip", "max_grad_norm"):
            C.require(getattr(self, f) >= 0, f"{name}.{f} must be >= 0, got {getattr(self, f)!r}")
        C.require(self.exploration in ("gaussian", "ou"),
                  f"{name}.exploration must be 'gaussian' or 'ou', got {self.exploration!r}")
        C.require(self.ou_theta * self.ou_dt <= 1.0,
                  f"{name}.ou_theta * ou_dt must be <= 1 (a stable mean-reverting step), got "
                  f"{self.ou_theta * self.ou_dt:g}")
        for f in ("actor_hidden", "critic_hidden", "critic_obs_hidden", "critic_action_hidden"):
            widths = getattr(self, f)
            C.require(all(int(w) > 0 for w in widths),
                      f"{name}.{f} widths must be > 0, got {widths!r}")
        C.require(len(self.critic_hidden) > 0,
                  f"{name}.critic_hidden needs at least one layer after the merge")
        activation(self.activation)
        C.require(self.learning_starts >= 0,
                  f"{name}.learning_starts must be >= 0, got {self.learning_starts}")
        C.require(self.batch_size <= self.buffer_size,
                  f"{name}.batch_size ({self.batch_size}) is larger than the buffer "
                  f"({self.buffer_size})")
        C.check_devices(self, "num_envs", "batch_size")
        C.require(self.num_envs <= self.buffer_size,
                  f"{name}.num_envs ({self.num_envs}) exceeds buffer_size "
                  f"({self.buffer_size}): one write would hit a ring slot twice")
        C.require(0 <= self.max_resets <= self.num_envs,
                  f"{name}.max_resets must be in 0..num_envs={self.num_envs}, got "
                  f"{self.max_resets}")
        C.require(self.num_iters >= 1,
                  f"total_steps={self.total_steps} is less than one log interval of num_envs x "
                  f"num_logs = {self.num_envs * self.num_logs}")
        C.require(self.first_update_iter < self.num_iters,
                  f"learning_starts={self.learning_starts} leaves no update: the run takes "
                  f"{self.env_steps} env steps (total_steps rounded down to whole log intervals of "
                  f"num_envs x num_logs = {self.num_envs * self.num_logs})")
        C.require(self.batch_size <= self.env_steps,
                  f"batch_size ({self.batch_size}) exceeds the {self.env_steps} env "
                  "steps of the run")
        env, params = C.make_env_for(self, self._name, discrete=False)
        space = env.action_space(params)
        C.require(space.bounded,
                  f"{self._name} needs a bounded action box; {self.env!r} has {space!r}")

    @property
    def first_update_iter(self) -> int:
        """The first iteration (vector-env step) followed by updates."""
        return -(-self.learning_starts // self.num_envs)

    def hparams(self) -> HParams:
        return C.hparams_from(self, HParams)


@dataclass(frozen=True)
class TD3Config(DDPGConfig):
    """TD3 (Fujimoto et al. 2018, Algorithm 1): DDPG with twin critics and the min target, the actor
    and the targets updated every second critic update, and target policy smoothing with noise 0.2
    clipped to 0.5 (sec. 5.3 / 6.1 of the paper). The other defaults are DDPGConfig's, rejax's
    Pendulum TD3 as it is: tau 0.05 and constant learning rates (15 of 16 seeds at >= 475 with them
    at 40,000 steps, `benchmarks/cartpole/ddpg.py --spread 16`)."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"tiny": _TINY, "mujoco": _MUJOCO,
                                                    "greenhouse": _GREENHOUSE,
                                                    "aircraft": _AIRCRAFT}

    tau: float = 0.05  # rejax (Pendulum): polyak 0.95
    lr_anneal: bool = False
    twin_critics: bool = True
    policy_delay: int = 2
    target_noise: float = 0.2
    target_noise_clip: float = 0.5

    _name: ClassVar[str] = "TD3"


Config = DDPGConfig


@struct.dataclass
class HParams:
    """The hyperparameters that may be arrays (vmapped over)."""

    actor_lr: jax.Array
    critic_lr: jax.Array
    gamma: jax.Array
    tau: jax.Array
    exploration_noise: jax.Array
    ou_theta: jax.Array
    target_noise: jax.Array
    target_noise_clip: jax.Array


class Transition(NamedTuple):
    """One replayed transition (leading batch axes as stored or sampled)."""

    obs: jax.Array  # (..., obs_dim) raw observation
    action: jax.Array  # (..., action_dim) in [-1, 1] (box units)
    reward: jax.Array  # (...)
    next_obs: jax.Array  # (..., obs_dim) info["final_obs"]: the true s', also at episode ends
    terminated: jax.Array  # (...) float32, 1 where s' is terminal (no bootstrap)


@struct.dataclass
class PolicyParams:
    """What `act` needs: the actor's parameters and the observation statistics it was trained
    with."""

    actor: Any
    obs_stats: rs.RunningStats


@struct.dataclass
class TrainState:
    params: PolicyParams
    critic_params: Any  # stacked over critics: each leaf (num_critics, ...)
    target_actor: Any
    target_critic: Any
    actor_opt: Any
    critic_opt: Any
    buffer: replay.ReplayState
    env_state: Any
    obs: jax.Array  # (num_envs, obs_dim)
    noise: jax.Array  # (num_envs, action_dim) OU state (zeros for Gaussian exploration)
    key: jax.Array
    hp: HParams


class _Nets:
    """The actor, the (stacked) critics and the observation normalisation of a config."""

    def __init__(self, cfg: DDPGConfig, action_dim: int):
        self.cfg = cfg
        self.num_critics = 2 if cfg.twin_critics else 1
        self.actor = DeterministicActor(action_dim, cfg.actor_hidden, cfg.activation,
                                        cfg.final_init)
        self.critic = ContinuousQNetwork(cfg.critic_hidden, cfg.activation, cfg.critic_obs_hidden,
                                         cfg.critic_action_hidden, cfg.final_init,
                                         cfg.critic_layer_norm)

    def norm(self, stats: rs.RunningStats, obs: jax.Array) -> jax.Array:
        return rs.normalize(stats, obs, self.cfg.obs_clip) if self.cfg.obs_norm else obs

    def q(self, critic_params: Any, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Q of every critic: (num_critics, ...)."""
        return jax.vmap(self.critic.apply, in_axes=(0, None, None))(critic_params, obs, action)


def td_target(nets: _Nets, target_actor: Any, target_critic: Any, next_obs: jax.Array,
              reward: jax.Array, terminated: jax.Array, gamma: jax.Array, key: jax.Array,
              target_noise: jax.Array, noise_clip: jax.Array) -> jax.Array:
    """The critics' regression target y (B,) from normalised next observations (B, d):

        a' = clip(pi'(s') + clip(target_noise * eps, -noise_clip, noise_clip), -1, 1),
        eps = normal(key, (B, k))
        y  = r + gamma (1 - terminated) min_i Q'_i(s', a')

    (Fujimoto et al. 2018, Algorithm 1; with one critic and target_noise = 0 it is DDPG's
    target)."""
    a_next = nets.actor.apply(target_actor, next_obs)
    eps = jax.random.normal(key, a_next.shape)
    smoothing = jnp.clip(target_noise * eps, -noise_clip, noise_clip)
    a_next = jnp.clip(a_next + smoothing, -1.0, 1.0)
    q_next = nets.q(target_critic, next_obs, a_next).min(axis=0)
    return reward + gamma * (1.0 - terminated) * q_next


def _adam(cfg: DDPGConfig) -> optax.GradientTransformation:
    if cfg.max_grad_norm > 0:
        return optim.clipped_adam(cfg.max_grad_norm)
    return optax.flatten(optax.scale_by_adam())


def _action_box(cfg: DDPGConfig) -> tuple[Any, Any, Box]:
    env, env_params = C.make_env_for(cfg, cfg._name, discrete=False)
    return env, env_params, env.action_space(env_params)


def make_act(cfg: DDPGConfig):
    """Deterministic policy `act(params: PolicyParams, obs, key) -> action` in the env's box, one
    obs."""
    _, _, space = _action_box(cfg)
    nets = _Nets(cfg, space.shape[0])

    def act(params: PolicyParams, obs: jax.Array, key: jax.Array) -> jax.Array:
        unit = nets.actor.apply(params.actor, nets.norm(params.obs_stats, obs))
        return scale_action(unit, space.low, space.high)

    return act


def make_loop(cfg: DDPGConfig) -> tuple[Loop, Any]:
    """The pieces of a run: the `Loop` (init + iteration) and a
    `finish(state, metrics) -> Result`."""
    base_env, env_params, space = _action_box(cfg)
    n = cfg.num_envs
    if cfg.max_resets > 0:
        batch_env = BatchAutoReset(EpisodeStats(base_env), n, cfg.max_resets)
        v_reset, v_step = batch_env.reset, batch_env.step
    else:
        env = EpisodeStats(AutoReset(base_env))
        v_reset = jax.vmap(env.reset, in_axes=(0, None))
        v_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    obs_shape = base_env.observation_space(env_params).shape
    action_dim = space.shape[0]
    nets = _Nets(cfg, action_dim)
    tx = _adam(cfg)
    start_iter, upi, delay = cfg.first_update_iter, cfg.updates_per_iter, cfg.policy_delay
    total_updates = (cfg.num_iters - start_iter) * upi
    # With fewer critic updates per vector step than policy_delay, some vector steps make no actor
    # update; their actor_loss is then -Q1(s, pi(s)) evaluated on the sampled batch, so that every
    # learning vector step reports one (a mean over zeros would halve it).
    eval_actor_loss = upi < delay
    mesh = sharding.mesh(cfg.devices)

    def init(key: jax.Array, hp: HParams | None = None) -> TrainState:
        hp = cfg.hparams() if hp is None else hp
        k_actor, k_critic, k_env, key = jax.random.split(key, 4)
        dummy_obs, dummy_action = jnp.zeros(obs_shape), jnp.zeros((action_dim,))
        actor = nets.actor.init(k_actor, dummy_obs)
        critic = jax.vmap(nets.critic.init, in_axes=(0, None, None))(
            jax.random.split(k_critic, nets.num_critics), dummy_obs, dummy_action)
        obs, env_state = v_reset(jax.random.split(k_env, n), env_params)
        obs, env_state, ou_state = sharding.split_batch((obs, env_state,
                                                         jnp.zeros((n, action_dim))), mesh, n)
        example = Transition(dummy_obs, dummy_action, jnp.zeros(()), dummy_obs, jnp.zeros(()))
        return TrainState(
            params=PolicyParams(actor, rs.init(obs_shape)), critic_params=critic,
            target_actor=actor, target_critic=critic, actor_opt=tx.init(actor),
            critic_opt=tx.init(critic), buffer=replay.init(example, cfg.buffer_size),
            env_state=env_state, obs=obs, noise=ou_state, key=key, hp=hp)

    def critic_loss(critic_params, obs, action, target):
        q = nets.q(critic_params, obs, action)  # (num_critics, B)
        return jnp.sum(jnp.mean((q - target) ** 2, axis=-1)), q[0].mean()

    def actor_loss(actor_params, critic_params, obs):
        # The deterministic policy gradient through the first critic (Fujimoto et al. 2018,
        # Algorithm 1).
        q1 = nets.critic.apply(jax.tree.map(lambda x: x[0], critic_params), obs,
                               nets.actor.apply(actor_params, obs))
        return -q1.mean()

    def update(state: TrainState, x: tuple[jax.Array, jax.Array]):
        # g: index of this critic update in the run (unbatched, so the cond below stays a branch)
        key, g = x
        k_sample, k_smooth = jax.random.split(key)
        hp, stats = state.hp, state.params.obs_stats
        lr_scale = 1.0 - g.astype(jnp.float32) / total_updates if cfg.lr_anneal else 1.0
        batch = sharding.split_batch(replay.sample(state.buffer, k_sample, cfg.batch_size), mesh,
                                     cfg.batch_size)
        obs, next_obs = nets.norm(stats, batch.obs), nets.norm(stats, batch.next_obs)
        target = td_target(nets, state.target_actor, state.target_critic, next_obs, batch.reward,
                           batch.terminated, hp.gamma, k_smooth, hp.target_noise,
                           hp.target_noise_clip)
        (c_loss, q_mean), grads = jax.value_and_grad(critic_loss, has_aux=True)(
            state.critic_params, obs, batch.action, jax.lax.stop_gradient(target))
        critic, critic_opt = optim.step(tx, state.critic_params, grads, state.critic_opt,
                                        hp.critic_lr * lr_scale)
        state = state.replace(critic_params=critic, critic_opt=critic_opt)

        def actor_step(state):
            a_loss, grads = jax.value_and_grad(actor_loss)(state.params.actor, state.critic_params,
                                                           obs)
            actor, actor_opt = optim.step(tx, state.params.actor, grads, state.actor_opt,
                                          hp.actor_lr * lr_scale)
            return state.replace(
                params=state.params.replace(actor=actor), actor_opt=actor_opt,
                target_actor=optax.incremental_update(actor, state.target_actor, hp.tau),
                target_critic=optax.incremental_update(state.critic_params, state.target_critic,
                                                       hp.tau),
            ), a_loss

        def no_actor_step(state):
            if eval_actor_loss:
                return state, actor_loss(state.params.actor, state.critic_params, obs)
            return state, jnp.zeros(())

        if delay == 1:
            (state, a_loss), did = actor_step(state), jnp.ones(())
        else:
            did = ((g + 1) % delay == 0).astype(jnp.float32)
            state, a_loss = jax.lax.cond(did > 0, actor_step, no_actor_step, state)
        return state, (c_loss, a_loss, did, q_mean)

    def explore(state: TrainState, policy: jax.Array,
                key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Noisy action in [-1, 1] (n, k) and the new OU state."""
        if cfg.exploration == "ou":
            x = noise.ou_step(state.noise, key, state.hp.ou_theta, state.hp.exploration_noise,
                              cfg.ou_dt)
        else:
            x = state.hp.exploration_noise * jax.random.normal(key, policy.shape)
        return jnp.clip(policy + x, -1.0, 1.0), (x if cfg.exploration == "ou" else state.noise)

    def iteration(state: TrainState, it: jax.Array):
        key, k_noise, k_rand, k_step, k_upd = jax.random.split(state.key, 5)
        params = state.params
        if cfg.obs_norm:
            params = params.replace(obs_stats=rs.update(params.obs_stats, state.obs))
        policy = nets.actor.apply(params.actor, nets.norm(params.obs_stats, state.obs))
        noisy, ou_state = explore(state, policy, k_noise)
        random = jax.random.uniform(k_rand, policy.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(it < start_iter, random, noisy)
        ts = v_step(jax.random.split(k_step, n), state.env_state,
                    scale_action(action, space.low, space.high), env_params)
        transitions = Transition(state.obs, action, ts.reward, ts.info["final_obs"],
                                 ts.terminated.astype(jnp.float32))
        ou_state = jnp.where(ts.done[:, None], 0.0, ou_state)  # a new episode starts from x = 0
        env_state, obs, ou_state = sharding.split_batch((ts.state, ts.obs, ou_state), mesh, n)
        state = state.replace(params=params, buffer=replay.add(state.buffer, transitions),
                              env_state=env_state, obs=obs, noise=ou_state, key=key)

        def learn(state):
            g = (it - start_iter) * upi + jnp.arange(upi, dtype=jnp.int32)
            state, (c_loss, a_loss, did, q) = jax.lax.scan(update, state,
                                                           (jax.random.split(k_upd, upi), g))
            # >= 1 actor step
            a_loss = a_loss.mean() if eval_actor_loss else jnp.sum(a_loss) / jnp.sum(did)
            return state, c_loss.mean(), a_loss, q.mean()

        def wait(state):
            return state, jnp.zeros(()), jnp.zeros(()), jnp.zeros(())

        learning = it >= start_iter
        state, c_loss, a_loss, q_mean = jax.lax.cond(learning, learn, wait, state)
        metrics = {  # losses and q_mean per log interval average over its update iterations only
            **episode_metrics(ts.info),
            "critic_loss_sum": c_loss,
            "actor_loss_sum": a_loss,
            "q_mean_sum": q_mean,
            "update_iters": learning.astype(jnp.int32),
        }
        return state, metrics

    act = make_act(cfg)
    loop = Loop(init, iteration, cfg.num_logs, cfg.iters_per_log, cfg.progress, cfg._name.lower())
    finish = make_finish(base_env, env_params, act, cfg.eval_episodes, cfg.iters_per_log * n,
                         cfg.num_logs)
    return loop, finish


def make_train(cfg: DDPGConfig):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and
    hparams)."""
    return make_train_fn(*make_loop(cfg))
