"""CartPole against the real Gymnasium CartPole-v1, step for step."""

import chex
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import jaxrl_ag
from jaxrl_ag.envs.cartpole import CartPoleState

N_STATES = 1000


def _random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States spread over (and a little past) the whole non-terminal region, float32-representable."""
    scale = np.array([2.6, 3.0, 0.23, 3.5])
    return (rng.uniform(-1, 1, size=(n, 4)) * scale).astype(np.float32)


def _to_state(s: np.ndarray) -> CartPoleState:
    return CartPoleState(*[jnp.asarray(s[..., i]) for i in range(4)], terminated=jnp.zeros(s.shape[:-1], bool))


@pytest.mark.parametrize("semi_implicit", [False, True])
def test_step_matches_gymnasium_from_random_states(semi_implicit):
    rng = np.random.default_rng(0)
    states = _random_states(rng, N_STATES)
    actions = rng.integers(0, 2, size=N_STATES)

    env, params = jaxrl_ag.make("cartpole", semi_implicit=semi_implicit)
    core = env.unwrapped
    step = jax.jit(jax.vmap(core.step, in_axes=(None, 0, 0, None)))
    ts = step(jax.random.key(0), _to_state(states), jnp.asarray(actions), params)
    chex.assert_shape(ts.obs, (N_STATES, 4))
    chex.assert_shape(ts.reward, (N_STATES,))

    ref = gymnasium.make("CartPole-v1").unwrapped
    if semi_implicit:
        ref.kinematics_integrator = "semi-implicit euler"
    ref.reset(seed=0)
    for i in range(N_STATES):
        ref.state = states[i].astype(np.float64)
        ref.steps_beyond_terminated = None
        obs, reward, terminated, truncated, _ = ref.step(int(actions[i]))
        np.testing.assert_allclose(np.asarray(ts.obs[i]), obs, rtol=1e-5, atol=1e-6, err_msg=f"state {i}")
        assert float(ts.reward[i]) == reward
        assert bool(ts.terminated[i]) == terminated, f"state {i}: {states[i]}"
        assert bool(ts.truncated[i]) == truncated
    n_term = int(ts.terminated.sum())
    assert 50 < n_term < N_STATES - 50, "the sample should cover both terminal and non-terminal transitions"


def test_reward_after_termination_matches_gymnasium():
    """Stepping on past termination without reset: Gymnasium gives 1 on the falling step, 0 after."""
    env, params = jaxrl_ag.make("cartpole")
    core = env.unwrapped
    ref = gymnasium.make("CartPole-v1").unwrapped
    ref.reset(seed=3)
    state = _to_state(np.asarray(ref.state, np.float32))
    ref.state = np.asarray(ref.state, np.float32).astype(np.float64)
    key = jax.random.key(0)
    for t in range(60):
        obs, reward, terminated, _, _ = ref.step(1)
        ts = core.step(key, state, 1, params)
        state = ts.state
        np.testing.assert_allclose(np.asarray(ts.obs), obs, rtol=1e-4, atol=1e-5)
        assert float(ts.reward) == reward, t
        assert bool(ts.terminated) == terminated, t


def test_sutton_barto_reward_matches_gymnasium():
    rng = np.random.default_rng(1)
    states = _random_states(rng, 200)
    env, params = jaxrl_ag.make("cartpole", sutton_barto_reward=True)
    ts = jax.vmap(env.unwrapped.step, in_axes=(None, 0, None, None))(jax.random.key(0), _to_state(states), 0, params)
    ref = gymnasium.make("CartPole-v1", sutton_barto_reward=True).unwrapped
    ref.reset(seed=0)
    for i in range(len(states)):
        ref.state = states[i].astype(np.float64)
        ref.steps_beyond_terminated = None
        _, reward, _, _, _ = ref.step(0)
        assert float(ts.reward[i]) == reward


def test_time_limit_truncates_at_500_like_gymnasium():
    """Gymnasium's TimeLimit: truncated on the 500th step; a balanced pole is not terminated."""
    env, params = jaxrl_ag.make("cartpole", x_threshold=1e9, theta_threshold_radians=1e9)  # nothing ends

    def policy_step(state, t):
        ts = env.step(jax.random.key(0), state, t % 2, params)
        return ts.state, (ts.truncated, ts.terminated)

    _, state = env.reset(jax.random.key(1), params)
    _, (trunc, term) = jax.lax.scan(policy_step, state, jnp.arange(500))
    assert not bool(term.any())
    assert not bool(trunc[:499].any()) and bool(trunc[499])

    ref = gymnasium.make("CartPole-v1", max_episode_steps=500)
    assert ref.spec.max_episode_steps == int(params.max_steps)


def test_reset_distribution_is_uniform_005():
    env, params = jaxrl_ag.make("cartpole")
    obs, _ = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 20000), params)
    obs = np.asarray(obs)
    assert obs.dtype == np.float32
    assert obs.min() >= -0.05 and obs.max() <= 0.05
    for i in range(4):
        p = stats.kstest(obs[:, i], stats.uniform(loc=-0.05, scale=0.1).cdf).pvalue
        assert p > 1e-3, f"component {i} does not look U(-0.05, 0.05): p={p}"
    # components independent of each other
    corr = np.corrcoef(obs.T)
    assert np.abs(corr - np.eye(4)).max() < 0.05


def test_spaces_match_gymnasium():
    env, params = jaxrl_ag.make("cartpole")
    ref = gymnasium.make("CartPole-v1")
    space = env.observation_space(params)
    np.testing.assert_allclose(space.low, ref.observation_space.low)
    np.testing.assert_allclose(space.high, ref.observation_space.high)
    assert env.action_space(params).n == ref.action_space.n


def test_continuous_variant_is_the_same_system():
    """Force +-1 on the continuous variant is exactly the discrete push right/left."""
    rng = np.random.default_rng(2)
    states = _to_state(_random_states(rng, 256))
    _, params = jaxrl_ag.make("cartpole")
    disc = jaxrl_ag.make("cartpole")[0].unwrapped
    cont = jaxrl_ag.make("cartpole-continuous")[0].unwrapped
    key = jax.random.key(0)
    for a_disc, a_cont in ((1, 1.0), (0, -1.0)):
        d = jax.vmap(disc.step, in_axes=(None, 0, None, None))(key, states, a_disc, params)
        c = jax.vmap(cont.step, in_axes=(None, 0, None, None))(key, states, jnp.array([a_cont]), params)
        np.testing.assert_array_equal(np.asarray(d.obs), np.asarray(c.obs))
        np.testing.assert_array_equal(np.asarray(d.terminated), np.asarray(c.terminated))
    # half force does half the cart push at theta = 0
    s0 = _to_state(np.zeros((1, 4), np.float32))
    half = jax.vmap(cont.step, in_axes=(None, 0, None, None))(key, s0, jnp.array([0.5]), params)
    full = jax.vmap(cont.step, in_axes=(None, 0, None, None))(key, s0, jnp.array([1.0]), params)
    np.testing.assert_allclose(np.asarray(half.obs[0, 1]) * 2, np.asarray(full.obs[0, 1]), rtol=1e-6)


def test_params_are_vmappable_for_domain_randomisation():
    env, params = jaxrl_ag.make("cartpole")
    masses = jnp.array([0.05, 0.1, 0.5])
    batch = jax.vmap(lambda m: params.replace(masspole=m))(masses)
    _, state = env.reset(jax.random.key(0), params)
    ts = jax.vmap(env.step, in_axes=(None, None, None, 0))(jax.random.key(0), state, 1, batch)
    chex.assert_shape(ts.obs, (3, 4))
    assert len(set(np.asarray(ts.obs[:, 3]).tolist())) == 3  # theta_dot depends on the pole mass


def test_make_validates_values():
    with pytest.raises(ValueError, match="masspole"):
        jaxrl_ag.make("cartpole", masspole=-1.0)
    with pytest.raises(ValueError, match="numeric"):
        jaxrl_ag.make("cartpole", gravity="strong")
    with pytest.raises(ValueError, match="finite"):
        jaxrl_ag.make("cartpole", gravity=float("nan"))
