"""The contract every registered environment keeps (DESIGN.md, "The environment contract")."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.core import AutoReset, Box, Discrete, EpisodeStats

# The Control Suite tasks compile for tens of seconds per MJX program on this CPU: tests/test_dmc.py checks
# the same contract (fuzz, NaN actions counted, spaces, same key -> same run) on one shared program each.
OWN_CONTRACT_TESTS = {"pendulum-swingup", "cartpole-swingup", "walker-walk"}
# Registered presets of an env tested here under its own name: the same class with other static settings (the
# crop row's 57.5 m test rows), whose contract is that env's; `test_presets_differ_only_in_static_settings`
# keeps them so, and CI has no time for the same contract twice.
PRESETS = {"croprow-57.5m": "croprow", "croprow-gt-57.5m": "croprow-gt"}
# The walker compiles for minutes per MJX program on a 2-core CPU: its contract runs with `make test-all`
# (tests/test_walker.py checks its episodes against Gymnasium's there too). The crop row's ground-truth
# variant is the LiDAR one's class and physics with another observation: `make test` keeps the LiDAR one.
SLOW = {"walker", "croprow-gt"}
ENVS = [pytest.param(name, marks=pytest.mark.slow) if name in SLOW else name
        for name in jaxrl_ag.list_envs() if name not in PRESETS and name not in OWN_CONTRACT_TESTS]

# Steps each env gets in the fuzz test, as (batch, steps); 10^5 in all.
FUZZ_SHAPE = (100, 1000)

# How the contract tests make an env where the default would not fit CI (2 CPU cores, 15 minutes for the
# whole suite). Each env's own test file covers its full configuration (croprow: the wheeled MJX robot,
# fuzzed on rough ground in tests/test_croprow.py).
MAKE = {
    "greenhouse": {"max_steps": 240},  # a 2880-h season would not end inside the fuzz run
    "croprow": {"planar": True},  # the default LiDAR ("tiered"); MJX compiles for ~35 s per program on this CPU
    "croprow-gt": {"planar": True},
}


# Fuzz (batch, steps) where 10^5 steps do not fit CI: the 1081-beam LiDAR costs ~1 ms per env-step on this
# CPU, so "croprow" gets 5 * 10^3 here (about 100 collisions and resets among its 25 envs); "croprow-gt"
# (the same robot, field and reward) gets the full 10^5.
# "walker" (16 MJX forward passes, each with a contact solve, per env-step) gets 5 * 10^3; tests/test_walker.py
# fuzzes it further from extreme states.
# "greenhouse" (12 RK4 sub-steps per env-step; max_steps 240 here) gets 3 * 10^4: 300 steps hold each env's
# whole episode, its truncation and its reset.
FUZZ = {"croprow": (25, 200), "walker": (25, 200), "greenhouse": (100, 300)}


def make(name):
    return jaxrl_ag.make(name, **MAKE.get(name, {}))


def _bad_actions(space, key, shape):
    """A mix of valid, out-of-range, extreme (+-1e30), NaN and inf actions, plus the expected count of
    invalid components (non-finite, or not an integer in range for a discrete space)."""
    k1, k2, k3 = jax.random.split(key, 3)
    specials = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1e30, -1e30, -1.0, 2.0, 0.5], jnp.float32)
    if isinstance(space, Discrete):
        valid = jax.random.randint(k1, shape, 0, space.n).astype(jnp.float32)
        bad = specials[jax.random.randint(k2, shape, 0, len(specials))]
        pick = jax.random.bernoulli(k3, 0.5, shape)
        actions = jnp.where(pick, bad, valid)
        ok = (actions >= 0) & (actions < space.n) & (jnp.floor(actions) == actions)
        return actions, jnp.sum(~ok)
    full = shape + space.shape
    valid = jax.random.uniform(k1, full, minval=-2.0, maxval=2.0)  # partly out of range: clipped, not counted
    bad = specials[jax.random.randint(k2, full, 0, len(specials))]
    pick = jax.random.bernoulli(k3, 0.3, full)
    actions = jnp.where(pick, bad, valid)
    return actions, jnp.sum(~jnp.isfinite(actions))


# The crop row's fuzz steps its MJX physics and LiDAR long enough to run longer than it compiles.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.optimized) if n == "croprow" else n
                                  for n in ENVS])
def test_fuzz_no_nan_and_invalid_actions_counted(name):
    env, params = make(name)
    env = AutoReset(env)
    space = env.action_space(params)
    batch, steps = FUZZ.get(name, FUZZ_SHAPE)

    @jax.jit
    def run(key):
        k_reset, k_act, k_run = jax.random.split(key, 3)
        _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, batch), params)
        actions, n_bad = _bad_actions(space, k_act, (steps, batch))

        def body(state, x):
            a, k = x
            ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k, batch), state, a, params)
            obs_ok = jnp.all(jax.tree.reduce(lambda acc, o: acc & jnp.all(jnp.isfinite(o)), ts.obs, True))
            fin_ok = jnp.all(jnp.isfinite(ts.info["final_obs"]))
            return ts.state, (
                obs_ok & fin_ok,
                jnp.all(jnp.isfinite(ts.reward)),
                ts.info["invalid_action"].sum(),
                ts.done.sum(),
            )

        _, (obs_ok, rew_ok, counted, dones) = jax.lax.scan(body, state, (actions, jax.random.split(k_run, steps)))
        return obs_ok.all(), rew_ok.all(), counted.sum(), n_bad, dones.sum()

    obs_ok, rew_ok, counted, expected, dones = run(jax.random.key(0))
    assert bool(obs_ok), "NaN/inf in an observation"
    assert bool(rew_ok), "NaN/inf in a reward"
    assert int(expected) > 0
    assert int(counted) == int(expected)
    assert int(dones) > 0, "episodes should end (and be reset) during the fuzz run"


def _rollout(env, params, key, batch, steps, policy_key):
    """Trajectory of (obs, reward, done) under random actions; written without jit on purpose."""
    space = env.action_space(params)
    k_reset, key = jax.random.split(key)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, batch), params)
    out = []
    for t in range(steps):
        k_step = jax.random.fold_in(key, t)
        k_act = jax.random.fold_in(policy_key, t)
        actions = jax.vmap(space.sample)(jax.random.split(k_act, batch))
        ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, batch), state, actions, params)
        state = ts.state
        out.append((ts.obs, ts.reward, ts.done, ts.info["episode_return"]))
    return jax.tree.map(lambda *xs: jnp.stack(xs), *out)


# Eager MJX steps the crop row op by op: minutes on 2 cores. make test-all runs it.
@pytest.mark.optimized
@pytest.mark.parametrize("name", [pytest.param("croprow", marks=pytest.mark.slow) if n == "croprow" else n
                                  for n in ENVS])
def test_same_key_bit_identical_jitted_or_not(name):
    env, params = make(name)
    env = EpisodeStats(AutoReset(env))
    batch, steps = 4, 60
    eager = _rollout(env, params, jax.random.key(7), batch, steps, jax.random.key(8))

    @jax.jit
    def jitted(key, policy_key):
        space = env.action_space(params)
        k_reset, key = jax.random.split(key)
        _, state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_reset, batch), params)

        def body(state, t):
            k_step = jax.random.fold_in(key, t)
            actions = jax.vmap(space.sample)(jax.random.split(jax.random.fold_in(policy_key, t), batch))
            ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_step, batch), state, actions, params)
            return ts.state, (ts.obs, ts.reward, ts.done, ts.info["episode_return"])

        return jax.lax.scan(body, state, jnp.arange(steps))[1]

    jit_a = jitted(jax.random.key(7), jax.random.key(8))
    jit_b = jitted(jax.random.key(7), jax.random.key(8))
    for e, a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jit_a), jax.tree.leaves(jit_b), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(e), np.asarray(a))
    other = jitted(jax.random.key(9), jax.random.key(8))
    assert not np.array_equal(np.asarray(other[0]), np.asarray(jit_a[0])), "a different key must change the run"


@pytest.mark.parametrize("name", ENVS)
def test_spaces_and_shapes(name):
    env, params = make(name)
    obs_space, act_space = env.observation_space(params), env.action_space(params)
    obs, state = env.reset(jax.random.key(0), params)
    chex.assert_shape(obs, obs_space.shape)
    assert obs.dtype == jnp.float32
    assert bool(obs_space.contains(obs))
    a = act_space.sample(jax.random.key(1))
    assert bool(act_space.contains(a))
    ts = env.step(jax.random.key(2), state, a, params)
    chex.assert_shape(ts.obs, obs_space.shape)
    assert ts.reward.dtype == jnp.float32 and ts.reward.shape == ()
    assert ts.terminated.dtype == jnp.bool_ and ts.truncated.dtype == jnp.bool_
    assert int(ts.info["invalid_action"]) == 0
    with pytest.raises(ValueError, match="shape"):
        env.step(jax.random.key(2), state, jnp.zeros((3, 5)), params)


@pytest.mark.optimized
def test_autoreset_keeps_final_obs_and_episode_stats():
    env, params = jaxrl_ag.make("cartpole", max_steps=20)
    env = EpisodeStats(AutoReset(env))
    obs, state = env.reset(jax.random.key(0), params)

    def body(carry, k):
        state, obs = carry
        ts = env.step(k, state, 1, params)  # always push right: falls within ~10 steps
        return (ts.state, ts.obs), (
            obs,
            ts.obs,
            ts.info["final_obs"],
            ts.done,
            ts.reward,
            ts.info["episode_return"],
            ts.info["episode_length"],
            ts.truncated,
        )

    _, (prev, obs_t, final, done, reward, ep_ret, ep_len, trunc) = jax.lax.scan(
        body, (state, obs), jax.random.split(jax.random.key(1), 200)
    )
    done = np.asarray(done)
    assert done.sum() >= 10
    # Where not done, final_obs is the observation; where done, obs is a fresh reset (|x| <= 0.05).
    np.testing.assert_array_equal(np.asarray(final)[~done], np.asarray(obs_t)[~done])
    assert np.all(np.abs(np.asarray(obs_t)[done]) <= 0.05)
    assert np.all(np.abs(np.asarray(final)[done][:, 2]) > 0.2)  # the pole really fell (|theta| > 12 deg)
    # Episode stats: return = length (reward 1 per step), lengths sum to the step count up to the last done.
    ends = np.flatnonzero(done)
    lengths = np.asarray(ep_len)[ends]
    np.testing.assert_array_equal(np.asarray(ep_ret)[ends], lengths.astype(np.float32))
    assert lengths.sum() == ends[-1] + 1
    assert not np.asarray(trunc).any()


def test_autoreset_truncation_keeps_final_obs():
    env, params = jaxrl_ag.make("cartpole", max_steps=5)
    env = AutoReset(env)
    _, state = env.reset(jax.random.key(0), params)
    for t in range(5):
        ts = env.step(jax.random.key(t), state, t % 2, params)
        state = ts.state
    assert bool(ts.truncated) and not bool(ts.terminated)
    assert int(state.time) == 0  # the TimeLimit counter restarted with the new episode
    assert not np.array_equal(np.asarray(ts.obs), np.asarray(ts.info["final_obs"]))


# The envs whose obs is a function of the state (they implement `Env.observe`).
OBSERVED = ["cartpole", "cartpole-continuous"]


class _SelectObsAutoReset(jaxrl_ag.core.Wrapper):
    """Reference: the obs selected between the reset's and the step's like the state (no `Env.observe`)."""

    def step(self, key, state, action, params=None):
        ts = self.env.step(key, state, action, params)
        obs_r, state_r = self.env.reset(key, params)
        pick = lambda a, b: jax.tree.map(lambda u, v: jnp.where(ts.done, u, v), a, b)  # noqa: E731
        return ts.replace(obs=pick(obs_r, ts.obs), state=pick(state_r, ts.state), info={**ts.info, "final_obs": ts.obs})


@pytest.mark.optimized
@pytest.mark.parametrize("name", OBSERVED)
def test_observe_is_the_obs_and_autoreset_reads_it_back_unchanged(name):
    """`Env.observe(state)` returns what reset/step return with that state, and `AutoReset`, which then reads
    the obs back from the kept state, gives bit for bit the trajectory of selecting the obs (terminations and
    truncations included), scanned and jitted as in training."""
    env, params = jaxrl_ag.make(name, max_steps=40)
    space = env.action_space(params)
    b = 64
    obs0, state0 = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), b), params)
    np.testing.assert_array_equal(jax.vmap(env.observe, in_axes=(0, None))(state0, params), obs0)

    def run(wrapped):
        def body(carry, k):
            state, _ = carry
            ka, ks = jax.random.split(k)
            action = jax.vmap(space.sample)(jax.random.split(ka, b))
            ts = jax.vmap(wrapped.step, in_axes=(0, 0, 0, None))(jax.random.split(ks, b), state, action, params)
            raw = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(ks, b), state, action, params)
            seen = jax.vmap(env.observe, in_axes=(0, None))(raw.state, params)
            return (ts.state, ts.obs), (ts.obs, ts.done, ts.info["final_obs"], seen, raw.obs)

        return jax.jit(lambda: jax.lax.scan(body, (state0, obs0), jax.random.split(jax.random.key(1), 300)))()

    (s_new, _), (obs, done, final, seen, raw_obs) = run(AutoReset(env))
    (s_ref, _), (obs_ref, done_ref, final_ref, _, _) = run(_SelectObsAutoReset(env))
    np.testing.assert_array_equal(seen, raw_obs)  # observe == step's obs, every step
    assert int(done.sum()) > 100  # many resets happened
    for a, r in [(obs, obs_ref), (done, done_ref), (final, final_ref)]:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(r))
    chex.assert_trees_all_equal(s_new, s_ref)


def test_presets_differ_only_in_static_settings():
    from jaxrl_ag.core.registry import spec

    for preset, base in PRESETS.items():
        p, b = spec(preset), spec(base)
        assert p.entry_point == b.entry_point and p.extra == b.extra and p.figures == b.figures
        assert {k: v for k, v in p.kwargs.items() if k not in b.kwargs} == {"row_length": 57.5}
        assert {k: v for k, v in p.kwargs.items() if k in b.kwargs} == b.kwargs
        assert type(make(preset)[0].unwrapped) is type(make(base)[0].unwrapped)


def test_registry_errors_name_valid_choices():
    with pytest.raises(ValueError, match="valid: .*cartpole"):
        jaxrl_ag.make("nope")
    with pytest.raises(ValueError, match="did you mean 'cartpole'"):
        jaxrl_ag.make("cartpol")
    with pytest.raises(ValueError, match="no parameter 'bogus'.*valid: .*gravity"):
        jaxrl_ag.make("cartpole", bogus=1)
    assert {"cartpole", "cartpole-continuous"} <= set(jaxrl_ag.list_envs())


def test_spaces_sample_contains_sanitize():
    d = Discrete(3)
    samples = jax.vmap(d.sample)(jax.random.split(jax.random.key(0), 1000))
    assert samples.dtype == jnp.int32 and set(np.unique(samples).tolist()) == {0, 1, 2}
    assert bool(d.contains(2)) and not bool(d.contains(3)) and not bool(d.contains(1.5))
    a, n = d.sanitize(jnp.float32(jnp.nan))
    assert int(a) == 0 and int(n) == 1

    b = Box(-1.0, 1.0, (2,))
    samples = jax.vmap(b.sample)(jax.random.split(jax.random.key(0), 1000))
    chex.assert_shape(samples, (1000, 2))
    assert bool(jnp.all(jax.vmap(b.contains)(samples)))
    a, n = b.sanitize(jnp.array([jnp.inf, 1e30]))
    np.testing.assert_array_equal(np.asarray(a), [0.0, 1.0])
    assert int(n) == 1
    assert not bool(b.contains(jnp.array([0.0, jnp.nan])))
