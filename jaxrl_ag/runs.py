"""Training runs on disk: what `jaxrl-ag train`, `eval` and `baseline` do.

A run directory holds `config.json` (algorithm, config, seeds, versions), `metrics.csv` (one row per
log interval and seed), `curve.png` (training episode return vs env steps), `result.json` (the
summary that `--json` prints) and `checkpoint/` (the final train state of every seed, Orbax). With
`checkpoint_every=K` the state is also saved every K log intervals, and `resume=True` continues an
interrupted run from its last checkpoint with the same result as an uncut run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import platform
import shutil
import sys
import time
import warnings
from collections.abc import Sequence
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_ag import __version__
from jaxrl_ag.algos import get as get_algo
from jaxrl_ag.algos.common import checkpoint
from jaxrl_ag.algos.common.config import to_dict
from jaxrl_ag.algos.common.evaluate import evaluate
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS
from jaxrl_ag.core.registry import make
from jaxrl_ag.core.registry import spec as env_spec


def build_config(algo: str, env: str, overrides: dict[str, Any]) -> Any:
    """The algorithm's config with `overrides`; ValueError (before anything compiles) if a value is
    bad."""
    spec = get_algo(algo)
    fields = {f.name: f for f in dataclasses.fields(spec.config)}
    unknown = sorted(set(overrides) - set(fields))
    if unknown:
        raise ValueError(f"{algo} has no setting {unknown[0]!r}; valid: "
                         f"{', '.join(sorted(fields))}")
    return spec.config(env=env, **overrides)


def _prepare_dir(out: str, overwrite: bool) -> str:
    out = os.path.abspath(out)
    if os.path.exists(out) and os.listdir(out):
        if not overwrite:
            raise FileExistsError(f"run directory {out} exists and is not empty; pass "
                                  "--overwrite to replace it")
        shutil.rmtree(out)
    os.makedirs(out, exist_ok=True)
    return out


def _versions() -> dict[str, str]:
    return {"jaxrl_ag": __version__, "jax": jax.__version__, "python": platform.python_version(),
            "device": jax.devices()[0].device_kind, "backend": jax.default_backend()}


def _info_keys(env_name: str) -> tuple[str, ...]:
    return env_spec(env_name).info_keys


def _sim_figures(env_name: str, returns: np.ndarray, final_info: dict[str, Any],
                 env_params: Any = None) -> dict[str, float]:
    """The simulator's own figures (`EnvSpec.figures`, DESIGN.md "The command") over the evaluated
    episodes; "-return" in the env's own units (a `reward_scale` in its params undone)."""
    scale = float(getattr(env_params, "reward_scale", 1.0))
    out = {}
    for name, key in env_spec(env_name).figures.items():
        value = (-returns.mean() / scale if key == "-return"
                 else np.asarray(final_info[key]).mean())
        out[name] = round(float(value), 4)
    return out


def _eval_summary(env_name: str, returns: np.ndarray, finished: Any) -> dict[str, Any]:
    """returns, finished: (seeds, episodes). Episodes still running at the step bound count with
    their partial return and are counted in `eval_unfinished`."""
    per_seed = returns.mean(axis=1)
    out = {
        "eval_return_mean": float(returns.mean()),
        "eval_return_std": float(returns.std()),
        "eval_episodes": int(returns.size),
        "eval_unfinished": int((~np.asarray(finished, bool)).sum()),
        "eval_return_mean_per_seed": [round(float(x), 2) for x in per_seed],
    }
    solved = env_spec(env_name).solved
    if solved is not None:
        out["seeds_solved"] = int((per_seed >= solved).sum())
        out["solved_threshold"] = solved
    return out


def write_metrics(path: str, metrics: dict[str, np.ndarray]) -> None:
    """metrics: each (seeds, num_logs). One CSV row per (log interval, seed)."""
    keys = [k for k in metrics if k != "env_steps"]
    seeds, logs = metrics["episodes"].shape
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["env_steps", "seed", *keys])
        for i in range(logs):
            for s in range(seeds):
                w.writerow([int(metrics["env_steps"][s, i]), s,
                            *[f"{float(metrics[k][s, i]):.6g}" for k in keys]])


def plot_curve(path: str, metrics: dict[str, np.ndarray], title: str) -> bool:
    """Training episode return vs env steps; one thin line per seed and the seed mean. False if no
    matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    steps = metrics["env_steps"][0]
    ret = metrics["episode_return"]
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    for r in ret:
        ax.plot(steps, r, color="tab:blue", alpha=0.25, lw=0.8)
    with warnings.catch_warnings():  # intervals in which no episode ended are NaN for every seed
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(ret, axis=0)
    ax.plot(steps, mean, color="tab:blue", lw=2, label=f"mean of {ret.shape[0]} seed(s)")
    ax.set_xlabel("env steps")
    ax.set_ylabel("training episode return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def train(
    algo: str,
    cfg: Any,
    *,
    seeds: int = 1,
    seed: int = 0,
    out: str | None = None,
    overwrite: bool = False,
    checkpoint_every: int | None = None,
    resume: bool = False,
    stop_after: int | None = None,
    shard_seeds: int = 1,
    log: Any = print,
) -> dict[str, Any]:
    """Train `seeds` seeds of `algo` in one vmapped, jitted call; write the run directory `out` if
    given.

    `stop_after=N` ends the job after N log intervals with a checkpoint and no evaluation (a
    time-boxed or pre-empted job); `resume=True` later continues it to the same result as an uncut
    run.
    `shard_seeds=D` splits the seeds across D devices (`cfg.devices` splits each seed's env batch
    instead).
    """
    spec = get_algo(algo)
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    if checkpoint_every is not None and checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    if (checkpoint_every or resume) and out is None:
        raise ValueError("checkpoints need a run directory (--out)")
    if seeds == 1 and not cfg.progress and sys.stderr.isatty():
        # a bar only for a person watching (a host callback also keeps the program out of JAX's
        # persistent compilation cache)
        cfg = dataclasses.replace(cfg, progress=True)
    if resume:
        out = os.path.abspath(out)
        saved = json.load(open(os.path.join(out, "config.json")))
        if (saved["config"] != json.loads(json.dumps(to_dict(cfg))) or saved["seeds"] != seeds
                or saved["seed"] != seed):
            raise ValueError(f"--resume: config, seeds or seed differ from the run in {out}")
    elif out is not None:
        out = _prepare_dir(out, overwrite)
        with open(os.path.join(out, "config.json"), "w") as f:
            json.dump({"algo": algo, "env": cfg.env, "seeds": seeds, "seed": seed,
                       "config": to_dict(cfg), "versions": _versions()}, f, indent=2)

    from jaxrl_ag.algos.common import sharding

    shard_seeds = sharding.resolve_devices(shard_seeds)
    sharding.check_divisible("seeds", seeds, shard_seeds)
    if shard_seeds > 1 and getattr(cfg, "devices", 1) > 1:
        raise ValueError("split either the seeds or each seed's envs across devices, not both")
    loop, finish = spec.make_loop(cfg)
    keys = jax.random.split(jax.random.key(seed), seeds)
    if shard_seeds > 1:
        keys = jax.device_put(keys, sharding.seeds_sharding(shard_seeds))
    t0 = time.perf_counter()
    init = jax.jit(jax.vmap(loop.init))
    state = init(keys)
    chunk = checkpoint_every or loop.num_logs
    ckpt_dir = os.path.join(out, "checkpoint") if out else None
    start, metrics_parts = 0, []
    if resume and os.path.exists(os.path.join(ckpt_dir, "progress.json")):
        progress = json.load(open(os.path.join(ckpt_dir, "progress.json")))
        start = progress["intervals"]
        saved = checkpoint.restore(os.path.join(ckpt_dir, "state"),
                                   {"state": state, "metrics": _metrics_like(loop, state, start)})
        state, metrics_parts = saved["state"], [saved["metrics"]]
        log(f"resuming {algo} on {cfg.env} from interval {start}/{loop.num_logs}")

    @partial(jax.jit, static_argnums=(2,))
    def run(state, start, n):
        return jax.vmap(loop.run, in_axes=(0, None, None))(state, start, n)

    # chunk length -> executable (start is an argument, not a constant)
    compiled_for: dict[int, Any] = {}

    def save_checkpoint(state, metrics_parts, intervals):
        merged = _merge_metrics(metrics_parts)
        checkpoint.save(os.path.join(ckpt_dir, "state"), {"state": state, "metrics": merged},
                        overwrite=True)
        with open(os.path.join(ckpt_dir, "progress.json"), "w") as f:
            json.dump({"intervals": intervals, "num_logs": loop.num_logs}, f)

    compile_s = None
    end = loop.num_logs if stop_after is None else min(loop.num_logs, stop_after)
    while start < end:
        n = min(chunk, end - start)
        if n not in compiled_for:
            tc = time.perf_counter()
            compiled_for[n] = run.lower(_abstract(state), jnp.int32(start), n).compile(
                compiler_options=COMPILER_OPTIONS)
            compile_s = (compile_s or 0.0) + time.perf_counter() - tc
        # the chunk's state comes back laid out as the compiler chose (seeds split over devices:
        # not always as init laid it out), so put it where the executable expects it
        state = jax.device_put(state, compiled_for[n].input_shardings[0][0])
        state, m = compiled_for[n](state, jnp.int32(start))
        metrics_parts.append(m)
        start += n
        if ckpt_dir is not None and checkpoint_every and start < end:
            save_checkpoint(state, metrics_parts, start)
    if start < loop.num_logs:
        if ckpt_dir is not None:
            save_checkpoint(state, metrics_parts, start)
        log(f"stopped after {start}/{loop.num_logs} log intervals; continue with "
            "resume=True (--resume)")
        return {"env": cfg.env, "algo": algo, "stopped_at": start, "num_logs": loop.num_logs,
                "run_dir": out}
    metrics = _merge_metrics(metrics_parts)
    result = jax.jit(jax.vmap(finish))(state, metrics)
    returns = np.asarray(jax.block_until_ready(result.eval.returns))
    wall_s = time.perf_counter() - t0

    np_metrics = {k: np.asarray(v) for k, v in result.metrics.items()}
    summary = {"env": cfg.env, "algo": algo,
               **_eval_summary(cfg.env, returns, result.eval.finished),
               **_sim_figures(cfg.env, returns, result.eval.final_info,
                              make(cfg.env, **cfg.env_params)[1]),
               "env_steps": int(cfg.env_steps), "seeds": seeds, "wall_s": round(wall_s, 2),
               "compile_s": round(compile_s or 0.0, 2), "device": jax.devices()[0].device_kind}
    if out is not None:  # the results first: a failing checkpoint must not lose them
        write_metrics(os.path.join(out, "metrics.csv"), np_metrics)
        plot_curve(os.path.join(out, "curve.png"), np_metrics, f"{algo} on {cfg.env}")
        with open(os.path.join(out, "result.json"), "w") as f:
            json.dump(summary, f, indent=2)
        summary["run_dir"] = out
        save_checkpoint(state, metrics_parts, start)
    return summary


def _merge_metrics(parts: list[Any]) -> Any:
    """The chunks' metrics (seeds, intervals, ...) joined along the intervals, on the host (chunks
    of a run split over devices may come back on different devices)."""
    return jax.tree.map(lambda *xs: np.concatenate([np.asarray(x) for x in xs], axis=1), *parts)


def _abstract(tree: Any) -> Any:
    """`tree` as ShapeDtypeStructs to lower a program on: the same program, and so the same entry
    in JAX's persistent compilation cache, whether the state is fresh from `init` or restored from a
    checkpoint (committed to its device). Shardings are kept where the state spans devices."""

    def spec(x):
        sharding = getattr(x, "sharding", None)
        spread = sharding is not None and len(sharding.device_set) > 1
        return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding if spread else None)

    return jax.tree.map(spec, tree)


def _metrics_like(loop: Any, state: Any, intervals: int) -> dict[str, jax.Array]:
    """Zero metrics shaped like `intervals` log intervals of a vmapped run (a restore target)."""
    shapes = jax.eval_shape(jax.vmap(lambda s: loop.run(s, 0, 1)[1]), state)
    return jax.tree.map(lambda s: jnp.zeros((s.shape[0], intervals) + s.shape[2:], s.dtype), shapes)


def load_run(run_dir: str) -> tuple[str, Any, dict[str, Any]]:
    path = os.path.join(os.path.abspath(run_dir), "config.json")
    if not os.path.exists(path):
        raise ValueError(f"{run_dir} is not a run directory (no config.json)")
    saved = json.load(open(path))
    spec = get_algo(saved["algo"])
    raw = saved["config"]
    fields = {f.name for f in dataclasses.fields(spec.config)}
    cfg = spec.config(**{k: tuple(v) if isinstance(v, list) else v
                         for k, v in raw.items() if k in fields})
    return saved["algo"], cfg, saved


def _check_max_steps(max_steps: int | None) -> None:
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int)
                                  or max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")


def evaluate_run(run_dir: str, episodes: int = 1000, seed: int = 1,
                 max_steps: int | None = None) -> dict[str, Any]:
    """Greedy evaluation of every seed's final policy in a run directory: `episodes` episodes per
    seed.

    `max_steps` cuts each episode there (default: the env's own limit); cut episodes are counted in
    `eval_unfinished`."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    _check_max_steps(max_steps)
    algo, cfg, saved = load_run(run_dir)
    spec = get_algo(algo)
    loop, _ = spec.make_loop(cfg)
    keys = jax.random.split(jax.random.key(saved["seed"]), saved["seeds"])
    like = jax.jit(jax.vmap(loop.init))(keys)
    ckpt = os.path.join(os.path.abspath(run_dir), "checkpoint", "state")
    metrics_like = _metrics_like(loop, like, loop.num_logs)
    state = checkpoint.restore(ckpt, {"state": like, "metrics": metrics_like})["state"]
    from jaxrl_ag.core.registry import make

    env, env_params = make(cfg.env, **dict(cfg.env_params))
    act = spec.make_act(cfg)
    t0 = time.perf_counter()
    eval_keys = jax.random.split(jax.random.key(seed), saved["seeds"])
    keys_ = _info_keys(cfg.env)
    res = jax.jit(jax.vmap(lambda p, k: evaluate(env, env_params, act, p, k, episodes, max_steps,
                                                 final_info=keys_)))(
        state.params, eval_keys)
    returns = np.asarray(jax.block_until_ready(res.returns))
    return {"env": cfg.env, "algo": algo, **_eval_summary(cfg.env, returns, res.finished),
            **_sim_figures(cfg.env, returns, res.final_info, env_params),
            "env_steps": int(cfg.env_steps),
            "seeds": saved["seeds"], "wall_s": round(time.perf_counter() - t0, 2),
            "device": jax.devices()[0].device_kind, "run_dir": os.path.abspath(run_dir)}


def evaluate_policy_file(stem: str, episodes: int = 1, seed: int = 1, max_steps: int | None = None,
                         env_overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Greedy evaluation of a stored policy (`algos.common.policy_file`: STEM.msgpack + STEM.json)
    on its config's env, with `env_overrides` on top of the config's `env_params` (e.g. a held-out
    weather year and the training randomisation off:
    `{"domain_randomization": False, "weather_year": 1000000}`)."""
    from jaxrl_ag.algos.common.policy_file import load_policy
    from jaxrl_ag.core.registry import make

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    _check_max_steps(max_steps)
    stem = (stem[: -len(".msgpack")] if stem.endswith(".msgpack")
            else stem[: -len(".json")] if stem.endswith(".json") else stem)
    if not (os.path.exists(stem + ".json") and os.path.exists(stem + ".msgpack")):
        raise ValueError(f"{stem}: no policy files {stem}.json and {stem}.msgpack")
    algo, cfg, params, meta = load_policy(stem)
    env_params = {**dict(cfg.env_params), **(env_overrides or {})}
    env, p = make(cfg.env, **env_params)
    act = get_algo(algo).make_act(cfg)
    t0 = time.perf_counter()
    res = jax.jit(lambda k: evaluate(env, p, act, params, k, episodes, max_steps,
                                     final_info=_info_keys(cfg.env)))(jax.random.key(seed))
    returns = np.asarray(jax.block_until_ready(res.returns))[None]
    out = {"env": cfg.env, "algo": algo, **_eval_summary(cfg.env, returns, res.finished[None]),
           **_sim_figures(cfg.env, returns, res.final_info, p), "env_params": env_params,
           "wall_s": round(time.perf_counter() - t0, 2), "device": jax.devices()[0].device_kind,
           "policy": stem}
    out.pop("eval_return_mean_per_seed")
    out.pop("seeds_solved", None)
    return out


def evaluate_reference(env_name: str, name: str, episodes: int = 1000, seed: int = 0,
                       env_overrides: dict[str, Any] | None = None,
                       max_steps: int | None = None) -> dict[str, Any]:
    """Evaluate a hand-written or model-based reference controller for `episodes` episodes (each cut
    at `max_steps` if given, as in `evaluate_run`)."""
    from jaxrl_ag.algos.baselines import make_reference
    from jaxrl_ag.core.registry import make

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    _check_max_steps(max_steps)
    env, params = make(env_name, **(env_overrides or {}))
    ref = make_reference(env_name, name, env, params)
    t0 = time.perf_counter()
    res = jax.jit(lambda k: evaluate(env, params, ref.act, ref.act_params, k, episodes, max_steps,
                                     use_state=ref.use_state,
                                     final_info=_info_keys(env_name)))(jax.random.key(seed))
    returns = np.asarray(jax.block_until_ready(res.returns))[None]
    out = {"env": env_name, "algo": f"baseline:{name}",
           **_eval_summary(env_name, returns, res.finished[None]),
           **_sim_figures(env_name, returns, res.final_info, params), "env_steps": 0,
           "wall_s": round(time.perf_counter() - t0, 2), "description": ref.description}
    out.pop("eval_return_mean_per_seed")
    out.pop("seeds_solved", None)
    out["min_return"] = float(returns.min())
    return out


def parse_overrides(pairs: Sequence[str], cfg_cls: type) -> dict[str, Any]:
    """`["lr=1e-3", "hidden=64,64"]` -> typed values for the config's fields (ValueError if
    malformed)."""
    fields = {f.name: f for f in dataclasses.fields(cfg_cls)}
    out: dict[str, Any] = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        if not sep:
            raise ValueError(f"--set expects NAME=VALUE, got {pair!r}")
        if name not in fields:
            raise ValueError(f"no setting {name!r}; valid: {', '.join(sorted(fields))}")
        default = fields[name].default
        if (default is dataclasses.MISSING
                and fields[name].default_factory is not dataclasses.MISSING):
            default = fields[name].default_factory()
        out[name] = _parse_value(name, text, default)
    return out


def _parse_value(name: str, text: str, default: Any) -> Any:
    try:
        if isinstance(default, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return text.lower() in ("true", "1", "yes")
        if isinstance(default, int):
            return int(text.replace("_", ""))
        if isinstance(default, float):
            return float(text)
        if isinstance(default, tuple):
            return tuple(int(t) for t in text.split(",") if t)
        if isinstance(default, dict):
            return json.loads(text)
        return text
    except (ValueError, json.JSONDecodeError):
        raise ValueError(f"bad value for {name}: {text!r} (expected "
                         f"{type(default).__name__})") from None
