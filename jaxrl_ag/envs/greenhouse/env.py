"""`"greenhouse"`: hourly setpoint control of a cucumber greenhouse over a season.

The source (`../shared/reference/seeds/000_*`) acts hourly with CO2 [ppm], temperature [degC] and humidity
[%RH] setpoints (Table II, "Action"), observes the Table II state plus the hour of day, and is rewarded with
price * dFW - C * resource cost. Its simulator is closed; ours is built from public models
(../shared/reference/greenhouse.md): van Henten's climate (`climate.py`), Vanthoor's carbohydrate-buffer crop
for cucumber (`crop.py`), FAO-56 synthetic weather or a measured CSV (`weather.py`), AGC prices
(`economics.py`) and a setpoint controller (`controller.py`).

One step = one hour = `substeps` zero-order-hold sub-steps (default 12 x 300 s); on each the controller sets
the actuators from the measured state and one classical RK4 step advances the 15 ODE states (air T, CO2,
vapour; 6 crop states; 6 flux integrals), all inside one `lax.scan`. Flux integrals restart every hour and
are added to the season totals with Kahan summation, so the CO2 balance closes in float32.

Action (Box, physical units): [CO2 setpoint ppm in [300, 1600], T setpoint degC in [10, 35],
RH setpoint % in [50, 100], lamp in [0, 1] (0 off, 1 on, between: dimmed)].
Observation (11,) = Table II / `OBS_SCALE`: [global radiation W m^-2, outside T degC, outside RH %, inside T
degC, inside RH %, inside CO2 ppm, lamps 0-1, vent opening %, cumulative irrigation L m^-2, cumulative
drain L m^-2, hour of day 0-23]. (Table II lists "outside humidity" twice; the second is the inside RH.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrl_ag.core.env import Env, Timestep
from jaxrl_ag.core.spaces import Box
from jaxrl_ag.envs.greenhouse import climate as cl
from jaxrl_ag.envs.greenhouse import controller as ctl
from jaxrl_ag.envs.greenhouse import crop as cr
from jaxrl_ag.envs.greenhouse import economics as ec
from jaxrl_ag.envs.greenhouse import weather as wx

OBS_NAMES = ("iglob_w_m2", "t_out_c", "rh_out_pct", "t_in_c", "rh_in_pct", "co2_in_ppm", "lamps", "vent_pct",
             "cum_irrigation_l_m2", "cum_drain_l_m2", "hour_of_day")
OBS_SCALE = np.array([500.0, 20.0, 100.0, 20.0, 100.0, 1000.0, 1.0, 100.0, 100.0, 100.0, 24.0], np.float32)
ACTION_LOW = np.array([300.0, 10.0, 50.0, 0.0], np.float32)
ACTION_HIGH = np.array([1600.0, 35.0, 100.0, 1.0], np.float32)
ACTION_NAMES = ("co2_sp_ppm", "t_sp_c", "rh_sp_pct", "lamp")

# ODE vector: climate (3), crop (6), hourly flux integrals (6).
Y_T, Y_XC, Y_XH, Y_BUF, Y_LEAF, Y_STEM, Y_FRUIT, Y_TSUM, Y_T24 = range(9)
Y_HARV, Y_VENT, Y_ASSIM, Y_RESP, Y_TRANSP, Y_COND = range(9, 15)
N_Y, N_STATE = 15, 9
# Season totals (Kahan-summed per hour).
TOTALS = ("harvest_dw_kg", "co2_dosed_kg", "co2_vented_kg", "co2_assim_kg", "co2_resp_kg", "heat_mj",
          "elec_kwh", "transp_kg", "cond_kg", "irrigation_l", "drain_l", "cost_eur", "revenue_eur")
K = {n: i for i, n in enumerate(TOTALS)}


@struct.dataclass
class GreenhouseParams:
    """Everything dynamic about a greenhouse season (a pytree: vmap over it for domain randomisation)."""

    climate: cl.ClimateParams = cl.ClimateParams()
    crop: cr.CropParams = cr.CropParams()
    econ: ec.EconomicsParams = ec.EconomicsParams()
    control: ctl.ControllerParams = ctl.ControllerParams()
    weather: wx.WeatherParams = wx.WeatherParams()
    weather_table: wx.WeatherTable | None = None  # measured weather on the sub-step grid; None: synthetic
    max_steps: int = 2880  # h, season length: 120 days (~4 months, the source's season, Table III) [U]
    start_day: float = 240.0  # day of year of the season start (28 Aug; the 1st AGC cucumber season ran
    #                            Aug-Dec 2018, Hemming et al. 2019, Sensors 19:1807) [U]
    init_t_c: float = 18.0  # degC initial air temperature [U]
    init_rh: float = 75.0  # % initial RH [U]
    drain_frac: float = 0.3  # -, drain share of irrigation (irrigation = transpiration / (1 - drain)) [U]

    def validate(self) -> None:
        for sub in (self.climate, self.crop, self.econ, self.control, self.weather):
            sub.validate()
        if int(self.max_steps) < 1:
            raise ValueError(f"greenhouse max_steps (season hours) must be >= 1, got {self.max_steps}")
        if not 0.0 <= float(self.start_day) < 366.0:
            raise ValueError(f"greenhouse start_day must be a day of year in [0, 366), got {self.start_day}")
        if not 0.0 <= float(self.drain_frac) < 1.0:
            raise ValueError(f"greenhouse drain_frac must be in [0, 1), got {self.drain_frac}")
        if not -10.0 <= float(self.init_t_c) <= 45.0 or not 0.0 <= float(self.init_rh) <= 100.0:
            raise ValueError("greenhouse init_t_c must be in [-10, 45] degC and init_rh in [0, 100] %")
        table = self.weather_table
        if table is not None and table.num_rows * float(table.dt_s) < int(self.max_steps) * 3600.0:
            raise ValueError(f"greenhouse weather_table covers {table.num_rows * float(table.dt_s) / 3600:.1f} h, "
                             f"less than the season's max_steps={int(self.max_steps)} h")


@struct.dataclass
class GreenhouseState:
    y: jax.Array  # (9,) float32: T degC, X_c kg m^-3, X_h kg m^-3, cBuf, cLeaf, cStem, cFruit mg m^-2, tSum, t24
    totals: jax.Array  # (13,) float32 season totals, see TOTALS
    comp: jax.Array  # (13,) float32 Kahan compensation of totals
    hour: jax.Array  # int32, hours since the season start
    wkey: jax.Array  # (2,) uint32 raw key of this season's synthetic weather
    weather: jax.Array  # (4,) weather at the current hour: iglob W m^-2, t_out degC, rh_out %, co2_out ppm
    last: jax.Array  # (4,) last hour's means: heating W m^-2, vent opening %, CO2 dosing mg m^-2 s^-1, lamp 0-1


def ode_rhs(y: jax.Array, u: tuple, w: tuple, p: GreenhouseParams) -> jax.Array:
    """dy/dt (15,) for actuators u = (U_q, U_v, U_c, lamp_w, q_lamp) and outdoor w = (rad, T, X_h, X_c)."""
    t, x_c, x_h = y[Y_T], y[Y_XC], y[Y_XH]
    u_q, u_v, u_c, lamp_w, q_lamp = u
    w_rad, w_t, w_h, w_c = w
    co2_ppm = cl.ppm_from_xc(x_c, t, p.climate)
    d_buf, d_leaf, d_stem, d_fruit, d_tsum, d_t24, harv, assim, resp, cover = cr.crop_rhs(
        t, co2_ppm, w_rad, lamp_w, y[Y_BUF], y[Y_LEAF], y[Y_STEM], y[Y_FRUIT], y[Y_TSUM], y[Y_T24], p.crop
    )
    assim_kg, resp_kg = 1e-6 * assim, 1e-6 * resp
    d_t, d_c, d_h, vent_c, transp, cond = cl.climate_rhs(
        t, x_c, x_h, u_q, u_v, u_c, q_lamp, w_rad, w_t, w_h, w_c, assim_kg - resp_kg, cover, p.climate
    )
    return jnp.stack([d_t, d_c, d_h, d_buf, d_leaf, d_stem, d_fruit, d_tsum, d_t24,
                      1e-6 * harv, vent_c, assim_kg, resp_kg, transp, cond])


def _runtime(params: GreenhouseParams) -> GreenhouseParams:
    """Keep XLA from constant-folding functions of the parameters (exp, sin of constants): folded on the host
    they round differently from the same ops run on device, which made a step under an outer `jit` (params
    closed over as constants) differ in the last bit from the same step called alone (params as arguments)."""
    return jax.lax.optimization_barrier(params)


RK4_C = (0.0, 0.5, 0.5, 1.0)  # stage offsets of the classical Runge-Kutta method
RK4_B = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)  # weights


def rk4(f, y: jax.Array, dt: jax.Array, unroll: bool = False) -> jax.Array:
    """One classical RK4 step of dy/dt = f(y). Rolled (default), the four stages are one `lax.scan` over the
    Butcher tableau, so `f` is traced and compiled once instead of four times (4x shorter compile)."""
    if unroll:
        k1 = f(y)
        k2 = f(y + 0.5 * dt * k1)
        k3 = f(y + 0.5 * dt * k2)
        k4 = f(y + dt * k3)
        return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def stage(carry, cb):
        acc, k = carry
        c, b = cb[0], cb[1]
        k = f(y + (c * dt) * k)
        return (acc + (b * dt) * k, k), None

    cb = jnp.asarray(np.stack([RK4_C, RK4_B], axis=1), jnp.float32)
    (acc, _), _ = jax.lax.scan(stage, (y, jnp.zeros_like(y)), cb)
    return acc


def _kahan(total, comp, x):
    yk = x - comp
    t = total + yk
    return t, (t - total) - yk


class Greenhouse(Env[GreenhouseState, GreenhouseParams]):
    """The cucumber greenhouse (see module docstring). `substeps` (static) sub-steps per hourly action."""

    deterministic_step = True  # the weather comes from the key drawn at reset; steps use no randomness

    def __init__(self, substeps: int = 12, unroll: bool = False):
        if int(substeps) < 1 or 3600 % int(substeps):
            raise ValueError(f"greenhouse substeps must divide 3600 s, got {substeps}")
        self.substeps = int(substeps)
        self.dt = 3600.0 / self.substeps
        self.unroll = bool(unroll)

    @property
    def name(self) -> str:
        return "greenhouse"

    @property
    def default_params(self) -> GreenhouseParams:
        return GreenhouseParams()

    # --- weather -------------------------------------------------------------------------------------------
    def weather_at(self, state_key: jax.Array, t_s: jax.Array, params: GreenhouseParams,
                   window_days: int | None = None) -> jax.Array:
        """Weather rows (..., 4) at times t_s [s since the season start] (`window_days`: see synthetic_weather)."""
        if params.weather_table is not None:
            if abs(params.weather_table.dt_s - self.dt) > 1e-6:
                raise ValueError(f"weather table dt_s={params.weather_table.dt_s} != sub-step {self.dt} s")
            return wx.table_weather(params.weather_table, t_s)
        key = jax.random.wrap_key_data(state_key)
        return wx.synthetic_weather(key, t_s, params.start_day, params.weather, window_days)

    # --- observation ------------------------------------------------------------------------------------------
    def raw_obs(self, state: GreenhouseState, params: GreenhouseParams) -> jax.Array:
        """The Table II state in physical units (11,) (see OBS_NAMES)."""
        c = params.climate
        t = state.y[Y_T]
        w = state.weather
        raw = jnp.stack([
            w[0], w[1], w[2], t, cl.rh_from_xh(state.y[Y_XH], t, c), cl.ppm_from_xc(state.y[Y_XC], t, c),
            state.last[3], state.last[1], state.totals[K["irrigation_l"]], state.totals[K["drain_l"]],
            jnp.mod(state.hour, 24).astype(jnp.float32),
        ])
        return raw

    def obs(self, state: GreenhouseState, params: GreenhouseParams) -> jax.Array:
        raw = self.raw_obs(state, params)
        raw = raw.at[4].set(jnp.clip(raw[4], 0.0, 100.0))  # measured RH: condensation keeps X_h near saturation
        return (raw / OBS_SCALE).astype(jnp.float32)

    # --- reset and step ------------------------------------------------------------------------------------------
    def initial_y(self, params: GreenhouseParams, weather0: jax.Array) -> jax.Array:
        c, p = params.climate, params.crop
        t0 = jnp.float32(params.init_t_c)
        tot = p.init_total
        y = jnp.stack([
            t0, cl.xc_from_ppm(weather0[3], t0, c), cl.xh_from_rh(params.init_rh, t0, c),
            jnp.float32(0.0), jnp.float32(0.7 * tot), jnp.float32(0.25 * tot), jnp.float32(0.05 * tot),
            jnp.float32(p.init_t_can_sum), t0,
        ])
        return y.astype(jnp.float32)

    def reset_env(self, key: jax.Array, params: GreenhouseParams) -> tuple[jax.Array, GreenhouseState]:
        params = _runtime(params)
        wkey = jax.random.key_data(jax.random.key(jax.random.bits(key, (), jnp.uint32)))
        w0 = self.weather_at(wkey, jnp.float32(0.0), params)
        zeros = jnp.zeros((len(TOTALS),), jnp.float32)
        state = GreenhouseState(self.initial_y(params, w0), zeros, zeros, jnp.zeros((), jnp.int32), wkey, w0,
                                jnp.zeros((4,), jnp.float32))
        return self.obs(state, params), state

    def hour_dynamics(self, state: GreenhouseState, action: jax.Array, params: GreenhouseParams):
        """Integrate one hour. Returns (y after the hour (15,), per-sub-step actuators (S, 5), weather (S+1, 4))."""
        c = params.climate
        co2_sp, t_sp, rh_sp, lamp = action[0], action[1], action[2], action[3]
        t0 = state.hour.astype(jnp.float32) * 3600.0
        times = t0 + self.dt * jnp.arange(self.substeps + 1, dtype=jnp.float32)
        wrows = self.weather_at(state.wkey, times, params, window_days=1)  # (S+1, 4), one hour
        dt = jnp.float32(self.dt)

        def sub(y, w):
            rad, w_t, w_rh, w_ppm = w[0], w[1], w[2], w[3]
            wd = (rad, w_t, cl.xh_from_rh(w_rh, w_t, c), cl.xc_from_ppm(w_ppm, w_t, c))
            t = y[Y_T]
            u = ctl.actuators(t, cl.ppm_from_xc(y[Y_XC], t, c), cl.rh_from_xh(y[Y_XH], t, c), co2_sp, t_sp, rh_sp,
                              lamp, rad, w_t, c, params.control)
            return rk4(lambda z: ode_rhs(z, u, wd, params), y, dt, self.unroll), jnp.stack(u)

        y0 = jnp.concatenate([state.y, jnp.zeros((N_Y - N_STATE,), jnp.float32)])
        y1, us = jax.lax.scan(sub, y0, wrows[:-1], unroll=self.substeps if self.unroll else 1)
        return y1, us, wrows

    def step_env(self, key: jax.Array, state: GreenhouseState, action: jax.Array,
                 params: GreenhouseParams) -> Timestep:
        params = _runtime(params)
        y1, us, wrows = self.hour_dynamics(state, action, params)
        p, e = params.crop, params.econ
        dt = self.dt
        hour_of_day = jnp.mod(state.hour, 24).astype(jnp.float32)
        harvest_dw = y1[Y_HARV]
        heat_mj = jnp.sum(us[:, 0]) * dt * 1e-6
        co2_kg = jnp.sum(us[:, 2]) * dt
        elec_kwh = jnp.sum(us[:, 3]) * dt / 3.6e6
        transp = y1[Y_TRANSP]
        irrigation = jnp.maximum(transp, 0.0) / (1.0 - params.drain_frac)  # kg m^-2 = L m^-2
        drain = params.drain_frac * irrigation
        cost = ec.hourly_cost(heat_mj, elec_kwh, state.totals[K["co2_dosed_kg"]], co2_kg, irrigation * 1e-3,
                              hour_of_day, e)
        d_fw = harvest_dw / p.dmc
        revenue = e.price_cucumber * d_fw
        reward = ec.reward(d_fw, cost, e)
        inc = jnp.stack([harvest_dw, co2_kg, y1[Y_VENT], y1[Y_ASSIM], y1[Y_RESP], heat_mj, elec_kwh, transp,
                         y1[Y_COND], irrigation, drain, cost, revenue])
        totals, comp = _kahan(state.totals, state.comp, inc)
        last = jnp.stack([jnp.mean(us[:, 0]), 100.0 * jnp.mean(us[:, 1]) / params.control.vent_max_m_s,
                          1e6 * jnp.mean(us[:, 2]), action[3]])
        nxt = GreenhouseState(y1[:N_STATE], totals, comp, state.hour + 1, state.wkey, wrows[-1], last)
        obs = self.obs(nxt, params)
        raw = self.raw_obs(nxt, params)
        info = {
            "cum_fw": totals[K["harvest_dw_kg"]] / p.dmc,  # kg FW m^-2
            "cum_dw": totals[K["harvest_dw_kg"]],  # kg DW m^-2
            "heat_mj": totals[K["heat_mj"]],
            "co2_kg": totals[K["co2_dosed_kg"]],
            "elec_kwh": totals[K["elec_kwh"]],
            "water_m3": totals[K["irrigation_l"]] * 1e-3,
            "cost": totals[K["cost_eur"]],  # EUR m^-2 so far
            "net_profit": totals[K["revenue_eur"]] - totals[K["cost_eur"]],  # EUR m^-2 so far
            "t_in": raw[3],
            "rh_in": raw[4],
            "co2_ppm": raw[5],
            "heat_w": last[0],
            "vent_pct": last[1],
            "co2_dose_mg": last[2],
            "lamp": last[3],
        }
        return Timestep(obs, nxt, reward.astype(jnp.float32), jnp.zeros((), bool), jnp.zeros((), bool), info)

    def observation_space(self, params: GreenhouseParams | None = None) -> Box:
        return Box(-np.inf, np.inf, (len(OBS_NAMES),))

    def action_space(self, params: GreenhouseParams | None = None) -> Box:
        neutral = np.array([400.0, 20.0, 85.0, 0.0], np.float32)
        return Box(ACTION_LOW, ACTION_HIGH, neutral=neutral)


def scaled_obs_to_raw(obs: jax.Array) -> jax.Array:
    """Undo the observation scaling: physical units per OBS_NAMES."""
    return obs * jnp.asarray(OBS_SCALE)


def _unwrap_state(state):
    while hasattr(state, "env_state"):
        state = state.env_state
    return state


def greenhouse_terminal_value(params: GreenhouseParams, buffer_fruit_share: float = 0.6, leaf_share: float = 0.5):
    """Value [EUR m^-2] of the crop carbohydrate still in the plant at the end of a planning horizon: fruit
    on the plant, the fruit share of the buffer and a share of the leaves (the canopy that will assimilate
    later), at the fresh-fruit price. Used by the MPC so that a 24-h horizon sees the worth of today's
    assimilation, harvested days or weeks later [U: shares 0.6 (the fruit's part of the buffer outflow
    under the recipe) and 0.5 (a guess; without it the planner starves the young canopy)]."""

    def value(state):
        s = _unwrap_state(state)
        dw_kg = 1e-6 * (s.y[Y_FRUIT] + buffer_fruit_share * s.y[Y_BUF] + leaf_share * s.y[Y_LEAF])
        return params.econ.price_cucumber * dw_kg / params.crop.dmc

    return value


def recipe_plan(env: Env, params: GreenhouseParams, state, horizon: int, policy) -> jax.Array:
    """The actions (horizon, 4) that `policy(None, obs, key)` takes over the next `horizon` hours, simulated
    on the true model from `state` (a possibly wrapped greenhouse state)."""
    base = env.unwrapped
    s0 = _unwrap_state(state)
    key = jax.random.key(0)

    def body(s, _):
        a = policy(None, base.obs(s, params), key)
        return base.step(key, s, a, params).state, a

    _, actions = jax.lax.scan(body, s0, None, length=horizon)
    return actions
