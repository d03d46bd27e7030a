"""Validation helpers for algorithm configs: refuse nonsense before anything compiles."""

from __future__ import annotations

import dataclasses
from typing import Any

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


def make_env_for(cfg: Any, algo: str, *, discrete: bool | None) -> tuple[Any, Any]:
    """Build `cfg.env` with `cfg.env_params` overrides and check its action space suits the algorithm."""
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
