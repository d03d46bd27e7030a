"""TD-MPC2 against the official results: seeds x env steps on the DeepMind Control reference tasks.

For each env it trains `--seeds` seeds in one `jit(vmap(...))` for `--steps` env steps, cut into `--evals`
equal chunks (one compiled program, run chunk after chunk); before the first chunk and after each one every
seed is evaluated with the official protocol (`tdmpc2.make_evaluate`: `--eval-episodes` episodes, each
decision warm-started from the previous plan, no exploration noise). Written to `--out`, after every
evaluation point (a run cut short keeps what it measured):

- `tdmpc2_dmc_<device>.json`: per env the config, compile and training wall-clock (evaluation excluded and
  timed apart), the curve (env steps, wall-clock, per-seed evaluation returns), the final per-seed returns,
  and the official mean at the same step with our ratio to it; `tdmpc2_dmc_<device>.md`, the table;
- `tdmpc2_dmc_<env>_<device>.png` (where matplotlib is installed): return vs env steps beside the official
  curves (`benchmarks/results/tdmpc2_official/<env>.csv`, copied from nicklashansen/tdmpc2) and return vs
  wall-clock (the official CSVs carry no times; the official code needs about 9 minutes per seed per 100k
  steps on an RTX 3090).

A job with a wall-clock budget: `--time-limit-s T` stops after the last chunk that fits in T seconds
(judged from the chunks so far) and saves the train state of every seed to `--out/state_<env>.npz`;
the same command with `--resume` continues from it (same config, seeds and keys: the result is the one an
uncut run gives, the compiled program being the same). Envs already finished in the JSON are skipped.

    python benchmarks/walker/tdmpc2_dmc.py --out benchmarks/results/tdmpc2_dmc            # GPU: 3 tasks, 3 seeds, 100k
    python benchmarks/walker/tdmpc2_dmc.py --envs pendulum-swingup --preset tiny --steps 400 --seeds 2 --evals 2 \\
        --eval-episodes 2 --out /tmp/dmc                                             # a CPU check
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

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from jaxrl_ag.algos import tdmpc2  # noqa: E402
from jaxrl_ag.algos.common.config import to_dict  # noqa: E402
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS  # noqa: E402
from jaxrl_ag.runs import parse_overrides  # noqa: E402

OFFICIAL_DIR = os.path.join(RESULTS, "tdmpc2_official")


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


def _is_key(x) -> bool:
    return jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def save_state(path: str, state, chunks_done: int) -> None:
    """The train state's leaves (keys as their raw data) in one .npz, written then renamed."""
    leaves = [np.asarray(jax.random.key_data(x) if _is_key(x) else x) for x in jax.tree.leaves(state)]
    tmp = path + ".tmp.npz"
    np.savez(tmp, chunks_done=chunks_done, **{f"leaf_{i}": x for i, x in enumerate(leaves)})
    os.replace(tmp, path)


def load_state(path: str, like):
    data = np.load(path)
    leaves, tree = jax.tree.flatten(like)
    out = []
    for i, ref in enumerate(leaves):
        x = data[f"leaf_{i}"]
        if x.shape != (jax.random.key_data(ref) if _is_key(ref) else ref).shape:
            raise ValueError(f"{path}: leaf {i} has shape {x.shape}, the run expects another config")
        out.append(jax.random.wrap_key_data(x, impl=jax.random.key_impl(ref)) if _is_key(ref) else jnp.asarray(x))
    return jax.tree.unflatten(tree, out), int(data["chunks_done"])


def run_env(env: str, args, overrides: dict, previous: dict | None, write) -> dict:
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
    out = {"env": env, "config": to_dict(cfg), "seeds": args.seeds, "env_steps": cfg.env_steps,
           "compile_s": [round(compile_s, 2)], "train_s": 0.0, "eval_s": 0.0, "curve": [],
           "train_episode_return_per_chunk": [], "done": False}
    ckpt = os.path.join(args.out, f"state_{env}.npz")
    start = 0
    if args.resume and os.path.exists(ckpt) and previous is not None:
        state, start = load_state(ckpt, state)
        out.update({k: previous[k] for k in ("train_s", "eval_s", "curve", "train_episode_return_per_chunk")})
        out["compile_s"] = previous["compile_s"] + out["compile_s"]
        print(f"{env}: resuming after chunk {start}/{cfg.num_logs}", flush=True)

    def evaluate_now(c: int) -> None:
        te = time.perf_counter()
        r = np.asarray(jax.block_until_ready(ev(state.params, eval_keys, jnp.int32(c)).returns))
        out["eval_s"] = round(out["eval_s"] + time.perf_counter() - te, 2)
        steps = c * k_iters * cfg.num_envs
        out["curve"].append({"env_steps": steps, "train_wall_s": round(out["compile_s"][0] + out["train_s"], 2),
                             "eval_return_per_seed": [round(float(x), 2) for x in r.mean(1)]})
        print(f"{env}: {steps:>8d} steps, {out['train_s']:7.1f} s training, return {r.mean():8.1f} "
              f"(seeds {np.round(r.mean(1), 1).tolist()})", flush=True)

    if start == 0:
        evaluate_now(0)
    chunk_s = None
    for c in range(start, cfg.num_logs):
        elapsed = time.perf_counter() - args.t_start
        if args.time_limit_s and chunk_s is not None and elapsed + chunk_s > args.time_limit_s:
            save_state(ckpt, state, c)
            print(f"{env}: time limit: stopped after chunk {c}/{cfg.num_logs}; state in {ckpt} (--resume)",
                  flush=True)
            return out
        tc = time.perf_counter()
        state, m = run(state, jnp.int32(c * k_iters))
        jax.block_until_ready(state.params)
        chunk_s = time.perf_counter() - tc
        out["train_s"] = round(out["train_s"] + chunk_s, 2)
        ep = np.asarray(m["episode_return_sum"]).sum(1) / np.maximum(np.asarray(m["episodes"]).sum(1), 1)
        out["train_episode_return_per_chunk"].append([round(float(x), 2) for x in ep])
        evaluate_now(c + 1)
        chunk_s += out["eval_s"] / len(out["curve"])
        write(out)
    final = out["curve"][-1]["eval_return_per_seed"]
    out.update(done=True, final_return_per_seed=final, final_return_mean=float(np.mean(final)))
    official = official_curve(env)
    at = [v[cfg.env_steps] for v in official.values() if cfg.env_steps in v] if official else []
    if at:
        out["official_mean_at_same_steps"] = float(np.mean(at))
        out["ratio_to_official"] = out["final_return_mean"] / out["official_mean_at_same_steps"]
    if os.path.exists(ckpt):
        os.remove(ckpt)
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


def markdown(results: list[dict], meta: dict) -> str:
    lines = [f"# TD-MPC2 on the Control Suite tasks, {meta['device']} (jax {meta['jax']}, {meta['date']})", "",
             "| env | seeds | env steps | return (mean of seeds) | per seed | official at the same steps | ratio "
             "| compile s | training s | evaluation s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        last = r["curve"][-1]
        per_seed = ", ".join(f"{x:.1f}" for x in last["eval_return_per_seed"])
        official = f"{r['official_mean_at_same_steps']:.1f}" if "official_mean_at_same_steps" in r else "-"
        ratio = f"{r['ratio_to_official']:.3f}" if "ratio_to_official" in r else "-"
        steps = f"{last['env_steps']}" + ("" if r["done"] else f" of {r['env_steps']} (stopped)")
        lines.append(f"| {r['env']} | {r['seeds']} | {steps} | {np.mean(last['eval_return_per_seed']):.1f} | "
                     f"{per_seed} | {official} | {ratio} | {sum(r['compile_s']):.1f} | {r['train_s']:.1f} | "
                     f"{r['eval_s']:.1f} |")
    return "\n".join(lines) + "\n"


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
    ap.add_argument("--time-limit-s", type=float, default=0.0, help="stop (with a checkpoint) before this")
    ap.add_argument("--resume", action="store_true", help="continue the envs of --out from their checkpoints")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    args.t_start = time.perf_counter()
    overrides = parse_overrides(args.set, tdmpc2.Config)
    os.makedirs(args.out, exist_ok=True)
    device = jax.devices()[0].device_kind
    tag = device.replace(" ", "_")
    json_path, md_path = (os.path.join(args.out, f"tdmpc2_dmc_{tag}.{ext}") for ext in ("json", "md"))
    meta = {"device": device, "backend": jax.default_backend(), "jax": jax.__version__,
            "python": platform.python_version(), "date": time.strftime("%Y-%m-%d"), "argv": sys.argv[1:]}
    saved = {}
    if args.resume and os.path.exists(json_path):
        saved = {r["env"]: r for r in json.load(open(json_path))["results"]}
    results = dict(saved)

    def write(current: dict) -> None:
        results[current["env"]] = current
        rows = list(results.values())
        with open(json_path, "w") as f:
            json.dump({"meta": meta, "results": rows}, f, indent=2)
        with open(md_path, "w") as f:
            f.write(markdown(rows, meta))

    for env in args.envs.split(","):
        if saved.get(env, {}).get("done"):
            print(f"{env}: finished in {json_path}; skipped", flush=True)
            continue
        res = run_env(env, args, overrides, saved.get(env), write)
        write(res)
        plot(res, os.path.join(args.out, f"tdmpc2_dmc_{env}_{tag}.png"), device)
        if not res["done"]:
            break
    for r in results.values():
        ratio = r.get("ratio_to_official")
        extra = f", official {r['official_mean_at_same_steps']:.1f}, ratio {ratio:.3f}" if ratio else ""
        last = r["curve"][-1]
        print(f"{r['env']}: {np.mean(last['eval_return_per_seed']):.1f} at {last['env_steps']} steps{extra}; "
              f"compile {sum(r['compile_s']):.1f} s, training {r['train_s']:.1f} s, eval {r['eval_s']:.1f} s")


if __name__ == "__main__":
    main()
