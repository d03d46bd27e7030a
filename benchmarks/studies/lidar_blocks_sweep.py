"""The "atomic" Pallas LiDAR kernels' launch shapes on a GPU, each timed beside the tiered XLA kernel on the same
batch of crop-row states and checked against it (identical hit/miss, max range difference).

    python benchmarks/studies/lidar_blocks_sweep.py --n-envs 8192 --atomic-shapes 16:4:4:4,8:2:4:4 --out R
    python benchmarks/studies/lidar_blocks_sweep.py --n-envs 2 --atomic-shapes 16:4:4:4 --repeats 1  # CPU

A shape is FAR_CAND:FAR_WARPS:NEAR_CAND:NEAR_WARPS (candidates per program and warps of each tier's programs):
lidar_blocks.py's module constants, read when the scan is traced. On a GPU each row also lists its kernels' times.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from benchmarks.croprow.shared import ATOMIC_KEYS, atomic_shape, bench_params, set_atomic_shape  # noqa: E402
from benchmarks.studies.kernel_times import kernel_times  # noqa: E402
from jaxrl_ag.envs.croprow import lidar as L  # noqa: E402
from jaxrl_ag.envs.croprow.env import CropRow  # noqa: E402


def timed_scan(mode: str, states, repeats: int) -> tuple[np.ndarray, float, float, dict]:
    """(ranges, best ms per batch of scans, compile s, {kernel: us} on a GPU) of `jit(vmap(env.scan))` with this
    LiDAR mode."""
    env = CropRow(planar=True, lidar_mode=mode)
    p = env.default_params
    t0 = time.perf_counter()
    scan = jax.jit(jax.vmap(lambda s: env.scan(s, p))).lower(states).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(scan(states))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(scan(states))
        best = min(best, time.perf_counter() - t0)
    kernels = {k: round(us, 1) for k, us, _ in kernel_times(scan, (states,))[:6]} \
        if jax.default_backend() == "gpu" else {}
    return np.asarray(out), 1e3 * best, compile_s, kernels


def correct_rows(results: list[dict]) -> list[dict]:
    """The "atomic" rows that ran with no hit/miss mismatch and ranges within 1e-5 m of tiered's (older sweeps also
    hold rows of a kernel since removed)."""
    return [r for res in results for r in res["rows"] if r["mode"] == "atomic" and "scan_ms" in r
            and r["hit_miss_mismatches"] == 0 and r["max_range_diff_m"] < 1e-5]


_RESULT_KEYS = {"mode", "scan_ms", "compile_s", "kernels_us", "rays_per_s", "hit_miss_mismatches", "max_range_diff_m"}


def best_shapes(results: list[dict]) -> list[str]:
    """`--atomic-shape FC:FW:NC:NW` of the fastest correct shape (empty where none): the least total over the sweeps
    given (e.g. row-start and spread states) of each sweep's best time for the shape, among the shapes every sweep
    ran correctly. Rows of other kernels or with other shape keys (older kernels) are left out."""
    out = []
    for mode, flag, keys in (("atomic", "--atomic-shape", ATOMIC_KEYS),):
        per_sweep = []
        for res in results:
            best: dict[tuple, float] = {}
            for r in correct_rows([res]):
                if r["mode"] == mode and set(r) - _RESULT_KEYS == set(keys):
                    shape = tuple(r[k] for k in keys)
                    best[shape] = min(best.get(shape, float("inf")), r["scan_ms"])
            per_sweep.append(best)
        common = set.intersection(*(set(b) for b in per_sweep)) if per_sweep else set()
        if common:
            shape = min(common, key=lambda sh: sum(b[sh] for b in per_sweep))
            out += [flag, ":".join(str(v) for v in shape)]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-envs", type=int, default=8192)
    ap.add_argument("--atomic-shapes", default="16:4:4:4,8:2:4:4,16:4:8:4,16:4:2:2")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--spread", action="store_true",
                    help="states with episodes started anywhere along the row (croprow/shared.py's bench_params)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--best", nargs="*", type=Path, default=None,
                    help="print the fastest correct shapes of these sweep JSONs as croprow/throughput.py arguments")
    ap.add_argument("--best-mode", nargs="*", type=Path, default=None,
                    help="print the mode (atomic, or tiered where none ran correctly) of the fastest correct row "
                         "of these sweep JSONs")
    args = ap.parse_args(argv)
    if args.best is not None:
        print(" ".join(best_shapes([json.loads(p.read_text()) for p in args.best])))
        return 0
    if args.best_mode is not None:
        rows = correct_rows([json.loads(p.read_text()) for p in args.best_mode])
        print(min(rows, key=lambda r: r["scan_ms"])["mode"] if rows else "tiered")
        return 0
    env = CropRow(planar=True)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(
        jax.random.split(jax.random.key(0), args.n_envs), bench_params(env, args.spread))
    dev = jax.devices()[0]
    res = {"device": getattr(dev, "device_kind", dev.platform), "n_envs": args.n_envs, "spread": args.spread,
           "rows": []}
    ref, ms, cs, kern = timed_scan("tiered", states, args.repeats)
    res["rows"].append({"mode": "tiered", "scan_ms": ms, "compile_s": cs, "kernels_us": kern,
                        "rays_per_s": args.n_envs * L.N_BEAMS / (ms / 1e3)})
    print(res["rows"][-1], flush=True)
    ref_hit = ref < L.RANGE_MAX  # env.scan returns ranges in m: a miss is exactly RANGE_MAX
    atomic_defaults = atomic_shape()
    for spec in filter(None, args.atomic_shapes.split(",")):
        mode, shape = "atomic", set_atomic_shape(spec)
        try:
            out, ms, cs, kern = timed_scan(mode, states, args.repeats)
            row = {"mode": mode, **shape, "scan_ms": ms, "compile_s": cs, "kernels_us": kern,
                   "rays_per_s": args.n_envs * L.N_BEAMS / (ms / 1e3),
                   "hit_miss_mismatches": int(((out < L.RANGE_MAX) != ref_hit).sum()),
                   "max_range_diff_m": float(np.abs(out - ref).max())}
        except Exception as e:  # noqa: BLE001 - a shape Triton rejects is a result of the sweep
            row = {"mode": mode, **shape, "error": repr(e)[:400]}
        finally:
            set_atomic_shape(atomic_defaults)
        res["rows"].append(row)
        print(row, flush=True)
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            name = res["device"].replace(" ", "_") + ("_spread" if args.spread else "")
            (args.out / f"lidar_blocks_sweep_{name}.json").write_text(
                json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
