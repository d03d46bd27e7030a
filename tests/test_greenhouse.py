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
from jaxrl_ag.envs.greenhouse.economics import HUMIDITY_COST_ON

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
    rows = np.asarray(ENV.weather_at(wkey, jnp.asarray(times), PARAMS).stack(), np.float64)
    ref = reference_run(y0, start, hours, rows, PARAMS, ENV.dt)
    ours = np.asarray(ys[start:start + hours], np.float64)
    # Harvested dry weight over the window (a whole season: benchmarks/greenhouse/throughput.py --accuracy).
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
    """Two grower recipes over a whole season, with the humidity term on: the recipe (RH at most 85 %) and the
    same recipe with the vents never opened for humidity (RH setpoint 100 %)."""
    env, params = jaxrl_ag.make("greenhouse")
    params = params.replace(econ=params.econ.replace(humidity_cost=HUMIDITY_COST_ON))
    ref = make_reference("greenhouse", "recipe", env, params)

    @jax.jit
    def run(key, rh_max):
        obs, s = env.reset(key, params)
        over = {"rh_max": rh_max}

        def body(c, _):
            obs, s = c
            ts = env.step(key, s, ref.act(over, obs, key), params)
            return (ts.obs, ts.state), (ts.reward, ts.info["cum_fw"], ts.info["net_profit"])

        (_, s1), out = jax.lax.scan(body, (obs, s), None, length=params.max_steps)
        return s, s1, out

    both = jax.vmap(run, in_axes=(None, 0))(jax.random.key(0), jnp.array([85.0, 100.0]))
    return params, both


def test_recipe_season_in_source_ranges_and_co2_balance_closes(season):
    params, both = season
    s0, s1, (reward, cum_fw, profit) = jax.tree.map(lambda x: x[0], both)  # the recipe
    s0, s1 = s0.env_state, s1.env_state
    tot = np.asarray(s1.totals, np.float64)
    k = ge.K
    # Table III ranges for ~4 months (calibrated, docs/envs/greenhouse.md).
    assert 35.0 <= float(cum_fw[-1]) <= 44.0
    assert 0.7 <= tot[k["harvest_dw_kg"]] <= 1.25
    # Return = net profit (C = 1; the recipe never spends an hour above 95 % RH, so the humidity term is 0).
    assert tot[k["humid_h"]] == 0.0
    np.testing.assert_allclose(float(np.sum(np.asarray(reward, np.float64))), float(profit[-1]), rtol=1e-4)
    # dosed + respired - assimilated - vented = change in air CO2, per m^2 of floor.
    stored = params.climate.c_cap_c * (float(s1.y[1]) - float(s0.y[1]))
    fluxes = tot[k["co2_dosed_kg"]] + tot[k["co2_resp_kg"]] - tot[k["co2_assim_kg"]] - tot[k["co2_vented_kg"]]
    scale = tot[k["co2_dosed_kg"]] + tot[k["co2_resp_kg"]] + tot[k["co2_assim_kg"]] + abs(tot[k["co2_vented_kg"]])
    assert scale > 1.0
    assert abs(stored - fluxes) / scale < 1e-6


def test_humidity_term_removes_the_humid_greenhouse_exploit(season):
    """Without the term, keeping the vents shut for humidity pays (less heat and CO2 lost, no disease in the
    model); with it on, the same policy's return falls below the recipe's. The return is the net profit minus
    the term for the hours above the limit."""
    params, (_, s1, (reward, _, profit)) = season
    humid = np.asarray(s1.env_state.totals[:, ge.K["humid_h"]], np.float64)
    ret = np.asarray(reward, np.float64).sum(-1)
    profit = np.asarray(profit[:, -1], np.float64)
    assert humid[1] > 500.0  # RH 100 % setpoint: the air sits above 95 % for much of the season
    assert profit[1] > profit[0] + 0.5  # the exploit with the term off (return = net profit), measured +0.9
    np.testing.assert_allclose(ret, profit - params.econ.humidity_cost * humid, rtol=1e-4)
    assert ret[1] < ret[0]


def test_humidity_cost_on_exceeds_any_hours_gain():
    """HUMIDITY_COST_ON is above the most an hour can earn by anything: the value of the largest net
    assimilation the crop model gives (extreme sun 1500 W m^-2 plus lamps, any temperature, CO2 to 10,000 ppm,
    full canopy) plus the largest resource cost of an hour (full heating, CO2 at the high tier, lamps at peak)."""
    from jaxrl_ag.envs.greenhouse import crop as cr

    p, e, c = PARAMS.crop, PARAMS.econ, PARAMS.control
    grid = jnp.meshgrid(jnp.linspace(5.0, 45.0, 41), jnp.array([400.0, 1600.0, 10_000.0]),
                        jnp.array([500.0, 1500.0]), jnp.array([0.5, 1.0, 1.1]) * p.c_leaf_max, indexing="ij")
    assim = jax.vmap(lambda t, co2, rad, leaf: cr.crop_rhs(t, co2, rad, c.lamp_w_max, p.c_buf_min, leaf, 3e4, 6e4,
                                                          500.0, 20.0, p)[7])(*[g.ravel() for g in grid])
    kg_ch2o_h = float(assim.max()) * 3600.0 * 1e-6 * (p.m_ch2o / p.m_co2)  # mg CO2 s^-1 -> kg CH2O h^-1
    value = e.price_cucumber * kg_ch2o_h / p.dmc
    resource = (e.price_heat * c.heat_max_w * 3600e-6 + e.price_co2_high * c.co2_max_kg * 3600.0
                + e.price_elec_peak * c.lamp_w_max / 1000.0)
    assert 0.1 < value < HUMIDITY_COST_ON - resource, (value, resource)


def test_bounds_under_any_action():
    env, params = jaxrl_ag.make("greenhouse")
    batch, steps = 16, 300
    n_act = env.action_space(params).shape[0]

    @jax.jit
    def run(key):
        _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, batch), params)
        specials = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1e30, -1e30, 0.0, 5000.0, -50.0])

        def body(s, k):
            k1, k2, k3 = jax.random.split(k, 3)
            lo, hi = jnp.asarray(ge.ACTION_LOW), jnp.asarray(ge.ACTION_HIGH)
            a = jax.random.uniform(k1, (batch, 4), minval=lo - 0.5 * (hi - lo), maxval=hi + 0.5 * (hi - lo))
            bad = specials[jax.random.randint(k2, (batch, 4), 0, 8)]
            a = jnp.where(jax.random.bernoulli(k3, 0.2, (batch, 4)), bad, a)[:, :n_act]
            ts = jax.vmap(env.step, in_axes=(None, 0, 0, None))(k, s, a, params)
            es = ts.state.env_state
            c = params.climate
            rh_state = 100.0 * es.y[:, 2] / (c.c_v1 / (c.c_r * (es.y[:, 0] + c.c_t_abs))
                                            * jnp.exp(c.c_v2 * es.y[:, 0] / (es.y[:, 0] + c.c_v3)))
            return ts.state, (ts.obs, ts.reward, rh_state, es.y[:, 0], es.weather.t_out, es.y[:, 1])

        return jax.lax.scan(body, s, jax.random.split(key, steps))[1]

    obs, reward, rh_state, t_in, t_out, xc = (np.asarray(x) for x in run(jax.random.key(5)))
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    rh_obs = obs[..., 4] * 100.0
    assert rh_obs.min() >= 0.0 and rh_obs.max() <= 100.0
    assert rh_state.min() >= 0.0 and rh_state.max() <= 100.5  # condensation keeps the air state (not only obs) in range
    assert t_in.min() >= t_out.min() - 3.0 and t_in.max() <= 60.0
    assert xc.min() > 0.0


# test_env_contract.py's test_same_key_bit_identical_jitted_or_not[greenhouse] asserts both (the same key gives
# the same run, another key another observation) on this env, jitted and eagerly, 60 steps of 4 envs; make
# test-all keeps this eager, unbatched form.
@pytest.mark.slow
def test_deterministic_in_key_and_weather_differs():
    env, params = jaxrl_ag.make("greenhouse")
    a = jnp.array([800.0, 20.0, 85.0])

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
    w = synthetic_weather(key, t, 240.0, WeatherParams()).stack()
    chex.assert_shape(w, (240, 4))
    # Any time can be evaluated alone: the same rows from a shuffled subset.
    idx = np.array([200, 3, 77])
    np.testing.assert_allclose(np.asarray(synthetic_weather(key, t[idx], 240.0, WeatherParams()).stack()),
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
    ts = env.step(jax.random.key(0), s, jnp.array([800.0, 20.0, 85.0]), params)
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
        np.testing.assert_array_equal(
            np.asarray(synthetic_weather(key, t, 240.0, WeatherParams(), window_days=1).stack()),
            np.asarray(synthetic_weather(key, t, 240.0, WeatherParams()).stack()))


def test_closed_cold_greenhouse_keeps_co2_positive():
    """Vents shut (RH setpoint 100, T setpoint 10), no dosing, lamps on, young crop: CO2 falls towards the
    compensation point and must stay there (the raw GreenLight net assimilation is unbounded below it)."""
    env, params = jaxrl_ag.make("greenhouse", lamp_action=True)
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


@pytest.mark.slow  # 48 h of gradient MPC; benchmarks/greenhouse/table.py runs whole seasons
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


def test_lamps_follow_the_schedule_and_the_lamp_action_reproduces_it():
    """Default (the source's setting): three setpoint actions, the lamps on the grower's schedule, shown in the
    observation for the coming hour. `lamp_action=True` with the recipe's lamp set by the same schedule gives
    the same season bit for bit; `scaled_actions=True` maps [-1, 1] onto the same setpoints. Every step's
    reward is its named terms: revenue - C (heat + elec + co2 + water) - humidity."""
    from jaxrl_ag.algos.baselines import greenhouse_recipe_act

    hours = 36
    # Humidity term on and the season started in humid air, so that every term of the reward is exercised.
    params = PARAMS.replace(econ=PARAMS.econ.replace(humidity_cost=HUMIDITY_COST_ON), init_rh=98.0)
    envs = {"three": Greenhouse(), "lamp": Greenhouse(lamp_action=True), "scaled": Greenhouse(scaled_actions=True)}
    chex.assert_shape(envs["three"].action_space(params).low, (3,))
    chex.assert_shape(envs["lamp"].action_space(params).low, (4,))
    space = envs["scaled"].action_space(params)
    np.testing.assert_array_equal(space.low, -1.0)
    np.testing.assert_allclose(np.asarray(envs["scaled"].physical_action(jnp.asarray(space.neutral))),
                               ge.ACTION_NEUTRAL[:3], rtol=1e-6)
    names = ("revenue", "cost_heat", "cost_elec", "cost_co2", "cost_water", "cost_humidity", "lamp")

    def run(env):
        act = greenhouse_recipe_act(env)

        @jax.jit
        def go(key):
            obs, s = env.reset(key, params)
            s = s.replace(y=s.y.at[ge.Y_FRUIT].set(7e4))  # fruit ready to pick, so that there is revenue

            def body(c, _):
                obs, s = c
                ts = env.step(key, s, act({"rh_max": 100.0}, obs, key), params)
                return (ts.obs, ts.state), (obs, ts.reward, {n: ts.info[n] for n in names}, s.weather.iglob, s.hour)

            return jax.lax.scan(body, (obs, s), None, length=hours)

        return jax.vmap(go)(jax.random.split(jax.random.key(2), 2))

    out = {name: run(env) for name, env in envs.items()}
    (_, s3), (obs3, rew3, info3, iglob, hour) = out["three"]
    (_, s4), (_, rew4, info4, _, _) = out["lamp"]
    (_, ss), (_, rews, _, _, _) = out["scaled"]
    np.testing.assert_array_equal(np.asarray(s3.y), np.asarray(s4.y))
    np.testing.assert_array_equal(np.asarray(s3.totals), np.asarray(s4.totals))
    np.testing.assert_array_equal(np.asarray(rew3), np.asarray(rew4))
    np.testing.assert_allclose(np.asarray(ss.totals), np.asarray(s3.totals), rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(np.asarray(rews), np.asarray(rew3), rtol=1e-3, atol=1e-6)
    c = params.control
    h = np.asarray(hour) % 24
    expect = ((h >= c.lamp_on_h) & (h < c.lamp_off_h) & (np.asarray(iglob) < c.lamp_off_sun_w)).astype(np.float32)
    lamp = np.asarray(info3["lamp"])
    np.testing.assert_array_equal(lamp, expect)
    assert 0 < lamp.mean() < 1  # lamps on some hours and off others
    np.testing.assert_array_equal(np.asarray(obs3)[..., 6], lamp)  # the observation shows the coming hour's lamps
    terms = {n: np.asarray(v, np.float64) for n, v in info3.items()}
    total = terms["revenue"] - params.econ.cost_weight * (terms["cost_heat"] + terms["cost_elec"] + terms["cost_co2"]
                                                          + terms["cost_water"]) - terms["cost_humidity"]
    np.testing.assert_allclose(np.asarray(rew3, np.float64), total, rtol=1e-5, atol=1e-8)
    for n in ("revenue", "cost_heat", "cost_elec", "cost_co2", "cost_humidity"):
        assert terms[n].min() >= 0.0 and terms[n].max() > 0.0, (n, terms[n].max())  # every term is exercised


def test_domain_randomisation_and_held_out_weather_years():
    from jaxrl_ag.envs.greenhouse.randomization import (
        EVAL_WEATHER_YEARS,
        DomainRandomization,
        eval_batch,
        eval_params,
        sample_params,
    )

    dr = DomainRandomization()
    batch = jax.jit(jax.vmap(sample_params, in_axes=(0, None)))(jax.random.split(jax.random.key(0), 256), PARAMS)
    years = np.asarray(batch.weather_year)
    assert years.min() >= 0 and years.max() < dr.num_train_years and len(np.unique(years)) > 200
    assert not set(years.tolist()) & set(EVAL_WEATHER_YEARS)
    f = np.asarray(batch.econ.price_cucumber) / PARAMS.econ.price_cucumber
    assert dr.price_cucumber[0] <= f.min() and f.max() <= dr.price_cucumber[1] and f.std() > 0.1
    g = np.asarray(batch.econ.price_elec_offpeak) / np.asarray(batch.econ.price_elec_peak)
    np.testing.assert_allclose(g, PARAMS.econ.price_elec_offpeak / PARAMS.econ.price_elec_peak, rtol=1e-5)
    t0 = np.asarray(batch.init_t_c)
    assert dr.init_t_c[0] <= t0.min() and t0.max() <= dr.init_t_c[1]
    # A batch of randomised seasons runs (vmapped over params) and its weather is its year's, whatever the key.
    k1, k2 = jax.random.split(jax.random.key(1))
    sub = jax.tree.map(lambda x: x[:4], batch)
    reset = jax.jit(jax.vmap(ENV.reset, in_axes=(None, 0)))
    (_, st1), (_, st2) = reset(k1, sub), reset(k2, sub)
    np.testing.assert_array_equal(np.asarray(st1.wkey), np.asarray(st2.wkey))
    assert len({tuple(w) for w in np.asarray(st1.wkey).tolist()}) == 4
    ts = jax.jit(jax.vmap(ENV.step, in_axes=(None, 0, None, 0)))(k1, st1, jnp.array([800.0, 20.0, 85.0]), sub)
    assert np.isfinite(np.asarray(ts.obs)).all() and np.isfinite(np.asarray(ts.reward)).all()
    np.testing.assert_allclose(np.asarray(st1.y[:, 4] + st1.y[:, 5] + st1.y[:, 6]),
                               np.asarray(sub.crop.init_total), rtol=1e-6)
    # Held-out years: a fixed list, refused if not one of them; the default (-1) draws the weather from the key.
    ev = eval_batch(PARAMS)
    chex.assert_shape(ev.weather_year, (len(EVAL_WEATHER_YEARS),))
    with pytest.raises(ValueError, match="held-out"):
        eval_params(PARAMS, 3)
    with pytest.raises(ValueError, match="num_train_years"):
        DomainRandomization(num_train_years=EVAL_WEATHER_YEARS[0] + 1)
    with pytest.raises(ValueError, match="weather_year"):
        jaxrl_ag.make("greenhouse", weather_year=-2)
