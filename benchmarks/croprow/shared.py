"""What the crop-row benchmarks share: the states they start from and the "atomic" LiDAR kernels' shape.

`croprow/throughput.py` and `studies/lidar_blocks_sweep.py` both import this (and not each other).
"""

from __future__ import annotations

from jaxrl_ag.envs.croprow import lidar_blocks as LB

SPREAD_END = 10.0  # m: with `spread`, episodes start at x0 ~ U(0, row length - SPREAD_END)


def bench_params(env, spread: bool):
    """The env's default params; with `spread`, episodes start anywhere along the row instead of in its first
    4 m (the thesis's start), as a training batch's robots are spread once their first episodes have ended. The
    LiDAR then sees stalks behind the robot as well, which the "atomic" kernels partly skip (out of view)."""
    p = env.default_params
    if spread and not env.row_length > SPREAD_END:
        raise ValueError(f"spread starts need a row longer than {SPREAD_END} m, got {env.row_length}")
    return p.replace(x0_max=env.row_length - SPREAD_END) if spread else p


ATOMIC_KEYS = ("far_cand", "far_warps", "near_cand", "near_warps")
_ATOMIC_CONSTANTS = ("FAR_CAND", "FAR_WARPS", "NEAR_CAND", "NEAR_WARPS")


def atomic_shape() -> dict:
    """The "atomic" kernels' current shape, {ATOMIC_KEYS: value} (lidar_blocks.py's module constants)."""
    return {k: getattr(LB, c) for k, c in zip(ATOMIC_KEYS, _ATOMIC_CONSTANTS, strict=True)}


def set_atomic_shape(spec: str | dict) -> dict:
    """Set lidar_blocks.py's "atomic" constants from FC:FW:NC:NW (or an `atomic_shape()` dict); returns the shape
    now in effect."""
    if isinstance(spec, dict):
        vals = spec
    else:
        ints = [int(v) for v in spec.split(":")]
        if len(ints) != len(ATOMIC_KEYS):
            raise ValueError(f"atomic shape {spec!r}: want FAR_CAND:FAR_WARPS:NEAR_CAND:NEAR_WARPS")
        vals = dict(zip(ATOMIC_KEYS, ints, strict=True))
    for k, c in zip(ATOMIC_KEYS, _ATOMIC_CONSTANTS, strict=True):
        setattr(LB, c, vals[k])
    return atomic_shape()
