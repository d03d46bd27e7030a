"""TD-MPC2 settings. Every default is the official `tdmpc2/config.yaml` (nicklashansen/tdmpc2), i.e.
its default 5M-parameter single-task agent; `PRESETS` holds the official model sizes
(`common/__init__.py: MODEL_SIZE`) and a small model for CPU runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from jaxrl_ag.algos.common import config as C
from jaxrl_ag.algos.common import sharding
from jaxrl_ag.algos.tdmpc2.model import ModelDims, conv1d_output_length
from jaxrl_ag.algos.tdmpc2.planner import MPPISettings
from jaxrl_ag.core.spaces import Box

PLAN_DTYPES = ("float32", "bfloat16")
ENCODERS = ("mlp", "conv1d")
# "pid": the env's reference controller (`baselines.make_reference`)
SEED_POLICIES = ("random", "pid")

# The crop-row presets' shared settings (the source: `seeds/004_*`, sec. 3.2-3.4 and 4.1).
# Horizon 3 (sec. 3.2.3: "the optimal performance was observed with ... H = 3"), no termination head
# (sec. 3.2.7: "complete removal of termination modeling"), the episode-length discount rule (sec.
# 3.2.7), seeding then a bootstrap burst then online updates (sec. 3.4.1-3.4.4). The model is the
# official 1M size (common/__init__.py: MODEL_SIZE[1]) rather than the 5M default, and 256 samples
# rather than 512: with hundreds of envs the planner's cost is per env, and a decision then takes
# 6.5 GFLOP of matmuls against 35.6 for the official 5M planner (plan_matmul_flops), 5.5x less.
# The crop-row LiDAR's `obs_proximity`: 0.5 m over its 6 m range (envs/croprow/lidar_math.py RANGE_MAX;
# the observation is range / 6 m), so the encoder sees exp(-r / 0.5 m).
CROPROW_LIDAR_PROXIMITY = 0.5 / 6.0
_CROPROW_COMMON: dict[str, Any] = {
    "horizon": 3, "episodic": False,
    "enc_dim": 256, "mlp_dim": 384, "latent_dim": 128, "num_enc_layers": 2, "num_q": 2,
    "num_samples": 256, "num_elites": 32, "num_pi_trajs": 12, "plan_dtype": "bfloat16",
    # 16 updates of 256 sub-trajectories per vector step of 512 envs
    "num_envs": 512, "utd_ratio": 1 / 32,
    "batch_size": 256, "pretrain_updates": 2_000, "num_logs": 40, "eval_episodes": 16,
}


@dataclass(frozen=True)
class Config(C.VectorStepSchedule):
    """TD-MPC2 (Hansen, Su & Wang 2024). Sources of the defaults: the official `config.yaml` unless
    noted.

    Sizes: `steps` counts env steps over all `num_envs` envs (the official runs use one env).
    Seeding: the first `seed_steps` env steps take uniform random actions (official: max(1000, 5 x
    episode length)); when they end, `pretrain_updates` updates run back to back (official: as many
    as seed steps); then every vector step of `num_envs` env steps plans each env's action and makes
    `utd_ratio * num_envs` updates (official: 1 update per env step)."""

    env: str = "cartpole-continuous"
    env_params: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 1
    total_steps: int = 100_000
    # --- schedule
    seed_steps: int = 0  # 0: max(1000, 5 * episode length) (official envs/__init__.py)
    pretrain_updates: int = -1  # -1: as many as seed steps (official online_trainer.py); 0: none
    utd_ratio: float = 1.0  # updates per env step; utd_ratio * num_envs must be a whole number
    # transitions over all envs, capped at the env steps taken (official)
    buffer_size: int = 1_000_000
    batch_size: int = 256
    # --- optimisation
    lr: float = 3e-4
    enc_lr_scale: float = 0.3
    grad_clip_norm: float = 20.0
    tau: float = 0.01  # Polyak rate of the target Qs and of the policy loss's RunningScale
    rho: float = 0.5  # temporal weight of the losses over the horizon
    consistency_coef: float = 20.0
    reward_coef: float = 0.1
    value_coef: float = 0.1
    termination_coef: float = 1.0
    entropy_coef: float = 1e-4
    # Behaviour-cloning prior on the policy (the crop-row source, sec. 3.2.7, eq. 3.8-3.9): the loss
    # adds prior_coef * mean_t rho^t |a_pi(z_t) - a_t|^2 over the sampled sub-trajectory. 0: the
    # official loss.
    prior_coef: float = 0.0
    # What acts while seeding: "random" (official: uniform actions) or "pid" (the env's PID
    # reference, `baselines.make_reference(env, "pid")`), in the first round(seed_policy_envs *
    # num_envs) envs (the others: uniform). `demo_envs`: the fraction of envs that keep acting with
    # that reference after seeding (demonstrations in the replay, which the BC prior clones); 0:
    # none (the official schedule).
    seed_policy: str = "random"
    seed_policy_envs: float = 1.0
    demo_envs: float = 0.0
    discount: float = 0.0  # 0: from the episode length (below)
    # gamma = clip((T/denom - 1) / (T/denom), discount_min, discount_max)
    discount_denom: float = 5.0
    discount_min: float = 0.95
    discount_max: float = 0.995
    # --- model (official MODEL_SIZE 5 = config.yaml's defaults)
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
    # "mlp", or "conv1d" for long range scans (ours: official has MLP and image conv)
    encoder: str = "mlp"
    num_channels: int = 32
    # > 0: the encoder sees exp(-obs / obs_proximity) (ours, for range scans: near returns large;
    # the crop row's 0.5 m is 0.083 of its 6 m range); 0: the observation itself (official)
    obs_proximity: float = 0.0
    episodic: bool = False  # a termination head, used in planning (official default false)
    # --- planning
    mpc: bool = True  # False: act with the policy prior alone
    horizon: int = 3
    iterations: int = 6  # +2 when action_dim >= 20 (official heuristic, see plan_iterations)
    num_samples: int = 512
    num_elites: int = 64
    num_pi_trajs: int = 24
    min_std: float = 0.05
    max_std: float = 2.0
    temperature: float = 0.5
    # matmul dtype while planning: "float32" or "bfloat16" (f32 accumulation)
    plan_dtype: str = "float32"
    plan_batch: int = 0  # plan this many envs at a time (lax.map) to bound memory; 0: all at once
    # --- logging
    num_logs: int = 50
    eval_episodes: int = 10  # official eval_episodes
    # a progress bar through jax.debug.callback (leave off when vmapping seeds)
    progress: bool = False
    # must be 1: a seed's envs are not split across devices (split seeds: --shard seeds)
    devices: int = 1

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # The smallest run that exercises every piece (seeding, the pretraining burst, planning with
        # the termination head, online updates, evaluation): seconds on a CPU; it learns nothing.
        "tiny": {"num_envs": 2, "total_steps": 200, "seed_steps": 40, "pretrain_updates": 4,
                 "utd_ratio": 0.5, "buffer_size": 200, "batch_size": 8, "latent_dim": 16,
                 "mlp_dim": 16, "enc_dim": 16, "num_q": 2, "num_samples": 16, "num_elites": 4,
                 "num_pi_trajs": 2, "iterations": 2, "episodic": True, "num_logs": 2,
                 "eval_episodes": 2},
        # Official MODEL_SIZE 1 and 5 (common/__init__.py).
        "1M": {"enc_dim": 256, "mlp_dim": 384, "latent_dim": 128, "num_enc_layers": 2, "num_q": 2},
        "5M": {"enc_dim": 256, "mlp_dim": 512, "latent_dim": 512, "num_enc_layers": 2, "num_q": 5},
        # A small model and planner for 2-core CPUs (ours): cartpole-continuous in 4,000 env steps.
        # Against the official values: a 64-wide model, 128 samples (16 elites, 8 policy
        # trajectories) per planning iteration, a shorter value horizon (discount 0.95: 20 steps,
        # where the episode rule gives 0.99 for 500-step episodes), faster target tracking (tau
        # 0.05) and a larger learning rate (1e-3), so that the value function, from which a 3-step
        # plan learns where the pole falls, settles within the run. Measured over 3 seeds in
        # docs/algos/tdmpc2.md.
        "cpu-small": {"enc_dim": 64, "mlp_dim": 64, "latent_dim": 32, "num_q": 2,
                      "num_samples": 128, "num_elites": 16, "num_pi_trajs": 8, "batch_size": 64,
                      "seed_steps": 1000, "pretrain_updates": 500, "num_envs": 4, "utd_ratio": 0.5,
                      "total_steps": 4_000, "buffer_size": 4_000, "episodic": True, "num_logs": 8,
                      "discount": 0.95, "tau": 0.05, "lr": 1e-3, "eval_episodes": 8},
        # The crop row on a GPU (`jaxrl-ag train croprow[-gt] tdmpc2` applies these): the source's
        # settings (_CROPROW_COMMON above), many envs at an update-to-data ratio of 1/32, 100k seed
        # steps (sec. 4.4: "random behavior until 100k steps (the SEED BOOTSTRAP PHASE)"). Both
        # observations go through the state MLP; the 1081-beam scan as proximities exp(-r / 0.5 m)
        # (`obs_proximity`, ours): on a 2-core CPU the MLP over raw ranges never learned to steer,
        # over proximities it drove 16/16 held-out fields for 30 m (docs/algos/tdmpc2.md); the
        # source's multi-stage CNN (sec. 4.1) stays selectable as `encoder="conv1d"`.
        # Replay: 1M transitions of 4 features; 512k scans (2 x 4.3 kB each: 4.4 GB).
        "croprow-gt": {**_CROPROW_COMMON, "encoder": "mlp", "total_steps": 1_024_000,
                       "seed_steps": 102_400, "buffer_size": 1_024_000},
        "croprow": {**_CROPROW_COMMON, "encoder": "mlp", "obs_proximity": CROPROW_LIDAR_PROXIMITY, "num_channels": 32,
                    "total_steps": 2_048_000, "seed_steps": 102_400, "buffer_size": 512_000},
        # A 2-core CPU smoke size for either crop-row env (ours): the kinematic planar base, 8 envs,
        # a 32-wide latent, 64 samples; ~1-2 minutes. Measured in docs/algos/tdmpc2.md ("Crop row").
        "croprow-cpu": {"env_params": {"planar": True}, "horizon": 3, "episodic": False,
                        "encoder": "mlp", "enc_dim": 64, "mlp_dim": 64, "latent_dim": 32,
                        "num_q": 2, "num_samples": 64, "num_elites": 8, "num_pi_trajs": 4,
                        "iterations": 4, "num_channels": 8, "num_envs": 8, "utd_ratio": 0.25,
                        "batch_size": 64, "total_steps": 4_000, "seed_steps": 1_000,
                        "pretrain_updates": 200, "buffer_size": 4_000, "discount": 0.95,
                        "tau": 0.05, "lr": 1e-3, "num_logs": 8, "eval_episodes": 4},
    }
    # The LiDAR on a 2-core CPU (ours): croprow-cpu with the scan as proximities, 8x the steps; ~6
    # minutes; it follows held-out rows, most to within 0.5 m of their end (docs/algos/tdmpc2.md).
    PRESETS["croprow-lidar-cpu"] = {**PRESETS["croprow-cpu"], "obs_proximity": CROPROW_LIDAR_PROXIMITY,
                                    "total_steps": 32_000, "buffer_size": 32_000}

    def __post_init__(self):
        name = type(self).__qualname__
        C.positive(self, "num_envs", "total_steps", "buffer_size", "batch_size", "lr",
                   "enc_lr_scale", "grad_clip_norm", "latent_dim", "mlp_dim", "enc_dim",
                   "num_enc_layers", "num_bins", "simnorm_dim", "horizon", "iterations",
                   "num_samples", "num_elites", "min_std", "max_std", "temperature", "num_logs",
                   "eval_episodes", "num_channels", "discount_denom", "utd_ratio")
        for k in ("consistency_coef", "reward_coef", "value_coef", "termination_coef",
                  "entropy_coef", "prior_coef", "dropout", "num_pi_trajs", "obs_proximity"):
            C.require(getattr(self, k) >= 0, f"{name}.{k} must be >= 0, got {getattr(self, k)!r}")
        C.require(0 < self.tau <= 1, f"{name}.tau must be in (0, 1], got {self.tau}")
        C.require(0 < self.rho <= 1, f"{name}.rho must be in (0, 1], got {self.rho}")
        C.require(self.dropout < 1, f"{name}.dropout must be < 1, got {self.dropout}")
        C.require(0 <= self.discount <= 1,
                  f"{name}.discount must be in (0, 1], or 0 for the episode-length rule, got "
                  f"{self.discount}")
        C.require(0 < self.discount_min <= self.discount_max <= 1,
                  f"{name}: need 0 < discount_min <= discount_max <= 1, got {self.discount_min}, "
                  f"{self.discount_max}")
        C.require(self.num_q >= 2,
                  f"{name}.num_q must be >= 2 (the TD target is the min of two heads), "
                  f"got {self.num_q}")
        C.require(self.num_bins >= 2,
                  f"{name}.num_bins must be >= 2 (two-hot regression), got {self.num_bins}")
        C.require(self.vmin < self.vmax, f"{name}: vmin ({self.vmin}) must be < vmax ({self.vmax})")
        C.require(self.latent_dim % self.simnorm_dim == 0,
                  f"{name}.latent_dim ({self.latent_dim}) must be a multiple of simnorm_dim "
                  f"({self.simnorm_dim})")
        C.require(self.log_std_min < self.log_std_max, f"{name}: log_std_min must be < log_std_max")
        C.require(self.min_std <= self.max_std,
                  f"{name}: min_std ({self.min_std}) > max_std ({self.max_std})")
        C.require(self.num_pi_trajs < self.num_samples,
                  f"{name}.num_pi_trajs ({self.num_pi_trajs}) must be < num_samples "
                  f"({self.num_samples})")
        C.require(self.num_elites <= self.num_samples,
                  f"{name}.num_elites ({self.num_elites}) must be <= num_samples "
                  f"({self.num_samples})")
        C.require(self.encoder in ENCODERS,
                  f"{name}.encoder must be one of {ENCODERS}, got {self.encoder!r}")
        C.require(self.plan_dtype in PLAN_DTYPES,
                  f"{name}.plan_dtype must be one of {PLAN_DTYPES}, got {self.plan_dtype!r}")
        C.require(self.seed_policy in SEED_POLICIES,
                  f"{name}.seed_policy must be one of {SEED_POLICIES}, got {self.seed_policy!r}")
        C.require(0 < self.seed_policy_envs <= 1,
                  f"{name}.seed_policy_envs must be in (0, 1], got {self.seed_policy_envs}")
        C.require(0 <= self.demo_envs < 1,
                  f"{name}.demo_envs must be in [0, 1), got {self.demo_envs}")
        C.require(self.demo_envs == 0 or self.seed_policy != "random",
                  f"{name}.demo_envs={self.demo_envs} needs a reference to demonstrate: set "
                  "seed_policy='pid'")
        C.require(self.num_demo_envs < self.num_envs,
                  f"{name}: demo_envs={self.demo_envs} leaves no env of {self.num_envs} "
                  "to the planner")
        C.require(self.plan_batch >= 0, f"{name}.plan_batch must be >= 0, got {self.plan_batch}")
        C.require(self.plan_batch == 0 or self.num_envs % self.plan_batch == 0,
                  f"{name}.plan_batch ({self.plan_batch}) must divide num_envs ({self.num_envs})")
        C.require(sharding.resolve_devices(self.devices) == 1,
                  f"{name}.devices={self.devices}: TD-MPC2 runs each seed on one device "
                  "(devices=1); split the seeds across devices instead (jaxrl-ag train ... "
                  "--devices N --shard seeds)")
        upi = self.utd_ratio * self.num_envs
        C.require(abs(upi - round(upi)) < 1e-9 and round(upi) >= 1,
                  f"{name}: utd_ratio * num_envs = {upi:g} must be a whole number >= 1 (updates "
                  "per vector step)")
        C.require(self.iters_per_log >= 1, f"total_steps={self.total_steps} is too small for "
                  f"num_envs={self.num_envs} x num_logs={self.num_logs}")
        C.require(self.num_envs <= self.buffer_size,
                  f"{name}.num_envs ({self.num_envs}) exceeds buffer_size ({self.buffer_size})")
        C.require(self.capacity_per_env >= self.horizon + 1,
                  f"{name}: buffer_size {self.buffer_size} over {self.num_envs} envs keeps "
                  f"{self.capacity_per_env} steps per env; sub-trajectories need horizon + 1 = "
                  f"{self.horizon + 1}")
        C.require(self.seed_steps >= 0,
                  f"{name}.seed_steps must be >= 1, or 0 for the official rule")
        C.require(self.pretrain_updates >= -1,
                  f"{name}.pretrain_updates must be >= 0, or -1 for seed_steps")
        env, params = C.make_env_for(self, "TD-MPC2", discrete=False)
        if self.seed_policy != "random":
            self.reference(env, params)  # ValueError where the env has no such reference
        obs_space, act_space = env.observation_space(params), env.action_space(params)
        C.require(len(obs_space.shape) == 1,
                  f"TD-MPC2 needs a flat observation vector; {self.env!r} has shape "
                  f"{obs_space.shape}")
        C.require(isinstance(act_space, Box) and len(act_space.shape) == 1 and act_space.bounded,
                  f"TD-MPC2 needs a bounded 1-D Box action space; {self.env!r} has {act_space!r}")
        if self.encoder == "conv1d":
            C.require(conv1d_output_length(obs_space.shape[0]) >= 1,
                      f"{name}: observation of {obs_space.shape[0]} values is too short for the "
                      "conv1d encoder")
        # The schedule must make updates and act online at least once.
        seed_iters = self.seed_iters_for(self.episode_length_of(params))
        C.require(seed_iters >= self.horizon,
                  f"{name}: {seed_iters} seeding vector steps cannot hold one sub-trajectory of "
                  f"horizon {self.horizon} per env; raise seed_steps")
        C.require(seed_iters < self.num_iters,
                  f"seed_steps={self.resolved_seed_steps(params)} leaves no update: seeding "
                  f"takes {seed_iters} of the run's {self.num_iters} vector steps of "
                  f"num_envs={self.num_envs} (the run takes {self.env_steps} env steps: "
                  "total_steps rounded down to whole log intervals), so the agent would never plan "
                  "or learn online")

    # --- derived sizes (iters_per_log, num_iters, env_steps: C.VectorStepSchedule)
    @property
    def capacity_per_env(self) -> int:
        """Time steps each env's replay ring keeps (official capacity: min(buffer_size, steps))."""
        return min(self.buffer_size, self.env_steps) // self.num_envs

    @property
    def num_seed_policy_envs(self) -> int:
        """Envs that act with `seed_policy` while seeding (the first ones; 0 for "random")."""
        return (0 if self.seed_policy == "random"
                else max(1, round(self.seed_policy_envs * self.num_envs)))

    @property
    def num_demo_envs(self) -> int:
        """Envs that act with the reference after seeding (the first ones)."""
        return round(self.demo_envs * self.num_envs)

    def reference(self, env: Any, env_params: Any) -> Any:
        """The `baselines.Reference` named by `seed_policy` for this config's env (observation-based
        only)."""
        from jaxrl_ag.algos.baselines import make_reference

        ref = make_reference(self.env, self.seed_policy, env, env_params)
        C.require(not ref.use_state,
                  f"seed_policy {self.seed_policy!r} on {self.env!r} reads the env state; TD-MPC2 "
                  "can seed only from observation-based references")
        return ref

    @property
    def updates_per_iter(self) -> int:
        return int(round(self.utd_ratio * self.num_envs))

    @staticmethod
    def episode_length_of(env_params: Any) -> int:
        return int(getattr(env_params, "max_steps", 1000))

    def resolved_seed_steps(self, env_params: Any) -> int:
        if self.seed_steps > 0:
            return self.seed_steps
        return max(1000, 5 * self.episode_length_of(env_params))

    def seed_iters_for(self, episode_length: int) -> int:
        """Vector steps of random actions: ceil(seed_steps / num_envs)."""
        steps = self.seed_steps if self.seed_steps > 0 else max(1000, 5 * episode_length)
        return -(-steps // self.num_envs)

    def resolved_pretrain_updates(self, env_params: Any) -> int:
        if self.pretrain_updates >= 0:
            return self.pretrain_updates
        return self.resolved_seed_steps(env_params)

    def resolved_discount(self, env_params: Any) -> float:
        """Official `_get_discount`: frac = T / denom; clip((frac - 1) / frac, min, max)."""
        if self.discount > 0:
            return float(self.discount)
        frac = self.episode_length_of(env_params) / self.discount_denom
        return float(min(max((frac - 1) / frac, self.discount_min), self.discount_max))

    def plan_iterations(self, action_dim: int) -> int:
        """Official heuristic: 2 more MPPI iterations for action spaces of 20 or more dimensions."""
        return self.iterations + 2 * int(action_dim >= 20)

    def model_dims(self, obs_dim: int, action_dim: int) -> ModelDims:
        return ModelDims(obs_dim, action_dim, self.latent_dim, self.mlp_dim, self.enc_dim,
                         self.num_enc_layers, self.num_q, self.num_bins, self.vmin, self.vmax,
                         self.simnorm_dim, self.dropout, self.log_std_min, self.log_std_max,
                         self.encoder, self.num_channels, self.episodic, self.obs_proximity)

    def hparams(self) -> Any:
        """The settings that may be arrays (`train.HParams`), from this config."""
        from jaxrl_ag.algos.tdmpc2.train import HParams

        return C.hparams_from(self, HParams)

    def mppi(self, action_dim: int, discount: float) -> MPPISettings:
        return MPPISettings(self.horizon, self.plan_iterations(action_dim), self.num_samples,
                            self.num_elites, self.num_pi_trajs, self.min_std, self.max_std,
                            self.temperature, discount)
