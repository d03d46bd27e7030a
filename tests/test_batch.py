"""BatchAutoReset equals vmap(AutoReset(env).step) on both of its paths (few resets gathered, or all)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.core import AutoReset
from jaxrl_ag.core.batch import BatchAutoReset


def _rollouts(name, batch, max_resets, steps, **overrides):
    env, params = jaxrl_ag.make(name, **overrides)
    per_env, batched = AutoReset(env), BatchAutoReset(env, batch, max_resets)
    space = env.action_space(params)

    def run(step_fn):
        keys = jax.random.split(jax.random.key(0), batch)
        obs, state = batched.reset(keys, params)

        def body(state, t):
            k_act, k_step = jax.random.split(jax.random.fold_in(jax.random.key(1), t))
            action = jax.vmap(space.sample)(jax.random.split(k_act, batch))
            ts = step_fn(jax.random.split(k_step, batch), state, action)
            return ts.state, (ts.obs, ts.reward, ts.done, ts.info["final_obs"])

        return jax.lax.scan(body, state, jnp.arange(steps))[1]

    ref = jax.jit(lambda: run(lambda k, s, a: jax.vmap(per_env.step, in_axes=(0, 0, 0, None))(k, s, a, params)))()
    out = jax.jit(lambda: run(lambda k, s, a: batched.step(k, s, a, params)))()
    return ref, out


@pytest.mark.parametrize("name, batch, max_resets, steps, overrides", [
    pytest.param("cartpole", 32, 2, 200, {}, marks=pytest.mark.optimized),
    pytest.param("croprow-gt", 8, 1, 60, {"planar": True}, marks=pytest.mark.slow),  # MJX: a minute to compile
])
def test_equals_per_env_autoreset_on_both_paths(name, batch, max_resets, steps, overrides):
    ref, out = _rollouts(name, batch, max_resets, steps, **overrides)
    done = np.asarray(ref[2]).sum(1)
    # both paths are taken: steps with 1..max_resets episode ends, and steps with more
    assert np.any((done >= 1) & (done <= max_resets)) and np.any(done > max_resets), done
    chex.assert_trees_all_equal_shapes(ref, out)
    for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(out), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_bad_sizes_rejected():
    env, _ = jaxrl_ag.make("cartpole")
    with pytest.raises(ValueError, match="max_resets"):
        BatchAutoReset(env, 8, 0)
    with pytest.raises(ValueError, match="max_resets"):
        BatchAutoReset(env, 8, 9)
    b = BatchAutoReset(env, 8, 2)
    with pytest.raises(ValueError, match="expects 8 keys"):
        b.step(jax.random.split(jax.random.key(0), 4), None, None)
