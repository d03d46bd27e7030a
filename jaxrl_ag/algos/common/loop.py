"""The shape every training run shares: one `lax.scan` over log intervals of a `lax.scan` over iterations.

An algorithm supplies `init(key, hparams) -> state` and `iteration(state, it) -> (state, metrics)`, where `it`
is the global iteration index (an unbatched int32, so `lax.cond` on it stays a real branch when seeds are
vmapped). `Loop.run(state, start, n)` advances `n` log intervals from interval `start`; running 0..L in one
call or in pieces gives the same result, which is what checkpoint/resume relies on.

Per-iteration metrics are reduced per log interval: keys ending in `_sum` and the key `episodes` are summed,
everything else is averaged. `episode_return` = `episode_return_sum / episodes` (NaN where no episode ended).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_ag.algos.common.evaluate import ActFn, EvalResult, evaluate
from jaxrl_ag.core.env import Env

# XLA options for compiling a training run (DebugOptions fields). Our networks are a few 64-unit layers, where
# the choice of matmul kernel hardly matters, so compile time is spent elsewhere:
# - no GEMM autotuning (timing candidate cuBLAS/Triton kernels for each of the program's batched matmul shapes);
# - matmuls through cuBLAS, not Triton-generated kernels (Triton codegen is slow to compile);
# - LLVM at -O1 instead of -O3.
# Measured on one H200 (jax 0.11.2, benchmarks/training.py --xla ..., 16-seed PPO on cartpole, each in a fresh
# process, `benchmarks/results/training_NVIDIA_H200-compile.json`): compile 6.80 s with autotuning off alone,
# 6.02 s without Triton GEMMs as well, 5.89 s with -O1 too, the run unchanged (1.53 / 1.49 / 1.50 s). On the
# 2-core CPU, -O1 cut PPO's compile from 18.9 to 12.0 s and DQN's from 16.7 to 7.1 s at equal run time
# (-O0 made the runs 2-3x slower). Pass to `jax.jit(f).lower(...).compile(compiler_options=COMPILER_OPTIONS)`.
COMPILER_OPTIONS: dict[str, Any] = {
    "xla_gpu_autotune_level": 0,
    "xla_gpu_enable_triton_gemm": False,
    "xla_backend_optimization_level": 1,
}


@struct.dataclass
class Result:
    """What `train(key)` returns: the final train state, metrics per log interval, the final evaluation."""

    state: Any
    metrics: dict[str, jax.Array]
    eval: EvalResult


def _reduce(metrics: dict[str, jax.Array]) -> dict[str, jax.Array]:
    out = {}
    for k, v in metrics.items():
        out[k] = v.sum(0) if (k.endswith("_sum") or k == "episodes") else v.mean(0)
    if "episode_return_sum" in out:
        n = out["episodes"]
        out["episode_return"] = jnp.where(n > 0, out["episode_return_sum"] / jnp.maximum(n, 1), jnp.nan)
    if "episode_length_sum" in out:
        n = out["episodes"]
        out["episode_length"] = jnp.where(n > 0, out["episode_length_sum"] / jnp.maximum(n, 1), jnp.nan)
    return out


class _ProgressBar:
    """Host side of the progress callback: a tqdm bar on a terminal, silent otherwise (CI logs)."""

    def __init__(self, total: int, desc: str):
        self.total, self.desc, self.bar = total, desc, None

    def __call__(self, interval, metrics) -> None:
        if not sys.stderr.isatty():
            return
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, desc=self.desc, unit="log", leave=False)
        self.bar.n = int(interval) + 1
        ret = float(metrics.get("episode_return", float("nan")))
        self.bar.set_postfix_str(f"return {ret:7.1f}", refresh=False)
        self.bar.refresh()
        if self.bar.n >= self.total:
            self.bar.close()
            self.bar = None


@dataclass(frozen=True)
class Loop:
    init: Callable[[jax.Array, Any], Any]
    iteration: Callable[[Any, jax.Array], tuple[Any, dict[str, jax.Array]]]
    num_logs: int
    iters_per_log: int
    progress: bool = False
    desc: str = "train"

    @property
    def num_iters(self) -> int:
        return self.num_logs * self.iters_per_log

    def run(self, state: Any, start: int, n: int) -> tuple[Any, dict[str, jax.Array]]:
        """Advance log intervals start .. start+n-1. Returns the state and metrics stacked (n, ...)."""
        if not (0 <= start and n >= 0 and start + n <= self.num_logs):
            raise ValueError(f"intervals {start}..{start + n} outside 0..{self.num_logs}")
        bar = _ProgressBar(self.num_logs, self.desc) if self.progress else None

        def interval(state, log_idx):
            its = log_idx * self.iters_per_log + jnp.arange(self.iters_per_log, dtype=jnp.int32)
            state, metrics = jax.lax.scan(self.iteration, state, its)
            metrics = _reduce(metrics)
            if bar is not None:
                jax.debug.callback(bar, log_idx, {"episode_return": metrics.get("episode_return", jnp.nan)})
            return state, metrics

        return jax.lax.scan(interval, state, start + jnp.arange(n, dtype=jnp.int32))


def episode_metrics(info: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """Sums over the episodes that `EpisodeStats` reports as ended in `info` (any batch shape)."""
    done = info["episode_done"]
    return {
        "episode_return_sum": jnp.sum(jnp.where(done, info["episode_return"], 0.0)),
        "episode_length_sum": jnp.sum(jnp.where(done, info["episode_length"], 0)).astype(jnp.float32),
        "episodes": jnp.sum(done).astype(jnp.int32),
    }


def make_finish(env: Env, env_params: Any, act: ActFn, eval_episodes: int, env_steps_per_log: int,
                num_logs: int) -> Callable[[Any, dict[str, jax.Array]], Result]:
    """`finish(state, metrics) -> Result`: the final greedy evaluation of `state.params` and the env-step
    axis of the metrics. `state` needs `params` and `key`."""

    def finish(state: Any, metrics: dict[str, jax.Array]) -> Result:
        k_eval = jax.random.fold_in(state.key, 0xE7A1)
        result = evaluate(env, env_params, act, state.params, k_eval, eval_episodes)
        steps = (jnp.arange(1, num_logs + 1) * env_steps_per_log).astype(jnp.int32)
        return Result(state, {**metrics, "env_steps": steps[-metrics["episodes"].shape[0]:]}, result)

    return finish


def make_train_fn(loop: Loop, finish: Callable[[Any, dict[str, jax.Array]], Result]):
    """`train(key, hparams=None) -> Result`: a whole run, pure and jittable; vmap it over keys (and hparams)."""

    def train(key: jax.Array, hp: Any = None) -> Result:
        state = loop.init(key, hp)
        state, metrics = loop.run(state, 0, loop.num_logs)
        return finish(state, metrics)

    return train
