"""The walker against Gymnasium's own Walker2d-v5 (MuJoCo C, float64), and its side of the env contract.

MJX compiles slowly on a CPU, so every MJX run here goes through one jitted program, `rollout`: B envs of
`AutoReset(TimeLimit(walker))`, a dynamic number of steps (at most T) from a given state, params and
actions as arguments.
"""

from __future__ import annotations

import os
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mujoco.mjx")
pytest.importorskip("imageio")  # gymnasium.envs.mujoco imports it

import jaxrl_ag  # noqa: E402
from jaxrl_ag.core import AutoReset  # noqa: E402
from jaxrl_ag.core.wrappers import TimeLimitState  # noqa: E402
from jaxrl_ag.envs import walker as W  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
import walker_reference as ref  # noqa: E402  (tests/ is on sys.path under pytest)

B, T = 100, 80  # envs, most steps per rollout call (random-action episodes last 7-70 steps)
TOL = 1e-3
ENV, PARAMS = jaxrl_ag.make("walker")
WRAPPED = AutoReset(ENV)
REC = ("obs", "final_obs", "reward", "terminated", "truncated", "invalid_action", "reward_forward", "reward_ctrl",
       "reward_survive")


@jax.jit
def rollout(params, state, actions, keys, n_steps, until_all_ended):
    """At most `n_steps` (<= T) steps of the B envs from `state` under `actions` (T, B, 6) with step keys (T, B);
    with `until_all_ended`, fewer: until every env has ended an episode. Returns per-step records (T, B, ...)
    of REC and of the returned state's qpos and qvel (zeros after the last step taken)."""
    ts0 = jax.eval_shape(lambda: jax.vmap(WRAPPED.step, in_axes=(0, 0, 0, None))(keys[0], state, actions[0], params))
    pick = lambda ts, k: ts.info[k] if k in ts.info else getattr(ts, k)  # noqa: E731
    rec = {k: jnp.zeros((T, *pick(ts0, k).shape), pick(ts0, k).dtype) for k in REC}
    rec["qpos"] = rec["qvel"] = jnp.zeros((T, B, 9), jnp.float32)

    def cond(carry):
        t, _, _, ended = carry
        return (t < n_steps) & ~(until_all_ended & jnp.all(ended))

    def body(carry):
        t, s, rec, ended = carry
        ts = jax.vmap(WRAPPED.step, in_axes=(0, 0, 0, None))(keys[t], s, actions[t], params)
        new = {k: pick(ts, k) for k in REC}
        new["qpos"], new["qvel"] = ts.state.env_state.qpos, ts.state.env_state.qvel
        return t + 1, ts.state, {k: rec[k].at[t].set(new[k]) for k in rec}, ended | ts.done

    return jax.lax.while_loop(cond, body, (0, state, rec, jnp.zeros(B, bool)))[2]


def reset(seed: int, params=PARAMS):
    return jax.vmap(WRAPPED.reset, in_axes=(0, None))(jax.random.split(jax.random.key(seed), B), params)


def step_keys(seed: int) -> jax.Array:
    return jax.random.split(jax.random.key(seed), (T, B))


def from_arrays(qpos, qvel, warm) -> TimeLimitState:
    s = W.WalkerState(*(jnp.asarray(x, jnp.float32) for x in (qpos, qvel, warm)))
    return TimeLimitState(s, jnp.zeros(len(qpos), jnp.int32))


def run(params, state, actions, seed=0, n_steps=T, until_all_ended=False):
    rec = rollout(params, state, jnp.asarray(actions, jnp.float32), step_keys(seed), n_steps, until_all_ended)
    return {k: np.asarray(v)[:n_steps] for k, v in rec.items()}


def test_model_is_gymnasiums_walker2d_v5():
    """The packaged XML is Gymnasium 1.3.0's walker2d_v5.xml: the same compiled model; the default physics
    changes only the solver caps and which geoms pair with the floor."""
    gym = ref.gym_walker().model
    ours, fast = W.load_model(reference=True), W.load_model(W.Physics())
    for f in ("body_pos", "body_quat", "body_mass", "body_inertia", "geom_size", "geom_pos", "geom_quat",
              "geom_friction", "geom_contype", "geom_conaffinity", "jnt_range", "jnt_axis", "dof_damping",
              "dof_armature", "actuator_gear", "actuator_ctrlrange", "qpos0"):
        np.testing.assert_array_equal(getattr(ours, f), getattr(gym, f), err_msg=f)
    assert ours.opt.timestep == gym.opt.timestep == 0.002
    assert ours.opt.integrator == gym.opt.integrator == fast.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert (gym.opt.iterations, gym.opt.ls_iterations) == (100, 50)
    assert (fast.opt.iterations, fast.opt.ls_iterations) == (5, 2)
    names = [mujoco.mj_id2name(fast, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(fast.ngeom)]
    colliding = {n for n, c in zip(names, fast.geom_contype, strict=True) if c and n != "floor"}
    assert colliding == {"leg_geom", "foot_geom", "leg_left_geom", "foot_left_geom"}
    np.testing.assert_array_equal(fast.geom_friction, gym.geom_friction)
    assert ENV.dt == pytest.approx(0.008)


@pytest.fixture(scope="module")
def one_step():
    """1000 states of random-action Gymnasium episodes, one control step from each: ours and Gymnasium's."""
    s = ref.random_states(1000, seed=0)
    g = ref.step_from(s)
    parts = []
    for i in range(0, 1000, B):
        state = from_arrays(s["qpos"][i:i + B], s["qvel"][i:i + B], s["qacc_warmstart"][i:i + B])
        act = np.zeros((T, B, 6), np.float32)
        act[0] = s["action"][i:i + B]
        parts.append({k: v[0] for k, v in run(PARAMS, state, act, n_steps=1).items()})
    ours = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return s, g, ours


@pytest.mark.slow
def test_one_step_matches_gymnasium_on_1000_states(one_step):
    """Observation and reward within 1e-3 of Gymnasium's step on every one of 1000 states, the same
    termination on all of them; the reward terms are Gymnasium's too."""
    s, g, ours = one_step
    chex.assert_shape(ours["final_obs"], (1000, 17))
    obs_err = np.abs(ours["final_obs"] - g["obs"]).max(1)
    assert obs_err.max() <= TOL, f"obs off by {obs_err.max():.2e} (state {obs_err.argmax()})"
    rew_err = np.abs(ours["reward"] - g["reward"])
    assert rew_err.max() <= TOL, f"reward off by {rew_err.max():.2e}"
    np.testing.assert_array_equal(ours["terminated"], g["terminated"])
    assert 10 <= g["terminated"].sum() <= 200  # the set holds falls, not only upright states
    for k in ("reward_forward", "reward_ctrl", "reward_survive"):
        np.testing.assert_allclose(ours[k], g[k], atol=TOL, err_msg=k)
    assert not ours["truncated"].any() and (ours["invalid_action"] == 0).all()


@pytest.fixture(scope="module")
def episodes():
    """B random-action episodes from our resets, each replayed in Gymnasium from the same initial state with
    the same actions (common random numbers: the comparison is not swamped by the return's spread)."""
    _, state = reset(1)
    q0, v0 = np.asarray(state.env_state.qpos), np.asarray(state.env_state.qvel)
    actions = np.random.default_rng(2).uniform(-1, 1, (T, B, 6)).astype(np.float32)
    rec = run(PARAMS, state, actions, seed=3, until_all_ended=True)
    return q0, v0, actions, rec


def _first_episodes(rec):
    """(return, length, ended) of each env's first episode (the partial return if it did not end)."""
    done = rec["terminated"] | rec["truncated"]
    ended = done.any(0)
    length = np.where(ended, done.argmax(0) + 1, T)
    mask = np.arange(T)[:, None] < length[None]
    return (rec["reward"] * mask).sum(0), length, ended


@pytest.mark.slow
def test_random_action_returns_match_gymnasium(episodes):
    """The mean return of 100 random-action episodes is within 5% of Gymnasium's on the same episodes, and
    nearly every episode ends on the same step."""
    q0, v0, actions, rec = episodes
    ret, length, ended = _first_episodes(rec)
    assert ended.all(), "every random-action episode should fall within T steps"
    g_ret, g_len, g_term = ref.episodes(q0, v0, [actions[:, b] for b in range(B)])
    assert g_term.all()
    rel = abs(ret.mean() - g_ret.mean()) / abs(g_ret.mean())
    assert rel <= 0.05, f"mean return {ret.mean():.4f} vs Gymnasium {g_ret.mean():.4f} ({rel:.1%})"
    assert (length == g_len).mean() >= 0.9, f"lengths equal on {(length == g_len).mean():.0%} of episodes"
    assert np.median(np.abs(ret - g_ret)) <= 0.05


@pytest.mark.slow
def test_terminated_on_fall_with_final_obs_then_reset(episodes):
    """A fall ends the episode as `terminated` (not truncated); `final_obs` is the fallen state, `obs` the new
    episode's start (z = 1.25 +- 0.005 m, |qvel| <= 0.005); elsewhere final_obs == obs."""
    _, _, _, rec = episodes
    term, trunc = rec["terminated"], rec["truncated"]
    assert term.sum() >= B and not trunc.any()  # every env fell at least once (the run stops then)
    fin, obs = rec["final_obs"][term], rec["obs"][term]
    z, pitch = fin[:, 0], fin[:, 1]
    assert np.all((z <= 0.8) | (z >= 2.0) | (np.abs(pitch) >= 1.0))
    assert np.all(np.abs(obs[:, 0] - 1.25) <= 0.005) and np.all(np.abs(obs[:, 8:]) <= 0.005)
    np.testing.assert_array_equal(rec["final_obs"][~term], rec["obs"][~term])
    np.testing.assert_array_equal(rec["reward_survive"][term], 0.0)  # Walker2d-v5: no healthy reward on a fall


@pytest.mark.slow  # compiles the walker's MJX step (a minute on 2 cores), as its contract tests do
def test_truncation_at_max_steps_and_bad_actions_sanitized():
    """With max_steps = 3 every episode is truncated (not terminated) on steps 3, 6, 9: no random-action
    episode falls in 0.024 s. Actions with NaN/inf components and out-of-range values run bit for bit as
    the same actions with those components replaced by 0 and the rest clipped to [-1, 1]; only the
    non-finite ones are counted."""
    params = PARAMS.replace(max_steps=3)
    _, state = reset(4, params)
    n = 9
    rng = np.random.default_rng(5)
    bad = 3 * rng.uniform(-1, 1, (T, B, 6)).astype(np.float32)
    pick = rng.random(bad.shape) < 0.2
    bad[pick] = rng.choice(np.array([np.nan, np.inf, -np.inf], np.float32), pick.sum())
    clean = np.clip(np.where(np.isfinite(bad), bad, 0.0), -1, 1)
    a, b = run(params, state, clean, n_steps=n), run(params, state, bad, n_steps=n)
    steps = np.arange(n)[:, None]
    np.testing.assert_array_equal(a["truncated"], np.broadcast_to(steps % 3 == 2, (n, B)))
    assert not a["terminated"].any()
    fin, obs = a["final_obs"][a["truncated"]], a["obs"][a["truncated"]]
    assert not np.any(np.all(fin == obs, axis=1))  # the episode's last obs, then the reset's
    assert np.all(np.abs(obs[:, 0] - 1.25) <= 0.005)
    for k in ("obs", "final_obs", "reward", "terminated", "truncated", "qpos", "qvel"):
        np.testing.assert_array_equal(b[k], a[k], err_msg=k)
    assert b["invalid_action"].sum() == pick[:n].sum() > 0
    assert a["invalid_action"].sum() == 0


@pytest.mark.slow
def test_fuzz_never_nan():
    """Extreme start states (joint angles far past their limits, feet deep in the floor, qvel up to 50) under
    a mix of valid, out-of-range, +-1e30, NaN and inf actions: obs, final_obs and reward stay finite and
    every non-finite action component is counted (the walker keeps its last finite state and ends the
    episode where MJX would produce NaN)."""
    rng = np.random.default_rng(8)
    qpos = W.load_model(reference=True).qpos0 + rng.uniform(-1.5, 1.5, (B, 9))
    qpos[:, 1] = rng.uniform(-0.2, 2.5, B)
    state = from_arrays(qpos, rng.uniform(-50, 50, (B, 9)), np.zeros((B, 9)))
    specials = np.array([np.nan, np.inf, -np.inf, 1e30, -1e30, 2.0, -5.0], np.float32)
    acts = rng.uniform(-2, 2, (T, B, 6)).astype(np.float32)
    pick = rng.random(acts.shape) < 0.3
    acts[pick] = rng.choice(specials, pick.sum())
    r = run(PARAMS, state, acts, seed=9, n_steps=20)
    for k in ("obs", "final_obs", "reward", "qpos", "qvel"):
        assert np.isfinite(r[k]).all(), k
    assert r["invalid_action"].sum() == (~np.isfinite(acts[:20])).sum()
    assert r["terminated"][0].sum() >= B // 2  # most extreme starts are unhealthy at once


def test_reset_distribution_and_determinism():
    """Reset: qpos0 + U(-0.005, 0.005)^9 and qvel U(-0.005, 0.005)^9, a zero warm start; the same key gives
    the same state, another key another one."""
    keys = jax.random.split(jax.random.key(10), 4000)
    obs, s = jax.vmap(ENV.reset, in_axes=(0, None))(keys, PARAMS)
    chex.assert_shape(obs, (4000, 17))
    dev = np.concatenate([np.asarray(s.env_state.qpos) - W.load_model(reference=True).qpos0,
                          np.asarray(s.env_state.qvel)], 1)
    assert np.abs(dev).max() <= 0.005 and np.abs(dev).max() > 0.0049
    assert abs(dev.mean()) < 1e-4 and abs(dev.std() - 0.005 / np.sqrt(3)) < 1e-4
    assert not np.asarray(s.env_state.qacc_warmstart).any()
    o1, _ = ENV.reset(jax.random.key(11), PARAMS)
    o2, _ = ENV.reset(jax.random.key(11), PARAMS)
    o3, _ = ENV.reset(jax.random.key(12), PARAMS)
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(np.asarray(o1), np.asarray(o3))


def test_settings_validated():
    with pytest.raises(ValueError, match="iterations"):
        jaxrl_ag.make("walker", iterations=0)
    with pytest.raises(ValueError, match="contacts"):
        jaxrl_ag.make("walker", contacts="hands")
    with pytest.raises(ValueError, match="solver"):
        jaxrl_ag.make("walker", solver="pgs")
    with pytest.raises(ValueError, match="frame_skip"):
        jaxrl_ag.make("walker", frame_skip=0)
    with pytest.raises(ValueError, match="healthy_z_min"):
        jaxrl_ag.make("walker", healthy_z_min=2.5)
    with pytest.raises(ValueError, match="max_steps"):
        jaxrl_ag.make("walker", max_steps=0)
    with pytest.raises(ValueError, match="reset_noise_scale"):
        jaxrl_ag.make("walker", reset_noise_scale=-1.0)
    env, params = jaxrl_ag.make("walker", iterations=100, ls_iterations=50, contacts="all")
    assert env.physics == W.Physics(100, 50, "newton", "all", False, "scan") and params.max_steps == 1000
