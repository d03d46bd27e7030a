"""Walker training on one card: evaluation return against wall-clock and env steps, three learners.

Learners, each with `--seeds` seeds (default 5), one after another in this one process and device:

- ours (`--algos`, default `td3,ddpg`): any registered algorithm (`jaxrl_ag.algos.get(name)`) on
  `--env` (default `walker`: Gymnasium's Walker2d-v5 on MJX), the seeds in one `jit(vmap(...))`. The
  run is cut into chunks of one log interval (`Loop.run(state, i, 1)`, the pieces a resumed run is
  made of, so the chunked run is the uncut one); after every `--eval-every` chunks the greedy policy
  of every seed plays `--eval-episodes` episodes (`jaxrl_ag.algos.common.evaluate.evaluate`).
- rejax 0.1.3's TD3 with its tuned config for brax's `walker2d` (`REJAX_TD3_WALKER2D`), the seeds in
  one `jit(vmap(...))`. Chunks are whole training iterations of its loop
  (`agent.train(train_state=ts)` with `total_timesteps = eval_freq = chunk`); its evaluation
  (`rejax.evaluate.evaluate`, 128 episodes, on `ts.rng`, as its own `eval_callback` does) runs
  between chunks instead of inside them.
- brax 0.14.2's SAC (`brax.training.agents.sac.train`) with the walker2d settings of brax's training
  notebook (`BRAX_SAC_WALKER2D`), its `progress_fn` giving the curve. brax's trainer runs one seed
  per call (a host loop over pmapped epochs, not vmappable), so the seeds run one after another:
  each gets `--sac-seed-budget-s` (default `--budget-s / --seeds`, so that all seeds together take
  the budget), and its curve is also given on the all-seeds axis (`wall_s_all_seeds` = its own time
  x seeds). JAX's persistent compilation cache (a fresh directory of this process) lets the later
  seeds reuse the first seed's compiled programs.

Wall-clock axis (`wall_s`): seconds of training only, compile and evaluation excluded, for every
learner: ours and rejax are compiled ahead and their chunk calls timed; brax's own epoch times
(`training/walltime`) less the compile spans JAX reports inside them (`CompileSpans`). A learner
trains until the next chunk (epoch for brax) would end after its budget (judged from the median
chunk so far), or until its configured env steps are done (rejax 5,242,880, brax 7,864,320, ours
`--max-steps`); both limits and the one that stopped it are recorded.

Throughput (`--throughput-envs`, default 1,024 and 4,096): the TD3 training loop (ours, the
learner's settings, 1 seed) timed over `--throughput-iters` iterations after compile and one warm
chunk: env steps/s and gradient updates/s.

Output in `--out`: `walker_training_<tag>.json` (every curve: per seed env steps, wall s, eval
return), `.md` (the table) and `.png` (the curves; skipped without matplotlib), rewritten after
every section so that an interrupted run keeps what it measured. A section that would not end
before `--deadline-s` (process seconds) is skipped and listed. `--merge A.json B.json ...` joins
runs of one card.

    # one 10-minute GPU command at a 60 s budget per learner:
    python benchmarks/walker/training.py --out benchmarks/results --budget-s 60
    # 300 s (5-minute) budgets: one learner per command, then a merge
    python benchmarks/walker/training.py --out /tmp/w-td3 --budget-s 300 --algos td3 --peers none
    python benchmarks/walker/training.py --merge /tmp/w-*/*.json --out benchmarks/results
    # a CPU: every learner at tiny sizes (ours on cartpole-continuous, the peers on brax's `fast`)
    python benchmarks/walker/training.py --smoke --out /tmp/walker-smoke
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import gc
import json
import math
import os
import re
import statistics
import sys
import tempfile
import time
import warnings
from importlib import metadata
from pathlib import Path
from typing import Any

# The repository after any PYTHONPATH entry (which may name another checkout of jaxrl_ag).
sys.path.append(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxrl_ag.algos import get as get_algo  # noqa: E402
from jaxrl_ag.algos.common.config import to_dict  # noqa: E402
from jaxrl_ag.algos.common.evaluate import evaluate  # noqa: E402
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS  # noqa: E402
from jaxrl_ag.core.registry import make as make_env  # noqa: E402
from jaxrl_ag.runs import parse_overrides  # noqa: E402

# Ours on a GPU, applied over the algorithm's `--preset` where its config has the field: many envs
# and a large batch, so that a vector step and each update fill the card, and several updates per
# vector step. A starting point chosen for throughput, not tuned for return.
OURS_GPU = {
    "num_envs": 1024,
    "updates_per_iter": 8,  # critic updates per vector step of 1,024 transitions
    "batch_size": 8192,
    "buffer_size": 2_097_152,  # 2,048 vector steps of 1,024 envs
    "learning_starts": 32_768,  # 32 vector steps of uniform random actions
    "obs_norm": True,
}
OURS_SMOKE = {
    "num_envs": 4,
    "updates_per_iter": 1,
    "batch_size": 16,
    "buffer_size": 2048,
    "learning_starts": 32,
    "obs_norm": True,
    "actor_hidden": (16, 16),
    "critic_hidden": (16, 16),
    "hidden": (16, 16),
    "num_steps": 8,
}

# keraJLi/rejax, tag v0.1.3, configs/brax/walker2d.yaml, section `td3`, verbatim (the YAML is not in
# the wheel). `env` is created by rejax.compat.brax2gymnax.create_brax ->
# brax.envs.create("walker2d"): the env's default backend ("generalized"), episode_length 1000,
# auto-reset.
REJAX_TD3_WALKER2D: dict[str, Any] = {
    "env": "brax/walker2d",
    "actor_kwargs": {"activation": "tanh"},
    "critic_kwargs": {"activation": "tanh"},
    "num_envs": 128,
    "buffer_size": 1_048_576,
    "fill_buffer": 8192,
    "batch_size": 256,
    "learning_rate": 0.00018789279685460533,
    "num_epochs": 128,
    "total_timesteps": 5_242_880,
    "eval_freq": 262_144,
    "gamma": 0.995,
    "polyak": 0.95,
    "max_grad_norm": 2,
    "exploration_noise": 0.5,
    "target_noise": 0.8,
    "target_noise_clip": 0.5,
    "policy_delay": 3,
    "normalize_observations": True,
}
REJAX_SMOKE = {
    "num_envs": 4,
    "buffer_size": 2048,
    "fill_buffer": 32,
    "batch_size": 16,
    "num_epochs": 2,
    "total_timesteps": 4 * 48,
    "eval_freq": 48,
}
# rejax.algos.algorithm.Algorithm.create: its eval_callback calls evaluate(..., 128, ...)
REJAX_EVAL_EPISODES = 128

# google/brax, tag v0.14.2, notebooks/training.ipynb, cell "Training": train_fn["walker2d"],
# verbatim but for `seed` (seeds 0..n-1 here; the notebook's is 1) and `num_evals`
# (`--sac-num-evals`: the notebook's 20 evaluations are 414k env steps apart, more than a seed's
# share of a short budget). Its env cell picks the backend (`backend = 'positional'` there by
# default; here `--brax-backend`, default the env's own).
BRAX_SAC_WALKER2D: dict[str, Any] = {
    "num_timesteps": 7_864_320,
    "num_evals": 20,
    "reward_scaling": 5,
    "episode_length": 1000,
    "normalize_observations": True,
    "action_repeat": 1,
    "discounting": 0.997,
    "learning_rate": 6e-4,
    "num_envs": 128,
    "batch_size": 128,
    "grad_updates_per_step": 32,
    "max_devices_per_host": 1,
    "max_replay_size": 1_048_576,
    "min_replay_size": 8192,
}
BRAX_SAC_SMOKE = {
    "num_timesteps": 2048,
    "num_evals": 5,
    "episode_length": 64,
    "num_envs": 4,
    "batch_size": 16,
    "grad_updates_per_step": 2,
    "max_replay_size": 4096,
    "min_replay_size": 64,
    "num_eval_envs": 4,
}

PEERS = ("rejax-td3", "brax-sac")
# Goals at the 5-minute mark (CleanRL's TD3 / DDPG on Walker2d-v4 at 1M steps: 4,058 / 1,240).
GOALS = {"td3": 4000.0, "ddpg": 2000.0}
DISTRIBUTIONS = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "brax", "rejax", "gymnax",
                 "mujoco", "mujoco-mjx", "distrax", "tfp-nightly", "ml-collections", "matplotlib")


# --- helpers --------------------------------------------------------------------------------------


class Budget:
    """Decides whether one more chunk of training fits: it must be expected (median chunk time so
    far) to end within `seconds` of training time. The first chunk always runs."""

    def __init__(self, seconds: float):
        self.seconds, self.train_s, self.chunks = float(seconds), 0.0, []
        self.compile_in_train_s = 0.0  # compile spans inside the timed chunks (0: compiled ahead)

    def run(self, fn, *args):
        """`fn(*args)` to completion (block_until_ready), timed as one chunk."""
        with CompileSpans() as spans:
            w, t = time.time(), time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            dt = time.perf_counter() - t
        self.train_s += dt
        self.chunks.append(dt)
        self.compile_in_train_s += spans.within(w, time.time())
        return out

    def allows_next(self) -> bool:
        return not self.chunks or self.train_s + statistics.median(self.chunks) <= self.seconds


class CompileSpans:
    """While entered, records the time spans (time.time() s) of JAX's tracing, lowering and
    backend compiling (persistent-cache reads included), as `jax.monitoring` reports them;
    `within(a, b)` is the length of their union inside [a, b]."""

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self):
        self.spans: list[tuple[float, float]] = []

    def _on(self, event: str, start: float, end: float, **kwargs) -> None:
        if event in self.EVENTS:
            self.spans.append((start, end))

    def __enter__(self) -> CompileSpans:
        jax.monitoring.register_event_time_span_listener(self._on)
        return self

    def __exit__(self, *exc) -> None:
        jax.monitoring.unregister_event_time_span_listener(self._on)

    def within(self, a: float, b: float) -> float:
        clipped = sorted((max(s, a), min(e, b)) for s, e in self.spans if e > a and s < b)
        total, cur_s, cur_e = 0.0, None, None
        for s, e in clipped:
            if cur_e is None or s > cur_e:
                total += 0.0 if cur_e is None else cur_e - cur_s
                cur_s, cur_e = s, e
            else:
                cur_e = max(cur_e, e)
        return total + (0.0 if cur_e is None else cur_e - cur_s)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "device"


def _versions() -> dict[str, str | None]:
    out = {}
    for name in DISTRIBUTIONS:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def _r(x: float | None, nd: int = 2) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


def _timed_compile(fn, *args, options: dict[str, Any] | None = None):
    t = time.perf_counter()
    compiled = fn.lower(*args).compile(compiler_options=options or {})
    return compiled, time.perf_counter() - t


def _seed_curves(n: int) -> list[dict[str, list]]:
    return [
        {"seed": s, "env_steps": [], "wall_s": [], "wall_s_all_seeds": [], "eval_return": []}
        for s in range(n)
    ]


def _append_point(curves, steps, wall_s, scale, returns) -> None:
    for c, ret in zip(curves, returns, strict=True):
        c["env_steps"].append(int(steps))
        c["wall_s"].append(round(float(wall_s), 3))
        c["wall_s_all_seeds"].append(round(float(wall_s) * scale, 3))
        c["eval_return"].append(round(float(ret), 2))


# --- ours -----------------------------------------------------------------------------------------


def ours_config(
    algo: str,
    env: str,
    args: argparse.Namespace,
    *,
    num_envs: int | None = None,
    chunk_steps: int | None = None,
    max_steps: int | None = None,
    extra: dict | None = None,
):
    """The config of `algo` for this benchmark: its defaults, `--preset` (if it has one of that
    name), the GPU (or `--smoke`) sizes where it has the fields, the explicit flags, then `--set`.
    ValueError if invalid. Log intervals are chunks: num_logs = max_steps // chunk_steps,
    total_steps = num_logs * chunk_steps."""
    spec = get_algo(algo)
    fields = {f.name for f in dataclasses.fields(spec.config)}
    values: dict[str, Any] = {}
    if args.preset and args.preset in spec.presets:
        values.update(spec.presets[args.preset])
    base = OURS_SMOKE if args.smoke else OURS_GPU
    values.update({k: v for k, v in base.items() if k in fields})
    flags = {
        "num_envs": num_envs or args.num_envs,
        "updates_per_iter": args.updates_per_iter,
        "batch_size": args.batch_size,
        "buffer_size": args.buffer_size,
        "learning_starts": args.learning_starts,
        "obs_norm": args.obs_norm,
    }
    for name, value in flags.items():
        if value is None:
            continue
        if name not in fields:
            raise ValueError(f"--{name.replace('_', '-')}: {algo} has no setting {name!r}")
        values[name] = value
    values.update(extra or {})
    for pair in args.set:
        target, sep, rest = pair.partition(":")
        if sep and "=" not in target:
            if target != algo:
                continue
            pair = rest
        values.update(parse_overrides([pair], spec.config))
    chunk = chunk_steps or args.chunk_steps
    cap = max_steps or args.max_steps
    if chunk < 1 or cap < chunk:
        raise ValueError(f"need 1 <= --chunk-steps ({chunk}) <= --max-steps ({cap})")
    num_logs = cap // chunk
    values.update(num_logs=num_logs, total_steps=num_logs * chunk, progress=False)
    return spec, spec.config(env=env, **values)


def _chunk_fn(loop):
    """`(states, i) -> (states, metrics)`: log interval i of every seed (one chunk), jitted."""
    return jax.jit(lambda s, i: jax.vmap(loop.run, in_axes=(0, None, None))(s, i, 1))


def run_ours(algo: str, cfg, spec, args: argparse.Namespace, log) -> dict[str, Any]:
    """Train `args.seeds` seeds of `algo` chunk by chunk within the budget, evaluating between."""
    seeds, budget = args.seeds, Budget(args.budget_s)
    loop, _ = spec.make_loop(cfg)
    steps_per_chunk = cfg.env_steps // loop.num_logs
    env, env_params = make_env(cfg.env, **dict(cfg.env_params))
    act = spec.make_act(cfg)
    keys = jax.random.split(jax.random.key(args.seed), seeds)
    eval_base = jax.random.key(args.seed + 10_000)

    init, init_compile_s = _timed_compile(
        jax.jit(jax.vmap(loop.init)), keys, options=COMPILER_OPTIONS
    )
    state = jax.block_until_ready(init(keys))
    chunk, chunk_compile_s = _timed_compile(
        _chunk_fn(loop), state, jnp.int32(0), options=COMPILER_OPTIONS
    )
    n_eval = args.eval_episodes
    ev_fn = jax.jit(jax.vmap(lambda p, k: evaluate(env, env_params, act, p, k, n_eval).returns))
    ev_keys = jax.random.split(eval_base, seeds)
    ev, eval_compile_s = _timed_compile(ev_fn, state.params, ev_keys, options=COMPILER_OPTIONS)
    log(
        f"  {algo}: compiled init {init_compile_s:.1f} s, chunk {chunk_compile_s:.1f} s, "
        f"eval {eval_compile_s:.1f} s; {steps_per_chunk:,} env steps per chunk and seed"
    )

    curves, train_curve, eval_s = _seed_curves(seeds), [], 0.0

    def evaluate_now(point: int, steps: int) -> None:
        nonlocal eval_s
        t = time.perf_counter()
        k = jax.random.split(jax.random.fold_in(eval_base, point), seeds)
        returns = np.asarray(jax.block_until_ready(ev(state.params, k))).mean(axis=1)
        eval_s += time.perf_counter() - t
        _append_point(curves, steps, budget.train_s, 1, returns)

    evaluate_now(0, 0)
    done, stopped_by = 0, "max_steps"
    while done < loop.num_logs:
        if not budget.allows_next():
            stopped_by = "budget"
            break
        state, metrics = budget.run(chunk, state, jnp.int32(done))
        done += 1
        ret = np.asarray(metrics["episode_return"])[:, 0]
        train_curve.append(
            {
                "env_steps": done * steps_per_chunk,
                "wall_s": round(budget.train_s, 3),
                "train_episode_return": [_r(x) for x in ret],
            }
        )
        if done % args.eval_every == 0 or done == loop.num_logs or not budget.allows_next():
            evaluate_now(done, done * steps_per_chunk)
            log(
                f"  {algo}: {done * steps_per_chunk:>11,} steps  {budget.train_s:7.1f} s  "
                f"eval return {np.mean([c['eval_return'][-1] for c in curves]):8.1f}"
            )
    env_steps = done * steps_per_chunk
    return {
        "learner": f"ours-{algo}",
        "impl": "jaxrl_ag",
        "algo": algo,
        "env": cfg.env,
        "seeds": seeds,
        "seeds_parallel": True,
        "budget_s": args.budget_s,
        "configured_env_steps": cfg.env_steps,
        "env_steps": env_steps,
        "stopped_by": stopped_by,
        "train_s": _r(budget.train_s, 3),
        "compile_in_train_s": _r(budget.compile_in_train_s, 3),
        "eval_s": _r(eval_s),
        "eval_episodes": n_eval,
        "chunks": done,
        "chunk_s_median": _r(statistics.median(budget.chunks) if budget.chunks else None, 3),
        "env_steps_per_s_all_seeds": _r(
            env_steps * seeds / budget.train_s if budget.train_s else None, 0
        ),
        "compile_s": {
            "init": _r(init_compile_s),
            "chunk": _r(chunk_compile_s),
            "eval": _r(eval_compile_s),
            "total": _r(init_compile_s + chunk_compile_s + eval_compile_s),
        },
        "config": to_dict(cfg),
        "curves": curves,
        "train_curve": train_curve,
    }


def run_throughput(algo: str, args: argparse.Namespace, log) -> list[dict[str, Any]]:
    """Env steps/s of `algo`'s training loop at each of `--throughput-envs`, updates running."""
    rows = []
    for n in args.throughput_envs:
        iters = args.throughput_iters
        spec, cfg = ours_config(
            algo,
            args.env,
            args,
            num_envs=n,
            chunk_steps=n * iters,
            max_steps=3 * n * iters,
            extra={"learning_starts": n},
        )
        loop, _ = spec.make_loop(cfg)
        keys = jax.random.split(jax.random.key(args.seed), args.throughput_seeds)
        state = jax.block_until_ready(jax.jit(jax.vmap(loop.init))(keys))
        chunk, compile_s = _timed_compile(
            _chunk_fn(loop), state, jnp.int32(0), options=COMPILER_OPTIONS
        )
        state, _ = jax.block_until_ready(chunk(state, jnp.int32(0)))  # warm; passes learning_starts
        times = []
        for i in (1, 2):
            t = time.perf_counter()
            state, _ = jax.block_until_ready(chunk(state, jnp.int32(i)))
            times.append(time.perf_counter() - t)
        best = min(times)
        steps = cfg.env_steps // loop.num_logs
        upi = getattr(cfg, "updates_per_iter", None)
        row = {
            "algo": algo,
            "env": cfg.env,
            "num_envs": n,
            "seeds": args.throughput_seeds,
            "iterations": iters,
            "compile_s": _r(compile_s),
            "run_s": [_r(x, 4) for x in times],
            "env_steps_per_s": _r(steps * args.throughput_seeds / best, 0),
            "updates_per_s": _r(upi * iters * args.throughput_seeds / best, 0) if upi else None,
            "config": to_dict(cfg),
        }
        log(
            f"  throughput {algo} at {n} envs: {row['env_steps_per_s']:,.0f} env steps/s "
            f"(compile {compile_s:.1f} s)"
        )
        rows.append(row)
        del state, chunk
        gc.collect()
    return rows


# --- peers ----------------------------------------------------------------------------------------


def rejax_config(args: argparse.Namespace) -> dict[str, Any]:
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in REJAX_TD3_WALKER2D.items()}
    cfg["env"] = f"brax/{args.brax_env}"
    if args.brax_backend:
        cfg["env_params"] = {"backend": args.brax_backend}
    if args.smoke:
        cfg.update(REJAX_SMOKE)
    return cfg


def run_rejax(args: argparse.Namespace, log) -> dict[str, Any]:
    """rejax's TD3, seeds vmapped, trained in chunks of whole training iterations (budget)."""
    import rejax
    from rejax.evaluate import evaluate as rejax_evaluate

    cfg = rejax_config(args)
    seeds, budget = args.seeds, Budget(args.budget_s)
    # a training iteration of rejax's TD3: policy_delay vector steps (rejax/algos/td3.py)
    per_iter = cfg["num_envs"] * cfg["policy_delay"]
    chunk_steps = -(-args.rejax_chunk_steps // per_iter) * per_iter
    agent = rejax.TD3.create(
        **{
            **cfg,
            "total_timesteps": chunk_steps,
            "eval_freq": chunk_steps,
            "skip_initial_evaluation": True,
        }
    )
    # no evaluation inside a chunk: the same evaluation runs between chunks, untimed
    agent = agent.replace(eval_callback=lambda algo, ts, rng: jnp.zeros(()))
    max_steps = agent.env_params.max_steps_in_episode
    keys = jax.random.split(jax.random.PRNGKey(args.seed), seeds)
    init, init_compile_s = _timed_compile(jax.jit(jax.vmap(agent.init_state)), keys)
    ts = jax.block_until_ready(init(keys))
    chunk, chunk_compile_s = _timed_compile(
        jax.jit(jax.vmap(lambda t: agent.train(train_state=t)[0])), ts
    )

    def eval_one(t):
        return rejax_evaluate(
            agent.make_act(t), t.rng, agent.env, agent.env_params, REJAX_EVAL_EPISODES, max_steps
        )[1]

    ev, eval_compile_s = _timed_compile(jax.jit(jax.vmap(eval_one)), ts)
    log(
        f"  rejax-td3: compiled init {init_compile_s:.1f} s, chunk {chunk_compile_s:.1f} s, "
        f"eval {eval_compile_s:.1f} s; {chunk_steps:,} env steps per chunk and seed"
    )
    curves, eval_s = _seed_curves(seeds), 0.0

    def evaluate_now(steps: int) -> None:
        nonlocal eval_s
        t = time.perf_counter()
        returns = np.asarray(jax.block_until_ready(ev(ts))).mean(axis=1)
        eval_s += time.perf_counter() - t
        _append_point(curves, steps, budget.train_s, 1, returns)

    evaluate_now(0)
    total, done, stopped_by = cfg["total_timesteps"], 0, "configured_steps"
    while done * chunk_steps < total:
        if not budget.allows_next():
            stopped_by = "budget"
            break
        ts = budget.run(chunk, ts)
        done += 1
        steps = int(np.asarray(ts.global_step)[0])
        if done % args.eval_every == 0 or done * chunk_steps >= total or not budget.allows_next():
            evaluate_now(steps)
            log(
                f"  rejax-td3: {steps:>11,} steps  {budget.train_s:7.1f} s  eval return "
                f"{np.mean([c['eval_return'][-1] for c in curves]):8.1f}"
            )
    steps = int(np.asarray(ts.global_step)[0])
    return {
        "learner": "rejax-td3",
        "impl": f"rejax {_versions()['rejax']}",
        "algo": "td3",
        "env": cfg["env"],
        "brax_backend": args.brax_backend or "env default",
        "seeds": seeds,
        "seeds_parallel": True,
        "budget_s": args.budget_s,
        "configured_env_steps": total,
        "env_steps": steps,
        "stopped_by": stopped_by,
        "train_s": _r(budget.train_s, 3),
        "compile_in_train_s": _r(budget.compile_in_train_s, 3),
        "eval_s": _r(eval_s),
        "eval_episodes": REJAX_EVAL_EPISODES,
        "chunks": done,
        "chunk_s_median": _r(statistics.median(budget.chunks) if budget.chunks else None, 3),
        "env_steps_per_s_all_seeds": _r(
            steps * seeds / budget.train_s if budget.train_s else None, 0
        ),
        "compile_s": {
            "init": _r(init_compile_s),
            "chunk": _r(chunk_compile_s),
            "eval": _r(eval_compile_s),
            "total": _r(init_compile_s + chunk_compile_s + eval_compile_s),
        },
        "config": {**cfg, "chunk_env_steps": chunk_steps},
        "curves": curves,
    }


class _StopTraining(Exception):
    """Raised from brax's progress_fn to end a run at the budget."""


def brax_sac_config(args: argparse.Namespace) -> dict[str, Any]:
    cfg = dict(BRAX_SAC_WALKER2D, num_evals=args.sac_num_evals)
    if args.smoke:
        cfg.update(BRAX_SAC_SMOKE)
    return cfg


def _brax_on_this_jax() -> str | None:
    """brax 0.14.2's trainers call `jax.device_put_replicated`, removed in jax 0.10 (google/brax
    issue 671). Where it is missing, supply `flax.jax_utils.replicate`: the same replication written
    with public APIs (a leading device axis, sharded over a mesh of the given devices). Returns what
    was done, or None."""
    try:
        jax.device_put_replicated  # noqa: B018
        return None
    except AttributeError:
        from flax.jax_utils import replicate

        jax.device_put_replicated = replicate
        return "jax.device_put_replicated = flax.jax_utils.replicate (removed from jax 0.10)"


def _brax_sac_seed(cfg: dict[str, Any], env, seed: int, seconds: float) -> dict[str, Any]:
    """One brax SAC run, stopped before an epoch that would end after `seconds` of training
    (median epoch so far). brax times each epoch itself (`training/walltime`, the replay prefill
    included) and then evaluates (`eval/epoch_eval_time`) before calling `progress_fn`; every call
    of its trainer traces its programs again, and the first compiles them, inside those epoch
    times. So the training interval before each evaluation is [now - eval time - epoch time,
    now - eval time], and the compile spans that JAX reports (`CompileSpans`) inside it are taken
    out of that epoch's training time."""
    from brax.training.agents.sac import train as sac

    points, epochs = [], []
    with CompileSpans() as spans:
        t_call = time.time()

        def progress(step, metrics):
            now = time.time()
            raw = float(metrics.get("training/walltime", 0.0))
            prev = points[-1] if points else None
            d_raw = raw - prev["train_raw_s"] if prev else raw
            end = now - float(metrics.get("eval/epoch_eval_time", 0.0))
            compile_s = min(spans.within(end - d_raw, end), d_raw) if step > 0 else 0.0
            train_s = (prev["train_s"] if prev else 0.0) + d_raw - compile_s
            points.append(
                {
                    "env_steps": int(step),
                    "train_s": train_s,
                    "train_raw_s": raw,
                    "eval_s": float(metrics.get("eval/walltime", 0.0)),
                    "host_s": now - t_call,
                    "return": float(metrics["eval/episode_reward"]),
                    "compile_s": compile_s,
                }
            )
            if step > 0:
                epochs.append(train_s - prev["train_s"])
                if train_s + statistics.median(epochs) > seconds:
                    raise _StopTraining

        try:
            sac.train(environment=env, seed=seed, progress_fn=progress, **cfg)
            stopped_by = "configured_steps"
        except _StopTraining:
            stopped_by = "budget"
        host_s = time.time() - t_call
        compile_total = spans.within(t_call, time.time())
    return {
        "points": points,
        "epoch_s": epochs,
        "stopped_by": stopped_by,
        "host_s": host_s,
        "compile_s": compile_total,
    }


def run_brax_sac(args: argparse.Namespace, log) -> dict[str, Any]:
    """brax's SAC, one seed after another, each within its share of the budget."""
    from brax import envs

    shim = _brax_on_this_jax()
    cfg = brax_sac_config(args)
    kwargs = {"backend": args.brax_backend} if args.brax_backend else {}
    env = envs.get_environment(args.brax_env, **kwargs)
    seeds = args.seeds
    seed_budget = args.sac_seed_budget_s or args.budget_s / seeds
    curves, runs = _seed_curves(seeds), []
    for s in range(seeds):
        run = _brax_sac_seed(cfg, env, args.seed + s, seed_budget)
        pts = run["points"]
        for pt in pts:
            _append_point([curves[s]], pt["env_steps"], pt["train_s"], seeds, [pt["return"]])
        runs.append(
            {
                "seed": s,
                "stopped_by": run["stopped_by"],
                "env_steps": pts[-1]["env_steps"],
                "train_s": _r(pts[-1]["train_s"], 3),
                "train_raw_s": _r(pts[-1]["train_raw_s"], 3),
                "compile_in_train_s": _r(sum(pt["compile_s"] for pt in pts), 3),
                "compile_s": _r(run["compile_s"], 3),
                "eval_s": _r(pts[-1]["eval_s"]),
                "host_s": _r(run["host_s"]),
                "epoch_s": [_r(x, 3) for x in run["epoch_s"]],
            }
        )
        log(
            f"  brax-sac seed {s}: {pts[-1]['env_steps']:>11,} steps  {pts[-1]['train_s']:7.1f} s  "
            f"eval return {pts[-1]['return']:8.1f}  ({run['stopped_by']}; compile "
            f"{run['compile_s']:.1f} s, {run['host_s']:.1f} s in all)"
        )
        gc.collect()
    steps = [r["env_steps"] for r in runs]
    train_s = sum(r["train_s"] for r in runs)
    return {
        "learner": "brax-sac",
        "impl": f"brax {_versions()['brax']}",
        "algo": "sac",
        "env": args.brax_env,
        "brax_backend": args.brax_backend or "env default",
        "seeds": seeds,
        "seeds_parallel": False,
        "jax_shim": shim,
        "budget_s": args.budget_s,
        "seed_budget_s": seed_budget,
        "configured_env_steps": cfg["num_timesteps"],
        "env_steps": min(steps),
        "env_steps_per_seed": steps,
        "stopped_by": ("budget" if any(r["stopped_by"] == "budget" for r in runs)
                       else "configured_steps"),
        "train_s": _r(train_s, 3),
        "eval_s": _r(sum(r["eval_s"] for r in runs)),
        "eval_episodes": cfg.get("num_eval_envs", 128),
        "env_steps_per_s_all_seeds": _r(sum(steps) / train_s if train_s else None, 0),
        "compile_s": {
            "first_seed": runs[0]["compile_s"],
            "later_seeds_mean": _r(
                statistics.mean(r["compile_s"] for r in runs[1:]) if len(runs) > 1 else None, 3
            ),
            "total": _r(sum(r["compile_s"] for r in runs)),
        },
        "runs": runs,
        "config": cfg,
        "curves": curves,
    }


# --- summary --------------------------------------------------------------------------------------


def _mean_curve(learner: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Seed-mean eval return at each point index up to the shortest seed:
    (wall_s_all_seeds, env_steps, eval_return)."""
    curves = learner["curves"]
    n = min(len(c["eval_return"]) for c in curves)
    pick = lambda k: np.array([c[k][:n] for c in curves], float).mean(axis=0)  # noqa: E731
    return pick("wall_s_all_seeds"), pick("env_steps"), pick("eval_return")


def final_returns(learner: dict[str, Any]) -> np.ndarray:
    """Each seed's last evaluation (within the budget)."""
    return np.array([c["eval_return"][-1] for c in learner["curves"]], float)


def time_to_reach(learner: dict[str, Any], value: float) -> tuple[float | None, int | None]:
    """(all-seeds wall s, env steps) of the first point whose seed-mean eval return is >= value."""
    wall, steps, ret = _mean_curve(learner)
    hit = np.nonzero(ret >= value)[0]
    if not hit.size:
        return None, None
    return float(wall[hit[0]]), int(steps[hit[0]])


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    """Markdown table lines."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return out + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def _fmt(x: float | None, fmt: str = ".1f") -> str:
    return "not reached" if x is None else format(x, fmt)


def summary_markdown(result: dict[str, Any]) -> str:
    """The result as a markdown page: the learners' table, the goals, ours' time to each peer's
    return, the throughput rows."""
    learners, meta, v = result["learners"], result["meta"], result["meta"]["versions"]
    versions = ", ".join(f"{k} {v.get(k)}" for k in ("jax", "jaxlib", "flax", "optax", "brax",
                                                     "rejax", "mujoco", "mujoco-mjx"))
    lines = [
        f"# Walker training within a wall-clock budget ({meta['device_kind']})",
        "",
        f"Card `{meta['device_kind']}` (`jax.devices()[0].device_kind`), backend "
        f"{meta['backend']}; {versions}; {meta['date']}.",
        "",
        f"    {meta['command']}",
        "",
        "Wall-clock: seconds of training only (compile and evaluation timed apart). The seeds of "
        "ours and of rejax train at once (vmapped); brax's SAC trains one seed at a time, so its "
        "time for all seeds is its per-seed time x seeds. Eval return: mean over seeds of each "
        "seed's last evaluation within the budget, ± std over seeds.",
        "",
    ]
    rows = []
    for lr in learners:
        f = final_returns(lr)
        steps = lr.get("env_steps_per_seed") or [lr["env_steps"]]
        span = f"{min(steps):,}" if len(set(steps)) == 1 else f"{min(steps):,}-{max(steps):,}"
        sps = lr.get("env_steps_per_s_all_seeds")
        backend = f" ({lr['brax_backend']})" if "brax_backend" in lr else ""
        rows.append([lr["learner"], lr["env"] + backend, lr["seeds"], f"{lr['budget_s']:g}",
                     f"{span} (of {lr['configured_env_steps']:,})", lr["stopped_by"],
                     f"{f.mean():.1f} ± {f.std():.1f}", f"{lr['train_s']:.1f}",
                     _fmt(sps, ",.0f"), lr["compile_s"]["total"], lr["eval_s"]])
    lines += _table(["learner", "env", "seeds", "budget s (all seeds)", "env steps per seed",
                     "stopped by", "eval return", "train s", "env steps/s (all seeds)",
                     "compile s", "eval s"], rows)
    ours = [lr for lr in learners if lr["impl"] == "jaxrl_ag"]
    peers = [lr for lr in learners if lr["impl"] != "jaxrl_ag"]
    goals = [lr for lr in ours if lr["algo"] in GOALS]
    if goals:
        rows = []
        for lr in goals:
            mean, goal = final_returns(lr).mean(), GOALS[lr["algo"]]
            rows.append([f"{lr['learner']}: eval return >= {goal:,.0f} within {lr['budget_s']:g} s",
                         f"{'yes' if mean >= goal else 'no'} ({mean:.1f})"])
        lines += ["", *_table(["goal", "reached"], rows)]
    if ours and peers:
        rows = []
        for o in ours:
            for p in peers:
                target = final_returns(p).mean()
                t, steps = time_to_reach(o, target)
                ratio = "not reached" if t is None else f"{t / p['budget_s']:.2f}"
                rows.append([o["learner"], p["learner"], f"{target:.1f}", _fmt(t), ratio,
                             _fmt(steps, ","), _fmt(time_to_reach(p, target)[0]),
                             f"{p['env_steps']:,}"])
        lines += ["", "Ours' time to each peer's return at its budget (the first evaluation whose "
                  "seed-mean is at least that return; ratio to the peer's budget; goal <= 0.5):",
                  "", *_table(["ours", "peer", "peer's return", "ours: s (all seeds)", "ratio",
                               "ours: env steps", "peer: s to first reach it",
                               "peer's env steps"], rows)]
    if result.get("throughput"):
        rows = [[r["algo"], r["env"], f"{r['num_envs']:,}", r["seeds"],
                 f"{r['env_steps_per_s']:,.0f}", _fmt(r["updates_per_s"], ",.0f"), r["compile_s"]]
                for r in result["throughput"]]
        lines += ["", "Training-loop throughput (updates running; best of 2 timed chunks after "
                  "compile and a warm chunk):", "",
                  *_table(["algo", "env", "envs", "seeds", "env steps/s", "gradient updates/s",
                           "compile s"], rows)]
    if result.get("skipped"):
        lines += ["", "Not run: " + "; ".join(result["skipped"])]
    return "\n".join(lines) + "\n"


def plot(result: dict[str, Any], path: Path) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=120)
    for i, lr in enumerate(result["learners"]):
        color = f"C{i}"
        wall, steps, ret = _mean_curve(lr)
        for c in lr["curves"]:
            axes[0].plot(c["wall_s_all_seeds"], c["eval_return"], color=color, alpha=0.25, lw=0.7)
            axes[1].plot(c["env_steps"], c["eval_return"], color=color, alpha=0.25, lw=0.7)
        label = f"{lr['learner']} ({lr['seeds']} seeds)"
        axes[0].plot(wall, ret, color=color, lw=2, label=label)
        axes[1].plot(steps, ret, color=color, lw=2, label=label)
    axes[0].set_xlabel("training wall-clock s, all seeds (compile and evaluation excluded)")
    axes[1].set_xlabel("env steps per seed")
    for ax in axes:
        ax.set_ylabel("evaluation return")
        ax.grid(alpha=0.3)
    axes[1].legend(loc="best", fontsize=8)
    envs = ", ".join(sorted({lr["env"] for lr in result["learners"]}))
    fig.suptitle(f"{envs}: {result['meta']['device_kind']}, {result['meta']['date']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def write_outputs(result: dict[str, Any], out: Path, tag: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"walker_training_{tag}.json", out / f"walker_training_{tag}.md"]
    paths[0].write_text(json.dumps(result, indent=1))
    paths[1].write_text(summary_markdown(result))
    png = out / f"walker_training_{tag}.png"
    if result["learners"] and plot(result, png):
        paths.append(png)
    return paths


def merge(files: list[str], out: Path, tag: str | None) -> list[Path]:
    """Join result files of one card into one result."""
    parts = [json.loads(Path(f).read_text()) for f in files]
    kinds = {p["meta"]["device_kind"] for p in parts}
    if len(kinds) != 1:
        raise ValueError(f"--merge: the files come from different cards: {sorted(kinds)}")
    names = [lr["learner"] for p in parts for lr in p["learners"]]
    if len(names) != len(set(names)):
        raise ValueError(f"--merge: a learner appears twice: {names}")
    meta = dict(
        parts[0]["meta"],
        command=" ; ".join(p["meta"]["command"] for p in parts),
        date=" / ".join(sorted({p["meta"]["date"] for p in parts})),
    )
    result = {
        "meta": meta,
        "learners": [lr for p in parts for lr in p["learners"]],
        "throughput": [r for p in parts for r in p.get("throughput", [])],
        "skipped": [s for p in parts for s in p.get("skipped", [])],
    }
    return write_outputs(result, out, tag or f"{_slug(meta['device_kind'])}_merged")


# --- main -----------------------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--tag", default=None, help="result file tag (default: device kind and date)")
    p.add_argument(
        "--smoke",
        action="store_true",
        help="tiny sizes for a CPU: ours on cartpole-continuous, the peers on brax's `fast` env",
    )
    p.add_argument(
        "--merge", nargs="+", default=None, metavar="JSON", help="join result files; run nothing"
    )
    p.add_argument("--seeds", type=int, default=None, help="default 5; smoke 2")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument(
        "--budget-s",
        type=float,
        default=None,
        help="training wall-clock per learner, all seeds (default 60; smoke 4)",
    )
    p.add_argument(
        "--deadline-s",
        type=float,
        default=570.0,
        help="skip a section unless its budget + --overhead-s fit before this (process s)",
    )
    p.add_argument(
        "--overhead-s",
        type=float,
        default=None,
        help="compile and evaluation allowance per section (default 60; smoke 0)",
    )
    p.add_argument(
        "--algos", default="td3,ddpg", help="ours, comma-separated registered algorithms"
    )
    p.add_argument(
        "--peers", default=",".join(PEERS), help=f"comma-separated subset of {PEERS}, or none"
    )
    p.add_argument(
        "--eval-every", type=int, default=1, help="evaluate after every N chunks (ours, rejax)"
    )
    p.add_argument(
        "--eval-episodes", type=int, default=None, help="ours: episodes per seed (default 128)"
    )
    g = p.add_argument_group("ours")
    g.add_argument(
        "--env", default=None, help="ours' env (default walker; smoke cartpole-continuous)"
    )
    g.add_argument(
        "--preset", default="mujoco", help="config preset applied first where the algorithm has it"
    )
    g.add_argument("--num-envs", type=int, default=None, help=f"default {OURS_GPU['num_envs']}")
    g.add_argument(
        "--updates-per-iter", type=int, default=None, help=f"default {OURS_GPU['updates_per_iter']}"
    )
    g.add_argument("--batch-size", type=int, default=None, help=f"default {OURS_GPU['batch_size']}")
    g.add_argument(
        "--buffer-size", type=int, default=None, help=f"default {OURS_GPU['buffer_size']}"
    )
    g.add_argument(
        "--learning-starts", type=int, default=None, help=f"default {OURS_GPU['learning_starts']}"
    )
    g.add_argument(
        "--obs-norm", action=argparse.BooleanOptionalAction, default=None, help="default on"
    )
    g.add_argument(
        "--chunk-steps",
        type=int,
        default=None,
        help="env steps per seed between evaluations (default 524,288; smoke 64)",
    )
    g.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="env steps per seed at most (the config's total_steps; default 100M; smoke 1,024)",
    )
    g.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="[ALGO:]NAME=VALUE",
        help="config override (for one algorithm with ALGO:), repeatable",
    )
    g = p.add_argument_group("peers")
    g.add_argument(
        "--brax-env", default=None, help="brax env of both peers (default walker2d; smoke fast)"
    )
    g.add_argument(
        "--brax-backend", default=None, help="brax physics backend (default: the env's own)"
    )
    g.add_argument(
        "--rejax-chunk-steps",
        type=int,
        default=None,
        help="rejax env steps per seed between evaluations (default 65,536; its config: 262,144)",
    )
    g.add_argument(
        "--sac-num-evals", type=int, default=200, help="brax SAC num_evals (notebook: 20)"
    )
    g.add_argument("--sac-seed-budget-s", type=float, default=None, help="default budget / seeds")
    g = p.add_argument_group("throughput")
    g.add_argument("--throughput-algo", default="td3")
    g.add_argument(
        "--throughput-envs",
        default=None,
        help="comma-separated (default 1024,4096; smoke 8); '' = skip",
    )
    g.add_argument(
        "--throughput-iters",
        type=int,
        default=None,
        help="iterations per timed chunk (default 200)",
    )
    g.add_argument("--throughput-seeds", type=int, default=1)
    g.add_argument(
        "--compile-cache",
        default=None,
        help="JAX compilation cache dir (default: a fresh temp dir)",
    )
    a = p.parse_args(argv)
    smoke = a.smoke
    defaults = {
        "budget_s": 4.0 if smoke else 60.0,
        "env": "cartpole-continuous" if smoke else "walker",
        "chunk_steps": 64 if smoke else 524_288,
        "max_steps": 1024 if smoke else 100_000_000,
        "brax_env": "fast" if smoke else "walker2d",
        "rejax_chunk_steps": 48 if smoke else 65_536,
        "throughput_envs": "8" if smoke else "1024,4096",
        "throughput_iters": 8 if smoke else 200,
        "eval_episodes": 2 if smoke else 128,
        "overhead_s": 0.0 if smoke else 60.0,
        "seeds": 2 if smoke else 5,
    }
    for k, v in defaults.items():
        if getattr(a, k) is None:
            setattr(a, k, v)
    a.algos = [x for x in a.algos.split(",") if x]
    a.peers = [] if a.peers in ("", "none") else [x for x in a.peers.split(",") if x]
    bad = [x for x in a.peers if x not in PEERS]
    if bad:
        p.error(f"--peers: unknown {bad}; valid: {', '.join(PEERS)}")
    try:
        a.throughput_envs = [int(x) for x in a.throughput_envs.split(",") if x]
    except ValueError:
        p.error(f"--throughput-envs expects comma-separated integers, got {a.throughput_envs!r}")
    for name in (
        "seeds",
        "eval_every",
        "eval_episodes",
        "chunk_steps",
        "max_steps",
        "rejax_chunk_steps",
        "sac_num_evals",
        "throughput_iters",
        "throughput_seeds",
    ):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(a, name)}")
    if a.budget_s <= 0 or (a.sac_seed_budget_s is not None and a.sac_seed_budget_s <= 0):
        p.error("budgets must be > 0")
    if a.sac_num_evals < 2:
        p.error("--sac-num-evals must be >= 2 (an evaluation after every epoch is the curve)")
    if a.tag is not None and not re.fullmatch(r"[\w.+-]+", a.tag):
        p.error(f"--tag may hold only letters, digits and . _ + -, got {a.tag!r}")
    return a


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.merge:
        for path in merge(args.merge, args.out, args.tag):
            print(path)
        return
    t_start = time.perf_counter()
    cache = args.compile_cache or tempfile.mkdtemp(prefix="walker-training-jax-cache-")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t_start:7.1f} s] {msg}", flush=True)

    # every config first: a bad value is refused before anything compiles
    try:
        ours = [(algo, *ours_config(algo, args.env, args)) for algo in args.algos]
        for n in args.throughput_envs:
            ours_config(
                args.throughput_algo,
                args.env,
                args,
                num_envs=n,
                chunk_steps=n * args.throughput_iters,
                max_steps=3 * n * args.throughput_iters,
                extra={"learning_starts": n},
            )
    except ValueError as e:
        sys.exit(f"walker/training.py: error: {e}")

    device = jax.devices()[0]
    date = datetime.date.today().isoformat()
    tag = args.tag or f"{_slug(device.device_kind)}_{date}" + ("_smoke" if args.smoke else "")
    result: dict[str, Any] = {
        "meta": {
            "device_kind": device.device_kind,
            "backend": jax.default_backend(),
            "date": date,
            "command": "python " + " ".join([os.path.relpath(__file__)] + (argv or sys.argv[1:])),
            "versions": _versions(),
            "seeds": args.seeds,
            "budget_s": args.budget_s,
            "smoke": args.smoke,
            "compile_cache": "fresh temp dir" if args.compile_cache is None else args.compile_cache,
        },
        "learners": [],
        "throughput": [],
        "skipped": [],
    }
    log(
        f"{device.device_kind}: {len(ours)} of ours, peers {args.peers or 'none'}, "
        f"{args.seeds} seeds, budget {args.budget_s:g} s each"
    )

    overheads = [args.overhead_s]  # seconds each section took beyond its budget (compile, eval)

    def section(name: str, budget: float, fn) -> None:
        left = args.deadline_s - (time.perf_counter() - t_start)
        if left < budget + max(overheads):
            result["skipped"].append(
                f"{name} ({left:.0f} s left of the {args.deadline_s:g} s deadline, "
                f"{budget + max(overheads):.0f} s expected)"
            )
            log(f"skipping {name}: {left:.0f} s left, {budget + max(overheads):.0f} s expected")
            return
        log(f"{name} ...")
        t = time.perf_counter()
        fn()
        overheads.append(time.perf_counter() - t - budget)
        gc.collect()
        for path in write_outputs(result, args.out, tag):
            log(f"  wrote {path}")

    for algo, spec, cfg in ours:
        section(
            f"ours-{algo}",
            args.budget_s,
            lambda a=algo, s=spec, c=cfg: result["learners"].append(run_ours(a, c, s, args, log)),
        )
    if "rejax-td3" in args.peers:
        section("rejax-td3", args.budget_s, lambda: result["learners"].append(run_rejax(args, log)))
    if "brax-sac" in args.peers:
        section(
            "brax-sac", args.budget_s, lambda: result["learners"].append(run_brax_sac(args, log))
        )
    if args.throughput_envs:
        section(
            "throughput",
            0.0,
            lambda: result["throughput"].extend(run_throughput(args.throughput_algo, args, log)),
        )
    result["meta"]["process_s"] = _r(time.perf_counter() - t_start, 1)
    for path in write_outputs(result, args.out, tag):
        log(f"wrote {path}")


if __name__ == "__main__":
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*deepcopy.*", category=RuntimeWarning)
        main()
