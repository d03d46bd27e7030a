"""Validation helpers for algorithm configs (refuse nonsense before anything compiles), and the
pieces configs share: run sizes, hyperparameters as arrays."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax.numpy as jnp

from jaxrl_ag.core.registry import make
from jaxrl_ag.core.spaces import Box, Discrete


def require(ok: bool, message: str) -> None:
    if not ok:
        raise ValueError(message)


def positive(cfg: Any, *names: str) -> None:
    for name in names:
        value = getattr(cfg, name)
        require(value > 0, f"{type(cfg).__qualname__}.{name} must be > 0, got {value!r}")


def in_unit_interval(cfg: Any, *names: str, closed: bool = True) -> None:
    for name in names:
        value = getattr(cfg, name)
        ok = 0.0 <= value <= 1.0 if closed else 0.0 < value < 1.0
        span = "[0, 1]" if closed else "(0, 1)"
        require(ok, f"{type(cfg).__qualname__}.{name} must be in {span}, got {value!r}")


def check_devices(cfg: Any, *batch_fields: str) -> None:
    """`cfg.devices` is available and splits each of the named batch sizes evenly."""
    from jaxrl_ag.algos.common import sharding

    n = sharding.resolve_devices(cfg.devices)
    for name in batch_fields:
        sharding.check_divisible(name, getattr(cfg, name), n)


def make_env_for(cfg: Any, algo: str, *, discrete: bool | None) -> tuple[Any, Any]:
    """Build `cfg.env` with `cfg.env_params` overrides and check its action space suits the
    algorithm."""
    env, params = make(cfg.env, **dict(cfg.env_params))
    space = env.action_space(params)
    if discrete is True and not isinstance(space, Discrete):
        raise ValueError(f"{algo} needs a discrete action space; {cfg.env!r} has {space!r}")
    if discrete is False and not isinstance(space, Box):
        raise ValueError(f"{algo} needs a continuous (Box) action space; {cfg.env!r} has {space!r}")
    return env, params


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-friendly dict of a config dataclass."""
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


def hparams_from(cfg: Any, hparams_cls: type) -> Any:
    """The `hparams_cls` (a struct dataclass of the settings that may be arrays) filled from `cfg`'s
    fields of the same names, as float32 scalars."""
    return hparams_cls(**{f.name: jnp.asarray(getattr(cfg, f.name), jnp.float32)
                          for f in dataclasses.fields(hparams_cls)})


class VectorStepSchedule:
    """Sizes of a run made of vector-env steps of `num_envs` envs, logged `num_logs` times (DQN,
    DDPG, TD-MPC2): `total_steps` rounded down to whole log intervals."""

    @property
    def iters_per_log(self) -> int:
        return self.total_steps // (self.num_envs * self.num_logs)

    @property
    def num_iters(self) -> int:
        return self.iters_per_log * self.num_logs

    @property
    def env_steps(self) -> int:
        """Env steps actually taken (total_steps rounded down to whole log intervals)."""
        return self.num_iters * self.num_envs


@dataclasses.dataclass(frozen=True)
class OnPolicyConfig:
    """Settings that REINFORCE and PPO share: the env, the actor-critic's shape, the optimiser,
    logging.
    The batch fields (`num_envs`, `num_steps`, `total_steps`, `learning_rate`) have
    algorithm-specific defaults and are declared by each algorithm's config."""

    env: str = "cartpole"
    env_params: dict[str, Any] = dataclasses.field(default_factory=dict)
    hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    # initial log std of a continuous (Gaussian) policy; 0 is PureJaxRL's and CleanRL's
    log_std_init: float = 0.0
    gamma: float = 0.99
    max_grad_norm: float = 0.5
    lr_anneal: bool = True  # linear decay to 0 over the run
    num_logs: int = 50  # metric points along the run
    eval_episodes: int = 128  # greedy episodes at the end of training
    # a progress bar through jax.debug.callback (leave off when vmapping seeds)
    progress: bool = False
    devices: int = 1  # split the env batch across this many devices (algos/common/sharding.py)

    def _validate_on_policy(self, algo: str) -> tuple[Any, Any]:
        positive(self, "num_envs", "num_steps", "total_steps", "learning_rate", "max_grad_norm",
                 "num_logs", "eval_episodes")
        check_devices(self, "num_envs")
        in_unit_interval(self, "gamma")
        require(math.isfinite(self.log_std_init),
                f"{algo}: log_std_init must be finite, got {self.log_std_init}")
        require(self.num_updates >= 1,
                f"total_steps={self.total_steps} is less than one log interval of "
                f"num_envs*num_steps*num_logs = {self.num_envs * self.num_steps * self.num_logs}")
        return make_env_for(self, algo, discrete=None)

    @property
    def updates_per_log(self) -> int:
        return self.total_steps // (self.num_envs * self.num_steps * self.num_logs)

    @property
    def num_updates(self) -> int:
        """Rollouts (and updates) in the run: total_steps rounded down to whole log intervals."""
        return self.updates_per_log * self.num_logs

    @property
    def env_steps(self) -> int:
        """Env steps actually taken."""
        return self.num_updates * self.num_envs * self.num_steps
