"""The CPU check of DDPG and TD3 defaults on cartpole-continuous: evaluation mean >= 475 within 3 minutes.

Each seed of each algorithm is its own process running exactly the command a user types,

    python -m jaxrl_ag.cli train cartpole-continuous ALGO --seed S --out DIR --json

timed from outside (`wall_s`: process start to exit, so Python and JAX imports, compilation, training and
the 128-episode evaluation are all in it), with the process's CPU time (user + system of the child) and
the 1-minute load average before and after: on a shared machine the wall-clock includes other people's
work, the CPU time much less so. Runs go one after another, never in parallel.

    python benchmarks/cartpole/ddpg.py --out benchmarks/results/ddpg_cartpole_cpu --seeds 3
    python benchmarks/cartpole/ddpg.py --out /tmp/ddpg_tiny --tiny      # seconds: a smoke run of the script

`--spread N --key K` adds, per algorithm, N seeds (`jax.random.split(jax.random.key(K), N)`) vmapped in one
jitted run of the defaults (or of `--set NAME=VALUE` overrides): the final evaluation of each seed, the
figure by which the defaults were chosen (docs/algos/ddpg.md). No wall-clock bar applies to it.

Writes `ddpg_cartpole.json` and `ddpg_cartpole.md` to `--out` (the run directories go under `--out/runs`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")  # the repository root
BAR_RETURN = 475.0  # Gymnasium's CartPole-v1 reward_threshold
BAR_WALL_S = 180.0


def _versions() -> dict[str, str]:
    code = "import jax, flax, optax; print(jax.__version__, flax.__version__, optax.__version__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    jax_v, flax_v, optax_v = out.stdout.split()
    return {"jax": jax_v, "flax": flax_v, "optax": optax_v, "python": platform.python_version()}


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _job(algo: str, seed: int, out: str, extra: list[str]) -> dict:
    """One `jaxrl-ag train` process, timed from outside."""
    run_dir = os.path.join(out, "runs", f"{algo}-seed{seed}")
    cmd = [sys.executable, "-m", "jaxrl_ag.cli", "train", "cartpole-continuous", algo, "--seed", str(seed),
           "--out", run_dir, "--overwrite", "--json", *extra]
    load_before = os.getloadavg()[0]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-2000:]}")
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    return {"algo": algo, "seed": seed, "command": " ".join(["python", *cmd[1:]]),
            "wall_s": round(wall, 1), "train_wall_s": summary["wall_s"], "compile_s": summary["compile_s"],
            "process_cpu_s": round((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), 1),
            "loadavg_1min_before": round(load_before, 2), "loadavg_1min_after": round(os.getloadavg()[0], 2),
            "eval_return_mean": summary["eval_return_mean"], "eval_return_std": summary["eval_return_std"],
            "eval_episodes": summary["eval_episodes"], "env_steps": summary["env_steps"],
            "meets_bar": bool(summary["eval_return_mean"] >= BAR_RETURN and wall <= BAR_WALL_S)}


def spread(algo: str, n: int, key: int, overrides: dict, eval_episodes: int) -> dict:
    """Final evaluation of n vmapped seeds of one config (in this process)."""
    sys.path.insert(0, ROOT)
    import jax

    from jaxrl_ag import runs
    from jaxrl_ag.algos import get
    from jaxrl_ag.algos.common.config import to_dict
    from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS

    cfg = runs.build_config(algo, "cartpole-continuous", {**overrides, "eval_episodes": eval_episodes})
    keys = jax.random.split(jax.random.key(key), n)
    t0 = time.perf_counter()
    train = jax.jit(jax.vmap(get(algo).make_train(cfg))).lower(keys).compile(compiler_options=COMPILER_OPTIONS)
    returns = np.asarray(jax.block_until_ready(train(keys).eval.returns))
    per_seed = [round(float(r), 1) for r in returns.mean(1)]
    return {"algo": algo, "key": key, "seeds": n, "overrides": overrides, "config": to_dict(cfg),
            "eval_episodes": eval_episodes, "eval_return_mean_per_seed": per_seed,
            "seeds_at_or_above_bar": int(sum(r >= BAR_RETURN for r in per_seed)),
            "wall_s": round(time.perf_counter() - t0, 1)}


def run(algos: list[str], seeds: list[int], out: str, tiny: bool) -> dict:
    extra = ["--preset", "tiny"] if tiny else []
    res = {"bar": {"eval_return_mean": BAR_RETURN, "wall_s": BAR_WALL_S}, "tiny": tiny, "jobs": [],
           "machine": {"cpu": _cpu_model(), "cpus": os.cpu_count(), **_versions()},
           "date": time.strftime("%Y-%m-%d")}
    for algo in algos:
        for seed in seeds:
            job = _job(algo, seed, out, extra)
            print(f"{algo} seed {seed}: eval {job['eval_return_mean']:.1f} in {job['wall_s']:.1f} s wall "
                  f"(compile {job['compile_s']:.1f} s, cpu {job['process_cpu_s']:.1f} s, load "
                  f"{job['loadavg_1min_before']:.1f}/{job['loadavg_1min_after']:.1f})", flush=True)
            res["jobs"].append(job)
    res["summary"] = {}
    for algo in algos:
        jobs = [j for j in res["jobs"] if j["algo"] == algo]
        if not jobs:
            continue
        ret, wall = np.array([j["eval_return_mean"] for j in jobs]), np.array([j["wall_s"] for j in jobs])
        res["summary"][algo] = {"seeds": len(jobs), "eval_min": float(ret.min()), "eval_median": float(np.median(ret)),
                                "wall_max_s": float(wall.max()), "wall_median_s": float(np.median(wall)),
                                "meets_bar": int(sum(j["meets_bar"] for j in jobs))}
    return res


def markdown(res: dict) -> str:
    m = res["machine"]
    lines = [f"# DDPG / TD3 defaults on cartpole-continuous ({m['cpu']}, {m['cpus']} cores, jax {m['jax']}, "
             f"{res['date']}{', tiny smoke sizes' if res['tiny'] else ''})", "",
             f"Bar: evaluation mean >= {BAR_RETURN:g} (128 deterministic episodes) within {BAR_WALL_S:g} s of "
             "wall-clock for the whole `jaxrl-ag train` process (imports and compile included).", "",
             "| algo | seed | env steps | eval mean | wall s | of it compile s | process CPU s | load before/after |"
             " meets bar |",
             "|---|---|---|---|---|---|---|---|---|"]
    for j in res["jobs"]:
        lines.append(f"| {j['algo']} | {j['seed']} | {j['env_steps']} | {j['eval_return_mean']:.1f} | "
                     f"{j['wall_s']:.1f} | {j['compile_s']:.1f} | {j['process_cpu_s']:.1f} | "
                     f"{j['loadavg_1min_before']:.1f} / {j['loadavg_1min_after']:.1f} | "
                     f"{'yes' if j['meets_bar'] else 'no'} |")
    lines += ["", "| algo | seeds | min / median eval | median / max wall s | meet the bar |", "|---|---|---|---|---|"]
    for algo, s in res["summary"].items():
        lines.append(f"| {algo} | {s['seeds']} | {s['eval_min']:.1f} / {s['eval_median']:.1f} | "
                     f"{s['wall_median_s']:.1f} / {s['wall_max_s']:.1f} | {s['meets_bar']}/{s['seeds']} |")
    for sp in res.get("spread", []):
        if not lines[-1].startswith("| spread"):
            lines += ["", "| spread | key | overrides | per-seed eval mean | seeds >= 475 |", "|---|---|---|---|---|"]
        lines.append(f"| spread {sp['algo']} | {sp['key']} | {json.dumps(sp['overrides']) or '{}'} | "
                     f"{', '.join(f'{r:.0f}' for r in sp['eval_return_mean_per_seed'])} | "
                     f"{sp['seeds_at_or_above_bar']}/{sp['seeds']} |")
    lines += ["", "A load average above the core count means other processes shared the CPU during the run; "
              "the process CPU time is then closer to what a quiet machine takes.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="directory for ddpg_cartpole.json and .md")
    p.add_argument("--algos", default="ddpg,td3")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1, one process each")
    p.add_argument("--tiny", action="store_true", help="the tiny preset: checks the script, not the bar")
    p.add_argument("--spread", type=int, default=0, metavar="N", help="also N vmapped seeds per algorithm")
    p.add_argument("--key", type=int, default=300, help="base key of the --spread seeds")
    p.add_argument("--spread-episodes", type=int, default=32, help="evaluation episodes per --spread seed")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="overrides for --spread")
    p.add_argument("--no-cli", action="store_true", help="only the --spread runs")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    algos = [a for a in args.algos.split(",") if a]
    os.makedirs(args.out, exist_ok=True)
    res = run(algos, [] if args.no_cli else list(range(args.seeds)), args.out, args.tiny)
    if args.spread:
        sys.path.insert(0, ROOT)
        from jaxrl_ag import runs
        from jaxrl_ag.algos import get

        overrides = dict(get(algos[0]).presets["tiny"]) if args.tiny else {}
        res["spread"] = []
        for algo in algos:
            over = {**overrides, **runs.parse_overrides(args.set, get(algo).config)}
            res["spread"].append(spread(algo, args.spread, args.key, over, args.spread_episodes))
            print(f"{algo} spread: {res['spread'][-1]['eval_return_mean_per_seed']}", flush=True)
    with open(os.path.join(args.out, "ddpg_cartpole.json"), "w") as f:
        json.dump(res, f, indent=2)
    with open(os.path.join(args.out, "ddpg_cartpole.md"), "w") as f:
        f.write(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
