"""The throughput harness: it really steps the envs, reports sane numbers, and times the peers the same way."""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag import throughput as tp

B, STEPS = 8, 40


def _check_row(row, impl, batch, steps):
    assert set(tp.FIELDS) <= set(row)
    assert row["impl"] == impl and row["batch_size"] == batch and row["num_steps"] == steps
    for k in ("run_s", "run_s_median", "steps_per_s", "steps_per_s_median"):
        assert math.isfinite(row[k]) and row[k] > 0, (k, row[k])
    assert math.isfinite(row["compile_s"]) and row["compile_s"] >= 0
    assert row["steps_per_s"] == pytest.approx(batch * steps / row["run_s"])
    assert row["run_s"] <= row["run_s_median"]
    assert row["device"] and row["backend"] and row["jax_version"] == jax.__version__


def test_ours_runs_and_steps_every_env():
    row = tp.env_throughput("cartpole", B, STEPS, repeats=2)
    _check_row(row, tp.OURS, B, STEPS)
    assert row["env"] == "cartpole" and row["scan_length"] == STEPS and row["chunks"] == 1
    # CartPole pays 1 on every step, including the one on which the pole falls; with AutoReset the next
    # step starts a fresh episode (state.terminated is False again), so every step of every env pays 1.
    assert row["total_reward"] == B * STEPS
    # A random policy drops the pole in ~20 steps: episodes ended and were reset inside the scan.
    assert row["episodes"] >= B


def test_harness_matches_a_plain_loop():
    """The jitted scan does exactly: split the key, sample per env, step per env, accumulate."""
    fns = tp.jaxrl_fns("cartpole")
    batch, n = 64, 6
    init, run = tp.make_runner(fns, batch, n, unroll=2)
    carry0 = jax.jit(init)(jax.random.key(3))
    out = jax.jit(run)(carry0, jnp.int32(2))

    key, state, _, reward_sum, episodes = carry0
    env, params = jaxrl_ag.make("cartpole")
    env = jaxrl_ag.AutoReset(env)
    space = env.action_space(params)

    @jax.jit
    def one_step(key, state):
        key, k_act, k_step = jax.random.split(key, 3)
        action = jax.vmap(space.sample)(jax.random.split(k_act, batch))
        ts = jax.vmap(lambda k, s, a: env.step(k, s, a, params))(jax.random.split(k_step, batch), state, action)
        return key, ts

    for _ in range(2 * n):  # step by step from Python
        key, ts = one_step(key, state)
        state = ts.state
        reward_sum = reward_sum + ts.reward
        episodes = episodes + ts.done.astype(jnp.int32)
    np.testing.assert_allclose(np.asarray(out[2]), np.asarray(ts.obs), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(out[3]), np.asarray(reward_sum))
    np.testing.assert_array_equal(np.asarray(out[4]), np.asarray(episodes))
    np.testing.assert_array_equal(np.asarray(out[3]), 2 * n)
    assert int(np.asarray(episodes).sum()) > 0, "no episode ended: the autoreset path was not exercised"


def test_calibrated_chunks_multiply_the_scan():
    row = tp.env_throughput("cartpole", 4, 16, repeats=1, min_run_s=0.02)
    assert row["scan_length"] == 16 and row["chunks"] >= 1
    assert row["num_steps"] == 16 * row["chunks"]
    assert row["total_reward"] == 4 * row["num_steps"]


def test_gymnax_peer_uses_the_same_harness():
    pytest.importorskip("gymnax")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnax asks for int64 without x64
        row = tp.gymnax_throughput("CartPole-v1", B, STEPS, repeats=2, env="cartpole")
    _check_row(row, "gymnax", B, STEPS)
    assert row["env"] == "cartpole"
    # gymnax's reward is 1 - (previous state terminal); its step resets on done, so also 1 per step.
    assert row["total_reward"] == B * STEPS
    assert row["episodes"] >= B


def test_gymnasium_numpy_peer():
    pytest.importorskip("gymnasium")
    row = tp.gymnasium_throughput("CartPole-v1", 4, 25, repeats=2, env="cartpole")
    _check_row(row, "gymnasium-numpy", 4, 25)
    assert row["backend"] == "numpy"
    # Next-step autoreset: the step after an episode's end is a reset step that pays 0.
    assert 0 < row["total_reward"] <= 4 * 25


def test_scan_length_schedule_and_ratios():
    lengths = [tp.scan_length_for(b) for b in tp.DEFAULT_BATCH_SIZES]
    assert lengths == sorted(lengths, reverse=True)
    assert min(lengths) == 16 and max(lengths) == 1024
    rows = [
        {"env": "cartpole", "impl": tp.OURS, "batch_size": 16, "steps_per_s": 3.0},
        {"env": "cartpole", "impl": "gymnax", "batch_size": 16, "steps_per_s": 2.0},
        {"env": "cartpole", "impl": "gymnax", "batch_size": 256, "steps_per_s": 2.0},
    ]
    assert tp.speed_ratios(rows) == [("cartpole", 16, 1.5)]


def test_bad_arguments():
    with pytest.raises(ValueError):
        tp.env_throughput("cartpole", 0, 10)
    with pytest.raises(ValueError, match="unknown environment"):
        tp.env_throughput("cartpol", 1, 10)
