"""The aircraft simulator: dynamics vs an independent float64 NumPy reference, Table 1 physics sanity, the
pilot-model reward and terminations, fuzz and determinism, and the reference controllers' captures."""

import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxrl_ag
from jaxrl_ag.envs.aircraft import dynamics as dyn
from jaxrl_ag.envs.aircraft import scenarios as sc
from jaxrl_ag.envs.aircraft.env import OBS_DIM, AircraftEnv, AircraftEnvParams, level_throttle
from jaxrl_ag.envs.aircraft.target import TargetState, target_step

P = AircraftEnvParams()

# Thesis Table 2, typed again here (the reference does not read the module's copy).
TABLE2_Z = np.arange(0.0, 15_001.0, 1000.0)
TABLE2_RHO = np.array([1.22500, 1.11200, 1.00700, 0.90930, 0.81940, 0.73640, 0.66010, 0.59000, 0.52580, 0.46710,
                       0.41350, 0.36976, 0.32602, 0.28228, 0.23854, 0.19480])


# ---------------------------------------------------------------------------------------------- float64 reference
def ref_rho(z):
    return np.interp(z, TABLE2_Z, TABLE2_RHO)


def ref_vlimits(z, p):
    z = np.clip(z, 0.0, p.z_max)
    vmax = np.where(z <= p.z_max_speed, p.v_max_sl + (p.v_max - p.v_max_sl) * z / p.z_max_speed,
                    p.v_max + (p.v_max_alt - p.v_max) * (z - p.z_max_speed) / (p.z_max - p.z_max_speed))
    return p.v_min_sl * np.sqrt(TABLE2_RHO[0] / ref_rho(z)), vmax


def ref_step(s, a, p, substeps=4):
    """One tick of the documented equations in float64: s (N, 8) = x, y, z, v, heading, pitch, roll, fuel;
    a (N, 4) normalised actions."""
    s = s.astype(np.float64).copy()
    a = np.clip(a.astype(np.float64), -1, 1)
    n = p.n_min + (a[:, 0] + 1) / 2 * (p.n_max - p.n_min)
    tau = a[:, 1] + 1
    roll = a[:, 2] * p.roll_max
    rudder = a[:, 3] * p.rudder_max
    x, y, z, v, hd, pitch, _, fuel = s.T
    z = np.clip(z, 0, p.z_max)
    vmin, vmax = ref_vlimits(z, p)
    v = np.clip(v, vmin, vmax)
    hd = np.mod(hd, 360.0)
    pitch = np.clip(pitch, -90, 90)
    t_eff = np.where(tau <= 1, tau * p.thrust_mil, p.thrust_mil + (tau - 1) * (p.thrust_full - p.thrust_mil))
    mil, full = p.sfc_mil * p.thrust_mil / 1e3, p.sfc_full * p.thrust_full / 1e3  # kg/h
    kg_h = np.where(tau <= 1, tau * mil, mil + (tau - 1) * (full - mil))
    h = p.dt / substeps
    r = np.radians(roll)
    for _ in range(substeps):
        rho = ref_rho(z)
        sig = (rho / TABLE2_RHO[0]) ** p.thrust_lapse
        g_, h_ = np.radians(pitch), np.radians(hd)
        q = 0.5 * rho * v**2
        lift = n * p.mass * p.gravity
        drag = q * p.wing_area * p.cd0 * (1 + p.equipment_drag_pct / 100) + p.k_induced * lift**2 / (q * p.wing_area)
        dv = (t_eff * sig - drag) / p.mass - p.gravity * np.sin(g_)
        dpitch = np.degrees(p.gravity / v * (n * np.cos(r) - np.cos(g_)))
        dhd = np.degrees(p.gravity * n * np.sin(r) / (v * np.maximum(np.cos(g_), p.cos_gamma_floor))) + rudder
        x = x + h * v * np.cos(g_) * np.sin(h_)
        y = y + h * v * np.cos(g_) * np.cos(h_)
        z = np.clip(z + h * v * np.sin(g_), 0, p.z_max)
        fuel = fuel + h * kg_h * sig / 3600
        hd = np.mod(hd + h * dhd, 360.0)
        pitch = np.clip(pitch + h * dpitch, -90, 90)
        vmin, vmax = ref_vlimits(z, p)
        v = np.clip(v + h * dv, vmin, vmax)
    return np.stack([x, y, z, v, hd, pitch, roll, fuel], 1)


def to_state(s):
    return dyn.AircraftState(*[jnp.asarray(s[:, i], jnp.float32) for i in range(8)])


def from_state(st):
    return np.stack([np.asarray(getattr(st, f), np.float64)
                     for f in ("x", "y", "z", "v", "heading", "pitch", "roll", "fuel")], 1)


def random_states(rng, n):
    z = rng.uniform(0, 15_000, n)
    vmin, vmax = ref_vlimits(z, P)
    s = np.stack([rng.uniform(-5e4, 5e4, n), rng.uniform(-5e4, 5e4, n), z, rng.uniform(vmin, vmax),
                  rng.uniform(0, 360, n), rng.uniform(-85, 85, n), rng.uniform(-90, 90, n), rng.uniform(0, 2000, n)], 1)
    return s.astype(np.float32)


@pytest.fixture(scope="module")
def jit_step():
    return jax.jit(jax.vmap(lambda s, a, p: dyn.step(s, dyn.controls_from_action(a, p), p), in_axes=(0, 0, None)))


def test_dynamics_match_float64_reference(jit_step):
    rng = np.random.default_rng(0)
    s = random_states(rng, 1000)
    a = rng.uniform(-1.1, 1.1, (1000, 4)).astype(np.float32)
    ours = from_state(jit_step(to_state(s), jnp.asarray(a), P))
    ref = ref_step(s.astype(np.float64), a.astype(np.float64), P)
    # Relative error per component; floors (1 m, 1 m/s, 1 deg, 1 kg) where a quantity crosses zero. Heading is
    # relative to its 360-deg range: a float32 heading that wraps past 360 carries the 3e-5 deg resolution
    # of numbers near 360 into a small heading.
    floor = np.array([1.0, 1.0, 1.0, 1.0, 360.0, 1.0, 1.0, 1.0])
    err = np.abs(ours - ref)
    err[:, 4] = np.abs((ours[:, 4] - ref[:, 4] + 180) % 360 - 180)  # heading: the angular difference
    rel = err / np.maximum(np.abs(ref), floor)
    assert rel.max() < 1e-5, f"max rel err {rel.max():.2e} in component {np.unravel_index(rel.argmax(), rel.shape)}"
    # The sample exercises the clamps too: the speed envelope and the pitch limit.
    vmin, vmax = ref_vlimits(ref[:, 2], P)
    assert np.sum(np.isclose(ref[:, 3], vmax) | np.isclose(ref[:, 3], vmin)) > 10
    assert np.all((ours[:, 4] >= 0) & (ours[:, 4] < 360))


def test_density_is_table2_interpolation():
    z = np.linspace(-500, 16_000, 997)
    np.testing.assert_allclose(np.asarray(dyn.air_density(jnp.asarray(z, jnp.float32))), ref_rho(z), rtol=2e-6)


def _level_hold(p, z0, v0):
    """A level-flight autopilot: pull the load factor that returns to z0 with pitch damping, trim throttle
    plus speed feedback, wings level."""

    def act(s):
        pull = jnp.cos(jnp.radians(s.pitch)) + 0.002 * (z0 - s.z) - 0.2 * s.pitch
        throttle = level_throttle(s.v, s.z, p) + 0.02 * (v0 - s.v)
        return dyn.Controls(pull, throttle, jnp.zeros(()), jnp.zeros(()))

    return act


def test_one_hour_cruise_stays_inside_envelope():
    z0, v0 = 8_000.0, 250.0
    act = _level_hold(P, z0, v0)
    s0 = dyn.AircraftState(*[jnp.float32(x) for x in (0, 0, z0 - 300.0, v0 + 20.0, 45.0, 2.0, 0, 0)])

    def body(s, _):
        s = dyn.step(s, act(s), P)
        return s, (s.z, s.v, s.pitch, s.fuel)

    _, (z, v, pitch, fuel) = jax.jit(lambda s: jax.lax.scan(body, s, None, 3600))(s0)
    z, v = np.asarray(z), np.asarray(v)
    vmin, vmax = ref_vlimits(z, P)
    assert np.all(np.isfinite(z)) and np.all(np.isfinite(v))
    assert np.all((z > 0) & (z < P.z_max)) and np.all((v > vmin + 1) & (v < vmax - 1)), "left the envelope"
    assert np.all(np.abs(z - z0) < 400) and abs(z[-1] - z0) < 5 and abs(v[-1] - v0) < 1
    # Fuel burned over the hour = the integral of the level-flight flow (within the settling transient).
    flow = float(dyn.fuel_flow(level_throttle(jnp.float32(v0), jnp.float32(z0), P), jnp.float32(z0), P))
    assert abs(float(fuel[-1]) - 3600 * flow) / (3600 * flow) < 0.01


@pytest.mark.parametrize("z, v_expected", [(0.0, 480.0), (12_000.0, 532.0)])
def test_full_thrust_level_flight_settles_at_table1_max_speed(z, v_expected):
    # The explicit envelope is widened so that drag = thrust is what stops the acceleration, not the clamp.
    p = P.replace(v_max_sl=900.0, v_max=900.0, v_max_alt=900.0)
    s0 = dyn.AircraftState(*[jnp.float32(x) for x in (0, 0, z, 300.0, 0, 0, 0, 0)])
    full = dyn.Controls(jnp.float32(1), jnp.float32(2), jnp.float32(0), jnp.float32(0))
    v = jax.jit(lambda s: jax.lax.scan(lambda s, _: (dyn.step(s, full, p), s.v), s0, None, 900))(s0)[1]
    v = np.asarray(v)
    assert abs(v[-1] - v_expected) < 1.0, v[-1]
    assert abs(v[-1] - v[-60]) < 0.05  # settled
    assert np.all(np.diff(v) >= -1e-3)  # approached from below, no overshoot
    # With the default envelope the same flight ends at the same speed (the clamp agrees with the physics).
    s = s0
    for _ in range(3):
        s = jax.lax.fori_loop(0, 300, lambda i, s: dyn.step(s, full, P), s)
    assert abs(float(s.v) - v_expected) < 1.0


@pytest.mark.parametrize("z", [0.0, 6_000.0])
def test_fuel_flow_matches_specific_consumptions(z):
    for throttle, sfc, thrust in ((1.0, P.sfc_mil, P.thrust_mil), (2.0, P.sfc_full, P.thrust_full)):
        s0 = dyn.AircraftState(*[jnp.float32(x) for x in (0, 0, z, 300.0, 0, 0, 0, 0)])
        c = dyn.Controls(jnp.float32(1), jnp.float32(throttle), jnp.float32(0), jnp.float32(0))
        s1 = dyn.step(s0, c, P)
        t_now = float(dyn.thrust(jnp.float32(throttle), jnp.float32(z), P))
        # kg burned in one 1-s tick per kN of thrust, per hour = the specific consumption of Table 1.
        np.testing.assert_allclose(float(s1.fuel) * 3600 / (t_now / 1000), sfc, rtol=1e-5)
        if z == 0.0:
            np.testing.assert_allclose(t_now, thrust, rtol=1e-6)
            np.testing.assert_allclose(float(s1.fuel), sfc * thrust / 1000 / 3600, rtol=1e-5)


def test_7_5g_level_turn_rate_is_textbook():
    n, v, z = 7.5, 300.0, 5_000.0
    roll = math.degrees(math.acos(1 / n))  # level turn: n cos(roll) = 1
    expected = math.degrees(P.gravity * math.sqrt(n * n - 1) / v)  # deg/s, g sqrt(n^2 - 1) / v
    s = dyn.AircraftState(*[jnp.float32(x) for x in (0, 0, z, v, 10.0, 0, roll, 0)])
    c = dyn.Controls(jnp.float32(n), jnp.float32(2), jnp.float32(roll), jnp.float32(0))
    rate = float(dyn.derivatives(s, c, P)[4])
    np.testing.assert_allclose(rate, expected, rtol=1e-5)
    # Over one tick the speed bleeds a little (induced drag at 7.5 g); the turn follows g sqrt(n^2-1)/v(t).
    p = P.replace(dt=0.1)
    s1 = dyn.step(s, c, p, substeps=8)
    turned = float(s1.heading) - 10.0
    np.testing.assert_allclose(turned, expected * 0.1 * v / (0.5 * (v + float(s1.v))), rtol=2e-4)
    assert abs(float(s1.pitch)) < 1e-3 and abs(float(s1.z) - z) < 0.05  # level


def test_heading_wraps_and_pitch_roll_clamp():
    s = dyn.AircraftState(*[jnp.float32(x) for x in (0, 0, 5000, 200, 359.0, 89.0, 0, 0)])
    c = dyn.Controls(jnp.float32(7.5), jnp.float32(1), jnp.float32(90), jnp.float32(1))
    s1 = dyn.step(s, c, P)
    assert 0 <= float(s1.heading) < 360 and float(s1.pitch) <= 90 and float(s1.roll) == 90
    s2 = dyn.step(s.replace(heading=jnp.float32(0.5)), dyn.Controls(jnp.float32(1), jnp.float32(1),
                                                                     jnp.float32(-90), jnp.float32(-1)), P)
    assert 180 < float(s2.heading) < 360


def test_target_arc_is_exact():
    t = TargetState(*[jnp.float32(x) for x in (0, 0, 5000, 200, 0, 3.0, 10.0)])
    t60 = jax.lax.fori_loop(0, 60, lambda i, t: target_step(t, jnp.float32(1.0)), t)
    radius = 200 / math.radians(3.0)  # a right turn from heading north: centre at (radius, 0)
    np.testing.assert_allclose(float(jnp.hypot(t60.x - radius, t60.y)), radius, rtol=1e-5)
    np.testing.assert_allclose(float(t60.heading), 180.0, atol=1e-3)
    np.testing.assert_allclose([float(t60.x), float(t60.y)], [2 * radius, 0.0], atol=0.05)
    assert abs(float(t60.z) - 5600) < 1e-2


# ------------------------------------------------------------------------------------------------------ the env
def ref_target_step(t, p):
    """The target's exact constant-turn arc over one tick in float64: t (N, 7) = x, y, z, v, heading,
    turn_rate, climb_rate (deg, deg/s, m/s)."""
    x, y, z, v, hd, turn, climb = t.astype(np.float64).T
    w = np.radians(turn)
    # Position = integral of v (sin, cos)(h0 + w s) ds over [0, dt], in closed form (the straight line at w = 0).
    h0 = np.radians(hd)
    safe = np.where(w == 0, 1.0, w)
    dx = np.where(w == 0, v * p.dt * np.sin(h0), v * (np.cos(h0) - np.cos(h0 + w * p.dt)) / safe)
    dy = np.where(w == 0, v * p.dt * np.cos(h0), v * (np.sin(h0 + w * p.dt) - np.sin(h0)) / safe)
    return np.stack([x + dx, y + dy, np.clip(z + climb * p.dt, p.target_z[0], p.target_z[1])], 1)


def ref_costs(air0, tgt0, prev, a, p):
    """The pilot model's per-step cost terms (env.py docstring) in float64 from the states before the step:
    air0 (N, 8) as `ref_step`, tgt0 (N, 7) as `ref_target_step`, prev and a (N, 4) normalised actions."""
    air1 = ref_step(air0, a, p)
    tpos0, tpos1 = tgt0[:, :3].astype(np.float64), ref_target_step(tgt0, p)
    rel0, rel1 = tpos0 - air0[:, :3].astype(np.float64), tpos1 - air1[:, :3]
    dist = np.linalg.norm(rel1, axis=1)
    d = rel1 - rel0
    s = np.clip(-np.sum(rel0 * d, 1) / np.maximum(np.sum(d * d, 1), 1e-6), 0, 1)
    captured = np.linalg.norm(rel0 + s[:, None] * d, axis=1) <= p.capture_radius
    out = ((air1[:, 2] < p.z_floor) | (dist > p.max_distance)) & ~captured
    return {
        "cost_distance": p.w_distance * dist / p.distance_scale,
        "cost_input": p.w_input * np.mean((np.clip(a, -1, 1) - prev) ** 2, axis=1),
        "cost_fuel": p.w_fuel * (air1[:, 7] - air0[:, 7].astype(np.float64)),
        "cost_level": p.w_level * (np.abs(air1[:, 5]) + np.abs(air1[:, 6])) / 90.0,
        "cost_terminal": np.where(out, p.crash_penalty, 0.0),
    }


def test_reward_is_minus_the_cost_terms_and_info():
    env, p = jaxrl_ag.make("aircraft")
    n = 64
    obs, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), n), p)
    chex.assert_shape(obs, (n, OBS_DIM))
    # Random pilots, some aircraft put in a dive near the ground (they crash this tick: the terminal term).
    a = jax.random.uniform(jax.random.key(1), (n, 4), minval=-1.0, maxval=1.0)
    e = s.env_state.aircraft
    dive = jnp.arange(n) % 8 == 0
    # Half of them late in a flight (500 kg burned): the tick's burn must not come from the float32 difference
    # of two running totals, which would carry ~3e-5 kg of rounding there, 1e-4 of a tick's burn.
    late = jnp.arange(n) % 2 == 1
    e = e.replace(z=jnp.where(dive, 150.0, e.z), pitch=jnp.where(dive, -60.0, e.pitch),
                  fuel=jnp.where(late, 500.0, e.fuel))
    s = s.replace(env_state=s.env_state.replace(aircraft=e))
    ts = jax.vmap(env.step, in_axes=(None, 0, 0, None))(jax.random.key(3), s, a, p)
    # An independent float64 computation of the cost from the states before the step and the params' weights.
    t = s.env_state.target
    tgt0 = np.stack([np.asarray(getattr(t, f), np.float64)
                     for f in ("x", "y", "z", "v", "heading", "turn_rate", "climb_rate")], 1)
    prev = np.asarray(s.env_state.prev_action, np.float64)
    ref = ref_costs(from_state(e), tgt0, prev, np.asarray(a, np.float64), p)
    total = sum(ref.values())
    terms = list(ref)
    crashed = ref["cost_terminal"] > 0
    assert crashed.sum() == dive.sum() and np.all(crashed == np.asarray(ts.info["crashed"]))  # both cases seen
    assert np.all(ref["cost_level"] > 0) and np.all(ref["cost_input"] > 0)  # every term is exercised
    np.testing.assert_allclose(-np.asarray(ts.reward, np.float64), total, rtol=1e-5)
    for k in terms:  # and each term of the info against its reference
        np.testing.assert_allclose(np.asarray(ts.info[k], np.float64), ref[k], rtol=1e-5, atol=1e-6, err_msg=k)
    for k in ("distance", "fuel_burned", "captured", *terms):
        assert k in ts.info
    # One aircraft (500 kg burned before) at full afterburner for a tick burns sfc_full * T_full(z) / 3600 kg.
    ts1 = env.step(jax.random.key(1), jax.tree.map(lambda x: x[1], s), jnp.array([0.3, 1.0, 0.5, -0.2]), p)
    z = float(e.z[1])
    expect = P.sfc_full * float(dyn.thrust(jnp.float32(2), jnp.float32(z), P)) / 1000 / 3600
    # (rtol: the 5.6-g pull climbs during the tick, and the flow falls with the density.)
    np.testing.assert_allclose(float(ts1.info["fuel_step"]), expect, rtol=2e-3)
    np.testing.assert_allclose(float(ts1.info["fuel_burned"]), 500.0 + float(ts1.info["fuel_step"]), rtol=1e-7)
    np.testing.assert_allclose(float(ts1.info["cost_fuel"]), P.w_fuel * float(ts1.info["fuel_step"]), rtol=1e-6)


def test_observation_is_order_one_over_resets():
    env = AircraftEnv()
    obs, _ = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 4096), P)
    obs = np.asarray(obs)
    assert np.all(np.isfinite(obs)) and np.abs(obs).max() <= 10.0
    assert np.all(np.abs(obs).mean(0) < 3.0)
    assert np.all(obs.std(0)[[0, 1, 2, 4, 5, 6, 10, 11, 15, 16]] > 0.05)  # informative, not constant


def test_capture_crash_and_lost_terminate():
    env = AircraftEnv()
    level = jnp.array([2 * (1 - P.n_min) / (P.n_max - P.n_min) - 1, 0.0, 0.0, 0.0])
    # Target 100 m ahead, head-on at 200 m/s: passed during the tick (end distance 350 m > radius, closest 0).
    s = sc.scenario_state("close_behind", P)
    s = s.replace(target=s.target.replace(y=jnp.float32(100.0), v=jnp.float32(200.0), heading=jnp.float32(180.0)))
    ts = env.step(jax.random.key(0), s, level, P)
    assert bool(ts.terminated) and bool(ts.info["captured"]) and float(ts.info["cost_terminal"]) == 0
    assert float(ts.info["distance"]) > P.capture_radius
    # Diving into the ground.
    s = sc.scenario_state("close_behind", P)
    s = s.replace(aircraft=s.aircraft.replace(z=jnp.float32(100.0), pitch=jnp.float32(-60.0)))
    ts = env.step(jax.random.key(0), s, level, P)
    assert bool(ts.terminated) and bool(ts.info["crashed"]) and float(ts.info["cost_terminal"]) == P.crash_penalty
    # Too far away.
    s = sc.scenario_state("close_behind", P)
    s = s.replace(target=s.target.replace(y=jnp.float32(70_000.0)))
    ts = env.step(jax.random.key(0), s, level, P)
    assert bool(ts.terminated) and bool(ts.info["lost"])
    # An ordinary step does not terminate.
    ts = env.step(jax.random.key(0), sc.scenario_state("large_distance_ahead", P), level, P)
    assert not bool(ts.terminated)


def test_time_limit_from_params():
    env, p = jaxrl_ag.make("aircraft", max_steps=5)
    _, s = env.reset(jax.random.key(0), p)
    for _ in range(5):
        ts = env.step(jax.random.key(0), s, jnp.zeros(4), p)
        s = ts.state
    assert bool(ts.truncated)


def test_fuzz_extreme_actions_and_states():
    env, p = jaxrl_ag.make("aircraft")
    specials = jnp.array([jnp.nan, jnp.inf, -jnp.inf, 1e30, -1e30, 0.3, -1.0, 1.0], jnp.float32)
    n, steps = 64, 50

    @jax.jit
    def run(key):
        k0, k1, k2 = jax.random.split(key, 3)
        _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k0, n), p)
        # Start at the envelope's corners: ground, ceiling, stall, vertical.
        e = s.env_state.aircraft
        corner = jax.random.randint(k2, (n,), 0, 4)
        e = e.replace(z=jnp.where(corner == 0, 60.0, jnp.where(corner == 1, 15_000.0, e.z)),
                      v=jnp.where(corner == 2, 1.0, e.v), pitch=jnp.where(corner == 3, 90.0, e.pitch))
        s = s.replace(env_state=s.env_state.replace(aircraft=e))
        acts = specials[jax.random.randint(k1, (steps, n, 4), 0, len(specials))]

        def body(s, a):
            ts = jax.vmap(env.step, in_axes=(None, 0, 0, None))(jax.random.key(0), s, a, p)
            ok = (jnp.isfinite(ts.obs).all(), jnp.isfinite(ts.reward).all())
            return ts.state, (*ok, ts.info["invalid_action"].sum())

        _, (obs_ok, rew_ok, counted) = jax.lax.scan(body, s, acts)
        return obs_ok.all(), rew_ok.all(), counted.sum(), jnp.sum(~jnp.isfinite(acts))

    obs_ok, rew_ok, counted, expected = run(jax.random.key(3))
    assert bool(obs_ok) and bool(rew_ok)
    assert int(counted) == int(expected) > 0


# test_env_contract.py's test_same_key_bit_identical_jitted_or_not[aircraft] asserts all three (eager == jitted
# bit for bit, jitted twice the same, another key another run) on this env wrapped, batched and twice as long;
# make test-all keeps this unwrapped, unbatched form.
@pytest.mark.slow
@pytest.mark.optimized
def test_determinism_jitted_vs_eager():
    env, p = jaxrl_ag.make("aircraft")
    key = jax.random.key(11)
    obs, s = env.reset(key, p)
    acts = jax.random.uniform(jax.random.key(12), (30, 4), minval=-1, maxval=1)
    eager = []
    for t in range(30):
        ts = env.step(jax.random.fold_in(key, t), s, acts[t], p)
        s = ts.state
        eager.append(ts.obs)

    @jax.jit
    def jitted(key):
        _, s = env.reset(key, p)
        return jax.lax.scan(lambda s, t: (lambda ts: (ts.state, ts.obs))(
            env.step(jax.random.fold_in(key, t), s, acts[t], p)), s, jnp.arange(30))[1]

    np.testing.assert_array_equal(np.stack(eager), np.asarray(jitted(key)))
    np.testing.assert_array_equal(np.asarray(jitted(key)), np.asarray(jitted(key)))
    assert not np.array_equal(np.asarray(jitted(jax.random.key(13))), np.asarray(jitted(key)))


def test_gradients_flow_through_a_rollout():
    s0 = sc.scenario_state("turning_target", P)
    env = AircraftEnv()

    def total(seq):
        def body(s, a):
            ts = env.step(jax.random.key(0), s, a, P)
            return ts.state, -ts.reward

        return jax.lax.scan(body, s0, seq)[1].sum()

    g = jax.grad(total)(jnp.zeros((3, 4)))
    assert np.all(np.isfinite(np.asarray(g))) and float(jnp.abs(g).max()) > 0


def test_params_validated():
    with pytest.raises(ValueError, match="mass"):
        jaxrl_ag.make("aircraft", mass=-1.0)
    with pytest.raises(ValueError, match="n_min"):
        jaxrl_ag.make("aircraft", n_min=2.0)
    with pytest.raises(ValueError, match="max_steps"):
        jaxrl_ag.make("aircraft", max_steps=0)
    with pytest.raises(ValueError, match="unknown aircraft scenario"):
        sc.get("nope")


# ------------------------------------------------------------------------------------------- reference controllers
def test_pursuit_captures_every_scenario():
    from jaxrl_ag.algos.baselines import aircraft_pursuit

    env = AircraftEnv()
    names, s0 = sc.scenario_batch(P)

    def run(s):
        def body(c, _):
            s, done = c
            ts = env.step(jax.random.key(0), s, aircraft_pursuit(P, s, jax.random.key(0)), P)
            return (ts.state, done | ts.terminated), ts.info["captured"] & ~done

        return jax.lax.scan(body, (s, jnp.zeros((), bool)), None, 300)[1].any()

    captured = np.asarray(jax.jit(jax.vmap(run))(s0))
    assert captured.all(), [n for n, c in zip(names, captured, strict=True) if not c]


def test_pursuit_assist_adds_the_action_to_the_pursuit_pilot_and_reward_scale_scales_reward():
    """At pursuit_assist 1 a zero action flies the pursuit pilot (the same states and costs up to
    float32 rounding: XLA fuses the pilot into the step differently); a
    nonzero one is added to it and clipped; reward_scale scales the reward, not the cost terms."""
    from jaxrl_ag.envs.aircraft.pursuit import lead_pursuit

    env = AircraftEnv()
    assisted = P.replace(pursuit_assist=1.0, reward_scale=0.01)
    _, s0 = sc.scenario_batch(P)
    s0 = jax.tree.map(lambda x: x[1], s0)

    def roll(params, policy):
        def body(s, _):
            ts = env.step(jax.random.key(0), s, policy(s), params)
            return ts.state, (ts.state.aircraft.position, ts.reward, ts.info["cost_distance"],
                              ts.state.prev_action)
        return jax.lax.scan(body, s0, None, 60)[1]

    pos_p, rew_p, dist_p, _ = jax.jit(lambda: roll(P, lambda s: lead_pursuit(P, s)))()
    pos_a, rew_a, dist_a, _ = jax.jit(lambda: roll(assisted, lambda s: jnp.zeros(4)))()
    np.testing.assert_allclose(np.asarray(pos_a), np.asarray(pos_p), rtol=1e-4, atol=1.0)
    np.testing.assert_allclose(np.asarray(dist_a), np.asarray(dist_p), rtol=1e-4)
    np.testing.assert_allclose(np.asarray(rew_a), 0.01 * np.asarray(rew_p), rtol=1e-4)
    # a correction (itself inside the action box) is added to the pilot's action, the sum clipped
    push = jnp.array([0.3, -1.0, 0.0, 0.0])
    _, _, _, applied = jax.jit(lambda: roll(assisted, lambda s: push))()
    first = np.clip(np.asarray(lead_pursuit(P, s0)) + np.asarray(push), -1.0, 1.0)
    np.testing.assert_allclose(np.asarray(applied[0]), first, atol=1e-5)
    assert np.all(np.abs(np.asarray(applied)) <= 1.0)
    with pytest.raises(ValueError, match="pursuit_assist"):
        jaxrl_ag.make("aircraft", pursuit_assist=-1.0)
    with pytest.raises(ValueError, match="reward_scale"):
        jaxrl_ag.make("aircraft", reward_scale=0.0)


def test_assist_options_default_to_the_reference_pilot_and_do_what_they_say():
    """lead_pursuit's options at their defaults are the reference pilot bit for bit; the turn-aware
    lead is the target model's own arc; the afterburner rule keeps the throttle at or below military
    inside the distance (or off the nose) and is the reference beyond it."""
    from jaxrl_ag.envs.aircraft.pursuit import lead_displacement, lead_pursuit

    names = ("close_behind", "large_distance_ahead", "large_distance_behind", "turning_target")
    _, s0 = sc.scenario_batch(P, names)
    pilot = jax.jit(jax.vmap(lambda s, o: lead_pursuit(P, s, o[0], o[1], o[2]), in_axes=(0, None)))
    ref = np.asarray(jax.jit(jax.vmap(lambda s: lead_pursuit(P, s)))(s0))
    np.testing.assert_array_equal(np.asarray(pilot(s0, jnp.array([0.0, 180.0, 0.0]))), ref)
    fuel = np.asarray(pilot(s0, jnp.array([20_000.0, 180.0, 0.0])))
    assert ref[0, 1] > 0.5 and fuel[0, 1] <= 0.0  # 2 km away: afterburner in the reference only
    np.testing.assert_array_equal(fuel[1], ref[1])  # 40 km away: the reference
    off_nose = np.asarray(pilot(s0, jnp.array([0.0, 45.0, 0.0])))
    assert ref[2, 1] > 0.5 and off_nose[2, 1] <= 0.0  # 25 km behind: no afterburner off the nose
    t = jax.tree.map(lambda x: x[3], s0.target)
    leads = jnp.array([0.5, 7.0, 15.0])
    arc = jax.jit(jax.vmap(lambda dt: lead_displacement(t, dt, 1.0)))(leads)
    moved = jax.jit(jax.vmap(lambda dt: target_step(t, dt).position - t.position))(leads)
    chex.assert_shape(arc, (3, 3))
    np.testing.assert_allclose(np.asarray(arc), np.asarray(moved), atol=0.05)
    straight = jax.jit(jax.vmap(lambda dt: (lead_displacement(t, dt, 0.0), t.velocity * dt)))(leads)
    np.testing.assert_array_equal(np.asarray(straight[0]), np.asarray(straight[1]))
    with pytest.raises(ValueError, match="assist_turn_lead"):
        AircraftEnvParams(assist_turn_lead=-1.0).validate()


def test_reset_close_fraction_draws_that_share_of_close_engagements():
    env = AircraftEnv()
    keys = jax.random.split(jax.random.key(0), 1024)

    reset = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))

    def distances(p):
        st = reset(keys, jax.tree.map(jnp.float32, p))[1]
        return np.hypot(np.asarray(st.target.x), np.asarray(st.target.y))

    d0 = distances(P)
    d_zero = distances(P.replace(reset_close_fraction=0.0, reset_close_distance=(3e3, 4e3)))
    np.testing.assert_array_equal(d_zero, d0)  # at 0 the default draws, bit for bit
    d1 = distances(P.replace(reset_close_fraction=1.0))
    assert d1.min() >= P.reset_close_distance[0] - 1.0 and d1.max() <= P.reset_close_distance[1] + 1.0
    d_half = distances(P.replace(reset_close_fraction=0.5))
    close = d_half <= P.reset_close_distance[1]
    expected = 0.5 + 0.5 * (P.reset_close_distance[1] - P.reset_distance[0]) / (
        P.reset_distance[1] - P.reset_distance[0])
    assert abs(close.mean() - expected) < 0.05, (close.mean(), expected)
    with pytest.raises(ValueError, match="reset_close_fraction"):
        P.replace(reset_close_fraction=1.5).validate()


def test_mpc_reference_captures_close_scenarios_and_uses_cost_to_go():
    from jaxrl_ag.algos.baselines import aircraft_cost_to_go, aircraft_mpc, aircraft_pursuit_plan

    env = AircraftEnv()
    mppi = aircraft_mpc(env, P, num_samples=16, iterations=1)
    names, s0 = sc.scenario_batch(P, ("close_behind", "turning_target"))

    def run(s, key):
        def body(c, k):
            s, plan, done = c
            a, plan = mppi.act(P, (s, plan), k)
            ts = env.step(k, s, a, P)
            return (ts.state, plan, done | ts.terminated), ts.info["captured"] & ~done

        init = (s, aircraft_pursuit_plan(env, P, s, mppi.horizon), jnp.zeros((), bool))
        return jax.lax.scan(body, init, jax.random.split(key, 45))[1].any()

    captured = np.asarray(jax.jit(jax.vmap(run))(s0, jax.random.split(jax.random.key(0), 2)))
    assert captured.all(), captured
    # The terminal cost is added to a rollout that has not ended, and only then.
    s = sc.scenario_state("large_distance_ahead", P)
    seq = jnp.zeros((mppi.horizon, 4))
    with_tc = float(mppi.rollout_cost(P, s, seq, jax.random.key(0)))
    without = float(dataclasses.replace(mppi, terminal_cost=None).rollout_cost(P, s, seq, jax.random.key(0)))
    final = jax.lax.scan(lambda s, a: (env.step(jax.random.key(0), s, a, P).state, None), s, seq)[0]
    np.testing.assert_allclose(with_tc - without, float(aircraft_cost_to_go(P)(final)), rtol=1e-4)


def test_mpc_plain_is_the_thesis_horizon_without_cost_to_go():
    """`mpc-plain` (the thesis's MPC) is our MPC's planner with nothing beyond its 21-s horizon: same settings,
    no terminal cost, so a plan's cost is exactly the env's cost summed over the horizon."""
    from jaxrl_ag.algos.baselines import aircraft_mpc, aircraft_mpc_plain, make_reference, reference_names

    env = AircraftEnv()
    assert {"mpc", "mpc-plain", "pursuit"} <= set(reference_names("aircraft"))
    assert make_reference("aircraft", "mpc-plain", env, P).use_state
    ours, plain = aircraft_mpc(env, P, num_samples=16), aircraft_mpc_plain(env, P, num_samples=16)
    assert ours.terminal_cost is not None and plain.terminal_cost is None
    assert dataclasses.replace(ours, terminal_cost=None) == plain
    assert plain.horizon == 21
    s = sc.scenario_state("large_distance_ahead", P)
    seq = jax.random.uniform(jax.random.key(0), (plain.horizon, 4), minval=-1.0, maxval=1.0)
    costs = jax.lax.scan(lambda s, a: (lambda ts: (ts.state, -ts.reward))(env.step(jax.random.key(0), s, a, P)),
                         s, seq)[1]
    np.testing.assert_allclose(float(plain.rollout_cost(P, s, seq, jax.random.key(0))), float(costs.sum()),
                               rtol=1e-6)


def test_scenario_kinds_and_the_training_distribution_contains_them():
    """The thesis names two scenario kinds; ours add two. Every named (evaluation) scenario lies inside the
    reset distribution a trainer samples, which draws climbing and turning targets too."""
    kinds = {s.name: (s.kind, s.kind_source) for s in sc.SCENARIOS}
    assert {k for k, src in kinds.values() if src == "thesis"} == set(sc.THESIS_KINDS) == {"fine_tuning",
                                                                                           "larger_distance"}
    assert {k for k, src in kinds.values() if src == "ours"} == {"altitude_change", "turning"}
    for s in sc.SCENARIOS:
        c = sc.scenario_conditions(s)
        assert P.reset_z[0] <= c["z"] <= P.reset_z[1] and P.reset_v[0] <= c["v"] <= P.reset_v[1], s.name
        assert P.reset_distance[0] <= c["distance"] <= P.reset_distance[1], s.name
        assert P.reset_dz[0] <= c["dz"] <= P.reset_dz[1] and P.target_z[0] <= c["target_z"] <= P.target_z[1], s.name
        assert P.target_v[0] <= c["target_v"] <= P.target_v[1], s.name
        assert abs(c["turn"]) <= P.target_turn_max and abs(c["climb"]) <= P.target_climb_max, s.name
    env = AircraftEnv()
    _, st = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(0), 2048), P)
    climb, turn = np.asarray(st.target.climb_rate), np.asarray(st.target.turn_rate)
    assert 0.4 < np.mean(climb != 0) < 0.6 and np.abs(climb).max() <= P.target_climb_max
    assert np.abs(climb).max() > 0.9 * P.target_climb_max and 0.4 < np.mean(turn != 0) < 0.6
    d = np.hypot(np.asarray(st.target.x), np.asarray(st.target.y))
    assert d.max() > 40_000.0 and d.min() < 5_000.0


def test_sweep_params_is_the_perturbation_list_stacked():
    labels, swept = sc.sweep_params(P)
    assert labels == tuple(label for label, _ in sc.PERTURBATIONS)
    for i, (_, overrides) in enumerate(sc.PERTURBATIONS):
        one = sc.perturbed(P, overrides)
        for f in ("mass", "equipment_drag_pct", "thrust_mil", "thrust_full"):
            np.testing.assert_allclose(float(getattr(swept, f)[i]), float(getattr(one, f)), rtol=1e-6)
    # One step of one scenario under every perturbation at once: heavier and draggier fly slower.
    env = AircraftEnv()
    s = sc.scenario_state("close_behind", P)
    full = jnp.array([0.0, 1.0, 0.0, 0.0])
    ts = jax.vmap(env.step, in_axes=(None, None, None, 0))(jax.random.key(0), s, full, swept)
    v = dict(zip(labels, np.asarray(ts.state.aircraft.v), strict=True))
    assert v["mass x1.6"] < v["nominal"] < v["mass x0.8"] and v["drag +100%"] < v["nominal"]
    assert v["thrust x0.7"] < v["nominal"] < v["thrust x1.2"]


def test_committed_learned_pilot_evaluates_in_pilot_model_units(capsys):
    """`jaxrl-ag eval` on the committed PPO pilot (a correction to pursuit, trained with the reward in
    hundredths): its total_cost is the pilot model's, and it captures every evaluated target."""
    import json
    import os

    from jaxrl_ag.cli import main

    stem = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results", "policies",
                        "aircraft_ppo_cpu-2core")
    assert main(["eval", stem, "--episodes", "8", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["env_params"]["reward_scale"] == 0.01 and out["env_params"]["pursuit_assist"] == 1.0
    np.testing.assert_allclose(out["total_cost"], -out["eval_return_mean"] / 0.01, rtol=1e-3)
    assert out["capture_rate"] == 1.0, out
