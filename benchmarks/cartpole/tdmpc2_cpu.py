"""The CPU bar of TD-MPC2: the `cpu-small` preset learns cartpole-continuous within 3 minutes.

One seed through the public API, as a user runs it: `jax.jit(tdmpc2.make_train(cfg))(key)` (compile, the
whole training run and the built-in final evaluation), timed end to end on the wall clock and in process
CPU time (on a shared machine the CPU time is the better estimate of an unloaded run's wall-clock, since
the program runs on one core). Then the final parameters are evaluated on `--episodes` fresh episodes with
the official protocol (`tdmpc2.make_evaluate`, warm-started plans, no exploration noise), timed apart.

The bar: mean evaluation return >= `--bar` (uniform random forces keep the pole up 20-25 steps; 500 is
the episode cap) with compile + training within `--budget-s` seconds of process CPU time.

    python benchmarks/cartpole/tdmpc2_cpu.py --seeds 0,1,2 --out benchmarks/results/tdmpc2_cpu
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from jaxrl_ag.algos import tdmpc2  # noqa: E402
from jaxrl_ag.algos.common.config import to_dict  # noqa: E402
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS  # noqa: E402
from jaxrl_ag.runs import parse_overrides  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="cartpole-continuous")
    ap.add_argument("--preset", default="cpu-small")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds, each a separate timed run")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--bar", type=float, default=100.0)
    ap.add_argument("--budget-s", type=float, default=180.0)
    ap.add_argument("--set", nargs="*", default=[], help="Config overrides NAME=VALUE")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    cfg = tdmpc2.Config(**{**tdmpc2.Config.PRESETS[args.preset], "env": args.env,
                           **parse_overrides(args.set, tdmpc2.Config)})
    os.makedirs(args.out, exist_ok=True)
    runs = []
    for seed in (int(s) for s in args.seeds.split(",")):
        w0, c0 = time.perf_counter(), time.process_time()
        train = jax.jit(tdmpc2.make_train(cfg)).lower(jax.random.key(seed)).compile(
            compiler_options=COMPILER_OPTIONS)
        w1, c1 = time.perf_counter(), time.process_time()
        result = jax.block_until_ready(train(jax.random.key(seed)))
        w2, c2 = time.perf_counter(), time.process_time()
        evaluate = jax.jit(lambda p, k: tdmpc2.make_evaluate(cfg)(p, k, args.episodes))
        ev = np.asarray(jax.block_until_ready(evaluate(result.state.params, jax.random.key(1000 + seed)).returns))
        w3, c3 = time.perf_counter(), time.process_time()
        train_ret = np.asarray(result.metrics["episode_return"])
        run = {
            "seed": seed, "compile_wall_s": round(w1 - w0, 2), "train_wall_s": round(w2 - w1, 2),
            "compile_cpu_s": round(c1 - c0, 2), "train_cpu_s": round(c2 - c1, 2),
            "total_wall_s": round(w2 - w0, 2), "total_cpu_s": round(c2 - c0, 2),
            "builtin_eval_return_mean": float(np.asarray(result.eval.returns).mean()),
            "eval_return_mean": float(ev.mean()), "eval_returns": ev.round(1).tolist(),
            "eval_wall_s": round(w3 - w2, 2), "eval_cpu_s": round(c3 - c2, 2),
            "train_episode_return_per_log": np.round(train_ret, 1).tolist(),
        }
        run["meets_bar"] = bool(run["eval_return_mean"] >= args.bar and run["total_cpu_s"] <= args.budget_s)
        runs.append(run)
        print(json.dumps(run), flush=True)
    meta = {"device": jax.devices()[0].device_kind, "cpu_count": os.cpu_count(), "jax": jax.__version__,
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"),
            "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None, "bar": args.bar,
            "budget_s": args.budget_s, "config": to_dict(cfg)}
    with open(os.path.join(args.out, "tdmpc2_cpu.json"), "w") as f:
        json.dump({"meta": meta, "runs": runs}, f, indent=2)


if __name__ == "__main__":
    main()
