"""The gymnasium / gymnax / brax adapters, driven by the real consumers of each interface.

Consumers: Gymnasium's `check_env` and vector wrappers, Gymnasium's own `make_vec("CartPole-v1")` as the
reference for vector autoreset, Stable-Baselines3 PPO, gymnax's `CartPole-v1` and step logic, rejax PPO,
brax's training wrappers and brax PPO.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings
from functools import partial
from typing import Any

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.core import AutoReset, EpisodeStats, TimeLimit

CONTROLLER = np.array([0.1, 0.3, 1.0, 1.0])  # keeps CartPole-v1 up for 500 steps: push toward the fall


def controller_action(obs: np.ndarray) -> np.ndarray:
    return (obs @ CONTROLLER > 0).astype(np.int64)


# --------------------------------------------------------------------------------------------------------
# Packaging: lazy imports and error messages
# --------------------------------------------------------------------------------------------------------


def _run_python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)


def test_importing_core_does_not_import_peer_libraries():
    res = _run_python(
        """
        import sys
        import jaxrl_ag, jaxrl_ag.core, jaxrl_ag.core.adapters as ad
        assert callable(ad.__getattr__)
        bad = [m for m in ("gymnasium", "gymnax", "brax", "stable_baselines3") if m in sys.modules]
        assert not bad, bad
        print("ok")
        """
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


@pytest.mark.parametrize(
    "blocked, name, pip",
    [("gymnasium", "to_gymnasium", "gymnasium"), ("gymnax", "to_gymnax", "gymnax"), ("brax", "to_brax", "brax")],
)
def test_missing_peer_library_names_the_pip_package(blocked, name, pip):
    res = _run_python(
        f"""
        import sys
        sys.modules[{blocked!r}] = None  # makes `import {blocked}` raise ImportError
        from jaxrl_ag.core import adapters
        try:
            getattr(adapters, {name!r})
        except ImportError as e:
            print(e)
        else:
            raise SystemExit("no ImportError")
        """
    )
    assert res.returncode == 0, res.stderr
    assert f"pip install {pip}" in res.stdout


# --------------------------------------------------------------------------------------------------------
# Gymnasium: single env
# --------------------------------------------------------------------------------------------------------

# What Gymnasium's own CartPole-v1 gets from check_env too (its velocities are unbounded).
_ALLOWED_CHECK_ENV_WARNINGS = ("Box observation space minimum value is -infinity", "maximum value is infinity")


@pytest.mark.parametrize("name", ["cartpole", "cartpole-continuous"])
def test_check_env_single(name):
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from jaxrl_ag.core.adapters import to_gymnasium

    env, params = jaxrl_ag.make(name)
    adapter = to_gymnasium(env, params=params)
    assert isinstance(adapter, gymnasium.Env)
    assert adapter.metadata["render_modes"] == [] and adapter.render_mode is None
    assert adapter.observation_space.dtype == np.float32
    if name == "cartpole":
        assert adapter.action_space == gymnasium.spaces.Discrete(2)
    else:
        assert adapter.action_space == gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(adapter, skip_render_check=True)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in _ALLOWED_CHECK_ENV_WARNINGS)]
    assert not unexpected, unexpected


def test_single_env_replays_the_jax_env_exactly():
    """Same obs/reward/flags as env.reset/env.step driven with the documented key stream."""
    from jaxrl_ag.core.adapters import to_gymnasium

    env, params = jaxrl_ag.make("cartpole", max_steps=25)
    adapter = to_gymnasium(env, params=params)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    rng = np.random.default_rng(0)

    key = jax.random.key(7)
    key, sub = jax.random.split(key)
    ref_obs, ref_state = reset(sub, params)
    obs, info = adapter.reset(seed=7)
    assert info == {}
    np.testing.assert_array_equal(obs, np.asarray(ref_obs))
    episodes = 0
    for _ in range(120):
        a = int(rng.integers(2))
        obs, reward, terminated, truncated, info = adapter.step(np.int64(a))
        key, sub = jax.random.split(key)
        ts = step(sub, ref_state, a, params)
        ref_state = ts.state
        assert isinstance(obs, np.ndarray) and obs.dtype == np.float32 and obs.shape == (4,)
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
        np.testing.assert_array_equal(obs, np.asarray(ts.obs))
        assert reward == float(ts.reward)
        assert (terminated, truncated) == (bool(ts.terminated), bool(ts.truncated))
        assert int(info["invalid_action"]) == 0
        if terminated or truncated:
            episodes += 1
            obs, _ = adapter.reset()  # unseeded: continues the key stream
            key, sub = jax.random.split(key)
            ref_obs, ref_state = reset(sub, params)
            np.testing.assert_array_equal(obs, np.asarray(ref_obs))
    assert episodes >= 3
    # One compiled program each for reset and step (constant action dtype and shape).
    assert adapter._step_fn._cache_size() == 1 and adapter._reset_fn._cache_size() == 1


def test_single_env_actions_are_checked():
    import gymnasium

    from jaxrl_ag.core.adapters import to_gymnasium

    env, params = jaxrl_ag.make("cartpole")
    adapter = to_gymnasium(env, params=params)
    with pytest.raises(gymnasium.error.ResetNeeded):
        adapter.step(0)
    adapter.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        adapter.step(np.array([1]))
    with pytest.raises(ValueError, match="shape"):
        adapter.step(np.zeros((2, 2)))
    *_, info = adapter.step(5)  # out of range: the env replaces it by the neutral action and counts it
    assert int(info["invalid_action"]) == 1
    *_, info = adapter.step(True)
    assert int(info["invalid_action"]) == 0

    env, params = jaxrl_ag.make("cartpole-continuous")
    adapter = to_gymnasium(env, params=params)
    adapter.reset(seed=0)
    with pytest.raises(ValueError, match=r"expected shape \(1,\)"):
        adapter.step(0.5)
    *_, info = adapter.step(np.array([np.nan], np.float32))
    assert int(info["invalid_action"]) == 1
    with pytest.raises(ValueError, match="vector envs only"):
        to_gymnasium(env, autoreset_mode="same_step")
    with pytest.raises(ValueError, match="AutoReset"):
        to_gymnasium(AutoReset(env))


@pytest.mark.slow  # needs the `peers` extra (torch): `make test-all` installs it
def test_sb3_ppo_learns_on_single_env():
    stable_baselines3 = pytest.importorskip("stable_baselines3")
    import torch

    from jaxrl_ag.core.adapters import to_gymnasium

    torch.set_num_threads(1)
    env, params = jaxrl_ag.make("cartpole")
    adapter = to_gymnasium(env, params=params, seed=0)
    model = stable_baselines3.PPO("MlpPolicy", adapter, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256
    obs, _ = adapter.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    adapter.step(action)


# --------------------------------------------------------------------------------------------------------
# Gymnasium: vector env
# --------------------------------------------------------------------------------------------------------


def _drive(vec, steps: int, seed: int, rng: np.random.Generator) -> dict[str, Any]:
    """Step a vector env (Gymnasium's or ours) with a per-env policy; check NEXT_STEP autoreset on the way.

    Even sub-environments follow the balancing controller (episodes run into the 500-step limit), odd
    ones act at random (episodes terminate early). Returns our own per-episode counts and the episode
    statistics RecordEpisodeStatistics reported.
    """
    import gymnasium

    stats = gymnasium.wrappers.vector.RecordEpisodeStatistics(vec)
    n = vec.num_envs
    obs, _ = stats.reset(seed=seed)
    prev_done = np.zeros(n, bool)
    length, ret = np.zeros(n, int), np.zeros(n)
    ours, reported = [], []
    for _ in range(steps):
        actions = np.where(np.arange(n) % 2 == 0, controller_action(obs), rng.integers(0, 2, n))
        obs, reward, terminated, truncated, infos = stats.step(actions)
        assert obs.shape == (n, 4) and obs.dtype == np.float32
        assert reward.shape == (n,) and terminated.dtype == np.bool_ and truncated.dtype == np.bool_
        # The step after a done: the env resets, ignores the action, reward 0 and not done.
        assert np.all(reward[prev_done] == 0.0)
        assert not np.any(terminated[prev_done] | truncated[prev_done])
        assert np.all(np.abs(obs[prev_done]) <= 0.05)  # CartPole's reset distribution U(-0.05, 0.05)
        live = ~prev_done
        length[live] += 1
        ret[live] += reward[live]
        done = terminated | truncated
        for i in np.flatnonzero(done):
            ours.append((int(length[i]), float(ret[i]), bool(truncated[i] and not terminated[i])))
            length[i], ret[i] = 0, 0.0
        if "episode" in infos:
            for i in np.flatnonzero(infos["_episode"]):
                reported.append((int(infos["episode"]["l"][i]), float(infos["episode"]["r"][i])))
        else:
            assert not done.any()
        assert np.array_equal(infos.get("_episode", np.zeros(n, bool)), done)
        prev_done = done
    return {"ours": ours, "reported": reported}


def test_vector_next_step_autoreset_matches_gymnasium_sync_vector_env():
    import gymnasium
    from gymnasium.vector import AutoresetMode

    from jaxrl_ag.core.adapters import to_gymnasium

    n, steps = 4, 1100
    reference = gymnasium.make_vec("CartPole-v1", num_envs=n, vectorization_mode="sync")
    env, params = jaxrl_ag.make("cartpole")
    ours = to_gymnasium(env, num_envs=n, params=params)
    assert ours.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert reference.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert ours.single_observation_space == reference.single_observation_space
    assert ours.single_action_space == reference.single_action_space
    assert ours.observation_space == reference.observation_space
    assert ours.action_space == reference.action_space

    results = {}
    for label, vec in (("gymnasium", reference), ("jaxrl_ag", ours)):
        out = _drive(vec, steps, seed=0, rng=np.random.default_rng(1))
        lengths = [ep[0] for ep in out["ours"]]
        assert max(lengths) == 500 and all(1 <= ln <= 500 for ln in lengths), label
        # Every episode reaching the limit is truncated, none before it.
        assert all(trunc == (ln == 500) for ln, _, trunc in out["ours"]), label
        assert out["reported"] == [(ln, r) for ln, r, _ in out["ours"]], label  # RecordEpisodeStatistics agrees
        results[label] = out
    # Controller envs: 2 full 500-step episodes each (500 + 1 autoreset step + 500 <= 1100) in both.
    for label, out in results.items():
        assert sum(1 for ln, _, trunc in out["ours"] if trunc) == 4, label
    reference.close()


def _select(mask: jax.Array, a: Any, b: Any) -> Any:
    """Per sub-env `where(mask, a, b)` over batched pytrees."""
    return jax.tree.map(lambda x, y: jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y), a, b)


@pytest.mark.optimized
def test_vector_replays_the_jax_env_exactly():
    """NEXT_STEP vector obs are exactly those of env.reset/env.step on the batch, with the documented keys.

    The reference steps the batch with `jit(vmap(env.step))`: XLA's vectorised code for a batch may differ
    in the last bit from its scalar code for one env (seen: 1 ulp in x_dot), so the exact comparison is
    against the same batched computation; per-env unbatched stepping is compared to 1e-6.
    """
    from jaxrl_ag.core.adapters import to_gymnasium

    n = 3
    env, params = jaxrl_ag.make("cartpole", max_steps=15)
    vec = to_gymnasium(env, num_envs=n, params=params)
    v_reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    v_step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    rng = np.random.default_rng(3)

    key = jax.random.key(11)
    key, sub = jax.random.split(key)
    keys = jax.random.split(sub, n)
    ref_obs, ref_state = v_reset(keys, params)
    single = [reset(keys[i], params) for i in range(n)]
    obs, infos = vec.reset(seed=11)
    assert infos == {}
    np.testing.assert_array_equal(obs, np.asarray(ref_obs))
    np.testing.assert_array_equal(obs, np.stack([np.asarray(o) for o, _ in single]))
    single_states = [s for _, s in single]
    autoreset = np.zeros(n, bool)
    for _ in range(100):
        actions = rng.integers(0, 2, n)
        obs, reward, terminated, truncated, infos = vec.step(actions)
        key, sub = jax.random.split(key)
        keys = jax.random.split(sub, n)
        ts = v_step(keys, ref_state, jnp.asarray(actions, jnp.int32), params)
        r_obs, r_state = v_reset(keys, params)
        m = jnp.asarray(autoreset)
        ref_state = _select(m, r_state, ts.state)
        np.testing.assert_array_equal(obs, np.asarray(_select(m, r_obs, ts.obs)))
        np.testing.assert_array_equal(reward, np.where(autoreset, 0.0, np.asarray(ts.reward)))
        np.testing.assert_array_equal(terminated, np.asarray(ts.terminated) & ~autoreset)
        np.testing.assert_array_equal(truncated, np.asarray(ts.truncated) & ~autoreset)
        if "_x" in infos:
            np.testing.assert_array_equal(infos["_x"], ~autoreset)
            np.testing.assert_array_equal(infos["x"], np.where(autoreset, 0.0, np.asarray(ts.info["x"])))
        else:
            assert autoreset.all()
        for i in range(n):  # and each sub-env against the unbatched env
            if autoreset[i]:
                o, single_states[i] = reset(keys[i], params)
                r, te, tr = 0.0, False, False
            else:
                t1 = step(keys[i], single_states[i], actions[i], params)
                o, single_states[i] = t1.obs, t1.state
                r, te, tr = float(t1.reward), bool(t1.terminated), bool(t1.truncated)
            np.testing.assert_allclose(obs[i], np.asarray(o), rtol=1e-6, atol=1e-7)
            assert (reward[i], terminated[i], truncated[i]) == (r, te, tr)
        autoreset = terminated | truncated
    chex.assert_shape(vec.state.env_state.x, (n,))
    assert vec._step_fn._cache_size() == 1


def test_vector_with_gymnasium_wrappers():
    import gymnasium

    from jaxrl_ag.core.adapters import to_gymnasium

    n = 8
    env, params = jaxrl_ag.make("cartpole-continuous")
    vec = to_gymnasium(env, num_envs=n, params=params, seed=5)
    wrapped = gymnasium.wrappers.vector.RecordEpisodeStatistics(gymnasium.wrappers.vector.NormalizeObservation(vec))
    wrapped.action_space.seed(0)
    obs, _ = wrapped.reset()
    episodes = 0
    for _ in range(300):
        obs, reward, terminated, truncated, infos = wrapped.step(wrapped.action_space.sample())
        chex.assert_shape(obs, (n, 4))
        assert np.all(np.isfinite(obs))
        if "episode" in infos:
            episodes += int(infos["_episode"].sum())
            assert np.all(infos["episode"]["l"][infos["_episode"]] >= 1)
    assert episodes == len(wrapped.length_queue) > 10
    assert abs(float(np.mean(obs))) < 2.0  # normalised


def test_vector_same_step_and_disabled_modes():
    from gymnasium.vector import AutoresetMode

    from jaxrl_ag.core.adapters import to_gymnasium

    n = 4
    env, params = jaxrl_ag.make("cartpole", max_steps=12)
    vec = to_gymnasium(env, num_envs=n, params=params, autoreset_mode="same_step")
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    # (Not through RecordEpisodeStatistics: Gymnasium 1.3's counts the step after a done as the autoreset
    # step whatever the mode, so under SAME_STEP it reports every episode after the first one step short,
    # for its own SyncVectorEnv as well.)
    v_reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))
    v_step = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))
    # AutoReset's rule: the step key itself where the dynamics ignore it (cartpole), else fold_in.
    assert env.deterministic_step
    reset_keys = lambda keys: keys  # noqa: E731
    obs, _ = vec.reset(seed=2)
    key = jax.random.key(2)
    key, sub = jax.random.split(key)
    ref_obs, states = v_reset(jax.random.split(sub, n), params)
    np.testing.assert_array_equal(obs, np.asarray(ref_obs))
    lengths = np.zeros(n, int)
    finished = 0
    for _ in range(60):
        obs, reward, terminated, truncated, infos = vec.step(np.ones(n, np.int64))
        key, sub = jax.random.split(key)
        keys = jax.random.split(sub, n)
        ts = v_step(keys, states, jnp.ones(n, jnp.int32), params)
        r_obs, r_state = v_reset(reset_keys(keys), params)
        done = terminated | truncated
        np.testing.assert_array_equal(done, np.asarray(ts.done))
        states = _select(jnp.asarray(done), r_state, ts.state)
        lengths += 1
        assert np.all(reward == 1.0)  # every step is a real step in SAME_STEP mode
        for i in range(n):
            if done[i]:
                assert infos["_final_obs"][i] and infos["_final_info"][i]
                np.testing.assert_array_equal(infos["final_obs"][i], np.asarray(ts.obs[i]))
                np.testing.assert_array_equal(obs[i], np.asarray(r_obs[i]))
                assert lengths[i] <= 12 and (truncated[i] == (lengths[i] == 12))
                lengths[i] = 0
                finished += 1
            else:
                np.testing.assert_array_equal(obs[i], np.asarray(ts.obs[i]))
                assert "_final_obs" not in infos or not infos["_final_obs"][i]
    assert finished >= n

    vec = to_gymnasium(env, num_envs=n, params=params, autoreset_mode=AutoresetMode.DISABLED)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    vec.reset(seed=0)
    done = np.zeros(n, bool)
    actions = np.array([0, 0, 1, 1])
    while not done.all():
        last_obs, _, terminated, truncated, _ = vec.step(actions)
        done = terminated | truncated
        if done.any() and not done.all():
            with pytest.raises(ValueError, match="reset_mask"):
                vec.step(actions)
            obs, _ = vec.reset(options={"reset_mask": done})
            assert np.all(np.abs(obs[done]) <= 0.05)
            np.testing.assert_array_equal(obs[~done], last_obs[~done])  # the others are untouched
            break
    else:
        raise AssertionError("all sub-environments finished at the same step")
    vec.step(actions)
    with pytest.raises(ValueError, match=r"expected shape \(4,\)"):
        vec.step(np.zeros(3, np.int64))
    with pytest.raises(ValueError, match="autoreset_mode"):
        to_gymnasium(env, num_envs=2, autoreset_mode="sometimes")


# --------------------------------------------------------------------------------------------------------
# gymnax
# --------------------------------------------------------------------------------------------------------


def _gymnax_v1_step(self, key, state, action, params=None):
    """`gymnax.environments.environment.Environment.step` of gymnax 1.0.1 (Apache-2.0), verbatim but for
    the decorator, used to check the adapter's >= 1.0 branch while gymnax 0.0.9 is installed."""
    if params is None:
        params = self.default_params

    # Step
    key_step, key_reset = jax.random.split(key)
    obs_st, state_st, reward, terminated, info = self.step_env(key_step, state, action, params)
    truncated = self.is_truncated(state_st, params)
    done = jnp.logical_or(terminated, truncated)
    obs_re, state_re = self.reset_env(key_reset, params)

    # Auto-reset environment based on termination
    state = jax.tree.map(lambda x, y: jax.lax.select(done, x, y), state_re, state_st)
    obs = jax.tree.map(
        lambda reset_leaf, step_leaf: jax.lax.select(done, reset_leaf, step_leaf),
        obs_re,
        obs_st,
    )
    info = {
        **info,
        "terminated": terminated,
        "truncated": truncated,
        "final_observation": obs_st,
    }
    return obs, state, reward, terminated, truncated, info


def test_gymnax_adapter_interface():
    from importlib.metadata import version

    from gymnax.environments import environment, spaces

    from jaxrl_ag.core.adapters import to_gymnax
    from jaxrl_ag.core.adapters.gymnax_adapter import GYMNAX_STEP_RETURNS_TRUNCATED, gymnax_step_returns_truncated

    installed_v1 = int(version("gymnax").split(".")[0]) >= 1
    assert GYMNAX_STEP_RETURNS_TRUNCATED == installed_v1

    class V1Like:  # gymnax 1.0.1's signature of Environment.step
        def step(
            self, key, state, action, params=None
        ) -> tuple[jax.Array, Any, jax.Array, jax.Array, jax.Array, dict[Any, Any]]:
            raise NotImplementedError

    assert gymnax_step_returns_truncated(V1Like)
    assert not gymnax_step_returns_truncated(type("V0Like", (), {}))

    env, params = jaxrl_ag.make("cartpole", max_steps=77)
    gx = to_gymnax(env, params)
    assert isinstance(gx, environment.Environment)
    gp = gx.default_params
    assert gp.env_params is params and gp.max_steps_in_episode == 77
    assert isinstance(gx.action_space(gp), spaces.Discrete) and gx.action_space(gp).n == 2
    obs_space = gx.observation_space(gp)
    assert isinstance(obs_space, spaces.Box) and obs_space.shape == (4,)
    assert gx.num_actions == 2 and gx.name == "cartpole"
    assert to_gymnax(TimeLimit(env.unwrapped, max_steps=9)).default_params.max_steps_in_episode == 9

    cont, cparams = jaxrl_ag.make("cartpole-continuous")
    gxc = to_gymnax(EpisodeStats(cont), cparams)
    assert isinstance(gxc.action_space(), spaces.Box) and gxc.num_actions == 1
    np.testing.assert_array_equal(gxc.action_space().low, [-1.0])
    with pytest.raises(ValueError, match="time limit"):
        to_gymnax(env.unwrapped)
    with pytest.raises(ValueError, match="AutoReset"):
        to_gymnax(AutoReset(env))

    obs, state = gx.reset(jax.random.PRNGKey(0), gp)
    out = gx.step(jax.random.PRNGKey(1), state, 1, gp)
    assert len(out) == (6 if installed_v1 else 5)
    info = out[-1]
    assert {"discount", "truncated", "invalid_action"} <= set(info)
    chex.assert_shape(out[0], (4,))
    chex.assert_type([out[2], info["discount"]], [jnp.float32, jnp.float32])


def test_gymnax_adapter_matches_gymnax_cartpole():
    """From the same (mapped) states and keys, gymnax's CartPole-v1 and the adapter agree step by step,
    through gymnax's own autoreset, terminations and truncations."""
    import gymnax

    from jaxrl_ag.core.adapters import to_gymnax
    from jaxrl_ag.core.adapters.gymnax_adapter import GymnaxState
    from jaxrl_ag.core.wrappers import TimeLimit, TimeLimitState
    from jaxrl_ag.envs.cartpole import CartPole, CartPoleState

    class GymnaxResetCartPole(CartPole):
        """Our cartpole with gymnax's reset draw (ours takes its 4 uniforms from 2 hashes instead of 4), so
        that the comparison below can be exact through resets too."""

        def reset_env(self, key, params):
            s = jax.random.uniform(key, (4,), minval=-0.05, maxval=0.05)
            state = CartPoleState(s[0], s[1], s[2], s[3], jnp.zeros((), bool))
            return state.obs, state

    limit = 40
    ref, ref_params = gymnax.make("CartPole-v1")
    ref_params = ref_params.replace(max_steps_in_episode=limit)
    _, params = jaxrl_ag.make("cartpole", max_steps=limit)
    env = TimeLimit(GymnaxResetCartPole())
    gx = to_gymnax(env, params, legacy_done=True)
    gp = gx.default_params
    false = jnp.zeros((), bool)

    def mapped(s):
        inner = CartPoleState(s.x, s.x_dot, s.theta, s.theta_dot, false)
        return GymnaxState(TimeLimitState(inner, jnp.asarray(s.time, jnp.int32)), false, false)

    @partial(jax.jit, static_argnums=1)
    def run(key, steps):
        k0, key = jax.random.split(key)
        _, rs = ref.reset(k0, ref_params)

        def body(carry, k):
            rs, os = carry
            ka, ks = jax.random.split(k)
            a = jax.random.randint(ka, (), 0, 2)
            r_obs, rs, r_rew, r_done, _ = ref.step(ks, rs, a, ref_params)
            o_obs, os, o_rew, o_done, o_info = gx.step(ks, os, a, gp)
            return (rs, os), (r_obs, r_rew, r_done, rs.time, o_obs, o_rew, o_done, os.env_state.time, o_info)

        return jax.lax.scan(body, (rs, mapped(rs)), jax.random.split(key, steps))[1]

    r_obs, r_rew, r_done, r_time, o_obs, o_rew, o_done, o_time, o_info = jax.device_get(run(jax.random.PRNGKey(1), 400))
    np.testing.assert_array_equal(o_obs, r_obs)
    np.testing.assert_array_equal(o_rew, r_rew)
    np.testing.assert_array_equal(o_done, r_done)
    np.testing.assert_array_equal(o_time, r_time)
    assert r_done.sum() >= 10 and o_info["truncated"].sum() >= 1  # both kinds of episode end occurred
    np.testing.assert_array_equal(o_info["discount"], 1.0 - (o_done & ~o_info["truncated"]))


def test_gymnax_adapter_v1_semantics():
    """With gymnax >= 1.0's step logic: `terminated` from step_env, truncation from is_truncated."""
    from jaxrl_ag.core.adapters import to_gymnax

    limit = 20
    env, params = jaxrl_ag.make("cartpole", max_steps=limit)
    gx = to_gymnax(env, params, legacy_done=False)
    gp = gx.default_params
    step = jax.jit(partial(_gymnax_v1_step, gx))
    obs, state = gx.reset(jax.random.PRNGKey(0), gp)
    length, n_trunc, n_term = 0, 0, 0
    for t in range(300):
        a = int(obs[2] + obs[3] > 0) if t % 60 < 30 else 1  # mostly balance, sometimes push it over
        obs, state, reward, terminated, truncated, info = step(jax.random.PRNGKey(t), state, a, gp)
        length += 1
        assert bool(truncated) == (length == limit) and length <= limit
        assert bool(info["truncated"]) == bool(truncated)
        assert float(info["discount"]) == 1.0 - float(terminated)
        if terminated or truncated:
            assert int(state.env_state.time) == 0 and not bool(state.truncated)  # autoreset by gymnax
            n_trunc += bool(truncated)
            n_term += bool(terminated)
            length = 0
    assert n_trunc >= 3 and n_term >= 1


def test_rejax_ppo_trains_on_gymnax_adapter():
    pytest.importorskip("rejax")
    from rejax import PPO

    from jaxrl_ag.core.adapters import to_gymnax

    env, params = jaxrl_ag.make("cartpole")
    gx_env = to_gymnax(env, params)
    gx_params = gx_env.default_params
    algo = PPO.create(env=gx_env, env_params=gx_params, total_timesteps=2048, num_envs=4, num_steps=64, eval_freq=1024)
    _, (lengths, returns) = jax.jit(algo.train)(jax.random.PRNGKey(0))
    chex.assert_shape([lengths, returns], (3, 128))  # initial evaluation + 2 during training
    assert np.all(np.isfinite(np.asarray(returns)))
    assert np.all((np.asarray(lengths) >= 1) & (np.asarray(lengths) <= 500))
    np.testing.assert_array_equal(np.asarray(returns), np.asarray(lengths))  # reward 1 per step


# --------------------------------------------------------------------------------------------------------
# brax
# --------------------------------------------------------------------------------------------------------


def test_device_put_replicated_shim():
    from jaxrl_ag.core.adapters.brax_adapter import device_put_replicated, install_device_put_replicated_shim

    tree = {"a": jnp.arange(3.0), "b": 2, "k": jax.random.PRNGKey(0)}
    out = device_put_replicated(tree, jax.local_devices()[:1])
    chex.assert_shape([out["a"], out["b"], out["k"]], [(1, 3), (1,), (1, 2)])
    np.testing.assert_array_equal(out["a"][0], tree["a"])
    assert out["a"].addressable_shards[0].data.shape == (1, 3)
    assert jax.pmap(lambda x: x * 2)(out["a"]).shape == (1, 3)
    install_device_put_replicated_shim()
    assert hasattr(jax, "device_put_replicated")
    assert install_device_put_replicated_shim() is False  # idempotent
    with pytest.raises(ValueError):
        device_put_replicated(tree, [])


def test_brax_adapter_interface():
    from brax.envs.base import Env as BraxEnv

    from jaxrl_ag.core.adapters import to_brax

    env, params = jaxrl_ag.make("cartpole-continuous")
    be = to_brax(env, params)
    assert isinstance(be, BraxEnv)
    assert (be.observation_size, be.action_size, be.backend, be.episode_length) == (4, 1, "jaxrl_ag", 500)
    assert be.env is env.unwrapped  # the TimeLimit is brax's EpisodeWrapper's job
    state = jax.jit(be.reset)(jax.random.PRNGKey(0))
    assert isinstance(state.pipeline_state, type(env.unwrapped.reset(jax.random.PRNGKey(0), params)[1]))
    nxt = jax.jit(be.step)(state, jnp.array([0.5]))
    assert jax.tree.structure(nxt) == jax.tree.structure(state)  # scan/where-compatible
    chex.assert_shape([nxt.obs, nxt.reward, nxt.done], [(4,), (), ()])
    chex.assert_type([nxt.reward, nxt.done, nxt.info["truncation"]], jnp.float32)
    assert not np.array_equal(nxt.info["rng"], state.info["rng"])
    # The step is that of the env itself, driven by the key in info["rng"].
    key, _ = jax.random.split(state.info["rng"])
    ts = env.unwrapped.step(key, state.pipeline_state, jnp.array([0.5]), params)
    # Two different compiled programs may contract a*b+c into an FMA differently: equal to float32 rounding.
    np.testing.assert_allclose(nxt.obs, ts.obs, rtol=1e-6, atol=1e-8)

    discrete, dparams = jaxrl_ag.make("cartpole")
    with pytest.raises(ValueError, match="continuous"):
        to_brax(discrete, dparams)
    with pytest.raises(ValueError, match="TimeLimit"):
        to_brax(EpisodeStats(env), params)
    with pytest.raises(ValueError, match="AutoReset"):
        to_brax(AutoReset(env.unwrapped), params)


def test_brax_training_wrappers_drive_the_adapter():
    """brax's own EpisodeWrapper + AutoResetWrapper + VmapWrapper (`training.wrap`) over the adapter."""
    from brax.envs.wrappers import training

    from jaxrl_ag.core.adapters import to_brax

    n, episode_length, steps = 8, 15, 300
    env, params = jaxrl_ag.make("cartpole-continuous")
    wrapped = training.wrap(to_brax(env, params), episode_length=episode_length)

    def run(key):
        k0, key = jax.random.split(key)
        state = wrapped.reset(jax.random.split(k0, n))

        def body(state, k):
            # Half the envs push nothing (the pole stays up > 15 steps), the others push at random, hard
            # enough to topple it within 15 steps.
            action = jnp.sign(jax.random.uniform(k, (n, 1), minval=-0.2, maxval=1.0))
            action = action.at[: n // 2].set(0.0)
            state = wrapped.step(state, action)
            return state, (state.done, state.info["truncation"], state.info["steps"], state.obs, state.reward)

        return state, jax.lax.scan(body, state, jax.random.split(key, steps))[1]

    first, (done, trunc, steps_, obs, reward) = jax.jit(run)(jax.random.PRNGKey(0))
    done, trunc, steps_, obs, reward = map(np.asarray, (done, trunc, steps_, obs, reward))
    chex.assert_shape([done, trunc, steps_], (steps, n))
    assert np.all(steps_ <= episode_length) and np.all(reward == 1.0)
    # Truncation only when the step count reaches episode_length, which always ends the episode.
    assert np.all(steps_[trunc == 1.0] == episode_length)
    assert np.all(done[steps_ == episode_length] == 1.0)
    np.testing.assert_array_equal(trunc[:, : n // 2], (steps_[:, : n // 2] == episode_length).astype(np.float32))
    assert trunc[:, : n // 2].sum() == (n // 2) * (steps // episode_length)
    assert np.any((done == 1.0) & (trunc == 0.0))  # the pushed poles fall: terminations
    # AutoResetWrapper restarts from the episode's first observation.
    reset_obs = np.asarray(
        training.wrap(to_brax(env, params), episode_length=episode_length)
        .reset(jax.random.split(jax.random.split(jax.random.PRNGKey(0))[0], n))
        .obs
    )
    rows, cols = np.nonzero(done == 1.0)
    np.testing.assert_array_equal(obs[rows, cols], reset_obs[cols])


@pytest.mark.slow  # brax's PPO compiles for a minute on 2 cores; the rejax and Gymnasium adapters run in make test
def test_brax_ppo_trains_on_brax_adapter():
    pytest.importorskip("brax")
    from brax.training.agents.ppo import train as ppo

    from jaxrl_ag.core.adapters import to_brax

    env, params = jaxrl_ag.make("cartpole-continuous")
    brax_env = to_brax(env, params)  # also installs the device_put_replicated shim on jax >= 0.10
    progress = []
    _, _, metrics = ppo.train(
        environment=brax_env,
        num_timesteps=2048,
        episode_length=100,
        num_envs=8,
        batch_size=8,
        unroll_length=8,
        num_minibatches=4,
        num_updates_per_batch=1,
        num_evals=2,
        num_eval_envs=8,
        seed=0,
        progress_fn=lambda step, m: progress.append(step),
    )
    assert len(progress) == 2
    assert np.isfinite(float(metrics["eval/episode_reward"])) and float(metrics["eval/episode_reward"]) >= 1
    assert all(np.all(np.isfinite(np.asarray(v))) for v in metrics.values())
    assert float(metrics["eval/episode_invalid_action"]) == 0.0
