"""Agent steps/s of the Control Suite ports (MJX, batched) against dm_control (MuJoCo C, one env).

    python benchmarks/walker/dmc_throughput.py --batch-sizes 1,16 --steps 32 --out /tmp/dmc_tp        # CPU smoke
    python benchmarks/walker/dmc_throughput.py --batch-sizes 1,256,4096,16384 --out benchmarks/results/dmc_tp_gpu

Ours: `jaxrl_ag.throughput.env_throughput` (random policy on `AutoReset(make(task))`, vmapped over the
batch, one `lax.scan` of `--steps` agent steps per jitted run, compile timed apart, best of `--repeats`).
Peer: dm_control's own task in a Python loop on the host CPU, the TD-MPC2 way (each random action repeated
twice, a reset at each episode end), `--dm-control-steps` agent steps. One agent step is 2 control steps
for both (pendulum 2, cartpole 2, walker 20 physics steps). Only ratios from one process on one machine
mean anything; on a loaded CPU, only roughly.

Writes `<out>/dmc_throughput.json` and `<out>/dmc_throughput.md`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

from jaxrl_ag import throughput as tp  # noqa: E402
from jaxrl_ag.envs.dmc.reference import SUITE_TASKS, load  # noqa: E402


def dm_control_steps_per_s(name: str, steps: int, action_repeat: int = 2) -> float:
    env = load(name, 0)
    rng = np.random.default_rng(0)
    nu = env.action_spec().shape[0]
    ts = env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        a = rng.uniform(-1, 1, nu)
        for _ in range(action_repeat):
            ts = env.step(a)
        if ts.last():
            env.reset()
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default=",".join(SUITE_TASKS))
    p.add_argument("--batch-sizes", default="1,16")
    p.add_argument("--steps", type=int, default=64, help="agent steps per env per timed run (ours)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--dm-control-steps", type=int, default=500)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    if any(t not in SUITE_TASKS for t in tasks):
        p.error(f"tasks must be among {', '.join(SUITE_TASKS)}")
    batches = [int(b) for b in args.batch_sizes.split(",") if b]
    if not batches or min(batches) < 1 or args.steps < 1 or args.repeats < 1 or args.dm_control_steps < 1:
        p.error("batch sizes, --steps, --repeats and --dm-control-steps must be >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in tasks:
        peer = dm_control_steps_per_s(name, args.dm_control_steps)
        for b in batches:
            r = tp.env_throughput(name, b, args.steps, repeats=args.repeats)
            row = {"task": name, "batch_size": b, "ours_steps_per_s": r["steps_per_s"], "compile_s": r["compile_s"],
                   "dm_control_steps_per_s": peer, "ratio": r["steps_per_s"] / peer,
                   "device": jax.devices()[0].device_kind, "jax": jax.__version__, "date": time.strftime("%Y-%m-%d")}
            rows.append(row)
            print(json.dumps(row), flush=True)
            (args.out / "dmc_throughput.json").write_text(json.dumps(rows, indent=1))
    lines = ["| task | batch | ours steps/s | dm_control steps/s (1 env, C) | ratio | device |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['task']} | {r['batch_size']} | {r['ours_steps_per_s']:.4g} | {r['dm_control_steps_per_s']:.4g} | "
              f"{r['ratio']:.3g} | {r['device']} |" for r in rows]
    (args.out / "dmc_throughput.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
