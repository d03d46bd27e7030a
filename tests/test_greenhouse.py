"""The greenhouse simulator against an independent float64 NumPy/SciPy model, conservation and bounds."""

from __future__ import annotations

import os
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.algos.baselines import greenhouse_recipe, make_reference
from jaxrl_ag.envs.greenhouse import SAMPLE_CSV, Greenhouse, GreenhouseParams, load_weather_csv
from jaxrl_ag.envs.greenhouse import env as ge

sys.path.insert(0, os.path.dirname(__file__))
from greenhouse_reference import reference_run  # noqa: E402  (tests/ is on sys.path under pytest)

ENV = Greenhouse()
PARAMS = GreenhouseParams()


@pytest.fixture(scope="module")
def midseason():
    """The recipe season run to day 30 (harvest under way), plus the next 2 days by the jitted step."""
    key = jax.random.key(3)

    @jax.jit
    def run(key):
        obs, s = ENV.reset(key, PARAMS)

        def body(c, _):
            obs, s = c
            ts = ENV.step(key, s, greenhouse_recipe(None, obs, key), PARAMS)
            return (ts.obs, ts.state), (ts.state.y, ts.state.totals)

        (_, s), (ys, tot) = jax.lax.scan(body, (obs, s), None, length=32 * 24)
        return s, ys, tot

    return run(key)


def test_float32_step_matches_float64_solve_ivp(midseason):
    s_end, ys, tot = midseason
    start, hours = 30 * 24, 48
    y0 = np.asarray(ys[start - 1], np.float64)
    wkey = s_end.wkey
    times = (start * 3600.0 + ENV.dt * np.arange(hours * ENV.substeps + 1)).astype(np.float32)
    rows = np.asarray(ENV.weather_at(wkey, jnp.asarray(times), PARAMS), np.float64)
    ref = reference_run(y0, start, hours, rows, PARAMS, ENV.dt)
    ours = np.asarray(ys[start:start + hours], np.float64)
    # Harvested dry weight over the window (a whole season: benchmarks/greenhouse_throughput.py --accuracy).
    dw_ours = float(tot[start + hours - 1, 0] - tot[start - 1, 0])
    dw_ref = float(ref[-1, 9])
    assert dw_ref > 1e-3, "the window should include harvest"
    assert abs(dw_ours - dw_ref) / dw_ref < 0.01
    for i, name in [(0, "T"), (1, "CO2"), (2, "vapour")]:
        rms = np.sqrt(np.mean((ours[:, i] - ref[:, i]) ** 2)) / np.sqrt(np.mean(ref[:, i] ** 2))
        assert rms < 0.01, f"{name} RMS rel error {rms}"
    np.testing.assert_allclose(ours[-1, 3:7], ref[-1, 3:7], rtol=0.01)


@pytest.fixture(scope="module")
def season():
    env, params = jaxrl_ag.make("greenhouse")
    ref = make_reference("greenhouse", "recipe", env, params)

    @jax.jit
    def run(key):
        obs, s = env.reset(key, params)

        def body(c, _):
            obs, s = c
            ts = env.step(key, s, ref.act(ref.act_params, obs, key), params)
            return (ts.obs, ts.state), (ts.reward, ts.info["cum_fw"], ts.info["net_profit"])

        (_, s1), out = jax.lax.scan(body, (obs, s), None, length=params.max_steps)
        return s, s1, out

    return params, run(jax.random.key(0))


def test_recipe_season_in_source_ranges_and_co2_balance_closes(season):
    params, (s0, s1, (reward, cum_fw, profit)) = season
    s0, s1 = s0.env_state, s1.env_state
    tot = np.asarray(s1.totals, np.float64)
    k = ge.K
    # Table III ranges for ~4 months (calibrated, CALIBRATION.md).
    assert 35.0 <= float(cum_fw[-1]) <= 44.0
    assert 0.7 <= tot[k["harvest_dw_kg"]] <= 1.2
    # Return = net profit (C = 1).
    np.testing.assert_allclose(float(np.sum(np.asarray(reward, np.float64))), float(profit[-1]), rtol=1e-4)
    # dosed + respired - assimilated - vented = change in air CO2, per m^2 of floor.
    stored = params.climate.c_cap_c * (float(s1.y[1]) - float(s0.y[1]))
    fluxes = tot[k["co2_dosed_kg"]] + tot[k["co2_resp_kg"]] - tot[k["co2_assim_kg"]] - tot[k["co2_vented_kg"]]
    scale = tot[k["co2_dosed_kg"]] + tot[k["co2_resp_kg"]] + tot[k["co2_assim_kg"]] + abs(tot[k["co2_vented_kg"]])
    assert scale > 1.0
    assert abs(stored - fluxes) / scale < 1e-6


def test_bounds_under_any_action():
    env, params = jaxrl_ag.make("greenhouse")
    batch, steps = 16, 300

    @jax.jit
    def run(key):
        _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, batch), params)
        specials = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1e30, -1e30, 0.0, 5000.0, -50.0])

        def body(s, k):
            k1, k2, k3 = jax.random.split(k, 3)
            lo, hi = jnp.asarray(ge.ACTION_LOW), jnp.asarray(ge.ACTION_HIGH)
            a = jax.random.uniform(k1, (batch, 4), minval=lo - 0.5 * (hi - lo), maxval=hi + 0.5 * (hi - lo))
            bad = specials[jax.random.randint(k2, (batch, 4), 0, 8)]
            a = jnp.where(jax.random.bernoulli(k3, 0.2, (batch, 4)), bad, a)
            ts = jax.vmap(env.step, in_axes=(None, 0, 0, None))(k, s, a, params)
            es = ts.state.env_state
            c = params.climate
            rh_state = 100.0 * es.y[:, 2] / (c.c_v1 / (c.c_r * (es.y[:, 0] + c.c_t_abs))
                                            * jnp.exp(c.c_v2 * es.y[:, 0] / (es.y[:, 0] + c.c_v3)))
            return ts.state, (ts.obs, ts.reward, rh_state, es.y[:, 0], es.weather[:, 1], es.y[:, 1])

        return jax.lax.scan(body, s, jax.random.split(key, steps))[1]

    obs, reward, rh_state, t_in, t_out, xc = (np.asarray(x) for x in run(jax.random.key(5)))
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    rh_obs = obs[..., 4] * 100.0
    assert rh_obs.min() >= 0.0 and rh_obs.max() <= 100.0
    assert rh_state.min() >= 0.0 and rh_state.max() <= 100.5  # condensation keeps the air state (not only obs) in range
    assert t_in.min() >= t_out.min() - 3.0 and t_in.max() <= 60.0
    assert xc.min() > 0.0


def test_deterministic_in_key_and_weather_differs():
    env, params = jaxrl_ag.make("greenhouse")
    a = jnp.array([800.0, 20.0, 85.0, 1.0])

    def run(key):
        obs, s = env.reset(key, params)
        out = [obs]
        for _ in range(3):
            ts = env.step(key, s, a, params)
            s = ts.state
            out.append(ts.obs)
        return np.stack(out)

    np.testing.assert_array_equal(run(jax.random.key(1)), run(jax.random.key(1)))
    assert not np.array_equal(run(jax.random.key(1)), run(jax.random.key(2)))


def test_synthetic_weather_pure_in_time_and_key():
    from jaxrl_ag.envs.greenhouse.weather import WeatherParams, synthetic_weather

    key = jax.random.key(4)
    t = jnp.arange(0, 10 * 86400, 3600.0)
    w = synthetic_weather(key, t, 240.0, WeatherParams())
    chex.assert_shape(w, (240, 4))
    # Any time can be evaluated alone: the same rows from a shuffled subset.
    idx = np.array([200, 3, 77])
    np.testing.assert_allclose(np.asarray(synthetic_weather(key, t[idx], 240.0, WeatherParams())),
                               np.asarray(w)[idx], rtol=1e-6, atol=1e-5)
    w = np.asarray(w)
    night = (np.arange(240) % 24 < 3)
    assert np.all(w[night, 0] == 0.0) and w[:, 0].max() > 200.0  # no sun at night, sun by day (late Aug, 52N)
    assert 0.0 <= w[:, 2].min() and w[:, 2].max() <= 100.0 and 5.0 < w[:, 1].mean() < 25.0


def test_weather_csv_loader_and_errors(tmp_path):
    tab = load_weather_csv(SAMPLE_CSV, dt_s=ENV.dt)
    raw = np.genfromtxt(SAMPLE_CSV, delimiter=",", names=True)
    np.testing.assert_allclose(np.asarray(tab.t_out), raw["t_out_c"], rtol=1e-6)
    env, params = jaxrl_ag.make("greenhouse", weather_table=tab, max_steps=24)
    obs, s = env.reset(jax.random.key(0), params)
    ts = env.step(jax.random.key(0), s, jnp.array([800.0, 20.0, 85.0, 0.0]), params)
    np.testing.assert_allclose(float(ts.obs[1]) * 20.0, raw["t_out_c"][12], rtol=1e-5)
    # hourly rows resample onto the sub-step grid
    hourly = tmp_path / "hourly.csv"
    lines = open(SAMPLE_CSV).read().splitlines()
    hourly.write_text("\n".join([lines[0]] + lines[1::12]) + "\n")
    tab_h = load_weather_csv(str(hourly), dt_s=300.0)
    assert tab_h.num_rows == 577  # 48 h on the 300-s grid, linear in time between the hourly rows
    np.testing.assert_allclose(np.asarray(tab_h.t_out)[::12], raw["t_out_c"][::12], rtol=1e-6)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,iglob_w_m2,t_out_c\n0,0,10\n300,0,10\n")
    with pytest.raises(ValueError, match="lacks column.*rh_out_pct"):
        load_weather_csv(str(bad))
    bad.write_text(lines[0] + "\n0,0,10,80,415\n300,abc,10,80,415\n")
    with pytest.raises(ValueError, match="line 3.*iglob_w_m2.*not a number"):
        load_weather_csv(str(bad))
    bad.write_text(lines[0] + "\n0,0,10,180,415\n300,0,10,80,415\n")
    with pytest.raises(ValueError, match="rh_out_pct"):
        load_weather_csv(str(bad))
    bad.write_text(lines[0] + "\n0,0,10,80,415\n300,0,10,80,415\n900,0,10,80,415\n")
    with pytest.raises(ValueError, match="even steps"):
        load_weather_csv(str(bad))
    with pytest.raises(ValueError, match="does not exist"):
        load_weather_csv(os.path.join(str(tmp_path), "nope.csv"))


def test_params_validated():
    with pytest.raises(ValueError, match="max_steps"):
        jaxrl_ag.make("greenhouse", max_steps=0)
    env, params = jaxrl_ag.make("greenhouse")
    with pytest.raises(ValueError, match="cost_weight"):
        params.replace(econ=params.econ.replace(cost_weight=2.0)).validate()
    with pytest.raises(ValueError, match="substeps"):
        Greenhouse(substeps=7)


def test_weather_window_draws_match_per_time_draws():
    from jaxrl_ag.envs.greenhouse.weather import WeatherParams, synthetic_weather

    key = jax.random.key(9)
    for h0 in (0, 11, 12, 23, 35 * 24 + 11):  # windows that cross noon and midnight
        t = h0 * 3600.0 + 300.0 * jnp.arange(13, dtype=jnp.float32)
        np.testing.assert_array_equal(np.asarray(synthetic_weather(key, t, 240.0, WeatherParams(), window_days=1)),
                                      np.asarray(synthetic_weather(key, t, 240.0, WeatherParams())))


def test_closed_cold_greenhouse_keeps_co2_positive():
    """Vents shut (RH setpoint 100, T setpoint 10), no dosing, lamps on, young crop: CO2 falls towards the
    compensation point and must stay there (the raw GreenLight net assimilation is unbounded below it)."""
    env, params = jaxrl_ag.make("greenhouse")
    a = jnp.array([300.0, 10.0, 100.0, 1.0])

    @jax.jit
    def run(key):
        obs, s = env.reset(key, params)

        def body(s, _):
            ts = env.step(key, s, a, params)
            return ts.state, ts.info["co2_ppm"]

        return jax.lax.scan(body, s, None, length=14 * 24)[1]

    ppm = np.asarray(run(jax.random.key(0)))
    assert np.isfinite(ppm).all()
    assert ppm.min() > 10.0 and ppm.max() < 2000.0


def test_gradient_mpc_beats_the_recipe_over_48_h():
    """The MPC reference's planner (GradientMPC on the true model, recipe warm start, crop terminal value), cut
    to a 6-h horizon and 5 Adam steps, re-planning every hour for 48 h from day 30 of 4 recipe seasons (4
    weathers): more reward (net profit) than the recipe on every greenhouse, and not by starving the crop (the
    crop value left at the end is no lower)."""
    from jaxrl_ag.algos.baselines import greenhouse_recipe_plan
    from jaxrl_ag.algos.mpc import GradientMPC

    n, hours = 4, 48
    value = ge.greenhouse_terminal_value(PARAMS)
    act = GradientMPC(ENV, horizon=6, iterations=5, terminal_value=value).policy(
        warm_start=greenhouse_recipe_plan(ENV, PARAMS))

    @jax.jit
    def run(key):
        key0 = jax.random.key(0)

        def rollout(s, policy, length):
            def body(s, _):
                ts = ENV.step(key0, s, policy(s), PARAMS)
                return ts.state, ts.reward

            return jax.lax.scan(body, s, None, length=length)

        recipe = lambda s: greenhouse_recipe(None, ENV.obs(s, PARAMS), key0)  # noqa: E731
        s0, _ = rollout(ENV.reset(key, PARAMS)[1], recipe, 30 * 24)
        s_rec, r_rec = rollout(s0, recipe, hours)
        s_mpc, r_mpc = rollout(s0, lambda s: act(PARAMS, s, key0), hours)
        return r_rec.sum(), r_mpc.sum(), value(s_rec), value(s_mpc)

    out = jax.vmap(run)(jax.random.split(jax.random.key(3), n))
    r_rec, r_mpc, v_rec, v_mpc = (np.asarray(a, np.float64) for a in out)
    chex.assert_tree_all_finite((r_rec, r_mpc, v_rec, v_mpc))
    assert np.all(r_rec > 0.2), r_rec  # mid-season: the recipe is harvesting at a profit
    assert np.all(r_mpc > 1.1 * r_rec), (r_mpc, r_rec)  # measured: +23 to +28 %
    assert np.all(v_mpc >= v_rec), (v_mpc, v_rec)
