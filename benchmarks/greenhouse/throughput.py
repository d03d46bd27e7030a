"""Greenhouse seasons per second: one jitted scan of N greenhouses x a full season (recipe policy) vs the
float64 SciPy reference (tests/greenhouse_reference.py, solve_ivp per sub-step) on the CPU.

    python benchmarks/greenhouse/throughput.py --out benchmarks/results             # 1024 .. 131072 greenhouses
    python benchmarks/greenhouse/throughput.py --smoke --out /tmp/gh                  # tiny, < 60 s on a CPU
    python benchmarks/greenhouse/throughput.py --accuracy --sizes 1024 --out ...      # + full-season float32
                                                                                      #   vs float64 accuracy
Goal: 100,000 full seasons in < 10 s on one GPU. Writes greenhouse_throughput_<device>.csv/.json/.md.
The SciPy peer is timed over `--scipy-hours` hours and extrapolated to a season (it is linear in time).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")  # the repository root
sys.path.insert(0, ROOT)

from benchmarks import RESULTS  # noqa: E402


def season_fn(env, params, steps):
    from jaxrl_ag.algos.baselines import greenhouse_recipe

    def one(key):
        obs, s = env.reset(key, params)

        def body(c, _):
            obs, s = c
            ts = env.step(key, s, greenhouse_recipe(None, obs, key), params)
            return (ts.obs, ts.state), None

        (_, s), _ = jax.lax.scan(body, (obs, s), None, length=steps)
        return s.totals[0] / params.crop.dmc  # CUM-FW per greenhouse

    return jax.jit(jax.vmap(one))


def scipy_reference(env, params, hours, method="RK45", rtol=1e-6, hour0=0, y0=None, key=None):
    """(seconds, trajectory) of the SciPy reference over `hours` from the season start (or y0 at hour0)."""
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from greenhouse_reference import reference_run

    key = jax.random.key(0) if key is None else key
    _, s = env.reset(key, params)
    if y0 is None:
        y0 = np.asarray(s.y, np.float64)
    times = (hour0 * 3600.0 + env.dt * np.arange(hours * env.substeps + 1)).astype(np.float32)
    rows = np.asarray(env.weather_at(s.wkey, jnp.asarray(times), params).stack(), np.float64)
    t0 = time.perf_counter()
    traj = reference_run(y0, hour0, hours, rows, params, env.dt, method=method, rtol=rtol)
    return time.perf_counter() - t0, traj


def accuracy(env, params, steps):
    """Full-season float32 jitted step vs float64 DOP853 (rtol 1e-10): CUM-DW rel err, climate RMS rel err."""
    from jaxrl_ag.algos.baselines import greenhouse_recipe

    key = jax.random.key(0)

    @jax.jit
    def run():
        obs, s = env.reset(key, params)

        def body(c, _):
            obs, s = c
            ts = env.step(key, s, greenhouse_recipe(None, obs, key), params)
            return (ts.obs, ts.state), ts.state.y

        (_, s), ys = jax.lax.scan(body, (obs, s), None, length=steps)
        return s.totals, ys

    totals, ys = run()
    wall, ref = scipy_reference(env, params, steps, method="DOP853", rtol=1e-10, key=key)
    ys = np.asarray(ys, np.float64)
    out = {"hours": steps, "scipy_dop853_wall_s": round(wall, 1),
           "cum_dw_ours": float(totals[0]), "cum_dw_ref": float(ref[-1, 9]),
           "cum_dw_rel_err": abs(float(totals[0]) - float(ref[-1, 9])) / float(ref[-1, 9])}
    for i, name in [(0, "t_air"), (1, "co2"), (2, "vapour")]:
        rms = np.sqrt(np.mean((ys[:, i] - ref[:, i]) ** 2)) / np.sqrt(np.mean(ref[:, i] ** 2))
        out[f"{name}_rms_rel_err"] = float(rms)
    return out


def hlo_stats(env, params, n: int = 1024) -> dict:
    """Kernel-level ops in the optimised HLO of one jitted hour step of `n` greenhouses: the instructions of
    the entry and of every loop body (a fusion is about one kernel launch on a GPU, run once per loop trip),
    and the root op of each fusion."""
    import collections
    import re

    from jaxrl_ag.algos.baselines import greenhouse_recipe

    keys = jax.random.split(jax.random.key(0), n)
    obs, s = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    step = jax.jit(jax.vmap(lambda k, s, o: env.step(k, s, greenhouse_recipe(None, o, k), params).state))
    hlo = step.lower(keys, s, obs).compile().as_text()
    ops, roots = collections.Counter(), collections.Counter()
    for body in re.split(r"\n(?=\S)", hlo):  # one computation per chunk
        name = body.split(" ", 2)[1 if body.startswith("ENTRY") else 0].lstrip("%")
        if name.startswith("fused") or "fusion" in name.split(".")[0]:
            m = re.search(r"ROOT \S+ = \S+ ([a-z][\w-]*)\(", body)
            roots[m.group(1) if m else "?"] += 1
        else:  # the entry, loop bodies and conditions: their instructions are what runs (fusion ~ a kernel)
            ops.update(re.findall(r"= \S+ ([a-z][\w-]*)\(", body))
    for trivial in ("parameter", "constant", "get-tuple-element", "tuple", "bitcast"):
        ops.pop(trivial, None)
    return {"device": jax.devices()[0].device_kind, "n": n, "substeps": env.substeps, "unroll": env.unroll,
            "ops": dict(ops.most_common()), "fusion_roots": dict(roots.most_common(20))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096, 16384, 65536, 100_000, 131072])
    ap.add_argument("--steps", type=int, default=None, help="hours per season (default params.max_steps)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scipy-hours", type=int, default=48)
    ap.add_argument("--no-scipy", action="store_true")
    ap.add_argument("--accuracy", action="store_true", help="full-season float64 accuracy check (CPU, minutes)")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--hlo-stats", action="store_true",
                    help="also count the kernels XLA emits for one hour step of 1024 greenhouses (what to profile)")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--substeps", type=int, nargs="+", default=[12],
                    help="RK4 sub-steps per hour to measure (the env's constructor argument; default 12)")
    ap.add_argument("--unroll", choices=["auto", "0", "1"], default="auto",
                    help="unroll the sub-step and RK4-stage loops (auto: on GPU/TPU; fewer, larger kernels there)")
    args = ap.parse_args()
    unroll = jax.default_backend() != "cpu" if args.unroll == "auto" else args.unroll == "1"

    import jaxrl_ag

    env, params = jaxrl_ag.make("greenhouse", unroll=unroll, substeps=args.substeps[0])
    base = env.unwrapped
    steps = args.steps or int(params.max_steps)
    if args.smoke:
        args.sizes, steps, args.scipy_hours, args.repeats = [64, 256], 48, 6, 1
    device = jax.devices()[0].device_kind
    tag = args.tag or ("cpu-2core" if device == "cpu" and (os.cpu_count() or 0) <= 2 else device.replace(" ", "_"))
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, f"greenhouse_throughput_{tag}" + ("_smoke" if args.smoke else ""))
    rows = []
    for substeps in args.substeps:
        sub_env = jaxrl_ag.make("greenhouse", unroll=unroll, substeps=substeps)[0].unwrapped
        fn = season_fn(sub_env, params, steps)
        for n in args.sizes:
            keys = jax.random.split(jax.random.key(n), n)
            t0 = time.perf_counter()
            jax.block_until_ready(fn(keys))
            first = time.perf_counter() - t0
            best = np.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                fw = jax.block_until_ready(fn(keys))
                best = min(best, time.perf_counter() - t0)
            row = {"greenhouses": n, "substeps": substeps, "unroll": unroll, "hours": steps, "wall_s": round(best, 3),
                   "first_call_s": round(first, 1),
                   # full-season equivalents per second (= greenhouses / wall when steps is the whole season)
                   "seasons_per_s": n * steps / int(params.max_steps) / best,
                   "cum_fw_mean": float(np.mean(np.asarray(fw)))}
            rows.append(row)
            print(json.dumps(row), flush=True)
            with open(stem + ".json", "w") as f:  # after every row: a run cut short keeps what it measured
                json.dump({"device": device, "jax": jax.__version__, "rows": rows}, f, indent=1)
    if args.hlo_stats:
        stats = hlo_stats(base, params)
        print(json.dumps({"hlo_stats": stats}), flush=True)
        with open(stem + "_hlo.json", "w") as f:
            json.dump(stats, f, indent=1)
    peer = None
    if not args.no_scipy:
        try:
            wall, _ = scipy_reference(base, params, args.scipy_hours)
            peer = {"hours_timed": args.scipy_hours, "wall_s": round(wall, 2), "method": "RK45 rtol 1e-6",
                    "seasons_per_s": 1.0 / (wall * params.max_steps / args.scipy_hours)}
            print(json.dumps({"scipy": peer}), flush=True)
        except ImportError as e:
            print(f"no scipy here ({e}): skipping the SciPy peer")
    acc = accuracy(base, params, steps) if args.accuracy else None
    if acc:
        print(json.dumps({"accuracy": acc}), flush=True)

    with open(stem + ".csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(stem + ".json", "w") as f:
        json.dump({"device": device, "jax": jax.__version__, "rows": rows, "scipy": peer, "accuracy": acc}, f,
                  indent=1)
    lines = [f"# Greenhouse throughput ({device}, jax {jax.__version__}; {steps} h seasons, recipe policy, "
             "sub-steps as listed)", "",
             "| greenhouses | RK4 sub-steps / h | wall s (best of repeats) | seasons/s | first call s (compile) |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['greenhouses']} | {r['substeps']} | {r['wall_s']} | {r['seasons_per_s']:,.0f} | "
              f"{r['first_call_s']} |" for r in rows]
    if peer:
        lines += ["", f"SciPy float64 reference (solve_ivp {peer['method']} per sub-step, this machine's CPU): "
                  f"{peer['seasons_per_s']:.5f} seasons/s ({peer['wall_s']} s for {peer['hours_timed']} h)."]
    if acc:
        lines += ["", "Full-season accuracy (float32 jitted step vs float64 DOP853 rtol 1e-10): "
                  + ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in acc.items())]
    with open(stem + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
