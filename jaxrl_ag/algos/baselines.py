"""Hand-written controllers the seeds compare learning against. Each is
`act(params, obs, key) -> action`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp


def cartpole_naive(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The cartpole seed's naive rule (`../shared/reference/seeds/002_*` sec. 4.1): push the cart
    toward the side the pole leans to (theta > 0: right, action 1), looking at the angle alone."""
    return (obs[2] > 0).astype(jnp.int32)


@dataclass(frozen=True)
class Reference:
    """A reference controller ready for `evaluate`: `act(act_params, obs_or_state, key)`."""

    name: str
    act: Callable[[Any, Any, jax.Array], jax.Array]
    act_params: Any
    use_state: bool  # planners read the true env state
    description: str


def _cartpole_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    from jaxrl_ag.algos.mpc import EnumerationMPC, cartpole_cost, cartpole_terminal_cost

    weights = (1.0, 0.1, 10.0, 0.1)
    return {
        "naive": lambda: Reference("naive", cartpole_naive, None, False,
                                   "push toward the pole's lean (seed 4.1)"),
        "mpc": lambda: Reference(
            "mpc",
            EnumerationMPC(env, 10, cartpole_cost(weights),
                           cartpole_terminal_cost(params, weights)).act,
            params,
            True,
            "all 2^10 action sequences on the true model, quadratic cost + LQR terminal "
            "cost (seed 4.4)",
        ),
    }


# --- greenhouse -----------------------------------------------------------------------------------
# A standard cucumber grower recipe [U: typical Dutch practice, e.g. the AGC teams' and growers'
# setpoints seen in the source's Fig. 2]: 21 degC by day (06-20 h), 18 degC at night, CO2 900 ppm
# while there is light (sun above 50 W m^-2 or lamps on) and outdoor 400 ppm otherwise, RH at most
# 85 %. The lamps are the env's (the grower's schedule, `controller.lamp_schedule`); where the lamp
# is an action (`lamp_action=True`) the recipe sets it by the same schedule, GREENHOUSE_RECIPE_LAMPS
# (the env's defaults), so both give the same season.
GREENHOUSE_RECIPE = {"t_day": 21.0, "t_night": 18.0, "co2_light": 900.0, "co2_dark": 400.0,
                     "rh_max": 85.0, "day_start": 6.0, "day_end": 20.0}
GREENHOUSE_RECIPE_LAMPS = {"lamp_start": 2.0, "lamp_end": 18.0, "lamp_below_w": 200.0}
GREENHOUSE_VARIANTS = {
    "recipe": {},
    "high-co2": {"co2_light": 1200.0},
    "warm": {"t_day": 23.0, "t_night": 20.0},
    "cool": {"t_day": 19.0, "t_night": 16.0},
}


def _recipe_setpoints(r: dict, hour: jax.Array, rad: jax.Array, lamp: jax.Array) -> jax.Array:
    light = (rad > 50.0) | (lamp > 0)
    t_sp = jnp.where((hour >= r["day_start"]) & (hour < r["day_end"]), r["t_day"], r["t_night"])
    co2 = jnp.where(light, r["co2_light"], r["co2_dark"])
    return jnp.stack([co2, t_sp, jnp.asarray(r["rh_max"], jnp.float32)])


def greenhouse_recipe(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The grower recipe as `act(params, obs, key)` for the source's setting (lamps on the grower's
    schedule):
    `params` a dict overriding `GREENHOUSE_RECIPE` (or None). Reads the hour of day, the global
    radiation and the lamps from the (scaled) observation; returns [CO2 setpoint ppm, T setpoint
    degC, RH setpoint %]."""
    from jaxrl_ag.envs.greenhouse import scaled_obs_to_raw

    r = {**GREENHOUSE_RECIPE, **(params or {})}
    raw = scaled_obs_to_raw(obs)
    return _recipe_setpoints(r, raw[10], raw[0], raw[6]).astype(jnp.float32)


def greenhouse_recipe_with_lamp(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The recipe for the env with the lamp as a fourth action: the setpoints of `greenhouse_recipe`
    and the lamp (0/1) by the grower's schedule `GREENHOUSE_RECIPE_LAMPS` (overridable in
    `params`)."""
    from jaxrl_ag.envs.greenhouse import scaled_obs_to_raw
    from jaxrl_ag.envs.greenhouse.controller import lamp_schedule

    r = {**GREENHOUSE_RECIPE, **GREENHOUSE_RECIPE_LAMPS, **(params or {})}
    raw = scaled_obs_to_raw(obs)
    hour, rad = raw[10], raw[0]
    lamp = lamp_schedule(hour, rad, r["lamp_start"], r["lamp_end"], r["lamp_below_w"])
    return jnp.concatenate([_recipe_setpoints(r, hour, rad, lamp), lamp[None]]).astype(jnp.float32)


def greenhouse_recipe_act(env: Any) -> Callable[[Any, jax.Array, jax.Array], jax.Array]:
    """The recipe `act(params, obs, key)` in `env`'s action units: three setpoints, or four with
    `lamp_action`, mapped to [-1, 1] with `scaled_actions`."""
    base = env.unwrapped
    fn = greenhouse_recipe_with_lamp if base.lamp_action else greenhouse_recipe
    if not base.scaled_actions:
        return fn
    return lambda params, obs, key: base.env_action(fn(params, obs, key))


def _greenhouse_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    from jaxrl_ag.algos.mpc import GradientMPC
    from jaxrl_ag.envs.greenhouse.env import greenhouse_terminal_value

    act = greenhouse_recipe_act(env)

    def recipe(name: str, over: dict) -> Callable[[], Reference]:
        desc = "grower recipe" + (f" with {over}" if over else f" {GREENHOUSE_RECIPE}")
        return lambda: Reference(name, act, dict(over), False, desc)

    table = {name: recipe(name, over) for name, over in GREENHOUSE_VARIANTS.items()}
    table["mpc"] = lambda: Reference(
        "mpc",
        GradientMPC(env, horizon=24, iterations=20,
                    terminal_value=greenhouse_terminal_value(params)).policy(
            warm_start=greenhouse_recipe_plan(env, params)),
        params,
        True,
        "gradient-shooting MPC on the true model, 24-h horizon, weather known (the upper bound)",
    )
    return table


def greenhouse_recipe_plan(env: Any, params: Any) -> Callable[[Any, Any], jax.Array]:
    """Initial plan (horizon, num_actions) for the greenhouse MPC: the recipe's actions for the
    coming hours (evaluated on the true future weather in the state), so the planner starts from the
    grower's plan."""
    from jaxrl_ag.envs.greenhouse.env import recipe_plan

    act = greenhouse_recipe_act(env)
    return lambda state, horizon: recipe_plan(env, params, state, horizon, act)


# --- aircraft -------------------------------------------------------------------------------------
def _aircraft_env_state(state: Any) -> Any:
    """The `AircraftEnvState` inside wrapper states (TimeLimit/AutoReset/EpisodeStats nest
    `env_state`)."""
    while hasattr(state, "env_state"):
        state = state.env_state
    return state


def aircraft_pursuit(params: Any, state: Any, key: jax.Array) -> jax.Array:
    """`envs.aircraft.pursuit.lead_pursuit` as a reference (`use_state=True`): reads the
    `AircraftEnvState` inside wrapper states; `key` is unused."""
    from jaxrl_ag.envs.aircraft.pursuit import lead_pursuit

    return lead_pursuit(params, _aircraft_env_state(state))


def aircraft_pursuit_plan(env: Any, env_params: Any, state: Any, horizon: int) -> jax.Array:
    """(horizon, 4): the pursuit pilot's actions along its own closed-loop rollout on the true model
    (a warm start for planners that beats a constant action: it already turns toward the target)."""

    def body(s, _):
        a = aircraft_pursuit(env_params, s, jax.random.key(0))
        return env.step(jax.random.key(0), s, a, env_params).state, a

    return jax.lax.scan(body, state, None, length=horizon)[1]


def aircraft_cost_to_go(params: Any, closing_floor: float = 10.0, max_time: float = 600.0
                        ) -> Callable[[Any], jax.Array]:
    """Terminal cost of the aircraft MPC: the pilot-model cost still to come until capture, if the
    aircraft kept its current closing rate: t_go * (the mean distance cost on the way + cruise fuel
    per tick), with t_go = (d - capture_radius) / max(closing rate, closing_floor) in ticks, at most
    max_time s.

    A 21-s horizon alone is myopic here: a capture ends all future costs, but the planner sees at
    most 21 of them, so from far away it saves fuel by *not* chasing (measured: it never closed on a
    target 40 km ahead), and near the target it trails at ~600 m instead of closing the last few
    hundred metres.
    """

    def cost(state: Any) -> jax.Array:
        p = params
        st = _aircraft_env_state(state)
        rel = st.target.position - st.aircraft.position
        d = jnp.sqrt(jnp.sum(rel * rel))
        closing = -jnp.sum(rel * (st.target.velocity - st.aircraft.velocity)) / jnp.maximum(d, 1.0)
        t_go = jnp.minimum(jnp.maximum(d - p.capture_radius, 0.0)
                           / jnp.maximum(closing, closing_floor), max_time)
        # ~1 kg of fuel per cruise tick
        per_tick = 0.5 * p.w_distance * d / p.distance_scale + p.w_fuel * 1.0
        return t_go / p.dt * per_tick

    return cost


# MPPI settings of the aircraft reference (thesis ch. 6.2: a 21 s horizon on the true model).
AIRCRAFT_MPC = {"horizon": 21, "num_samples": 256, "iterations": 2, "temperature": 0.3,
                "noise_std": 0.3}


def aircraft_mpc(env: Any, params: Any, **overrides: Any) -> Any:
    """The aircraft's model-optimisation reference: MPPI over a 21-tick (21 s) horizon on the true
    model, minimising the env's own cost (-reward: the pilot model, crash penalty included; captures
    end the rollout's cost) plus `aircraft_cost_to_go` beyond the horizon, warm-started from the
    pursuit pilot's rollout (and from the shifted previous plan when the caller carries it).

    Why MPPI (sampling) and not gradient shooting: the model is differentiable almost everywhere,
    but the parts that decide a pursuit are not: the speed envelope and ceiling are hard clamps
    (zero gradient exactly where a fighter flies, at the speed limit with the afterburner on),
    capture and crash are terminations (a step change of the cost), and the heading wraps. Sampled
    rollouts see those effects; gradients do not. The plan is small (21 x 4 = 84 numbers) and the
    warm start already points at the target, so a few hundred samples suffice, and each is one cheap
    vmapped rollout.
    """
    from jaxrl_ag.algos.mpc import MPPI

    return MPPI(env, **{**AIRCRAFT_MPC, "terminal_cost": aircraft_cost_to_go(params), **overrides})


def aircraft_mpc_plain(env: Any, params: Any, **overrides: Any) -> Any:
    """The thesis's MPC (ch. 6.2, 8.2): the same MPPI on a plain 21-s horizon, with no cost beyond
    it. The thesis argues that this horizon's myopia is why its learned pilot beats the MPC at long
    range (abstract); `aircraft_mpc` adds `aircraft_cost_to_go` and is the stronger reference."""
    return aircraft_mpc(env, params, **{"terminal_cost": None, **overrides})


def aircraft_mpc_policy(mppi: Any) -> Callable[[Any, Any, jax.Array], jax.Array]:
    """`act(env_params, state, key)` for `evaluate(use_state=True)`: plans from the pursuit warm
    start each decision (the stateless interface cannot carry the previous plan)."""

    def act(env_params, state, key):
        init = aircraft_pursuit_plan(mppi.env, env_params, state, mppi.horizon)
        return mppi.plan(env_params, state, init, key)[0]

    return act


def _aircraft_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    def mpc(name: str, make: Callable[..., Any], horizon_note: str) -> Callable[[], Reference]:
        def build() -> Reference:
            mppi = make(env, params)
            desc = (f"MPPI on the true model, {mppi.horizon}-s horizon {horizon_note}, "
                    f"{mppi.num_samples} samples x {mppi.iterations} iterations, "
                    "pursuit warm start")
            return Reference(name, aircraft_mpc_policy(mppi), params, True, desc)

        return build

    return {
        "pursuit": lambda: Reference("pursuit", aircraft_pursuit, params, True,
                                     "hand-written lead pursuit: bank toward the lead point, close "
                                     "on afterburner"),
        "mpc": mpc("mpc", aircraft_mpc, "+ cost-to-go terminal cost (ours)"),
        "mpc-plain": mpc("mpc-plain", aircraft_mpc_plain,
                         "and nothing beyond it (the thesis's, 6.2)"),
    }


def _croprow_gains(params: Any) -> Any:
    from jaxrl_ag.algos.croprow_pid import PIDGains

    return PIDGains(v_min=float(params.v_min), v_max=float(params.v_max), w_max=float(params.w_max))


def _croprow_gt_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    from jaxrl_ag.algos.croprow_pid import gt_pid

    return {"pid": lambda: Reference("pid", gt_pid, _croprow_gains(params), False,
                                     "row-centring PD on the ground-truth distance and "
                                     "heading errors")}


def _croprow_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    from jaxrl_ag.algos.croprow_pid import lidar_pid

    return {"pid": lambda: Reference("pid", lidar_pid, _croprow_gains(params), False,
                                     "LiDAR row lines (LS fit per side) -> centre line -> "
                                     "row-centring PD")}


_REFERENCES = {"cartpole": _cartpole_references, "greenhouse": _greenhouse_references,
               "aircraft": _aircraft_references, "croprow": _croprow_references,
               "croprow-gt": _croprow_gt_references, "croprow-57.5m": _croprow_references,
               "croprow-gt-57.5m": _croprow_gt_references}


def reference_names(env_name: str) -> list[str]:
    if env_name not in _REFERENCES:
        return []
    from jaxrl_ag.core.registry import make

    env, params = make(env_name)
    return sorted(_REFERENCES[env_name](env, params))


def make_reference(env_name: str, name: str, env: Any, params: Any) -> Reference:
    """The reference controller `name` for `env_name`; ValueError naming the valid ones
    otherwise."""
    table = _REFERENCES.get(env_name)
    if table is None:
        valid = ", ".join(sorted(_REFERENCES))
        raise ValueError(f"no reference controllers for {env_name!r}; envs that have them: {valid}")
    builders = table(env, params)
    if name not in builders:
        raise ValueError(f"unknown reference {name!r} for {env_name!r}; valid: "
                         f"{', '.join(sorted(builders))}")
    return builders[name]()
