"""Train seeds of an off-policy or on-policy algorithm in chunks of log intervals, with a wall-clock limit.

The whole run is the algorithm's `Loop` (as `jaxrl-ag train` runs it), vmapped over seeds and advanced a
chunk of log intervals per jitted call, so that progress prints as it goes and a time-boxed job (a GPU slot)
stops cleanly between chunks with the state reached. No final evaluation: the callers evaluate the policy
where they need it (held-out weather years, named scenarios).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import jax
import numpy as np


def add_set_argument(ap: argparse.ArgumentParser) -> None:
    """`--set KEY=JSON` (repeatable): a Config field overridden, e.g. `--set gamma=0.995`."""
    ap.add_argument("--set", action="append", default=[], metavar="KEY=JSON",
                    help="override a Config field, e.g. --set gamma=0.995 --set 'actor_hidden=[256, 256]' "
                         "(env_params entries are merged into the preset's)")


def parse_set(ap: argparse.ArgumentParser, items: list[str]) -> dict[str, Any]:
    """The `--set` items as {field: value} (JSON lists as tuples); a malformed item is a usage error."""
    over: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--set {item!r}: expected KEY=JSON")
        try:
            over[key] = json.loads(value)
        except json.JSONDecodeError as e:
            ap.error(f"--set {item!r}: {e}")
        if isinstance(over[key], list):
            over[key] = tuple(over[key])
    return over


def train_seeds(algo: str, cfg: Any, seeds: int, seed: int = 0, time_limit_s: float = 0.0,
                chunks: int = 10, log=print, sequential: bool = False) -> dict[str, Any]:
    """Returns {"state": the vmapped train state, "metrics": {name: (seeds, logs_done)}, "logs_done",
    "env_steps", "train_s", "compile_s"}. `time_limit_s` > 0 stops before a chunk that would end past it
    (timed from after compilation; with `sequential`, per seed).

    `sequential=True` trains the seeds one after another with one compiled program (same keys as the
    vmapped run) and stacks the results: on jax 0.10.2's CPU backend the TD3 aircraft run vmapped over 2
    seeds never returned from its first chunk (threads idle on a futex; one seed runs), cause not found."""
    if sequential and seeds > 1:
        keys = jax.random.split(jax.random.key(seed), seeds)
        outs = [_train(algo, cfg, keys[i:i + 1], time_limit_s, chunks, log) for i in range(seeds)]
        logs = min(o["logs_done"] for o in outs)
        cut = [jax.tree.map(lambda x: x[:, :logs], o["metrics"]) for o in outs]
        return {"state": jax.tree.map(lambda *xs: jax.numpy.concatenate(xs),
                                      *[o["state"] for o in outs]),
                "metrics": {k: np.concatenate([c[k] for c in cut]) for k in cut[0]}, "logs_done": logs,
                "compile_s": outs[0]["compile_s"], "train_s": sum(o["train_s"] for o in outs),
                "env_steps": logs * cfg.env_steps // cfg.num_logs}
    return _train(algo, cfg, jax.random.split(jax.random.key(seed), seeds), time_limit_s, chunks, log)


def _train(algo: str, cfg: Any, keys: jax.Array, time_limit_s: float, chunks: int, log) -> dict[str, Any]:
    seeds = keys.shape[0]
    from jaxrl_ag.algos import get

    loop, _ = get(algo).make_loop(cfg)
    chunk = max(1, cfg.num_logs // chunks)
    run = jax.jit(jax.vmap(loop.run, in_axes=(0, None, None)), static_argnums=(2,))
    t0 = time.perf_counter()
    state = jax.jit(jax.vmap(loop.init))(keys)
    compiled = run.lower(state, 0, chunk).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    parts, done = [], 0
    while done < cfg.num_logs:
        n = min(chunk, cfg.num_logs - done)
        state, metrics = compiled(state, done) if n == chunk else run(state, done, n)
        metrics = jax.tree.map(np.asarray, metrics)
        parts.append(metrics)
        done += n
        elapsed = time.perf_counter() - t0
        ret = metrics["episode_return_sum"].sum(-1) / np.maximum(metrics["episodes"].sum(-1), 1)
        q = metrics["q_mean_sum"].sum(-1) / np.maximum(metrics["update_iters"].sum(-1), 1) \
            if "q_mean_sum" in metrics else np.full(seeds, np.nan)
        log(f"  {done}/{cfg.num_logs} logs, {elapsed:.0f} s: episode return per seed {np.round(ret, 1).tolist()}, "
            f"q {np.round(q, 1).tolist()}")
        if time_limit_s and done < cfg.num_logs and elapsed * (done + chunk) / done > time_limit_s:
            log(f"  stopping at {done}/{cfg.num_logs} logs: the next chunk would pass the time limit")
            break
    train_s = time.perf_counter() - t0
    metrics = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}
    return {"state": state, "metrics": metrics, "logs_done": done, "compile_s": compile_s, "train_s": train_s,
            "env_steps": done * cfg.env_steps // cfg.num_logs}
