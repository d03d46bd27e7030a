"""TD-MPC2's `croprow-cpu` preset on a 2-core CPU: the LiDAR encoder (state MLP against 1-D convolutions) and
the PID seed policy with the behaviour-cloning prior, against the official random seeding.

    python benchmarks/studies/croprow_tdmpc2_cpu.py --out DIR \\
        [--variants gt,gt-pid,lidar-mlp,lidar-conv1d,lidar-mlp-pid] [--set total_steps=32000 ...]

Each variant trains one seed (`key(0)`) for the preset's 3,968 env steps (4,000 rounded to whole log
intervals; 8 envs, planar base, 120 m rows) in one jitted run, then evaluates the greedy planner
(`tdmpc2.make_act`) on 16 held-out fields (`evaluate(..., key(10**6), 16, max_steps=300)`: 30 s of driving,
about 30 m) and reports the mean return, how many fields it drove for the whole 300 steps without a
collision, the distance where it collided and the wall-clock of compile + training. `--set KEY=JSON`
overrides a Config field of every variant (a longer run: `--set total_steps=32000 --set buffer_size=32000`).
Writes `croprow_tdmpc2_cpu.json` to `--out`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))  # this checkout's jaxrl_ag
from benchmarks.train_chunks import add_set_argument, parse_set  # noqa: E402

PID_BC = {"seed_policy": "pid", "seed_policy_envs": 0.5, "demo_envs": 0.25, "prior_coef": 1.0}
VARIANTS = {"gt": ("croprow-gt", {}), "gt-pid": ("croprow-gt", PID_BC), "lidar-mlp": ("croprow", {}),
            "lidar-conv1d": ("croprow", {"encoder": "conv1d"}), "lidar-mlp-pid": ("croprow", PID_BC)}
EVAL_SEED, EPISODES, STEPS = 10**6, 16, 300


def run_variant(env_name: str, over: dict, common: dict) -> dict:
    from jaxrl_ag.algos import tdmpc2
    from jaxrl_ag.algos.common.evaluate import evaluate
    from jaxrl_ag.core.registry import make

    over = {**over, **common}
    cfg = tdmpc2.Config(env=env_name, **{**tdmpc2.Config.PRESETS["croprow-cpu"], **over})
    t0 = time.perf_counter()
    loop, _ = tdmpc2.make_loop(cfg)
    state = jax.jit(loop.init)(jax.random.key(0))
    state, m = jax.jit(loop.run, static_argnums=(2,))(state, 0, cfg.num_logs)
    jax.block_until_ready(state)
    train_s = time.perf_counter() - t0
    ret = np.asarray(m["episode_return_sum"]) / np.maximum(np.asarray(m["episodes"]), 1)
    env, p = make(env_name, **cfg.env_params)
    res = jax.jit(lambda k: evaluate(env, p, tdmpc2.make_act(cfg), state.params, k, EPISODES, STEPS,
                                     final_info=("distance", "collision_cause")))(jax.random.key(EVAL_SEED))
    cause = np.asarray(res.final_info["collision_cause"])
    dist = np.asarray(res.final_info["distance"])
    return {"env": env_name, "overrides": over, "eval_return_mean": float(np.asarray(res.returns).mean()),
            "fields_driven_300_steps": int((cause == 0).sum()), "episodes": EPISODES,
            "mean_distance_at_collision_m": float(dist[cause > 0].mean()) if (cause > 0).any() else None,
            "collision_causes": cause.astype(int).tolist(), "train_episode_return": np.round(ret, 2).tolist(),
            "compile_train_s": round(train_s, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    add_set_argument(ap)
    args = ap.parse_args()
    common = parse_set(ap, args.set)
    names = args.variants.split(",")
    for n in names:
        if n not in VARIANTS:
            ap.error(f"unknown variant {n!r}; valid: {', '.join(VARIANTS)}")
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for n in names:
        rows.append({"variant": n, **run_variant(*VARIANTS[n], common)})
        print(rows[-1], flush=True)
        with open(os.path.join(args.out, "croprow_tdmpc2_cpu.json"), "w") as f:
            json.dump({"jax": jax.__version__, "cpu_count": os.cpu_count(), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
