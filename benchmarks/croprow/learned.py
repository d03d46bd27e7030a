"""The crop row learned: TD-MPC2 from the LiDAR (`croprow`) and from ground truth (`croprow-gt`), PPO from the
LiDAR as the model-free row, beside the PID references, on held-out fields (the source: `seeds/004_*`,
sec. 4.3-4.6, Table 1).

    python benchmarks/croprow/learned.py --smoke --out /tmp/crl      # CPU: planar base, 20 m rows, minutes
    python benchmarks/croprow/learned.py --out DIR --time-limit-s 120 \\
        --eval-settings noise:lidar_noise_std=0.02,lidar_dropout=0.05 --finetune-setting noise   # GPU

Each run trains one seed in chunks of log intervals (the algorithm's `Loop`, as `jaxrl-ag train` runs it)
until `--time-limit-s` (training wall-clock, compile and evaluation apart) and evaluates the greedy policy
after every chunk on `--curve-episodes` held-out fields: the curve of completion rate against training
wall-clock and env steps. The final table evaluates `--eval-episodes` held-out fields with the env's own step
limit (or `--eval-max-steps`): completion rate, mean distance reached along the row (Table 1's "Dist."),
mean distance travelled, collisions by cause (lateral / tilt / stall / contact), episodes cut by the step
limit, mean |lateral error| over the episode's steps and mean speed (distance travelled / time).

Held-out fields: every evaluation resets its fields from `jax.random.key(--eval-seed)` (default 10**6), the
same draw as `jaxrl-ag eval STEM --seed EVAL_SEED` and `jaxrl-ag baseline ENV pid --seed EVAL_SEED`.
Training draws every key from `jax.random.key(--seed)` (seeds 0, 1, ... in practice) by splits, and never
from the root key 10**6, so those fields are not the training ones (a field is a pure function of its key).

Zero-shot transfer: `--eval-settings NAME:param=value,...` (repeatable) evaluates every trained policy and
the PID on the env with those overrides (any `CropRowParams` field by name, dotted names too: the settings
are `registry.make(ENV, **overrides)`), then `--finetune-setting NAME` trains each TD-MPC2 policy on that
setting for `--finetune-steps` more env steps (50,000: the source's few-shot budget, sec. 4.6) and
evaluates it again there and on the default fields.

Writes `croprow_learned_<tag>.json`, `.md` and `_curve.png` to `--out`, and each headline policy with
`save_policy` as `policies/croprow_<algo>_<env>_<tag>[_ft-NAME]`; the table's row is reproduced by
`jaxrl-ag eval STEM --episodes N --seed EVAL_SEED [--max-steps M]` (the command is in each row).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

DEFAULT_EVAL_SEED = 10**6
INFO = ("completion", "row_distance", "distance", "collision_cause")
SMOKE_ROW_M = 20.0  # m, --smoke's rows
DT = 0.1  # s, the crop row's control period (envs/croprow/env.py)
# The source's Table 1 (sec. 4.4, 57.5 m rows) and its transfer figures (sec. 4.6).
THESIS_ROWS = (("TD-MPC2 (thesis, ground truth)", "100%", "57.5"), ("TD-MPC2 (thesis, LiDAR)", "33.3%", "46.9"),
               ("CropfollowRL (camera, model-free)", "0%", "32.7"), ("CROW (LiDAR + iLQR)", "100%", "57.5"))
THESIS_TRANSFER = "zero-shot: rotated rows (+-15 deg) 7 m average, corn 6 m; 50k steps of fine-tuning recover them"


# --- settings ----------------------------------------------------------------------------------------

def parse_value(text: str) -> Any:
    if text in ("true", "false"):
        return text == "true"
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_setting(text: str) -> tuple[str, dict[str, Any]]:
    """"NAME:param=value,param=value" -> (NAME, {param: value}); ValueError if malformed."""
    name, sep, body = text.partition(":")
    if not sep or not name:
        raise ValueError(f"--eval-settings expects NAME:param=value,..., got {text!r}")
    over = {}
    for pair in filter(None, body.split(",")):
        k, eq, v = pair.partition("=")
        if not eq:
            raise ValueError(f"--eval-settings {name}: expected param=value, got {pair!r}")
        over[k] = parse_value(v)
    return name, over


# --- evaluation --------------------------------------------------------------------------------------

def field_rollout(env, env_params, act, policy_params, key: jax.Array, episodes: int, max_steps: int) -> dict:
    """`episodes` episodes of the greedy `act` from `key`, drawn exactly as `evaluate.evaluate` draws them
    (so `jaxrl-ag eval --seed` reproduces it); per episode (episodes,): return, length, finished, the
    `INFO` entries of its last step (the step limit's step for an unfinished one), and the sums of
    |lateral error| (m) over its steps."""
    k_reset, k_run = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, episodes), env_params)
    z = jnp.zeros((episodes,), jnp.float32)
    last = {k: z for k in INFO}
    carry = (0, obs, state, z, jnp.zeros((episodes,), jnp.int32), jnp.zeros((episodes,), bool), last, z)

    def cond(c):
        return (c[0] < max_steps) & ~jnp.all(c[5])

    def body(c):
        t, obs, state, ret, length, done, last, lat = c
        k_act, k_step = jax.random.split(jax.random.fold_in(k_run, t))
        a = jax.vmap(act, in_axes=(None, 0, 0))(policy_params, obs, jax.random.split(k_act, episodes))
        ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, episodes), state, a, env_params)
        live = ~done
        last = {k: jnp.where(live, ts.info[k].astype(jnp.float32), v) for k, v in last.items()}
        lat = lat + jnp.where(live, jnp.abs(ts.info["lateral_error"]), 0.0)
        return (t + 1, ts.obs, ts.state, ret + jnp.where(live, ts.reward, 0.0), length + live.astype(jnp.int32),
                done | ts.done, last, lat)

    _, _, _, ret, length, done, last, lat = jax.lax.while_loop(cond, body, carry)
    return {"returns": ret, "lengths": length, "finished": done, "abs_lateral_sum": lat, **last}


def summarise(out: dict, wall_s: float) -> dict:
    from jaxrl_ag.envs.croprow.env import CAUSES

    o = {k: np.asarray(v) for k, v in out.items()}
    cause, done = o["collision_cause"].astype(int), o["completion"] > 0.5
    steps = np.maximum(o["lengths"], 1)
    return {"episodes": int(len(cause)), "completion_rate": float(done.mean()),
            "mean_row_distance_m": float(o["row_distance"].mean()), "mean_distance_m": float(o["distance"].mean()),
            "causes": {c: int((cause == i).sum()) for i, c in enumerate(CAUSES) if c != "none"},
            "time_limited": int(((cause == 0) & ~done).sum()),
            "mean_abs_lateral_m": float((o["abs_lateral_sum"] / steps).mean()),
            "mean_speed_mps": float((o["distance"] / (steps * DT)).mean()),
            "eval_return_mean": float(o["returns"].mean()), "mean_length_steps": float(o["lengths"].mean()),
            "wall_s": round(wall_s, 1)}


_COMPILED: dict[tuple, Any] = {}  # one program per (env statics, act, episodes, step limit): params are arguments


class Evaluator:
    """Held-out evaluations of an env with overrides; envs that differ only in `params` share one program."""

    def __init__(self, env_name: str, overrides: dict, episodes: int, max_steps: int | None, seed: int):
        from jaxrl_ag.core.registry import make

        self.env, self.params = make(env_name, **overrides)
        self.max_steps = int(self.params.max_steps) if max_steps is None else int(max_steps)
        self.episodes, self.key = episodes, jax.random.key(seed)

    def __call__(self, act, policy_params) -> dict:
        env, n, limit = self.env, self.episodes, self.max_steps
        cache_key = (repr(env.unwrapped), type(env).__name__, id(act), n, limit)
        fn = _COMPILED.get(cache_key)
        if fn is None:
            fn = jax.jit(lambda pp, p, k: field_rollout(env, p, act, pp, k, n, limit))
            _COMPILED[cache_key] = fn
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(policy_params, self.params, self.key))
        return summarise(out, time.perf_counter() - t0)


_REF_ACTS: dict[tuple, Any] = {}


def reference_act(ref) -> Any:
    """A reference's `act` with its (static, hashable) gains bound, one function object per gains, so the
    evaluations of one env's settings share a program; its policy params are None."""
    k = (ref.act, ref.act_params)
    if k not in _REF_ACTS:
        _REF_ACTS[k] = lambda _, obs, key: ref.act(ref.act_params, obs, key)
    return _REF_ACTS[k]


# --- configs and training ----------------------------------------------------------------------------

def make_config(algo: str, env: str, args, env_params: dict, **extra) -> Any:
    from jaxrl_ag.algos import get

    cls = get(algo).config
    sets = dict(parse_setting("set:" + ",".join(args.set))[1]) if args.set else {}
    if algo == "tdmpc2":
        preset = dict(cls.PRESETS[args.preset or ("croprow-cpu" if args.smoke else env)])
        if args.smoke:
            preset.update(total_steps=2_400, seed_steps=800, pretrain_updates=100, num_logs=6)
        env_params = {**preset.pop("env_params", {}), **env_params}
        return cls(env=env, env_params=env_params, **{**preset, **sets, **extra})
    # PPO from the LiDAR: its defaults (64 envs x 32 steps), the GPU's size with --ppo-envs
    sizes = {"num_envs": 16, "num_steps": 32, "total_steps": 16 * 32 * 12, "num_logs": 6} if args.smoke else \
        {"num_envs": args.ppo_envs, "num_steps": 32, "total_steps": args.ppo_steps, "num_logs": 40}
    env_params = {**({"planar": True} if args.smoke else {}), **env_params}
    return cls(env=env, env_params=env_params, **{**sizes, **extra})


def train_with_curve(algo: str, cfg, seed: int, time_limit_s: float, chunks: int, curve_eval,
                     state=None, log=print) -> dict:
    """One seed in chunks of log intervals; `curve_eval(params) -> row` after each chunk. `state`: start
    from these weights (fine-tuning; the fresh run's replay and env states)."""
    from jaxrl_ag.algos import get

    spec = get(algo)
    loop, _ = spec.make_loop(cfg)
    act = spec.make_act(cfg)
    t0 = time.perf_counter()
    fresh = jax.jit(loop.init)(jax.random.key(seed))
    if state is not None:
        keep = {f.name: getattr(state, f.name) for f in dataclasses.fields(fresh)
                if f.name in ("params", "target_qs", "opt_state", "pi_opt_state", "scale")}
        fresh = fresh.replace(**keep)
    state = fresh
    # The largest divisor of num_logs within num_logs / chunks: every chunk one compiled program.
    chunk = max(d for d in range(1, max(1, cfg.num_logs // chunks) + 1) if cfg.num_logs % d == 0)
    run = jax.jit(loop.run, static_argnums=(2,))
    compiled = run.lower(state, 0, chunk).compile()
    compile_s = time.perf_counter() - t0
    curve, done, train_s, parts = [], 0, 0.0, []
    steps_per_log = cfg.env_steps // cfg.num_logs  # env steps per log interval (either config family)
    while done < cfg.num_logs:
        n = min(chunk, cfg.num_logs - done)
        t1 = time.perf_counter()
        state, m = compiled(state, done) if n == chunk else run(state, done, n)
        jax.block_until_ready(state)
        train_s += time.perf_counter() - t1
        done += n
        parts.append(jax.tree.map(np.asarray, m))
        row = curve_eval(act, state.params)
        curve.append({"env_steps": done * steps_per_log, "train_s": round(train_s, 1), **row})
        log(f"  {algo} {cfg.env}: {done}/{cfg.num_logs} logs, {done * steps_per_log} env steps, {train_s:.0f} s: "
            f"completion {row['completion_rate']:.2f}, distance {row['mean_row_distance_m']:.1f} m")
        if time_limit_s and done < cfg.num_logs and train_s * (done + chunk) / done > time_limit_s:
            log(f"  stopping at {done}/{cfg.num_logs} logs: the next chunk would pass the time limit")
            break
    metrics = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    ep = metrics["episode_return_sum"] / np.maximum(metrics["episodes"], 1)
    return {"state": state, "act": act, "curve": curve, "compile_s": round(compile_s, 1),
            "train_s": round(train_s, 1), "env_steps": done * steps_per_log, "logs_done": done,
            "train_episode_return": [round(float(x), 2) for x in ep]}


def finetune_config(algo: str, cfg, overrides: dict, steps: int) -> Any:
    """`cfg` on the env with `overrides`, for `steps` env steps from trained weights: seeding cut to the
    least the schedule allows (horizon vector steps, no pretraining burst)."""
    env_params = {**dict(cfg.env_params), **overrides}
    if algo == "tdmpc2":
        n = cfg.num_envs
        logs = max(1, min(10, steps // (n * 2 * cfg.horizon)))
        return dataclasses.replace(cfg, env_params=env_params, total_steps=steps, seed_steps=n * cfg.horizon,
                                   pretrain_updates=0, num_logs=logs)
    logs = max(1, min(10, steps // (cfg.num_envs * cfg.num_steps)))
    return dataclasses.replace(cfg, env_params=env_params, total_steps=steps, num_logs=logs)


def eval_command(stem: str, r: dict, seed: int, max_steps: int | None) -> str:
    return (f"jaxrl-ag eval {stem} --episodes {r['episodes']} --seed {seed}"
            + (f" --max-steps {max_steps}" if max_steps else ""))


# --- output ------------------------------------------------------------------------------------------

def row_md(label: str, r: dict) -> str:
    c = r["causes"]
    return (f"| {label} | {r['episodes']} | {r['completion_rate']:.2f} | {r['mean_row_distance_m']:.1f} | "
            f"{r['mean_distance_m']:.1f} | {c['lateral']} / {c['tilt']} / {c['stall']} / {c['contact']} | "
            f"{r['time_limited']} | {r['mean_abs_lateral_m']:.3f} | {r['mean_speed_mps']:.2f} |")


TABLE_HEAD = ["| policy | fields | completion | mean distance m (reached along the row) | mean travelled m | "
              "ended by lateral / tilt / stall / contact | step limit | mean abs lateral error m | speed m/s |",
              "|---|---|---|---|---|---|---|---|---|"]


def plot_curves(path: str, runs: list[dict]) -> None:
    """The curves as a PNG, where matplotlib is installed (the GPU image may lack it: the JSON has them)."""
    try:
        import matplotlib
    except ImportError:
        print(f"matplotlib missing: no {path} (the curves are in the JSON)")
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for r in runs:
        xs_t = [p["train_s"] for p in r["curve"]]
        xs_n = [p["env_steps"] for p in r["curve"]]
        ys = [p["completion_rate"] for p in r["curve"]]
        label = f"{r['label']} {r['env']}"
        axes[0].plot(xs_t, ys, marker="o", label=label)
        axes[1].plot(xs_n, ys, marker="o", label=label)
    for ax, xl in zip(axes, ("training wall-clock s (compile and evaluation apart)", "env steps"), strict=True):
        ax.set_xlabel(xl)
        ax.set_ylabel("completion rate, held-out fields")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)



def write_report(stem_out: str, res: dict) -> None:
    """The markdown table, the curve PNG and the JSON from the results `res` (also: `--report JSON`)."""
    settings = res["settings"]
    plot_curves(stem_out + "_curve.png", res["runs"])
    lines = [f"# Crop row, learned controllers on held-out fields ({res['device']}, jax {res['jax']})", "",
             f"`{res['command']}`", "",
             f"Fields from `jax.random.key({res['eval_seed']})` (never drawn in training); "
             f"{res['eval_episodes']} per row; step limit "
             f"{res['eval_max_steps'] or 'the env max_steps'}.", ""]
    for sname in ["default"] + list(settings):
        over = settings.get(sname, {})
        lines += [f"## Fields: {sname}" + (f" ({', '.join(f'{k}={v}' for k, v in over.items())})" if over else ""),
                  ""] + TABLE_HEAD
        for p in res["pid"]:
            if p["setting"] == sname:
                lines.append(row_md(f"PID reference, `{p['env']}`", p))
        for r in res["runs"]:
            lines.append(row_md(f"{r['label']} `{r['env']}` ({r['env_steps']} steps, {r['train_s']:.0f} s)",
                                r["evals"][sname]))
            ft = r.get("finetune")
            if ft and sname in ft["evals"]:
                lines.append(row_md(f"{r['label']} `{r['env']}` + {ft['env_steps']} steps on {ft['setting']}",
                                    ft["evals"][sname]))
        lines.append("")
    lines += ["## Training", "", "| run | envs | updates per env step | env steps | train s | compile s | "
              "completion along the run (env steps: rate) |", "|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        pts = ", ".join(f"{p['env_steps']}: {p['completion_rate']:.2f}" for p in r["curve"])
        lines.append(f"| {r['label']} `{r['env']}` | {r['config']['num_envs']} | {r['updates_per_env_step'] or '-'} | "
                     f"{r['env_steps']} | {r['train_s']:.0f} | {r['compile_s']:.0f} | {pts} |")
    cmds = [r["eval_command"] for r in res["runs"]] + [r["finetune"]["eval_command"] for r in res["runs"]
                                                        if "finetune" in r]
    lines += ["", "Reproduce a row's return and completion (`jaxrl-ag eval` counts 0 m for an episode cut by the "
              "step limit): " + "; ".join(f"`{c}`" for c in cmds), "",
              "## The source's figures (sec. 4.4 Table 1, 57.5 m rows; sec. 4.6)", "",
              "| policy | completion | mean distance m |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in THESIS_ROWS] + ["", f"Transfer: {THESIS_TRANSFER}.", ""]
    with open(stem_out + ".md", "w") as fh:
        fh.write("\n".join(lines))
    with open(stem_out + ".json", "w") as fh:
        json.dump(res, fh, indent=1, default=str)
    print("\n".join(lines))


def merge_reports(args) -> int:
    """`--report`: one report from several results files of this script (e.g. runs made apart)."""
    parts = [json.load(open(p)) for p in args.report]
    res = {**parts[0], "runs": [], "pid": [], "command": " && ".join(p["command"] for p in parts)}
    seen = set()
    for p in parts:
        res["runs"] += [{"label": r["algo"], **r} for r in p["runs"]]
        for row in p["pid"]:
            if (row["env"], row["setting"]) not in seen:
                seen.add((row["env"], row["setting"]))
                res["pid"].append(row)
        res["settings"] = {**p["settings"], **res["settings"]}
    res.setdefault("eval_episodes", min(args.eval_episodes, 8) if args.smoke else args.eval_episodes)
    res.setdefault("eval_max_steps", args.eval_max_steps)
    os.makedirs(args.out, exist_ok=True)
    tag = args.tag or os.path.splitext(os.path.basename(args.report[0]))[0].removeprefix("croprow_learned_")
    write_report(os.path.join(args.out, f"croprow_learned_{tag}"), res)
    return 0


def main(argv=None) -> int:
    from jaxrl_ag.algos.baselines import make_reference
    from jaxrl_ag.algos.common.config import to_dict
    from jaxrl_ag.algos.common.policy_file import save_policy
    from jaxrl_ag.core.registry import spec

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", default="tdmpc2:croprow-gt,tdmpc2:croprow,ppo:croprow",
                    help="ALGO:ENV[:k=v;k=v] (config overrides of that run), comma separated")
    ap.add_argument("--preset", default=None, help="TD-MPC2 preset (default: the env's; croprow-cpu with --smoke)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="TD-MPC2 config overrides")
    ap.add_argument("--env-set", action="append", default=[], metavar="NAME=VALUE",
                    help="training env overrides (every run)")
    ap.add_argument("--ppo-envs", type=int, default=1024)
    ap.add_argument("--ppo-steps", type=int, default=20_971_520)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-limit-s", type=float, default=0.0, help="training wall-clock per run; 0: none")
    ap.add_argument("--chunks", type=int, default=8, help="evaluations along each run")
    ap.add_argument("--eval-seed", type=int, default=DEFAULT_EVAL_SEED)
    ap.add_argument("--eval-episodes", type=int, default=100)
    ap.add_argument("--eval-max-steps", type=int, default=None, help="default: the env's max_steps")
    ap.add_argument("--curve-episodes", type=int, default=32)
    ap.add_argument("--curve-max-steps", type=int, default=None, help="default: 2x a row at v_max")
    ap.add_argument("--eval-settings", action="append", default=[], metavar="NAME:param=value,...")
    ap.add_argument("--finetune-setting", default=None, metavar="NAME")
    ap.add_argument("--finetune-steps", type=int, default=50_000)
    ap.add_argument("--finetune-envs", default="croprow",
                    help="the TD-MPC2 runs fine-tuned: ENV (every run on it) or LABEL:ENV (tdmpc2:croprow, "
                    "tdmpc2-encoder=mlp:croprow), comma separated")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, planar base, short episodes: CPU minutes")
    ap.add_argument("--tag", default=None)
    ap.add_argument("--report", nargs="+", default=None, metavar="JSON",
                    help="no training: merge these results files (runs, and PID rows by env and setting) and "
                    "write the report to --out")
    args = ap.parse_args(argv)
    if args.report:
        return merge_reports(args)

    runs = []  # (algo, env, config overrides, label)
    for item in filter(None, args.runs.split(",")):
        algo, _, rest = item.partition(":")
        env, _, over = rest.partition(":")
        if algo not in ("tdmpc2", "ppo") or not env:
            ap.error(f"--runs expects ALGO:ENV[:k=v;k=v] with ALGO tdmpc2 or ppo, got {item!r}")
        spec(env)  # ValueError for an unknown env, before any work
        extra = parse_setting("run:" + over.replace(";", ","))[1]
        runs.append((algo, env, extra, algo + "".join(f"-{k}={v}" for k, v in extra.items())))
    settings = dict(parse_setting(s) for s in args.eval_settings)
    if args.finetune_setting is not None and args.finetune_setting not in settings:
        ap.error(f"--finetune-setting {args.finetune_setting!r} is not one of --eval-settings {sorted(settings)}")
    train_env = dict(parse_setting("env:" + ",".join(args.env_set))[1]) if args.env_set else {}
    if args.smoke:  # 20 m rows (a completion within the smoke's few hundred steps), planar base
        train_env = {"row_length": SMOKE_ROW_M, **train_env}
        args.eval_episodes = args.curve_episodes = min(args.eval_episodes, 8)  # one program for both
        args.finetune_steps = min(args.finetune_steps, 800)
        args.chunks = min(args.chunks, 3)
    dev = jax.devices()[0]
    device = getattr(dev, "device_kind", dev.platform)
    tag = args.tag or ("cpu-2core" if dev.platform == "cpu" else device.replace(" ", "_"))
    tag += "_smoke" if args.smoke else ""
    os.makedirs(os.path.join(args.out, "policies"), exist_ok=True)
    res = {"device": device, "jax": jax.__version__, "command": " ".join(sys.argv), "eval_seed": args.eval_seed,
           "settings": settings, "runs": [], "pid": []}
    stem_out = os.path.join(args.out, f"croprow_learned_{tag}")

    def evaluator(env, cfg_env_params, overrides, episodes, max_steps):
        return Evaluator(env, {**cfg_env_params, **overrides}, episodes, max_steps, args.eval_seed)

    # The PID references on the same fields (default and each setting), per env.
    for env in sorted({r[1] for r in runs}):
        base = {**({"planar": True} if args.smoke else {}), **train_env}
        for sname, over in [("default", {})] + list(settings.items()):
            ev = evaluator(env, base, over, args.eval_episodes, args.eval_max_steps)
            ref = make_reference(env, "pid", ev.env, ev.params)
            row = {"env": env, "setting": sname, **ev(reference_act(ref), None)}
            res["pid"].append(row)
            print("pid", row, flush=True)

    for algo, env, extra, label in runs:
        cfg = make_config(algo, env, args, train_env, **extra)
        curve_max = args.curve_max_steps
        if curve_max is None:
            e = evaluator(env, dict(cfg.env_params), {}, 1, args.eval_max_steps)
            curve_max = e.max_steps if args.smoke else int(2 * e.env.unwrapped.row_length / (e.params.v_max * DT))
        curve_ev = evaluator(env, dict(cfg.env_params), {}, args.curve_episodes, curve_max)
        print(f"== {algo} on {env}: {cfg.num_envs} envs, up to {cfg.env_steps} env steps", flush=True)
        t = train_with_curve(algo, cfg, args.seed, args.time_limit_s, args.chunks,
                             lambda a, p, ev=curve_ev: ev(a, p))
        act, params = t["act"], t["state"].params
        run = {"algo": algo, "label": label, "env": env, "config": to_dict(cfg),
               "curve": t["curve"], "compile_s": t["compile_s"], "train_s": t["train_s"],
               "env_steps": t["env_steps"], "train_episode_return": t["train_episode_return"],
               "updates_per_env_step": getattr(cfg, "utd_ratio", None), "evals": {}}
        for sname, over in [("default", {})] + list(settings.items()):
            ev = evaluator(env, dict(cfg.env_params), over, args.eval_episodes, args.eval_max_steps)
            run["evals"][sname] = ev(act, params)
            print(f"  {sname}: {run['evals'][sname]}", flush=True)
        stem = os.path.join(args.out, "policies", f"croprow_{label}_{env}_{tag}".replace("=", ""))
        save_policy(stem, algo, cfg, params, {"command": res["command"], "eval_seed": args.eval_seed,
                                              "row": run["evals"]["default"], "curve": t["curve"]})
        run["policy"] = stem
        run["eval_command"] = eval_command(stem, run["evals"]["default"], args.eval_seed, args.eval_max_steps)
        if args.finetune_setting is not None and algo == "tdmpc2" and \
                {env, f"{label}:{env}"} & set(args.finetune_envs.split(",")):
            over = settings[args.finetune_setting]
            fcfg = finetune_config(algo, cfg, over, args.finetune_steps)
            ft_ev = evaluator(env, dict(cfg.env_params), over, args.curve_episodes, curve_max)
            print(f"== fine-tuning on {args.finetune_setting}: {fcfg.env_steps} env steps", flush=True)
            f = train_with_curve(algo, fcfg, args.seed + 1, 0.0, min(args.chunks, fcfg.num_logs),
                                 lambda a, p, ev=ft_ev: ev(a, p), state=t["state"])
            fparams = f["state"].params
            ft = {"setting": args.finetune_setting, "env_steps": f["env_steps"], "train_s": f["train_s"],
                  "curve": f["curve"], "evals": {}}
            for sname, o in (("default", {}), (args.finetune_setting, over)):
                ev = evaluator(env, dict(cfg.env_params), o, args.eval_episodes, args.eval_max_steps)
                ft["evals"][sname] = ev(act, fparams)  # the trained run's act: the same program
                print(f"  fine-tuned, {sname}: {ft['evals'][sname]}", flush=True)
            fstem = f"{stem}_ft-{args.finetune_setting}"
            save_policy(fstem, algo, fcfg, fparams, {"command": res["command"], "eval_seed": args.eval_seed,
                                                     "row": ft["evals"][args.finetune_setting]})
            ft["policy"] = fstem
            ft["eval_command"] = eval_command(fstem, ft["evals"][args.finetune_setting], args.eval_seed,
                                              args.eval_max_steps)
            run["finetune"] = ft
        res["runs"].append(run)
        with open(stem_out + ".json", "w") as fh:
            json.dump(res, fh, indent=1, default=str)

    res.update(eval_episodes=args.eval_episodes, eval_max_steps=args.eval_max_steps)
    write_report(stem_out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
