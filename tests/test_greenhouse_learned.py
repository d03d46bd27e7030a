"""What the greenhouse's learned row rests on: reset-time domain randomisation, the potential-based crop-value
reward (it telescopes to net profit plus the crop gained), the TD3 preset, and stored policies."""

from __future__ import annotations

import json
import os

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.algos import ddpg
from jaxrl_ag.algos.baselines import greenhouse_recipe
from jaxrl_ag.envs.greenhouse import env as ge
from jaxrl_ag.envs.greenhouse.randomization import EVAL_WEATHER_YEARS, NUM_TRAIN_WEATHER_YEARS

HOURS = 24


def _season(env, params, key, hours=HOURS):
    obs, s = env.reset(key, params)

    def body(c, _):
        obs, s = c
        ts = env.step(key, s, greenhouse_recipe(None, obs, key), params)
        return (ts.obs, ts.state), (ts.reward, ts.info["net_profit"])

    (_, s), (rew, profit) = jax.lax.scan(body, (obs, s), None, length=hours)
    return s, rew, profit


@pytest.mark.slow
def test_domain_randomisation_draws_a_season_per_reset_and_runs_under_it():
    dr, params = jaxrl_ag.make("greenhouse", domain_randomization=True)
    dr = dr.unwrapped
    plain = ge.Greenhouse()
    keys = jax.random.split(jax.random.key(0), 4)
    _, states = jax.vmap(dr.reset, in_axes=(0, None))(keys, params)
    drawn = states.drawn
    years = np.asarray(drawn.weather_year)
    assert ((0 <= years) & (years < NUM_TRAIN_WEATHER_YEARS)).all() and len(set(years.tolist())) == 4
    assert len(set(np.asarray(drawn.econ.price_cucumber).round(6).tolist())) == 4
    # One drawn season equals the plain env run under the drawn params (same reset key after the draw).
    one = jax.tree.map(lambda x: x[0], drawn)
    s_dr, r_dr, p_dr = jax.jit(lambda k: _season(dr, params, k))(keys[0])
    k_after = jax.random.split(keys[0])[0]  # the env splits the reset key: (its own, the draw's)
    s_pl, r_pl, p_pl = jax.jit(lambda k: _season(plain, one, k))(k_after)
    chex.assert_trees_all_close(r_dr, r_pl, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.asarray(s_dr.y), np.asarray(s_pl.y), rtol=1e-6)
    assert s_dr.drawn is not None and s_pl.drawn is None


def test_crop_value_reward_telescopes_to_profit_plus_crop_gained():
    base = ge.Greenhouse()
    params = base.default_params.replace(weather_year=EVAL_WEATHER_YEARS[0])
    shaped = params.replace(reward_crop_value=1.0, reward_scale=100.0)
    key = jax.random.key(1)
    season = jax.jit(lambda p: _season(base, p, key))  # one program: the reward weights are arguments
    s, rew, profit = season(shaped)
    _, rew0, profit0 = season(params)
    _, s0 = base.reset(key, params)
    gained = float(ge.crop_value(s.y, params) - ge.crop_value(s0.y, params))
    assert gained > 0  # a day of growth
    np.testing.assert_allclose(float(jnp.sum(rew)) / 100.0, float(profit[-1]) + gained, rtol=2e-4)
    np.testing.assert_allclose(float(jnp.sum(rew0)), float(profit0[-1]), rtol=2e-4)  # off: the source's
    np.testing.assert_allclose(np.asarray(profit), np.asarray(profit0))  # the info terms are unscaled


def test_greenhouse_preset_validates_and_refuses_a_bad_reward_weight():
    cfg = ddpg.TD3Config(env="greenhouse", **ddpg.TD3Config.PRESETS["greenhouse"])
    assert cfg.env_params["domain_randomization"] and cfg.first_update_iter < cfg.num_iters
    bad = {**ddpg.TD3Config.PRESETS["greenhouse"]["env_params"], "reward_crop_value": 2.0}
    with pytest.raises(ValueError, match="reward_crop_value"):
        ddpg.TD3Config(env="greenhouse", **{**ddpg.TD3Config.PRESETS["greenhouse"], "env_params": bad})
    with pytest.raises(ValueError, match="has no field"):
        jaxrl_ag.make("greenhouse", **{"econ.humidity": 0.4})
    assert float(jaxrl_ag.make("greenhouse", **{"econ.humidity_cost": 0.4})[1].econ.humidity_cost) == 0.4


def test_policy_file_round_trip_acts_identically(tmp_path):
    from jaxrl_ag.algos.common.policy_file import load_policy, save_policy

    cfg = ddpg.TD3Config(env="cartpole-continuous", **ddpg.TD3Config.PRESETS["tiny"])
    loop, _ = ddpg.make_loop(cfg)
    # fresh weights and statistics: what is stored is what acts (jitted: one program, not one per op)
    params = jax.jit(loop.init)(jax.random.key(0)).params
    stats = params.obs_stats.replace(mean=params.obs_stats.mean + 0.5)  # non-default statistics travel too
    params = params.replace(obs_stats=stats)
    stem = str(tmp_path / "policy")
    save_policy(stem, "td3", cfg, params, {"note": "tiny"})
    algo, cfg2, params2, meta = load_policy(stem)
    assert algo == "td3" and cfg2 == cfg and meta == {"note": "tiny"}
    obs = jax.random.normal(jax.random.key(1), (16, 4))
    act = jax.jit(jax.vmap(ddpg.make_act(cfg), in_axes=(None, 0, None)))  # one program for both parameter sets
    k = jax.random.key(2)
    np.testing.assert_array_equal(np.asarray(act(params, obs, k)), np.asarray(act(params2, obs, k)))
    assert os.path.getsize(stem + ".msgpack") < 100_000 and json.load(open(stem + ".json"))["algo"] == "td3"


@pytest.mark.optimized
def test_offset_action_zero_is_the_recipe_and_offsets_move_the_setpoints():
    recipe_env, offset_env = ge.Greenhouse(), ge.Greenhouse(offset_actions=True)
    params = recipe_env.default_params.replace(weather_year=EVAL_WEATHER_YEARS[0])
    key = jax.random.key(0)

    @jax.jit
    def both(params):
        obs, s = recipe_env.reset(key, params)
        _, s2 = offset_env.reset(key, params)

        def body(c, _):
            obs, s, s2 = c
            ts = recipe_env.step(key, s, greenhouse_recipe(None, obs, key), params)
            ts2 = offset_env.step(key, s2, jnp.zeros((3,)), params)
            return (ts.obs, ts.state, ts2.state), (ts.reward, ts2.reward)

        _, (r, r2) = jax.lax.scan(body, (obs, s, s2), None, length=HOURS)
        return r, r2, offset_env.setpoints(s2, jnp.array([1.0, -1.0, 1.0]), params)

    r, r2, sp = both(params)
    np.testing.assert_array_equal(np.asarray(r), np.asarray(r2))  # the same season, bit for bit
    c = params.control  # hour 0, no sun, lamps off: night base 400 ppm, 18 degC, 85 %
    np.testing.assert_allclose(np.asarray(sp), [400 + c.offset_co2_ppm, 18 - c.offset_t_k, 100.0], rtol=1e-6)
    with pytest.raises(ValueError, match="offset_actions"):
        ge.Greenhouse(offset_actions=True, scaled_actions=True)


@pytest.mark.slow
def test_stored_policy_reproduces_its_learned_row():
    """The committed CPU policy, flown again on the held-out years it was evaluated on, gives its row."""
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))  # the repository root
    from benchmarks.greenhouse.learned import evaluate_policy, totals_row
    from jaxrl_ag.algos.common.policy_file import load_policy

    stem = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results", "policies",
                        "greenhouse_td3_cpu-2core")
    algo, cfg, params, meta = load_policy(stem)
    totals, _ = evaluate_policy(cfg, params, tuple(meta["eval_years"]))
    row = totals_row("again", totals, float(ge.GreenhouseParams().crop.dmc))
    for k in ("cum_fw", "net_profit", "heat_mj", "humid_h"):
        np.testing.assert_allclose(row[k], meta["row"][k], rtol=1e-4)
