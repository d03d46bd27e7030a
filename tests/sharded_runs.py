"""Run by tests/test_sharding.py in a fresh process with 8 CPU devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=8`, which must be set before JAX starts).

For each algorithm named on the command line, with its `tiny` preset on 8 envs: the run with the env batch
split across 8 devices against the one-device run (max parameter difference, evaluation returns); the
split run cut at a checkpoint and resumed against the uncut split run; and 8 seeds split across the
devices against the same 8 seeds on one device; and the same cut and resume through `runs.train` (the
command line's path) with envs and with seeds split. Prints one JSON object.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile

import jax
import numpy as np

from jaxrl_ag.algos import get
from jaxrl_ag.algos.common import checkpoint, sharding


def _env_for(spec):
    try:
        spec.config(env="cartpole", **spec.presets["tiny"])
        return "cartpole"
    except ValueError:
        return "cartpole-continuous"


def _max_diff(a, b) -> float:
    return max(float(np.max(np.abs(np.asarray(x, np.float64) - np.asarray(y, np.float64))))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _leaves_equal(a, b) -> bool:
    def raw(x):
        return jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x

    return all(np.array_equal(np.asarray(raw(x)), np.asarray(raw(y)))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def check(name: str) -> dict:
    spec = get(name)
    tiny = dict(spec.presets["tiny"])
    tiny.update(num_envs=8, total_steps=tiny["total_steps"] * 8 // tiny["num_envs"], eval_episodes=4)
    if "batch_size" in tiny:
        tiny["batch_size"] = max(8, tiny["batch_size"])
    base = spec.config(env=_env_for(spec), **tiny)
    split = dataclasses.replace(base, devices=8)
    # The one-device reference is seed 0 of the 8 one-device seeds below (one program for both).
    keys = jax.random.split(jax.random.key(0), 8)
    key = keys[0]
    train = jax.jit(jax.vmap(spec.make_train(base)))
    a = train(keys)
    one = jax.tree.map(lambda x: x[0], a)
    many = jax.jit(spec.make_train(split))(key)
    out = {"param_max_diff": _max_diff(one.state.params, many.state.params),
           "eval_equal": bool(np.array_equal(np.asarray(one.eval.returns), np.asarray(many.eval.returns))),
           "obs_sharding": str(many.state.obs.sharding.spec) if hasattr(many.state, "obs") else ""}

    # Cut the split run at a checkpoint and resume it: the same state as the split run kept in memory
    # (both halves one compiled program; one scan against two is the one-device tests' business).
    loop, _ = spec.make_loop(split)
    run = jax.jit(loop.run, static_argnums=(2,))
    state0 = jax.jit(loop.init)(key)

    def rest_of_run(state):  # the intervals after the first, one a call of the same compiled chunk
        for i in range(1, loop.num_logs):
            state, _ = run(state, i, 1)
        return state

    first, _ = run(state0, 0, 1)
    uncut = rest_of_run(first)
    with tempfile.TemporaryDirectory() as d:
        path = checkpoint.save(f"{d}/ckpt", first)
        restored = checkpoint.restore(path, state0)
    resumed = rest_of_run(restored)
    out["resume_bit_identical"] = _leaves_equal(uncut, resumed)
    out["restored_sharding_kept"] = str(jax.tree.leaves(restored.env_state)[0].sharding) == str(
        jax.tree.leaves(first.env_state)[0].sharding)

    # Seeds split across devices: no cross-device sums, so the one-device result up to how XLA compiles
    # the two programs (TD3: 3.1e-6).
    b = train(jax.device_put(keys, sharding.seeds_sharding(8)))
    out["seeds_split_param_max_diff"] = _max_diff(a.state.params, b.state.params)
    out["seeds_split_eval_equal"] = bool(np.array_equal(np.asarray(a.eval.returns), np.asarray(b.eval.returns)))
    out.update(check_command_line_runs(name, tiny))
    return out


def check_command_line_runs(name: str, tiny: dict) -> dict:
    """`runs.train` (what `jaxrl-ag train --devices 8` and `--shard seeds` run): checkpointed at every
    interval of 2, stopped after the first and resumed, against the uncut run, with the env batch split
    and with 8 seeds split across the devices (each mode's runs share one compiled chunk)."""
    from jaxrl_ag import runs

    cfg = dict(tiny, num_logs=2)
    out = {}
    for label, overrides, seeds, shard_seeds in (("envs", {"devices": 8}, 1, 1), ("seeds", {}, 8, 8)):
        c = runs.build_config(name, _env_for(get(name)), {**cfg, **overrides})
        with tempfile.TemporaryDirectory() as d:
            common = dict(seeds=seeds, checkpoint_every=1, shard_seeds=shard_seeds, log=lambda *a: None)
            uncut = runs.train(name, c, out=f"{d}/uncut", **common)
            runs.train(name, c, out=f"{d}/cut", stop_after=1, **common)
            resumed = runs.train(name, c, out=f"{d}/cut", resume=True, **common)
            with open(f"{d}/uncut/metrics.csv") as f, open(f"{d}/cut/metrics.csv") as g:
                same_curve = f.read() == g.read()
        out[f"runs_{label}_resume_equal"] = bool(
            uncut["eval_return_mean_per_seed"] == resumed["eval_return_mean_per_seed"] and same_curve)
    return out


def main(argv: list[str]) -> None:
    assert len(jax.devices()) == 8, jax.devices()
    print(json.dumps({name: check(name) for name in argv}))


if __name__ == "__main__":
    main(sys.argv[1:])
