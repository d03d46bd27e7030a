"""TD-MPC2's MPPI planner: plans per second for many envs at once, against the card's peak.

For each model preset, matmul precision and number of envs N, it times one jitted call that plans for N
latent states at once (the learned model's `plan`, vmapped; encoder pass included), at the official planner
settings (6 iterations x 512 samples x horizon 3, 24 policy trajectories, 64 elites) unless overridden,
with random weights (the cost of a plan does not depend on their values). Reported per configuration:

- plans_per_s: N / (median time of one call);
- matmul_gflop_per_plan: our count of the plan's multiply-add FLOPs, layer by layer
  (`planner.plan_matmul_flops`: dynamics and reward at each of the 3 steps, a policy pass and two Q heads
  at the end, for each of 512 samples in each of 6 iterations, plus the policy trajectories and the
  encoder); traced_matmul_gflop_per_plan: the same counted from the traced program, every `dot_general`
  times its scans' trip counts (`planner.traced_matmul_flops`), which must agree; XLA's `cost_analysis()["flops"]`
  is kept as xla_gflop_per_plan_loop_bodies_once (it counts each loop body once, elementwise work
  included);
- achieved_tflops = matmul FLOPs x plans_per_s, and peak_fraction = achieved / the card's dense peak for
  the matmul precision used (`--peak-tflops`, or the table below for the device found);
- robots_at_10hz = plans_per_s / 10 (the crop row's control rate).

    python benchmarks/walker/tdmpc2_planner.py --out benchmarks/results/tdmpc2_planner            # GPU: 1M, 5M
    python benchmarks/walker/tdmpc2_planner.py --presets cpu-small --envs 1,4,16 --out /tmp/plan  # a CPU check

float32 matmuls on an NVIDIA GPU run as TF32 under JAX's default precision, so their peak is the TF32 one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS  # noqa: E402
from jaxrl_ag.algos.tdmpc2 import Config  # noqa: E402
from jaxrl_ag.algos.tdmpc2.model import WorldModel, param_count  # noqa: E402
from jaxrl_ag.algos.tdmpc2.planner import latent_model, plan, plan_matmul_flops, traced_matmul_flops  # noqa: E402

# Dense (no sparsity) tensor-core peaks in TFLOP/s from NVIDIA's H100 / H200 datasheets (SXM5 boards).
PEAK_TFLOPS = {
    ("NVIDIA H100 80GB HBM3", "bfloat16"): 989.4,
    ("NVIDIA H100 80GB HBM3", "float32"): 494.7,  # TF32
    ("NVIDIA H200", "bfloat16"): 989.4,
    ("NVIDIA H200", "float32"): 494.7,
    ("NVIDIA H100 PCIe", "bfloat16"): 756.0,
    ("NVIDIA H100 PCIe", "float32"): 378.0,
}


def _xla_flops(compiled) -> float:
    cost = compiled.cost_analysis()
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else {}
    return float((cost or {}).get("flops", float("nan")))


def bench_one(preset: str, dtype: str, num_envs: int, obs_dim: int, action_dim: int, overrides: dict,
              repeats: int, plan_batch: int) -> dict:
    cfg = Config(**{**Config.PRESETS.get(preset, {}), **overrides, "plan_dtype": dtype})
    dims = cfg.model_dims(obs_dim, action_dim)
    model = WorldModel(dims, jnp.bfloat16 if dtype == "bfloat16" else jnp.float32)
    params = WorldModel(dims).init(jax.random.key(0))
    settings = cfg.mppi(action_dim, 0.99)

    def plan_all(params, obs, means, key):
        def one(o, m, k):
            z = model.encode(params, o)
            return plan(latent_model(model, params), settings, z, m, k, eval_mode=False)

        keys = jax.random.split(key, obs.shape[0])
        fn = jax.vmap(one)
        if plan_batch and plan_batch < obs.shape[0]:
            return jax.lax.map(lambda x: fn(*x), (obs, means, keys), batch_size=plan_batch)
        return fn(obs, means, keys)

    obs = jax.random.normal(jax.random.key(1), (num_envs, obs_dim))
    means = jnp.zeros((num_envs, cfg.horizon, action_dim))
    t0 = time.perf_counter()
    compiled = jax.jit(plan_all).lower(params, obs, means, jax.random.key(2)).compile(
        compiler_options=COMPILER_OPTIONS)
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(params, obs, means, jax.random.key(3)))
    times = []
    for i in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(compiled(params, obs, means, jax.random.key(4 + i)))
        times.append(time.perf_counter() - t)
    sec = float(np.median(times))
    flops = plan_matmul_flops(dims, settings)
    traced = traced_matmul_flops(plan_all, params, obs, means, jax.random.key(2)) / num_envs
    plans_per_s = num_envs / sec
    device = jax.devices()[0].device_kind
    peak = PEAK_TFLOPS.get((device, dtype))
    achieved = flops["total"] * plans_per_s / 1e12
    return {
        "preset": preset, "plan_dtype": dtype, "num_envs": num_envs, "obs_dim": obs_dim, "action_dim": action_dim,
        "params": param_count(params), "iterations": settings.iterations, "num_samples": settings.num_samples,
        "horizon": settings.horizon, "compile_s": round(compile_s, 2), "call_s_median": sec,
        "call_s_all": [round(t, 6) for t in times], "plans_per_s": plans_per_s,
        "matmul_gflop_per_plan": flops["total"] / 1e9, "planning_gflop_per_plan": flops["planning"] / 1e9,
        "traced_matmul_gflop_per_plan": traced / 1e9,
        "xla_gflop_per_plan_loop_bodies_once": _xla_flops(compiled) / num_envs / 1e9, "achieved_tflops": achieved,
        "peak_tflops": peak, "peak_fraction": (achieved / peak) if peak else None,
        "robots_at_10hz": plans_per_s / 10.0, "plan_batch": plan_batch,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default="1M,5M", help="Config.PRESETS names ('default' = config defaults)")
    ap.add_argument("--dtypes", default="float32,bfloat16")
    ap.add_argument("--envs", default="1,256,4096", help="numbers of envs planned for in one call")
    ap.add_argument("--obs-dim", type=int, default=24, help="walker-walk's observation size")
    ap.add_argument("--action-dim", type=int, default=6, help="walker-walk's action size")
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--plan-batch", type=int, default=0, help="plan this many envs at a time (0: all)")
    ap.add_argument("--peak-tflops", type=float, default=None, help="override the card's peak")
    ap.add_argument("--set", nargs="*", default=[], help="Config overrides NAME=VALUE (ints/floats)")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    overrides = {}
    for pair in args.set:
        k, v = pair.split("=")
        overrides[k] = float(v) if "." in v or "e" in v else int(v)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for preset in args.presets.split(","):
        for dtype in args.dtypes.split(","):
            for n in (int(x) for x in args.envs.split(",")):
                try:
                    row = bench_one(preset, dtype, n, args.obs_dim, args.action_dim, overrides, args.repeats,
                                    args.plan_batch)
                except Exception as e:  # e.g. out of memory at 4,096 envs: record it, go on
                    row = {"preset": preset, "plan_dtype": dtype, "num_envs": n,
                           "error": f"{type(e).__name__}: {e}"[:500]}
                if args.peak_tflops and "achieved_tflops" in row:
                    row["peak_tflops"] = args.peak_tflops
                    row["peak_fraction"] = row["achieved_tflops"] / args.peak_tflops
                rows.append(row)
                print(json.dumps({k: row.get(k) for k in ("preset", "plan_dtype", "num_envs", "plans_per_s",
                                                          "matmul_gflop_per_plan", "peak_fraction", "error")}),
                      flush=True)
    device = jax.devices()[0].device_kind
    meta = {"device": device, "backend": jax.default_backend(), "jax": jax.__version__,
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d")}
    tag = device.replace(" ", "_")
    with open(os.path.join(args.out, f"tdmpc2_planner_{tag}.json"), "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    lines = [f"# TD-MPC2 planner throughput on {device} (jax {jax.__version__}, {meta['date']})", "",
             "| preset | matmuls | envs | plans/s | matmul GFLOP/plan (counted / traced) | TFLOP/s | of peak "
             "| robots at 10 Hz |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['preset']} | {r['plan_dtype']} | {r['num_envs']} | {r['error'][:60]} | | | | |")
            continue
        frac = f"{r['peak_fraction']:.1%}" if r["peak_fraction"] is not None else "n/a"
        lines.append(f"| {r['preset']} | {r['plan_dtype']} | {r['num_envs']} | {r['plans_per_s']:,.0f} | "
                     f"{r['matmul_gflop_per_plan']:.4g} / {r['traced_matmul_gflop_per_plan']:.4g} | "
                     f"{r['achieved_tflops']:.2f} | {frac} | {r['robots_at_10hz']:,.0f} |")
    with open(os.path.join(args.out, f"tdmpc2_planner_{tag}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
