"""The Control Suite ports against dm_control itself (MuJoCo C), and the env contract.

MJX compiles for tens of seconds per program on this CPU, so every test of a task shares one compiled
program: the batched step of `EpisodeStats(AutoReset(TimeLimit(env)))` with params as an argument
(`_program`). The step-for-step check feeds it dm_control's recorded states; resets come out of it by
stepping states whose time limit is due (`_fresh`: AutoReset then returns new episodes); the episode,
fuzz and determinism checks loop over it. The generic contract tests (tests/test_env_contract.py) leave
these tasks to this file for that reason.
"""

from __future__ import annotations

import functools
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import jaxrl_ag
from jaxrl_ag.core import AutoReset, EpisodeStats
from jaxrl_ag.core.wrappers import EpisodeStatsState, TimeLimitState

pytest.importorskip("mujoco.mjx")
dm_control = pytest.importorskip("dm_control")  # a dev extra: the reference implementation
from dm_control.utils import rewards as dm_rewards  # noqa: E402

from jaxrl_ag.envs.dmc import base as B  # noqa: E402
from jaxrl_ag.envs.dmc.base import DMCState  # noqa: E402
from jaxrl_ag.envs.dmc.reference import SUITE_TASKS, load, suite_resets, suite_rollout  # noqa: E402
from jaxrl_ag.envs.dmc.tolerance import SIGMOIDS, tolerance  # noqa: E402

TASKS = list(SUITE_TASKS)
BATCH = 32  # the compiled batch: states compared per task, envs per episode loop, resets per call

# Step-for-step tolerances (absolute) on (orientations/positions/heights, velocities, summed reward).
# Float32 physics from the same float64 state differs from MuJoCo C by ~1e-6 relative per physics step:
# pendulum (no constraints) keeps that; cartpole (RK4) too, except in its rail's stiff soft limit, which
# amplifies the round-off to 1.6e-4 m/s (largest of 756 states, benchmarks/walker/dmc_solver.py). The
# walker's 20 physics steps through contacts and joint limits, solved by MJX's Newton solver at its cap
# (8 iterations x 8 line-search steps, where 4 x 8 lose agreement: benchmarks/walker/dmc_solver.py,
# docs/envs/dmc.md), reach MuJoCo C's result to ~4e-5 in positions and ~5e-4 rad/s in velocities on the
# recorded states; a state whose contacts switch within float32's round-off can differ more (one of 1,000
# by 0.85 rad/s), which these fixed states do not contain.
TOL = {
    "pendulum-swingup": (1e-5, 1e-4, 1e-5),
    "cartpole-swingup": (1e-5, 5e-4, 1e-5),
    "walker-walk": (5e-4, 1e-2, 1e-4),
}
VELOCITY_SLICE = {"pendulum-swingup": slice(2, 3), "cartpole-swingup": slice(3, 5), "walker-walk": slice(15, 24)}


def _make(name, **kw):
    env, params = jaxrl_ag.make(name, **kw)
    return EpisodeStats(AutoReset(env)), params


@functools.cache
def _program(name):
    """The one compiled program of task `name`: `step(keys (B,), state (B,), action (B, nu), params)`."""
    env, params = _make(name)
    return env, params, jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, None)))


def _wrap(state: DMCState, time: int = 0) -> EpisodeStatsState:
    """A batch of raw DMCStates as the wrapped env's state, `time` steps into an episode."""
    n = state.qpos.shape[0]
    zi, zf = jnp.zeros((n,), jnp.int32), jnp.zeros((n,), jnp.float32)
    return EpisodeStatsState(TimeLimitState(state, zi + time), zf, zi, zf, zi)


def _fresh(name, key, params):
    """BATCH new episodes `(obs, state)` from the one program: states at the model's qpos0 whose time limit
    falls due on this step, so that AutoReset replaces them by resets drawn from the step keys."""
    env, _, step = _program(name)
    raw = env.unwrapped
    m, _ = raw.models
    q0 = jnp.broadcast_to(jnp.asarray(m.qpos0, jnp.float32), (BATCH, m.nq))
    zv = jnp.zeros((BATCH, m.nv), jnp.float32)
    state = _wrap(DMCState(q0, zv, zv, jnp.zeros((BATCH, raw.obs_size), jnp.float32)), int(params.max_steps) - 1)
    nu = env.action_space(params).shape[0]
    ts = step(jax.random.split(key, BATCH), state, jnp.zeros((BATCH, nu)), params)
    assert bool(ts.truncated.all())
    return ts.obs, ts.state


# -- tolerance ------------------------------------------------------------------------------------------------
def test_tolerance_equals_dm_control_formula():
    x = np.concatenate([np.linspace(-6, 6, 241), [-np.inf, np.inf, 1.2, 0.6, 1e6, -1e6]])
    cases = [((0.0, 0.0), 0.0, "gaussian", 0.1), ((1.2, np.inf), 0.6, "gaussian", 0.1),
             ((1.0, np.inf), 0.5, "linear", 0.5), ((0.0, 0.0), 1.0, "quadratic", 0.0),
             ((np.cos(np.deg2rad(8)), 1.0), 0.0, "gaussian", 0.1), ((-np.inf, 0.5), 2.0, "cosine", 0.0)]
    cases += [((-1.0, 0.5), 1.5, s, 0.3) for s in SIGMOIDS]
    ours_all = jax.jit(lambda v: [tolerance(v, *c) for c in cases])(jnp.asarray(x, jnp.float32))
    for (bounds, margin, sigmoid, vm), ours in zip(cases, ours_all, strict=True):
        with np.errstate(all="ignore"):  # dm_control's inf - inf and cosh overflow, discarded by its where
            ref = dm_rewards.tolerance(x, bounds=bounds, margin=margin, sigmoid=sigmoid, value_at_margin=vm)
        # float32: a few ulp of 1 (1 - tanh^2 cancels)
        np.testing.assert_allclose(np.asarray(ours), ref, rtol=1e-5, atol=1e-6, err_msg=f"{bounds} {margin} {sigmoid}")
        assert np.all((np.asarray(ours) >= 0) & (np.asarray(ours) <= 1))
    g = jax.grad(lambda v: tolerance(v, (1.0, np.inf), 0.5, "linear", 0.5))(jnp.float32(0.8))
    assert float(g) == pytest.approx(0.5 / 0.5) and np.isfinite(float(g))
    for bad in [dict(bounds=(1.0, 0.0)), dict(margin=-1.0), dict(margin=1.0, sigmoid="nope"),
                dict(margin=1.0, value_at_margin=1.0), dict(margin=1.0, sigmoid="gaussian", value_at_margin=0.0)]:
        with pytest.raises(ValueError):
            tolerance(jnp.float32(0.0), **bad)


# -- the model and the episode --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", TASKS)
def test_suite_xml_timestep_and_episode(name):
    denv = load(name, 0)
    domain = SUITE_TASKS[name][0]
    suite_dir = os.path.join(os.path.dirname(dm_control.__file__), "suite")
    for f in (f"{domain}.xml", *B.COMMON_ASSETS):
        with open(os.path.join(suite_dir, f), "rb") as a, open(os.path.join(B.XML_DIR, f), "rb") as b:
            assert a.read() == b.read(), f"{f} differs from dm_control's"
    env, params = jaxrl_ag.make(name)
    raw = env.unwrapped
    assert raw.physics_timestep == denv.physics.timestep()
    assert raw.n_sub * raw.physics_timestep == pytest.approx(denv.control_timestep())
    assert raw.control_steps == denv._step_limit == 1000
    assert raw.action_repeat == 2 and params.max_steps == 500
    m, _ = raw.models
    assert m.opt.integrator == denv.physics.model.opt.integrator
    spec = denv.action_spec()
    space = env.action_space(params)
    np.testing.assert_array_equal(space.low, spec.minimum)
    np.testing.assert_array_equal(space.high, spec.maximum)
    assert env.observation_space(params).shape == (sum(int(np.prod(v.shape)) for v in
                                                      denv.observation_spec().values()),)
    with pytest.raises(ValueError, match="action_repeat"):
        jaxrl_ag.make(name, action_repeat=0)


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_step_matches_dm_control(name):
    """Same state + action -> dm_control's observation and summed reward, from BATCH recorded states."""
    half = BATCH // 2
    # half: every 4th state of a random-action trajectory; half: the states of a trajectory of long-held
    # actions where constraints push hardest (largest warm-start acceleration: the cart in its rail's soft
    # limit, the walker's impacts)
    rand, held = suite_rollout(name, 4 * half, seed=1, hold=1), suite_rollout(name, 500, seed=3, hold=20)
    hard = np.sort(np.argsort(-np.abs(held.qacc_warmstart).max(1))[:half])
    ref = {k: np.concatenate([getattr(rand, k)[::4], getattr(held, k)[hard]]) for k in rand._fields
           if k != "reset_obs"}
    if name == "cartpole-swingup":
        assert (np.abs(ref["qpos"][:, 0]) > 1.8).sum() >= half // 2  # the limit constraint is active
    env, params, step = _program(name)
    fields = ("qpos", "qvel", "qacc_warmstart", "state_obs")
    state = _wrap(DMCState(*(jnp.asarray(ref[k], jnp.float32) for k in fields)))
    keys = jax.random.split(jax.random.key(0), BATCH)
    ts = step(keys, state, jnp.asarray(ref["action"], jnp.float32), params)
    chex.assert_shape(ts.obs, (BATCH, env.observation_space(params).shape[0]))
    assert not np.asarray(ts.done).any()
    tol_pos, tol_vel, tol_rew = TOL[name]
    err = np.abs(np.asarray(ts.obs, np.float64) - ref["obs"])
    vel = VELOCITY_SLICE[name]
    assert np.delete(err, np.arange(err.shape[1])[vel], axis=1).max() <= tol_pos
    assert err[:, vel].max() <= tol_vel
    np.testing.assert_allclose(np.asarray(ts.reward), ref["reward"], rtol=0, atol=tol_rew)
    assert np.ptp(ref["reward"]) > 0 or name == "pendulum-swingup"  # the states span rewarded and not


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_reset_distribution_is_dm_controls(name):
    """Our resets and dm_control's are samples of one distribution (two-sample KS per randomised
    coordinate; the others equal), lie in its support, and give the observation dm_control computes for
    the same state."""
    env, params, _ = _program(name)
    draws = [_fresh(name, jax.random.key(100 + i), params) for i in range(8)]
    obs = np.concatenate([np.asarray(o) for o, _ in draws])
    qpos = np.concatenate([np.asarray(s.env_state.env_state.qpos, np.float64) for _, s in draws])
    qvel = np.concatenate([np.asarray(s.env_state.env_state.qvel, np.float64) for _, s in draws])
    ref_qpos, ref_qvel = suite_resets(name, len(qpos), seed=4)
    for q, r in ((qpos, ref_qpos), (qvel, ref_qvel)):
        for j in range(q.shape[1]):
            if np.ptp(r[:, j]) == 0:
                np.testing.assert_array_equal(q[:, j], r[0, j])  # not randomised (a root slide, a velocity)
            else:
                assert stats.ks_2samp(q[:, j], r[:, j]).pvalue > 1e-3, f"coordinate {j}"
    m = env.unwrapped.models[0]
    lo = np.where(m.jnt_limited, m.jnt_range[:, 0], -np.pi)  # uniform draws: limited joints, free hinges
    hi = np.where(m.jnt_limited, m.jnt_range[:, 1], np.pi)
    if name != "cartpole-swingup":  # cartpole's reset is Gaussian
        assert (qpos >= lo - 1e-6).all() and (qpos <= hi + 1e-6).all()
    denv = load(name, 0)
    for i in range(4):
        with denv.physics.reset_context():
            denv.physics.data.qpos[:] = qpos[i]
            denv.physics.data.qvel[:] = qvel[i]
        want = np.concatenate([np.ravel(v) for v in denv.task.get_observation(denv.physics).values()])
        np.testing.assert_allclose(obs[i], want, rtol=0, atol=2e-6)


@functools.cache
def _inputs(nu):
    """`inputs(key, t)`: step t's (BATCH, nu) actions, NaN/inf/huge components mixed in (20%), and its
    BATCH step keys (one call per step)."""
    specials = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1e30, -1e30, 2.0], jnp.float32)

    @jax.jit
    def inputs(key, t):
        k1, k2, k3, k4 = jax.random.split(jax.random.fold_in(key, t), 4)
        bad = specials[jax.random.randint(k2, (BATCH, nu), 0, len(specials))]
        good = jax.random.uniform(k1, (BATCH, nu), minval=-1.5, maxval=1.5)  # partly out of range: clipped
        return jnp.where(jax.random.bernoulli(k3, 0.2, (BATCH, nu)), bad, good), jax.random.split(k4, BATCH)

    return inputs


def _episodes(name, key, steps, max_steps):
    """`steps` agent steps of BATCH envs under random and bad actions: per-step records (host arrays,
    leading axis time) and the number of non-finite action components given."""
    env, params, step = _program(name)
    params = params.replace(max_steps=max_steps)
    inputs = _inputs(env.action_space(params).shape[0])
    k_reset, k_run = jax.random.split(key)
    _, state = _fresh(name, k_reset, params)
    out = []
    for t in range(steps):
        actions, keys = inputs(k_run, t)
        ts = step(keys, state, actions, params)
        state = ts.state
        out.append((actions, ts.obs, ts.reward, ts.terminated, ts.truncated, ts.info["invalid_action"],
                    ts.info["episode_length"], ts.info["episode_return"], ts.info["final_obs"]))
    names = ("actions", "obs", "reward", "terminated", "truncated", "invalid", "ep_len", "ep_ret", "final")
    rec = dict(zip(names, (np.stack(v) for v in zip(*jax.device_get(out), strict=True)), strict=True))
    return rec, int((~np.isfinite(rec.pop("actions"))).sum())


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_episodes_contract_and_fuzz(name):
    """500 agent steps an episode (pendulum, cartpole: the full default episode; walker: the same
    TimeLimit at a shortened max_steps, a dynamic param of the same program), never terminated, returns
    in [0, 1000], rewards in [0, action_repeat], no NaN/inf out for NaN/inf/huge actions, which are
    counted; same key -> bit-identical, other key -> different."""
    max_steps = 500 if name != "walker-walk" else 20
    steps = max_steps + 3
    rec, n_bad = _episodes(name, jax.random.key(11), steps, max_steps)
    assert np.isfinite(rec["obs"]).all() and np.isfinite(rec["final"]).all() and np.isfinite(rec["reward"]).all()
    assert int(rec["invalid"].sum()) == n_bad > 0
    assert not rec["terminated"].any(), "the tasks never terminate (no physics divergence expected)"
    trunc = rec["truncated"]
    assert trunc[max_steps - 1].all() and not np.delete(trunc, max_steps - 1, axis=0).any()
    np.testing.assert_array_equal(rec["ep_len"][max_steps - 1], max_steps)
    assert (rec["reward"] >= 0).all() and (rec["reward"] <= 2 + 1e-6).all()
    ret = rec["ep_ret"][max_steps - 1]
    np.testing.assert_allclose(ret, rec["reward"][:max_steps].sum(0), rtol=1e-5, atol=1e-4)
    assert (ret >= 0).all() and (ret <= 2 * max_steps * (1 + 1e-6)).all() and (ret <= 1000 + 1e-3).all()
    # the new episode's first observation differs from the finished one's last, kept in final_obs
    assert not np.allclose(rec["obs"][max_steps - 1], rec["final"][max_steps - 1])
    again, _ = _episodes(name, jax.random.key(11), 8, max_steps)
    other, _ = _episodes(name, jax.random.key(12), 8, max_steps)
    for k in again:
        np.testing.assert_array_equal(again[k], rec[k][:8])
    assert not np.array_equal(other["obs"], again["obs"])
