"""DDPG and TD3: they learn cartpole-continuous, resume exactly, refuse bad configs, their critic target
equals a NumPy transcription, the Ornstein-Uhlenbeck exploration has its stationary variance and restarts
with each episode, s' is the final observation through terminations and truncations, and TD3 updates its
actor and targets every `policy_delay` critic updates. Budgets are CPU-sized; the full runs are in
benchmarks/cartpole/ddpg.py."""

import re

import chex
import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.algos import ddpg
from jaxrl_ag.algos.common import checkpoint, networks, noise
from jaxrl_ag.algos.common import running_stats as rs
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS
from jaxrl_ag.algos.common.networks import scale_action
from jaxrl_ag.cli import main

# A short run: the defaults' networks and update rule on a quarter of their env steps.
_SHORT = dict(total_steps=10_000, num_logs=5, eval_episodes=16)
# A tiny run for the properties that do not need learning.
_TINY = dict(total_steps=480, buffer_size=400, learning_starts=80, num_logs=4, eval_episodes=4,
             actor_hidden=(16, 16), critic_hidden=(16, 16))


def _call(fn, *args, options=None):
    """fn(*args), compiled with the suite's settings (tests/conftest.py), or with `options` (COMPILER_OPTIONS:
    as runs.train compiles, LLVM at -O1, for a run long enough that the faster code pays for the compile)."""
    return jax.jit(fn).lower(*args).compile(compiler_options=options)(*args)


def _leaves(tree):
    """Leaves as NumPy arrays, PRNG keys as their raw data (so they compare)."""
    raw = [jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x
           for x in jax.tree.leaves(tree)]
    return [np.asarray(x) for x in raw]


# DDPG is TD3's loop with twin critics, policy delay and target smoothing off; its TD target and its
# training program are tested below, its learning run with `make test-all`.
@pytest.mark.parametrize("cls", [pytest.param(ddpg.DDPGConfig, marks=pytest.mark.slow), ddpg.TD3Config])
def test_learns_cartpole_continuous(cls):
    cfg = cls(**_SHORT)
    result = _call(jax.vmap(ddpg.make_train(cfg)), jax.random.split(jax.random.key(0), 1),
                   options=COMPILER_OPTIONS)
    chex.assert_shape(result.eval.returns, (1, 16))
    chex.assert_shape(result.metrics["episode_return"], (1, 5))
    learned = np.asarray(result.metrics["update_iters"])[0] > 0
    assert learned[1:].all() and bool(jnp.all(jnp.isfinite(result.metrics["critic_loss"][0, 1:])))
    # Random actions last ~22 steps; a quarter of the default budget must balance far longer.
    assert float(result.eval.returns.mean()) > 150.0, result.eval.returns.mean(1)


@pytest.mark.optimized
def test_resume_from_checkpoint_is_bit_identical(tmp_path):
    """TD3 with OU noise and observation normalisation, so every piece of the state is carried."""
    cfg = ddpg.TD3Config(**_TINY, exploration="ou", obs_norm=True)
    loop, _ = ddpg.make_loop(cfg)
    state0 = _call(loop.init, jax.random.key(3))
    uncut, m_uncut = _call(lambda s: loop.run(s, 0, 4), state0)
    # one program for both chunks: start is an argument
    run_two = jax.jit(loop.run, static_argnums=(2,)).lower(state0, jnp.int32(0), 2).compile()
    first, m1 = run_two(state0, jnp.int32(0))
    path = checkpoint.save(tmp_path / "ckpt", first)
    resumed, m2 = run_two(checkpoint.restore(path, state0), jnp.int32(2))
    for a, b in zip(_leaves(uncut), _leaves(resumed), strict=True):
        np.testing.assert_array_equal(a, b)
    for k in m_uncut:
        np.testing.assert_array_equal(np.asarray(m_uncut[k]), np.concatenate([m1[k], m2[k]]))
    # The run did learn something in between (updates ran, statistics moved).
    assert float(jnp.abs(uncut.params.obs_stats.mean).max()) > 0
    assert not np.array_equal(_leaves(uncut.critic_params)[0], _leaves(state0.critic_params)[0])


def test_zero_learning_rates_leave_parameters_unchanged_and_seeds_and_hparams_vmap():
    """The initial parameters come from the same compiled program as the run, so the comparison is bit for
    bit whatever XLA's passes do to the initialisers' float arithmetic."""
    cfg = ddpg.DDPGConfig(**_TINY)
    loop, _ = ddpg.make_loop(cfg)
    hp = jax.tree.map(lambda x: jnp.stack([x, x]), cfg.hparams())
    hp = hp.replace(actor_lr=jnp.array([0.0, 1e-3]), critic_lr=jnp.array([0.0, 1e-3]))
    keys = jnp.stack([jax.random.key(0), jax.random.key(0)])
    result, init = _call(lambda k, h: (jax.vmap(ddpg.make_train(cfg))(k, h), jax.vmap(loop.init)(k, h)),
                         keys, hp)
    pairs = ((result.state.params.actor, init.params.actor), (result.state.critic_params, init.critic_params))
    for got, start in pairs:
        for a, b in zip(_leaves(got), _leaves(start), strict=True):
            np.testing.assert_array_equal(a[0], b[0])
            assert not np.array_equal(a[1], b[1])


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["train", "cartpole-continuous", "td3", "--set", "bogus=1"], "no setting 'bogus'"),
        (["train", "cartpole-continuous", "ddpg", "--set", "policy_delay=0"], "policy_delay must be > 0"),
        (["train", "cartpole-continuous", "ddpg", "--set", "exploration=pink"], "exploration must be"),
        (["train", "cartpole-continuous", "td3", "--preset", "nope"], "no preset 'nope'"),
        (["train", "cartpole", "ddpg"], "continuous (Box) action space"),
    ],
)
def test_cli_refuses_a_bad_config_in_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(actor_lr=-1e-3), "actor_lr must be > 0"),
        (dict(critic_lr=0.0), "critic_lr must be > 0"),
        (dict(gamma=1.5), "gamma must be in"),
        (dict(tau=0.0), "tau must be > 0"),
        (dict(exploration_noise=-0.1), "exploration_noise must be >= 0"),
        (dict(ou_dt=0.0), "ou_dt must be > 0"),
        (dict(ou_theta=0.5, ou_dt=4.0), "ou_theta \\* ou_dt must be <= 1"),
        (dict(policy_delay=0), "policy_delay must be > 0"),
        (dict(updates_per_iter=0), "updates_per_iter must be > 0"),
        (dict(num_envs=64, buffer_size=32, batch_size=16), "num_envs \\(64\\) exceeds buffer_size \\(32\\)"),
        (dict(batch_size=512, buffer_size=256), "larger than the buffer"),
        # 10,000 steps of 8 envs in 50 log intervals: 25 x 50 x 8 = 10,000 taken, all before learning_starts.
        (dict(total_steps=10_000, num_envs=8, learning_starts=10_000), "leaves no update"),
        # 10,399 steps round down to 10,000 (whole intervals of 8 x 50), so 10,200 random steps are all of them.
        (dict(total_steps=10_399, num_envs=8, learning_starts=10_200), "leaves no update"),
        (dict(total_steps=100, num_envs=8), "less than one log interval"),
        (dict(total_steps=400, num_logs=4, num_envs=4, learning_starts=0, batch_size=512), "exceeds the 400"),
        (dict(max_resets=17), "max_resets must be in"),
        (dict(actor_hidden=(64, 0)), "widths must be > 0"),
        (dict(activation="sigmoid"), "unknown activation"),
        (dict(devices=2), "this process sees 1 device"),
        (dict(env="cartpole"), "continuous \\(Box\\) action space"),
    ],
)
def test_bad_config_is_refused_before_compiling(kw, message):
    with pytest.raises(ValueError, match=message):
        ddpg.DDPGConfig(**kw)


def test_presets_are_valid_configs():
    """Every preset builds (validated) on an env it fits (an env's own preset on that env); `td3` is
    TD3Config's defaults."""
    for cls in (ddpg.DDPGConfig, ddpg.TD3Config):
        assert "tiny" in cls.PRESETS
        for name, preset in cls.PRESETS.items():
            env = name if name in jaxrl_ag.list_envs() else "cartpole-continuous" if name == "tiny" else "walker"
            cls(env=env, **preset)
    seed = ddpg.DDPGConfig(env="walker", **ddpg.DDPGConfig.PRESETS["seed-003"])
    assert (seed.actor_hidden, seed.gamma, seed.tau, seed.buffer_size, seed.batch_size, seed.exploration) == (
        (256, 128, 64), 0.999, 0.001, 100_000, 128, "ou")
    td3 = jaxrl_ag.algos.get("td3").config()
    assert (td3.twin_critics, td3.policy_delay, td3.target_noise, td3.target_noise_clip) == (True, 2, 0.2, 0.5)


def _mlp(layers, x):
    """NumPy forward of our MLP (Dense + ReLU per layer): layers = [{'kernel', 'bias'}, ...]."""
    for layer in layers:
        x = np.maximum(x @ np.asarray(layer["kernel"], np.float64) + np.asarray(layer["bias"], np.float64), 0.0)
    return x


def _dense(layer, x):
    return x @ np.asarray(layer["kernel"], np.float64) + np.asarray(layer["bias"], np.float64)


def _layers(tree, name):
    block = tree.get(name, {})
    return [block[f"Dense_{i}"] for i in range(len(block))]


def _np_actor(params, obs):
    p = params["params"]
    return np.tanh(_dense(p["Dense_0"], _mlp(_layers(p, "MLP_0"), obs)))


def _np_critic(params, obs, action):
    p = params["params"]  # MLP_0: obs branch, MLP_1: action branch, MLP_2: after the merge
    h = np.concatenate([_mlp(_layers(p, "MLP_0"), obs), _mlp(_layers(p, "MLP_1"), action)], axis=-1)
    return _dense(p["Dense_0"], _mlp(_layers(p, "MLP_2"), h))[..., 0]


@pytest.mark.parametrize("twin", [False, True])
def test_td_target_equals_a_numpy_transcription(twin):
    """y = r + gamma (1 - terminated) min_i Q'_i(s', clip(pi'(s') + clip(0.6 eps, -0.5, 0.5), -1, 1)):
    TD3's min over twin critics and its clipped target smoothing; DDPG's target with one critic."""
    cfg = ddpg.TD3Config(env="aircraft", twin_critics=twin, actor_hidden=(8, 8), critic_obs_hidden=(6,),
                         critic_action_hidden=(5,), critic_hidden=(7,), final_init=0.5, total_steps=5_000)
    nets = ddpg._Nets(cfg, 4)
    batch, gamma, sigma, clip = 6, 0.97, 0.6, 0.5
    terminated = jnp.array([0.0, 1.0, 0.0, 0.0, 1.0, 0.0])

    def case(key):
        k_a, k_c, k_obs, k_r, k_noise = jax.random.split(key, 5)
        actor = nets.actor.init(k_a, jnp.zeros(22))
        critics = jax.vmap(nets.critic.init, in_axes=(0, None, None))(
            jax.random.split(k_c, nets.num_critics), jnp.zeros(22), jnp.zeros(4))
        next_obs = jax.random.normal(k_obs, (batch, 22))
        reward = jax.random.normal(k_r, (batch,))
        y = ddpg.td_target(nets, actor, critics, next_obs, reward, terminated, jnp.float32(gamma), k_noise,
                           jnp.float32(sigma), jnp.float32(clip))
        return actor, critics, next_obs, reward, jax.random.normal(k_noise, (batch, 4)), y

    actor, critics, next_obs, reward, eps, y = jax.device_get(_call(case, jax.random.key(7)))
    chex.assert_shape(y, (batch,))

    eps = np.asarray(eps, np.float64)  # the draw td_target makes from its key
    smoothing = np.clip(sigma * eps, -clip, clip)
    assert np.any(np.abs(sigma * eps) > clip)  # the clip is exercised
    s2 = np.asarray(next_obs, np.float64)
    a2 = np.clip(_np_actor(actor, s2) + smoothing, -1.0, 1.0)
    qs = [_np_critic(jax.tree.map(lambda x, i=i: x[i], critics), s2, a2) for i in range(nets.num_critics)]
    if twin:
        assert np.abs(qs[0] - qs[1]).min() > 1e-4  # two different critics, so the min matters
    want = np.asarray(reward, np.float64) + gamma * (1.0 - np.asarray(terminated)) * np.min(qs, axis=0)
    np.testing.assert_allclose(np.asarray(y), want, rtol=1e-5, atol=1e-5)
    # terminated rows carry the reward alone
    np.testing.assert_array_equal(np.asarray(y)[[1, 4]], np.asarray(reward)[[1, 4]])


def test_orthogonal_init_is_flax_s_one_matrix_at_a_time_under_vmap():
    """The networks' orthogonal initialiser draws flax's values, also vmapped over seeds and stacked
    critics, and there each QR factorises one matrix: a batched QR stalls TD3's twin critics split
    across CPU devices (networks.orthogonal)."""
    keys = jax.random.split(jax.random.key(0), 6).reshape(2, 3)  # (seeds, critics)
    shape = (7, 4)
    ours = jax.vmap(jax.vmap(lambda k: networks.orthogonal(2.0)(k, shape)))
    theirs = jax.vmap(jax.vmap(lambda k: nn.initializers.orthogonal(2.0)(k, shape)))
    w = jax.jit(ours)(keys)
    chex.assert_shape(w, (2, 3, 7, 4))
    np.testing.assert_array_equal(w, theirs(keys))
    np.testing.assert_allclose(np.einsum("scki,sckj->scij", w, w),  # W^T W = gain^2 I
                               np.broadcast_to(4.0 * np.eye(4), (2, 3, 4, 4)), atol=1e-5)
    qr_out_ranks = [len(dims.split(",")) for line in str(jax.make_jaxpr(ours)(keys)).splitlines()
                    if "= qr[" in line for dims in re.findall(r"f32\[([\d,]+)\]", line.split("=")[0])]
    assert qr_out_ranks and set(qr_out_ranks) == {2}, qr_out_ranks


def test_ou_noise_has_its_stationary_variance():
    """x' = x - theta x dt + sigma sqrt(dt) eps is AR(1) with coefficient 1 - theta dt: stationary variance
    sigma^2 / (theta (2 - theta dt)) = 0.1441 at Lillicrap's theta 0.15, sigma 0.2, dt 1 (the continuous
    process's sigma^2 / (2 theta) = 0.1333 is 8% off, so the discrete form is what is checked)."""
    theta, sigma, dt, n, steps = 0.15, 0.2, 1.0, 8192, 1100

    def body(x, key):
        x = noise.ou_step(x, key, theta, sigma, dt)
        return x, x

    _, xs = _call(lambda k: jax.lax.scan(body, jnp.zeros(n), jax.random.split(k, steps)), jax.random.key(0),
                  options=COMPILER_OPTIONS)  # 9M draws: the faster code pays for its compile
    xs = np.asarray(xs[100:], np.float64)  # 100 steps of burn-in: 0.85^100 ~ 1e-7
    want = noise.ou_stationary_variance(theta, sigma, dt)
    assert want == pytest.approx(sigma**2 / (theta * (2 - theta * dt)))
    assert xs.var() == pytest.approx(want, rel=0.015)
    assert abs(xs.mean()) < 0.01
    lag1 = np.mean(xs[1:] * xs[:-1]) / xs.var()
    assert lag1 == pytest.approx(1 - theta * dt, abs=0.01)


# One rollout of TD3 iterations serves three tests: episodes of at most 20 steps (so truncations happen as
# well as terminations), OU exploration, one critic update per vector step with the actor every second one.
_ROLL = dict(_TINY, num_envs=16, buffer_size=2_000, total_steps=1_920, learning_starts=160, updates_per_iter=1,
             exploration="ou", env_params={"max_steps": 20})
_ROLL_ITERS = 40


@pytest.fixture(scope="module")
def rollout():
    cfg = ddpg.TD3Config(**_ROLL)
    loop, _ = ddpg.make_loop(cfg)

    def run(key):
        def body(state, it):
            before = state
            state, metrics = loop.iteration(state, it)
            return state, {"ou": state.noise, "length": state.env_state.episode_length,
                           "obs": before.obs, "update_iters": metrics["update_iters"],
                           "actor": jax.tree.leaves(state.params.actor)[0],
                           "target_actor": jax.tree.leaves(state.target_actor)[0],
                           "critic": jax.tree.leaves(state.critic_params)[0],
                           "target_critic": jax.tree.leaves(state.target_critic)[0]}

        return jax.lax.scan(body, loop.init(key), jnp.arange(_ROLL_ITERS, dtype=jnp.int32))

    # s' stored in the buffer and the observation carried to the next step are one value computed in two
    # places of this program; XLA's fusion emitters (its default, which the suite turns off outside
    # `optimized` tests: tests/conftest.py) give both the same bits, as the test below asserts.
    state, trace = jax.device_get(_call(run, jax.random.key(1), options={"xla_cpu_use_fusion_emitters": True}))
    return cfg, state, trace


def test_ou_state_restarts_with_each_episode(rollout):
    """Per env, the OU state is 0 exactly where that env's episode just ended, and nonzero elsewhere."""
    _, _, trace = rollout
    chex.assert_shape(trace["ou"], (_ROLL_ITERS, 16, 1))
    fresh = trace["length"] == 0  # AutoReset(EpisodeStats(env)): a new episode has length 0
    assert fresh.sum() > 10
    np.testing.assert_array_equal(trace["ou"][fresh], 0.0)
    assert np.all(trace["ou"][~fresh] != 0.0)


def test_s_prime_is_the_final_obs_and_truncation_bootstraps(rollout):
    """Replayed transitions: where the pole fell, s' is the fallen state and terminated = 1; where the time
    limit cut the episode, terminated = 0 (so the target bootstraps) and s' is the state the step reached,
    not the next episode's reset state; elsewhere s' is the next observation acted on."""
    _, state, trace = rollout
    data, n = state.buffer.data, 16
    steps = _ROLL_ITERS * n
    obs, nxt = np.asarray(data.obs[:steps]), np.asarray(data.next_obs[:steps])
    term = np.asarray(data.terminated[:steps]) > 0
    ended = (trace["length"] == 0).reshape(-1)  # the episode ended at this transition
    trunc = ended & ~term
    assert term.sum() > 5 and trunc.sum() > 5
    fallen = (np.abs(nxt[:, 2]) > 12 * 2 * np.pi / 360) | (np.abs(nxt[:, 0]) > 2.4)
    np.testing.assert_array_equal(fallen, term)  # terminated exactly where s' is outside the bounds
    acted_next = trace["obs"][1:].reshape(-1, 4)  # the observation acted on at the following vector step
    cont = ~ended[:-n]
    np.testing.assert_array_equal(nxt[:-n][cont], acted_next[cont])
    # at a truncation the next acted-on observation is a reset state (|x| <= 0.05), s' is not
    assert np.all(np.abs(acted_next[trunc[:-n]]) <= 0.05)
    assert np.all(np.abs(nxt[:-n][trunc[:-n]] - acted_next[trunc[:-n]]).max(-1) > 0.05)
    np.testing.assert_array_equal(obs[n:], acted_next)


def test_td3_updates_actor_and_targets_every_second_critic_update(rollout):
    cfg, _, trace = rollout
    changed = {k: np.any(trace[k][1:] != trace[k][:-1], axis=tuple(range(1, trace[k].ndim)))
               for k in ("actor", "target_actor", "critic", "target_critic")}
    learning = trace["update_iters"][1:] > 0
    assert learning.sum() > 20 and not learning[0]
    np.testing.assert_array_equal(changed["critic"], learning)  # the critic at every update
    g = np.cumsum(learning)  # critic updates made so far; the actor steps on every second one
    actor_step = learning & (g % cfg.policy_delay == 0)
    assert 0 < actor_step.sum() < learning.sum()
    for k in ("actor", "target_actor", "target_critic"):
        np.testing.assert_array_equal(changed[k], actor_step, err_msg=k)


def test_actions_cover_the_box_and_act_normalises_like_the_learner():
    low, high = np.array([300.0, 10.0, 50.0, 0.0]), np.array([1600.0, 35.0, 100.0, 1.0])
    np.testing.assert_allclose(np.asarray(scale_action(jnp.array([-1.0, 1.0, 0.0, 1.0]), low, high)),
                               [300.0, 35.0, 75.0, 1.0])
    cfg = ddpg.DDPGConfig(env="greenhouse", env_params={"lamp_action": True}, obs_norm=True, total_steps=30_000,
                          num_logs=2, buffer_size=1_000, final_init=1.0)  # large outputs, so the input shows
    env, params = jaxrl_ag.make("greenhouse", lamp_action=True)
    space = env.action_space(params)
    chex.assert_trees_all_close(space.low, low)
    obs_dim = env.observation_space(params).shape[0]
    nets = ddpg._Nets(cfg, 4)
    act = ddpg.make_act(cfg)

    def case(key):
        actor = nets.actor.init(key, jnp.zeros(obs_dim))
        obs = jax.random.normal(jax.random.fold_in(key, 1), (64, obs_dim)) * 50.0 + 20.0
        stats = rs.update(rs.update(rs.init((obs_dim,)), obs[:40]), obs[40:])
        a = jax.vmap(act, in_axes=(None, 0, None))(ddpg.PolicyParams(actor, stats), obs, key)
        want = scale_action(nets.actor.apply(actor, rs.normalize(stats, obs, cfg.obs_clip)), low, high)
        raw = scale_action(nets.actor.apply(actor, obs), low, high)
        return obs, stats, a, want, raw

    obs, stats, a, want, raw = jax.device_get(_call(case, jax.random.key(0)))
    np.testing.assert_allclose(stats.mean, obs.mean(0), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(stats.var, obs.var(0), rtol=1e-3)
    chex.assert_shape(a, (64, 4))
    np.testing.assert_allclose(a, want, rtol=1e-6)
    assert np.abs(a - raw).max() > 1.0  # unnormalised observations would give other actions
    assert np.all((np.asarray(a) >= low) & (np.asarray(a) <= high))
