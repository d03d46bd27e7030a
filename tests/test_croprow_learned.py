"""TD-MPC2 on the crop row: the presets validate and build for both observations, the PID seed policy fills
the replay with the reference's actions for the stored observations, and a trained TD-MPC2 policy
round-trips through `save_policy`/`load_policy` (and `jaxrl-ag eval`'s loader) acting identically."""

from __future__ import annotations

import dataclasses

import chex
import jax
import numpy as np
import pytest

from jaxrl_ag.algos import tdmpc2
from jaxrl_ag.algos.baselines import make_reference
from jaxrl_ag.algos.common.policy_file import load_policy, save_policy
from jaxrl_ag.core.registry import make
from jaxrl_ag.envs.croprow.lidar_math import RANGE_MAX

PRESETS = tdmpc2.Config.PRESETS


@pytest.mark.parametrize("env,preset,encoder", [("croprow-gt", "croprow-gt", "mlp"),
                                                 ("croprow", "croprow", "mlp"),
                                                 ("croprow", "croprow-lidar-cpu", "mlp"),
                                                 ("croprow", "croprow-cpu", "mlp")])
def test_croprow_presets_validate_and_build(env, preset, encoder):
    cfg = tdmpc2.Config(env=env, **PRESETS[preset])
    assert cfg.encoder == encoder and cfg.horizon == 3 and not cfg.episodic  # the source's settings
    # the LiDAR presets encode proximities exp(-r / 0.5 m); features (and croprow-cpu, for either env) as given
    assert cfg.obs_proximity == (0.5 / 6.0 if preset in ("croprow", "croprow-lidar-cpu") else 0.0)
    if cfg.obs_proximity:  # 0.5 m in the observation's units (range / RANGE_MAX)
        assert cfg.obs_proximity * RANGE_MAX == pytest.approx(0.5)
    assert cfg.updates_per_iter >= 1 and cfg.seed_iters_for(cfg.episode_length_of(make(env)[1])) < cfg.num_iters
    loop, _ = tdmpc2.make_loop(cfg)
    state = jax.eval_shape(loop.init, jax.random.key(0))  # shapes only: the GPU sizes are not allocated
    obs_dim = 4 if env == "croprow-gt" else 1081
    chex.assert_shape(state.obs, (cfg.num_envs, obs_dim))
    chex.assert_shape(state.buffer.obs, (cfg.num_envs, cfg.capacity_per_env, obs_dim))
    first = "conv_0" if encoder == "conv1d" else "layer_0"
    assert first in state.params["encoder"]
    assert "termination" not in state.params


def test_seed_policy_refusals():
    with pytest.raises(ValueError, match="no reference controllers"):
        tdmpc2.Config(env="cartpole-continuous", seed_policy="pid", **PRESETS["tiny"])
    with pytest.raises(ValueError, match="seed_policy='pid'"):
        tdmpc2.Config(env="croprow-gt", env_params={"planar": True}, demo_envs=0.5, **PRESETS["tiny"])
    with pytest.raises(ValueError, match="seed_policy must be one of"):
        tdmpc2.Config(env="croprow-gt", env_params={"planar": True}, seed_policy="expert", **PRESETS["tiny"])


def _pid_config() -> tdmpc2.Config:
    # 4 envs: env 0 demonstrates throughout (demo_envs 0.25), envs 0-1 act with the PID while seeding
    # (seed_policy_envs 0.5), envs 2-3 act uniformly then; 10 seeding vector steps of 50. Acting with the
    # policy prior (mpc=False) keeps the planner out of this program; the round trip plans.
    tiny = {**PRESETS["tiny"], "num_envs": 4, "total_steps": 200, "seed_steps": 40, "buffer_size": 200}
    # A 10 m row: the field's draw (the reset) compiles in a fraction of a 120 m row's time.
    return tdmpc2.Config(env="croprow-gt", env_params={"planar": True, "row_length": 10.0}, seed_policy="pid",
                         seed_policy_envs=0.5, demo_envs=0.25, prior_coef=1.0, mpc=False, **tiny)


@pytest.fixture(scope="module")
def pid_run():
    cfg = _pid_config()
    loop, _ = tdmpc2.make_loop(cfg)
    state = jax.jit(loop.init)(jax.random.key(3))
    run = jax.jit(loop.run, static_argnums=(2,)).lower(state, 0, cfg.num_logs).compile(
        compiler_options={"xla_backend_optimization_level": 0})  # compiling is most of this test's time
    state, metrics = run(state, 0)
    return cfg, state, metrics


def test_pid_seed_policy_fills_the_replay_with_pid_actions(pid_run):
    cfg, state, metrics = pid_run
    env, params = make(cfg.env, **cfg.env_params)
    ref = make_reference(cfg.env, "pid", env, params)
    buf = state.buffer
    seed_iters = cfg.seed_iters_for(cfg.episode_length_of(params))
    assert int(buf.t) == cfg.num_iters == buf.reward.shape[1]  # every step is still in the ring
    pid = jax.vmap(jax.vmap(lambda o: ref.act(ref.act_params, o, jax.random.key(0))))(buf.obs)  # (N, C, 2)
    same = np.all(np.abs(np.asarray(pid - buf.action)) < 1e-6, axis=-1)  # (N, C); the action box is [-1, 1]^2
    assert same[0].all()  # the demonstrating env, seeding and online
    assert same[1, :seed_iters].all() and not same[1, seed_iters:].any()  # PID while seeding, then planned
    assert not same[2:, :seed_iters].any()  # uniform while seeding
    assert np.isfinite(np.asarray(metrics["bc_loss_sum"])).all() and float(metrics["bc_loss_sum"].sum()) > 0


def test_tdmpc2_policy_round_trips_through_save_and_load(pid_run, tmp_path):
    from jaxrl_ag import runs

    cfg, state, _ = pid_run
    cfg = dataclasses.replace(cfg, mpc=True)  # the same parameters, acting through the planner
    stem = str(tmp_path / "croprow_tdmpc2")
    save_policy(stem, "tdmpc2", cfg, state.params, {"note": "test"})
    algo, cfg2, params2, meta = load_policy(stem)
    assert algo == "tdmpc2" and cfg2 == cfg and meta["note"] == "test"
    chex.assert_trees_all_equal(params2, jax.device_get(state.params))
    act = jax.jit(jax.vmap(tdmpc2.make_act(cfg), in_axes=(None, 0, 0)))
    obs = state.buffer.obs[:, -1]
    keys = jax.random.split(jax.random.key(1), obs.shape[0])
    np.testing.assert_array_equal(np.asarray(act(state.params, obs, keys)), np.asarray(act(params2, obs, keys)))
    # `jaxrl-ag eval STEM` (runs.evaluate_policy_file) plans with the loaded parameters inside a jitted
    # evaluation (NumPy leaves from msgpack could not be indexed by the planner's traced Q-head choice).
    summary = runs.evaluate_policy_file(stem, episodes=2, seed=5, max_steps=4)
    assert summary["algo"] == "tdmpc2" and summary["eval_episodes"] == 2
    assert 0 < summary["eval_return_mean"] <= 4 * 0.5  # eq. 3.10's reward is in (0, 0.5] per step
