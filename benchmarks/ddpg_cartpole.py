"""The CPU check of DDPG and TD3 defaults on cartpole-continuous: evaluation mean >= 475 within 3 minutes.

For each algorithm:
- `single`: one seed through `jaxrl_ag.runs.train`, what `jaxrl-ag train cartpole-continuous ALGO` runs
  (compile included in the wall-clock), with the process CPU time beside it: on a shared machine the wall
  clock includes other people's work, the CPU time much less so;
- `seeds`: `--seeds` seeds vmapped in one run (a different set of keys), for the spread of the final
  evaluation (128 episodes per seed by default).
`--separate` instead runs every seed as its own single-seed job (each with its own compile and wall-clock).

    python benchmarks/ddpg_cartpole.py --out benchmarks/results/ddpg_cartpole_cpu
    python benchmarks/ddpg_cartpole.py --out /tmp/ddpg_tiny --tiny      # seconds: a smoke run of the script

Writes `ddpg_cartpole.json` and `ddpg_cartpole.md` to `--out`.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxrl_ag import runs  # noqa: E402
from jaxrl_ag.algos.common.config import to_dict  # noqa: E402

BAR_RETURN = 475.0  # Gymnasium's CartPole-v1 reward_threshold
BAR_WALL_S = 180.0
TINY = {"total_steps": 2_000, "buffer_size": 2_000, "learning_starts": 200, "num_logs": 4, "eval_episodes": 8,
        "actor_hidden": (16, 16), "critic_hidden": (16, 16)}


def _quiet(*_a, **_k) -> None:
    pass


def _job(algo: str, overrides: dict, seeds: int, seed: int) -> dict:
    cfg = runs.build_config(algo, "cartpole-continuous", overrides)
    load_before = os.getloadavg()[0]
    c0 = time.process_time()
    summary = runs.train(algo, cfg, seeds=seeds, seed=seed, log=_quiet)
    cpu_s = time.process_time() - c0
    per_seed = summary["eval_return_mean_per_seed"]
    return {"seeds": seeds, "seed": seed, "wall_s": summary["wall_s"], "compile_s": summary["compile_s"],
            "process_cpu_s": round(cpu_s, 1), "loadavg_1min_before": round(load_before, 2),
            "loadavg_1min_after": round(os.getloadavg()[0], 2), "eval_return_mean_per_seed": per_seed,
            "eval_return_mean": summary["eval_return_mean"], "seeds_solved": summary.get("seeds_solved"),
            "env_steps": summary["env_steps"], "eval_episodes_per_seed": cfg.eval_episodes}


def run(algos: list[str], seeds: int, separate: bool, tiny: bool) -> dict:
    overrides = dict(TINY) if tiny else {}
    out = {"bar": {"eval_return_mean": BAR_RETURN, "wall_s": BAR_WALL_S}, "algos": {},
           "machine": {"cpu": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
                       "device": jax.devices()[0].device_kind, "jax": jax.__version__,
                       "python": platform.python_version()},
           "date": time.strftime("%Y-%m-%d"), "tiny": tiny}
    for algo in algos:
        entry = {"config": to_dict(runs.build_config(algo, "cartpole-continuous", overrides))}
        entry["single"] = _job(algo, overrides, 1, 0)
        print(f"{algo} single seed: eval {entry['single']['eval_return_mean']:.1f}, wall "
              f"{entry['single']['wall_s']:.1f} s (cpu {entry['single']['process_cpu_s']:.1f} s)", flush=True)
        if separate:
            entry["separate"] = [_job(algo, overrides, 1, s) for s in range(1, seeds)]
            returns = [entry["single"]["eval_return_mean"]] + [j["eval_return_mean"] for j in entry["separate"]]
        else:
            entry["seeds"] = _job(algo, overrides, seeds, 1)
            returns = entry["seeds"]["eval_return_mean_per_seed"]
        entry["spread"] = {"n": len(returns), "min": float(np.min(returns)), "median": float(np.median(returns)),
                           "max": float(np.max(returns)), "solved": int(np.sum(np.asarray(returns) >= BAR_RETURN))}
        print(f"{algo} spread over {len(returns)} seeds: {entry['spread']}", flush=True)
        out["algos"][algo] = entry
    return out


def markdown(res: dict) -> str:
    m = res["machine"]
    lines = [f"# DDPG / TD3 on cartpole-continuous, defaults ({m['device']}, {m['cpus']} cores, jax {m['jax']}, "
             f"{res['date']}{', tiny smoke sizes' if res['tiny'] else ''})", "",
             f"Bar: evaluation mean >= {BAR_RETURN:g} within {BAR_WALL_S:g} s wall-clock including compile.", "",
             "| algo | env steps | single seed eval | wall s (compile) | process CPU s | load avg before/after |"
             " seeds | min / median / max eval | seeds >= 475 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for algo, e in res["algos"].items():
        s, sp = e["single"], e["spread"]
        lines.append(f"| {algo} | {s['env_steps']} | {s['eval_return_mean']:.1f} | {s['wall_s']:.1f} "
                     f"({s['compile_s']:.1f}) | {s['process_cpu_s']:.1f} | {s['loadavg_1min_before']:.1f} / "
                     f"{s['loadavg_1min_after']:.1f} | {sp['n']} | {sp['min']:.1f} / {sp['median']:.1f} / "
                     f"{sp['max']:.1f} | {sp['solved']}/{sp['n']} |")
    lines += ["", "Per-seed evaluation means:", ""]
    for algo, e in res["algos"].items():
        per = e["seeds"]["eval_return_mean_per_seed"] if "seeds" in e else (
            [e["single"]["eval_return_mean"]] + [j["eval_return_mean"] for j in e["separate"]])
        lines.append(f"- {algo}: {', '.join(f'{x:.1f}' for x in per)}")
    lines += ["", "The wall-clock is that of a shared 2-core machine when the load average is above 2; the "
              "process CPU time is closer to what a quiet machine takes.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="directory for ddpg_cartpole.json and .md")
    p.add_argument("--algos", default="ddpg,td3")
    p.add_argument("--seeds", type=int, default=8, help="seeds for the spread")
    p.add_argument("--separate", action="store_true", help="each seed its own single-seed job")
    p.add_argument("--tiny", action="store_true", help="tiny sizes: checks the script, not the bar")
    args = p.parse_args(argv)
    res = run([a for a in args.algos.split(",") if a], args.seeds, args.separate, args.tiny)
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "ddpg_cartpole.json"), "w") as f:
        json.dump(res, f, indent=2)
    with open(os.path.join(args.out, "ddpg_cartpole.md"), "w") as f:
        f.write(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
