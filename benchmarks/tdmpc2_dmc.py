"""TD-MPC2 against the official results: seeds x env steps on the DeepMind Control reference tasks.

For each env it trains `--seeds` seeds in one `jit(vmap(...))` for `--steps` env steps, cut into `--evals`
equal chunks (one compiled program, resumed chunk after chunk); after each chunk (and before the first)
every seed is evaluated with the official protocol (`tdmpc2.make_evaluate`: `--eval-episodes` episodes,
each decision warm-started from the previous plan, no exploration noise). It writes, to `--out`:

- `tdmpc2_dmc_<device>.json`: per env the config, compile and training wall-clock (evaluation excluded and
  timed apart), the curve (env steps, wall-clock, per-seed evaluation returns), the final per-seed returns,
  and the official mean at the same step with our ratio to it;
- `tdmpc2_dmc_<env>_<device>.png`: return vs env steps beside the official curves
  (`benchmarks/results/tdmpc2_official/<env>.csv`, copied from nicklashansen/tdmpc2), and return vs
  wall-clock (the official CSVs carry no times; the official code needs about 9 minutes per seed per
  100k steps on an RTX 3090).

    python benchmarks/tdmpc2_dmc.py --out benchmarks/results/tdmpc2_dmc            # GPU: the 3 tasks, 3 seeds, 100k
    python benchmarks/tdmpc2_dmc.py --envs cartpole-continuous --preset cpu-small --steps 8000 --seeds 1 \\
        --evals 4 --eval-episodes 4 --out /tmp/dmc                                   # what runs on a CPU today
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from jaxrl_ag.algos import tdmpc2  # noqa: E402
from jaxrl_ag.algos.common.config import to_dict  # noqa: E402
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS  # noqa: E402
from jaxrl_ag.runs import parse_overrides  # noqa: E402

OFFICIAL_DIR = os.path.join(os.path.dirname(__file__), "results", "tdmpc2_official")


def official_curve(env: str) -> dict[int, dict[int, float]] | None:
    """{seed: {step: return}} from the copied official CSV, or None if there is none for `env`."""
    path = os.path.join(OFFICIAL_DIR, f"{env}.csv")
    if not os.path.exists(path):
        return None
    out: dict[int, dict[int, float]] = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            out.setdefault(int(row["seed"]), {})[int(row["step"])] = float(row["reward"])
    return out


def run_env(env: str, args, overrides: dict) -> dict:
    preset = tdmpc2.Config.PRESETS.get(args.preset, {})
    cfg = tdmpc2.Config(**{**preset, **overrides, "env": env, "total_steps": args.steps, "num_logs": args.evals,
                           "eval_episodes": args.eval_episodes})
    loop, _ = tdmpc2.make_loop(cfg)
    k_iters = loop.iters_per_log
    evaluate = tdmpc2.make_evaluate(cfg)

    def chunk(state, it0):
        return jax.lax.scan(loop.iteration, state, it0 + jnp.arange(k_iters, dtype=jnp.int32))

    keys = jax.random.split(jax.random.key(args.seed), args.seeds)
    eval_keys = jax.random.split(jax.random.key(args.seed + 1), args.seeds)
    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(loop.init))(keys)
    run = jax.jit(jax.vmap(chunk, in_axes=(0, None))).lower(state, jnp.int32(0)).compile(
        compiler_options=COMPILER_OPTIONS)
    ev = jax.jit(jax.vmap(lambda p, k, c: evaluate(p, jax.random.fold_in(k, c), args.eval_episodes),
                          in_axes=(0, 0, None))).lower(state.params, eval_keys, jnp.int32(0)).compile(
        compiler_options=COMPILER_OPTIONS)
    compile_s = time.perf_counter() - t0
    curve, train_s, eval_s = [], 0.0, 0.0

    def evaluate_now(c: int, steps: int) -> None:
        nonlocal eval_s
        te = time.perf_counter()
        r = np.asarray(jax.block_until_ready(ev(state.params, eval_keys, jnp.int32(c)).returns))
        eval_s += time.perf_counter() - te
        curve.append({"env_steps": steps, "train_wall_s": round(compile_s + train_s, 2),
                      "eval_return_per_seed": [round(float(x), 2) for x in r.mean(1)]})
        print(f"{env}: {steps:>8d} steps, {compile_s + train_s:7.1f} s, return {r.mean():8.1f} "
              f"(seeds {np.round(r.mean(1), 1).tolist()})", flush=True)

    evaluate_now(0, 0)
    train_returns = []
    for c in range(cfg.num_logs):
        tc = time.perf_counter()
        state, m = run(state, jnp.int32(c * k_iters))
        jax.block_until_ready(state.params)
        train_s += time.perf_counter() - tc
        ep = np.asarray(m["episode_return_sum"]).sum(1) / np.maximum(np.asarray(m["episodes"]).sum(1), 1)
        train_returns.append([round(float(x), 2) for x in ep])
        evaluate_now(c + 1, (c + 1) * k_iters * cfg.num_envs)
    final = curve[-1]["eval_return_per_seed"]
    out = {"env": env, "config": to_dict(cfg), "seeds": args.seeds, "env_steps": cfg.env_steps,
           "compile_s": round(compile_s, 2), "train_s": round(train_s, 2),
           "train_wall_s": round(compile_s + train_s, 2), "eval_s": round(eval_s, 2), "curve": curve,
           "train_episode_return_per_chunk": train_returns, "final_return_per_seed": final,
           "final_return_mean": float(np.mean(final))}
    official = official_curve(env)
    if official is not None:
        at = [v[cfg.env_steps] for v in official.values() if cfg.env_steps in v]
        if at:
            out["official_mean_at_same_steps"] = float(np.mean(at))
            out["ratio_to_official"] = out["final_return_mean"] / out["official_mean_at_same_steps"]
    return out


def plot(result: dict, path: str, device: str) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    env = result["env"]
    steps = np.array([p["env_steps"] for p in result["curve"]])
    walls = np.array([p["train_wall_s"] for p in result["curve"]])
    ret = np.array([p["eval_return_per_seed"] for p in result["curve"]])  # (points, seeds)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6), dpi=120)
    for r in ret.T:
        a1.plot(steps, r, color="tab:blue", alpha=0.3, lw=0.8)
        a2.plot(walls, r, color="tab:blue", alpha=0.3, lw=0.8)
    a1.plot(steps, ret.mean(1), color="tab:blue", lw=2, label=f"ours, mean of {ret.shape[1]}")
    a2.plot(walls, ret.mean(1), color="tab:blue", lw=2, label=f"ours ({device})")
    official = official_curve(env)
    if official is not None:
        limit = steps.max()
        for i, (_, pts) in enumerate(sorted(official.items())):
            xs = np.array(sorted(s for s in pts if s <= limit))
            if xs.size:
                a1.plot(xs, [pts[s] for s in xs], "o--", color="tab:orange", alpha=0.6, ms=4,
                        label="official TD-MPC2 (3 seeds)" if i == 0 else None)
    a1.set_xlabel("env steps")
    a2.set_xlabel("wall-clock s (compile + training)")
    for a in (a1, a2):
        a.set_ylabel("evaluation return")
        a.grid(alpha=0.3)
        a.legend(loc="lower right", fontsize=8)
    fig.suptitle(f"TD-MPC2 on {env}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--envs", default="pendulum-swingup,cartpole-swingup,walker-walk")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--preset", default="5M", help="a Config.PRESETS name ('default': none)")
    ap.add_argument("--evals", type=int, default=10, help="evaluation points after the first")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--set", nargs="*", default=[], help="Config overrides NAME=VALUE")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    overrides = parse_overrides(args.set, tdmpc2.Config)
    os.makedirs(args.out, exist_ok=True)
    device = jax.devices()[0].device_kind
    tag = device.replace(" ", "_")
    results = []
    for env in args.envs.split(","):
        res = run_env(env, args, overrides)
        results.append(res)
        plot(res, os.path.join(args.out, f"tdmpc2_dmc_{env}_{tag}.png"), device)
        meta = {"device": device, "backend": jax.default_backend(), "jax": jax.__version__,
                "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"), "argv": sys.argv[1:]}
        with open(os.path.join(args.out, f"tdmpc2_dmc_{tag}.json"), "w") as f:
            json.dump({"meta": meta, "results": results}, f, indent=2)
    for r in results:
        ratio = r.get("ratio_to_official")
        extra = f", official {r['official_mean_at_same_steps']:.1f}, ratio {ratio:.3f}" if ratio else ""
        print(f"{r['env']}: {r['final_return_mean']:.1f} at {r['env_steps']} steps{extra}; "
              f"compile+train {r['train_wall_s']:.1f} s, eval {r['eval_s']:.1f} s")


if __name__ == "__main__":
    main()
