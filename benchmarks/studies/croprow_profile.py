"""Where the crop-row env step's time goes: the AutoReset step split into its parts, each timed alone on a
batch (vmap) of envs, jitted, best of a few runs. Parts: the whole AutoReset step; the env step without
AutoReset; reset (field draw + first scan); field draw alone; the physics (`robot.step`) alone; the LiDAR
scan alone; the chassis-stalk contact test alone; and the whole step with `core.batch.BatchAutoReset`
(at most `--max-resets` resets a step, default n_envs / 64), whose result equals the AutoReset step's.

    python benchmarks/studies/croprow_profile.py --n-envs 8192 --lidar sparse          # GPU
    python benchmarks/studies/croprow_profile.py --n-envs 128 --lidar sparse           # CPU (ratios only)
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import jax

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))  # this checkout's jaxrl_ag

from benchmarks.studies.timing import first_and_best  # noqa: E402
from jaxrl_ag.core import AutoReset
from jaxrl_ag.core.batch import BatchAutoReset
from jaxrl_ag.envs.croprow import field as F
from jaxrl_ag.envs.croprow import robot as R
from jaxrl_ag.envs.croprow.env import CropRow


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-envs", type=int, default=8192)
    ap.add_argument("--lidar", default="sparse")
    ap.add_argument("--planar", action="store_true")
    ap.add_argument("--max-resets", type=int, default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    n = args.n_envs
    env = CropRow(planar=args.planar, lidar_mode=args.lidar)
    p = env.default_params
    auto = AutoReset(env)
    keys = jax.random.split(jax.random.key(0), n)
    _, s = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(keys, p)
    a = jax.random.uniform(jax.random.key(1), (n, 2), minval=-1.0, maxval=1.0)
    parts = {
        "autoreset_step": lambda k, s, a: auto.step(k, s, a, p).obs.sum(),
        "env_step": lambda k, s, a: env.step_env(k, s, a, p).obs.sum(),
        "reset": lambda k, s, a: env.reset_env(k, p)[0].sum(),
        "field_draw": lambda k, s, a: F.sample_field(k, p.field, env.row_length, env.n_max).x.sum(),
        "physics": lambda k, s, a: R.step(s.robot, *env.command(a, p), p.tau_cmd, env.planar, env.n_sub).x,
        "lidar_scan": lambda k, s, a: env.scan(s, p).sum(),
        "contact": lambda k, s, a: env.contact(s.robot, s.field),
    }
    res = {"device": jax.devices()[0].device_kind, "n_envs": n, "lidar": args.lidar, "planar": args.planar}
    k = args.max_resets or max(1, n // 64)
    batched = BatchAutoReset(env, n, k)
    # All but the last step's envs run on; a realistic handful (n / 512) are done this step.
    s_done = s.replace(robot=s.robot.replace(y=s.robot.y.at[: max(1, n // 512)].set(1.0)))  # past d_max
    parts[f"batch_autoreset_step_k{k}"] = lambda k_, s_, a_: batched.step(k_, s_, a_, p).obs.sum()
    for name, f in parts.items():
        batch_level = name.startswith("batch_")
        fn = jax.jit(f) if batch_level else jax.jit(jax.vmap(f))
        first, best = first_and_best(fn, (keys, s_done if batch_level or name == "autoreset_step" else s, a), 3)
        res[name + "_ms"] = 1e3 * best
        res[name + "_first_s"] = first
        print(f"{name:<16} {1e3 * best:9.3f} ms per batch of {n}  (first call {first:.1f} s)", flush=True)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
