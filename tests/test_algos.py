"""The training algorithms and references: they learn, resume exactly, refuse bad configs, and the
references reproduce the cartpole seed's numbers. Budgets are CPU-sized; full runs are in benchmarks/."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.algos import dqn, ppo, reinforce
from jaxrl_ag.algos.baselines import cartpole_naive, make_reference
from jaxrl_ag.algos.common import checkpoint, optim
from jaxrl_ag.algos.common.evaluate import evaluate
from jaxrl_ag.algos.mpc import MPPI, cartpole_cost


def _train(make_train, cfg, seeds=2, key=0):
    return jax.jit(jax.vmap(make_train(cfg)))(jax.random.split(jax.random.key(key), seeds))


@pytest.mark.optimized
def test_dqn_learns_cartpole():
    cfg = dqn.Config(total_steps=30_000, learning_starts=2_000, num_logs=10, eval_episodes=32)
    result = _train(dqn.make_train, cfg)
    chex.assert_shape(result.eval.returns, (2, 32))
    chex.assert_shape(result.metrics["episode_return"], (2, 10))
    # Random play lasts ~22 steps; 30k steps of DQN must do much better on both seeds.
    assert float(result.eval.returns.mean(1).min()) > 100.0, result.eval.returns.mean(1)
    assert bool(jnp.all(jnp.isfinite(result.metrics["loss"])))


def test_ppo_learns_cartpole():
    cfg = ppo.Config(total_steps=131_072, num_logs=8, eval_episodes=32)
    result = _train(ppo.make_train, cfg)
    assert float(result.eval.returns.mean(1).min()) > 200.0, result.eval.returns.mean(1)


@pytest.mark.optimized
def test_reinforce_learns_cartpole():
    cfg = reinforce.Config(num_envs=32, total_steps=640_000, num_logs=8, eval_episodes=32)
    result = _train(reinforce.make_train, cfg)
    assert float(result.eval.returns.mean(1).min()) > 100.0, result.eval.returns.mean(1)


def test_ppo_continuous_actions_learn():
    cfg = ppo.Config(env="cartpole-continuous", total_steps=131_072, num_logs=8, eval_episodes=32)
    result = _train(ppo.make_train, cfg, seeds=1)
    assert float(result.eval.returns.mean()) > 100.0, result.eval.returns.mean()


# One vmapped DQN run over three hyperparameter rows serves four tests (one compiled program): row 0 with
# learning rate 0, row 1 with learning rate 1e-3, row 2 with eps_fraction = 0 (the config's, as a user sets it).
_HP_CFG = dict(total_steps=4_000, learning_starts=1_500, buffer_size=2_000, num_logs=4, eval_episodes=2)


@pytest.fixture(scope="module")
def dqn_hparam_rows():
    cfg = dqn.Config(**_HP_CFG)
    no_decay = dqn.Config(**_HP_CFG, eps_fraction=0.0)
    loop, _ = dqn.make_loop(cfg)
    rows = [cfg.hparams().replace(learning_rate=jnp.float32(0.0)),
            cfg.hparams().replace(learning_rate=jnp.float32(1e-3)), no_decay.hparams()]
    batch = jax.tree.map(lambda *x: jnp.stack([jnp.asarray(v, jnp.float32) for v in x]), *rows)
    keys = jnp.stack([jax.random.key(0)] * 3)
    result = jax.jit(jax.vmap(dqn.make_train(cfg)))(keys, batch)
    init = jax.vmap(loop.init)(keys, batch)
    return no_decay, jax.device_get(result), jax.device_get(init)


def test_zero_learning_rate_leaves_parameters_unchanged_and_hparams_vmap(dqn_hparam_rows):
    """Hyperparameters are arrays the run can be vmapped over; lr = 0 must leave the network as initialised."""
    _, result, init = dqn_hparam_rows
    chex.assert_shape(result.metrics["loss"], (3, 4))
    for a, b in zip(jax.tree.leaves(result.state.params), jax.tree.leaves(init.params), strict=True):
        np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
        assert not np.array_equal(np.asarray(a[1]), np.asarray(b[1]))
        assert not np.array_equal(np.asarray(a[2]), np.asarray(b[2]))


@pytest.mark.parametrize("algo", ["dqn", "ppo"])
def test_resume_from_checkpoint_is_bit_identical(algo, tmp_path):
    if algo == "dqn":
        cfg = dqn.Config(total_steps=4_000, learning_starts=500, buffer_size=2_000, num_logs=4)
        loop, _ = dqn.make_loop(cfg)
    else:
        cfg = ppo.Config(num_envs=8, num_steps=16, total_steps=4 * 8 * 16 * 2, num_logs=4)
        loop, _ = ppo.make_loop(cfg)
    state0 = jax.jit(loop.init)(jax.random.key(3))
    uncut, m_uncut = jax.jit(lambda s: loop.run(s, 0, 4))(state0)
    half = jax.jit(loop.run, static_argnums=(2,))  # one program for both halves: start is an argument
    first, m1 = half(state0, jnp.int32(0), 2)
    path = checkpoint.save(tmp_path / "ckpt", first)
    with pytest.raises(FileExistsError):
        checkpoint.save(path, first)  # never replaced without being asked
    resumed, m2 = half(checkpoint.restore(path, state0), jnp.int32(2), 2)
    for a, b in zip(jax.tree.leaves(uncut), jax.tree.leaves(resumed), strict=True):
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for k in m_uncut:
        np.testing.assert_array_equal(np.asarray(m_uncut[k]), np.concatenate([m1[k], m2[k]]))


def test_dqn_stores_the_final_observation_not_the_reset_one(dqn_hparam_rows):
    """s' of a terminal transition is the fallen state (|theta| > 12 deg or |x| > 2.4), not a fresh reset:
    the last 2,000 transitions of each hyperparameter row's run."""
    _, result, _ = dqn_hparam_rows
    for row in range(3):
        data = jax.tree.map(lambda x, row=row: np.asarray(x[row]), result.state.buffer.data)
        term = data.terminated > 0
        assert term.sum() > 20
        nxt = data.next_obs[term]
        assert np.all((np.abs(nxt[:, 2]) > 0.2094) | (np.abs(nxt[:, 0]) > 2.4))
        # Non-terminal transitions follow the Euler step: x' = x + 0.02 * x_dot.
        live = ~term
        np.testing.assert_allclose(data.next_obs[live, 0], data.obs[live, 0] + 0.02 * data.obs[live, 1],
                                   atol=1e-5)


@pytest.mark.parametrize(
    "make_cfg, message",
    [
        (lambda: dqn.Config(learning_rate=-1e-3), "learning_rate must be > 0"),
        (lambda: dqn.Config(batch_size=100_000), "larger than the buffer"),
        (lambda: dqn.Config(env="cartpole-continuous"), "discrete action space"),
        (lambda: dqn.Config(gamma=1.5), "gamma must be in"),
        (lambda: dqn.Config(loss="l1"), "loss must be"),
        (lambda: ppo.Config(num_envs=3, num_steps=5, num_minibatches=4), "num_minibatches"),
        (lambda: ppo.Config(total_steps=10), "less than one log interval"),
        (lambda: reinforce.Config(env="nope"), "unknown environment"),
        (lambda: reinforce.Config(num_steps=499), "must be >= the env's max_steps"),
        # learning_starts equal to the steps actually taken: 10,050 rounds down to 10,000 (50 x 20 x 10)
        (lambda: dqn.Config(total_steps=10_050, learning_starts=10_000), "leaves no update"),
        (lambda: dqn.Config(total_steps=10_000, learning_starts=10_000), "leaves no update"),
        (lambda: dqn.Config(num_envs=64, buffer_size=32, batch_size=16), "exceeds buffer_size"),
    ],
)
def test_bad_config_is_refused_before_compiling(make_cfg, message):
    with pytest.raises(ValueError, match=message):
        make_cfg()


def test_naive_controller_matches_the_seed():
    env, params = jaxrl_ag.make("cartpole")
    res = jax.jit(lambda k: evaluate(env, params, cartpole_naive, None, k, 1000))(jax.random.key(0))
    # The seed reports 42.22 over 1000 episodes; the rule is the same, so only sampling noise differs
    # (std of the mean ~ 9 / sqrt(1000) ~ 0.3).
    assert abs(float(res.mean) - 42.22) < 1.5


def test_evaluate_matches_a_python_rollout():
    env, params = jaxrl_ag.make("cartpole")
    res = jax.jit(lambda k: evaluate(env, params, cartpole_naive, None, k, 3))(jax.random.key(5))
    k_reset, _ = jax.random.split(jax.random.key(5))
    for i, k in enumerate(jax.random.split(k_reset, 3)):
        obs, state = env.reset(k, params)
        total, done = 0.0, False
        while not done:
            ts = env.step(jax.random.key(0), state, cartpole_naive(None, obs, None), params)
            total += float(ts.reward)
            obs, state, done = ts.obs, ts.state, bool(ts.done)
        assert total == float(res.returns[i])


@pytest.mark.optimized
def test_enumeration_mpc_balances_every_episode():
    env, params = jaxrl_ag.make("cartpole")
    ref = make_reference("cartpole", "mpc", env, params)
    res = jax.jit(lambda k: evaluate(env, params, ref.act, ref.act_params, k, 8, use_state=True))(
        jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(res.returns), 500.0)


def test_mppi_keeps_the_continuous_pole_up():
    env, params = jaxrl_ag.make("cartpole-continuous", max_steps=200)
    planner = MPPI(env, horizon=20, num_samples=128, iterations=2, cost=cartpole_cost(), temperature=10.0)
    res = jax.jit(lambda k: evaluate(env, params, planner.policy(), params, k, 4, use_state=True))(
        jax.random.key(0))
    assert float(res.returns.min()) >= 150.0, res.returns  # random actions last ~22 steps


def test_reference_registry_errors():
    env, params = jaxrl_ag.make("cartpole")
    with pytest.raises(ValueError, match="valid: mpc, naive"):
        make_reference("cartpole", "lqr", env, params)


def test_evaluate_keeps_each_episodes_last_info():
    """`final_info` holds the info of the step on which each episode ended: for the naive cartpole rule,
    an episode shorter than 500 steps ended because the pole or the cart crossed its threshold."""
    env, params = jaxrl_ag.make("cartpole")
    res = jax.jit(lambda k: evaluate(env, params, cartpole_naive, None, k, 64, final_info=("x", "theta")))(
        jax.random.key(0))
    lengths, x, theta = (np.asarray(a) for a in (res.lengths, res.final_info["x"], res.final_info["theta"]))
    chex.assert_shape([x, theta], [(64,), (64,)])
    fell = lengths < 500
    assert fell.sum() > 50
    assert np.all((np.abs(theta[fell]) > params.theta_threshold_radians) | (np.abs(x[fell]) > params.x_threshold))


def test_evaluate_keeps_the_bounds_info_for_episodes_still_running():
    """An episode cut by `max_steps` keeps the info of its last (the bound's) step, not zeros: 5 steps
    of the naive rule, replayed by hand from the same resets (cartpole's step uses no randomness)."""
    env, params = jaxrl_ag.make("cartpole")
    key, n, bound = jax.random.key(2), 16, 5
    res = evaluate(env, params, cartpole_naive, None, key, n, max_steps=bound, final_info=("x",))
    assert not np.asarray(res.finished).any()
    resets = jax.random.split(jax.random.split(key)[0], n)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(resets, params)
    for _ in range(bound):
        actions = jax.vmap(cartpole_naive, in_axes=(None, 0, None))(None, obs, None)
        ts = jax.vmap(env.step, in_axes=(None, 0, 0, None))(key, state, actions, params)
        obs, state = ts.obs, ts.state
    assert np.all(np.asarray(ts.info["x"]) != 0)
    np.testing.assert_array_equal(np.asarray(res.final_info["x"]), np.asarray(ts.info["x"]))


def test_gradient_mpc_costs_nothing_after_the_simulated_episode_ends():
    """GradientMPC's objective counts only live steps: with cost 1 per step and a constant push that makes
    the pole fall, the objective is the number of steps up to and including the one that terminates."""
    from jaxrl_ag.algos.mpc import GradientMPC

    env, params = jaxrl_ag.make("cartpole-continuous")
    mpc = GradientMPC(env, horizon=60, iterations=1, cost=lambda ts: jnp.ones((), jnp.float32))
    _, state = env.reset(jax.random.key(0), params)
    seq = jnp.ones((60, 1))
    objective = float(mpc.objective(params, state, seq, jax.random.key(1)))
    s, steps = state, 0
    for _ in range(60):
        ts = env.step(jax.random.key(1), s, seq[0], params)
        s, steps = ts.state, steps + 1
        if bool(ts.done):
            break
    assert steps < 60, "the constant push should end the episode inside the horizon"
    assert objective == steps


def test_flat_optimiser_equals_the_per_leaf_chain():
    """`optim.clipped_adam` runs clip + Adam on the parameters flattened into one vector: per element the same
    arithmetic as optax's chain on each leaf (only the global norm's summation order differs), with clipping
    active (grad norm > max) in some steps and not in others."""
    import optax

    keys = jax.random.split(jax.random.key(3), 4)
    params = {"a": {"w": jax.random.normal(keys[0], (4, 64)), "b": jnp.zeros(64)},
              "v": jax.random.normal(keys[1], (64, 1))}
    flat, leaf = optim.clipped_adam(0.5, eps=1e-5), optax.chain(optax.clip_by_global_norm(0.5),
                                                                   optax.scale_by_adam(eps=1e-5))
    @jax.jit  # one program for the four steps: the step index and the gradient scale are arguments
    def both_steps(p_flat, s_flat, p_leaf, s_leaf, i, scale):
        grads = jax.tree.map(lambda x: scale * jax.random.normal(jax.random.fold_in(keys[2], i), x.shape), params)
        p_flat, s_flat = optim.step(flat, p_flat, grads, s_flat, jnp.float32(1e-2))
        u, s_leaf = leaf.update(grads, s_leaf, p_leaf)
        return p_flat, s_flat, optax.apply_updates(p_leaf, jax.tree.map(lambda g: -1e-2 * g, u)), s_leaf

    p_flat, p_leaf, s_flat, s_leaf = params, params, flat.init(params), leaf.init(params)
    for i, scale in enumerate((0.01, 3.0, 0.05, 10.0)):
        p_flat, s_flat, p_leaf, s_leaf = both_steps(p_flat, s_flat, p_leaf, s_leaf, i, jnp.float32(scale))
    chex.assert_trees_all_equal_shapes(p_flat, params)
    chex.assert_trees_all_close(p_flat, p_leaf, rtol=1e-5, atol=1e-6)
    assert not np.allclose(np.asarray(p_flat["v"]), np.asarray(params["v"]))  # the steps moved the parameters


def test_dqn_without_epsilon_decay_stays_finite(dqn_hparam_rows):
    """eps_fraction = 0 means epsilon is eps_end from the first step (it used to be 0/0 = NaN)."""
    cfg, result, _ = dqn_hparam_rows
    assert cfg.eps_fraction == 0.0
    np.testing.assert_allclose(np.asarray(result.metrics["epsilon"][2]), cfg.eps_end, rtol=1e-6)
    assert np.all(np.isfinite(np.asarray(result.metrics["loss"][2, 1:])))
    assert float(result.metrics["epsilon"][0, 0]) > cfg.eps_end + 0.1  # the other rows decay from 1


def test_dqn_loss_averages_over_update_iterations_only(dqn_hparam_rows):
    """An interval without updates logs NaN, not 0; a partly warm-up interval averages its updates only."""
    _, result, _ = dqn_hparam_rows
    for row in range(3):
        m = jax.tree.map(lambda x, row=row: np.asarray(x[row]), result.metrics)
        np.testing.assert_array_equal(m["update_iters"], [0, 50, 100, 100])  # 100 iterations of 10 envs each
        assert np.isnan(m["loss"][0]) and np.all(np.isfinite(m["loss"][1:]))
        np.testing.assert_allclose(m["loss"][1:], m["loss_sum"][1:] / m["update_iters"][1:], rtol=1e-6)


def _never_falls():
    """CartPole with thresholds out of reach: no episode terminates, only a time limit ends one."""
    from jaxrl_ag.envs.cartpole import CartPole

    params = CartPole().default_params.replace(theta_threshold_radians=1e9, x_threshold=1e9)
    return CartPole(), params


def test_evaluate_honours_an_explicit_step_bound_over_params():
    """TimeLimit(env, max_steps=1000) with params.max_steps = 500: evaluate(max_steps=1000) runs the whole
    1,000 steps (it used to stop at params.max_steps and call the episodes finished)."""
    from jaxrl_ag.core.wrappers import TimeLimit

    base, params = _never_falls()
    env = TimeLimit(base, max_steps=1000)
    assert int(params.max_steps) == 500
    res = jax.jit(lambda k: evaluate(env, params, cartpole_naive, None, k, 4, max_steps=1000))(jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(res.lengths), 1000)
    np.testing.assert_array_equal(np.asarray(res.returns), 1000.0)
    assert bool(np.all(np.asarray(res.finished)))


def test_evaluate_flags_episodes_still_running_at_the_bound():
    from jaxrl_ag.core.wrappers import TimeLimit

    base, params = _never_falls()
    env = TimeLimit(base, max_steps=1000)
    res = jax.jit(lambda k: evaluate(env, params, cartpole_naive, None, k, 4, max_steps=700))(jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(res.lengths), 700)
    assert not bool(np.any(np.asarray(res.finished)))


def test_checkpoint_takes_zero_size_leaves(tmp_path):
    """An env state with no joints (the planar crop-row robot's empty qpos) must save and restore."""
    tree = {"qpos": jnp.zeros((0,)), "pair": jnp.zeros((3, 0), jnp.int32), "x": jnp.arange(4.0),
            "key": jax.random.key(7)}
    path = checkpoint.save(tmp_path / "ckpt", tree)
    like = jax.tree.map(jnp.zeros_like, {k: v for k, v in tree.items() if k != "key"})
    back = checkpoint.restore(path, {**like, "key": jax.random.key(0)})
    chex.assert_shape([back["qpos"], back["pair"]], [(0,), (3, 0)])
    assert back["pair"].dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(back["x"]), np.arange(4.0))
    np.testing.assert_array_equal(np.asarray(jax.random.key_data(back["key"])),
                                  np.asarray(jax.random.key_data(jax.random.key(7))))
