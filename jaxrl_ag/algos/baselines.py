"""Hand-written controllers the seeds compare learning against. Each is `act(params, obs, key) -> action`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp


def cartpole_naive(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The cartpole seed's naive rule (`../shared/reference/seeds/002_*` sec. 4.1): push the cart toward the
    side the pole leans to (theta > 0: right, action 1), looking at the angle alone."""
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
        "naive": lambda: Reference("naive", cartpole_naive, None, False, "push toward the pole's lean (seed 4.1)"),
        "mpc": lambda: Reference(
            "mpc",
            EnumerationMPC(env, 10, cartpole_cost(weights), cartpole_terminal_cost(params, weights)).act,
            params,
            True,
            "all 2^10 action sequences on the true model, quadratic cost + LQR terminal cost (seed 4.4)",
        ),
    }


# --- greenhouse -------------------------------------------------------------------------------------------------
# A standard cucumber grower recipe [U: typical Dutch practice, e.g. the AGC teams' and growers' setpoints seen
# in the source's Fig. 2]: 21 degC by day (06-20 h), 18 degC at night, CO2 900 ppm while there is light (sun
# above 50 W m^-2 or lamps on) and outdoor 400 ppm otherwise, RH at most 85 %, lamps on 04-20 h (16-h
# photoperiod) while the sun gives less than 150 W m^-2.
GREENHOUSE_RECIPE = {"t_day": 21.0, "t_night": 18.0, "co2_light": 900.0, "co2_dark": 400.0, "rh_max": 85.0,
                     "lamp_below_w": 150.0, "day_start": 6.0, "day_end": 20.0, "lamp_start": 4.0, "lamp_end": 20.0}
GREENHOUSE_VARIANTS = {
    "recipe": {},
    "high-co2": {"co2_light": 1200.0},
    "warm": {"t_day": 23.0, "t_night": 20.0},
    "cool": {"t_day": 19.0, "t_night": 16.0},
}


def greenhouse_recipe(params: Any, obs: jax.Array, key: jax.Array) -> jax.Array:
    """The grower recipe as `act(params, obs, key)`: `params` a dict overriding `GREENHOUSE_RECIPE` (or None).

    Reads the hour of day and the global radiation from the (scaled) observation; returns the action
    [CO2 setpoint ppm, T setpoint degC, RH setpoint %, lamp 0/1]."""
    from jaxrl_ag.envs.greenhouse import scaled_obs_to_raw

    r = {**GREENHOUSE_RECIPE, **(params or {})}
    raw = scaled_obs_to_raw(obs)
    hour, rad = raw[10], raw[0]
    lamp = ((hour >= r["lamp_start"]) & (hour < r["lamp_end"]) & (rad < r["lamp_below_w"])).astype(jnp.float32)
    light = (rad > 50.0) | (lamp > 0)
    t_sp = jnp.where((hour >= r["day_start"]) & (hour < r["day_end"]), r["t_day"], r["t_night"])
    co2 = jnp.where(light, r["co2_light"], r["co2_dark"])
    return jnp.stack([co2, t_sp, jnp.asarray(r["rh_max"], jnp.float32), lamp]).astype(jnp.float32)


def _greenhouse_references(env: Any, params: Any) -> dict[str, Callable[[], Reference]]:
    from jaxrl_ag.algos.mpc import GradientMPC
    from jaxrl_ag.envs.greenhouse.env import greenhouse_terminal_value

    def recipe(name: str, over: dict) -> Callable[[], Reference]:
        desc = "grower recipe" + (f" with {over}" if over else f" {GREENHOUSE_RECIPE}")
        return lambda: Reference(name, greenhouse_recipe, dict(over), False, desc)

    table = {name: recipe(name, over) for name, over in GREENHOUSE_VARIANTS.items()}
    table["mpc"] = lambda: Reference(
        "mpc",
        GradientMPC(env, horizon=24, iterations=20, terminal_value=greenhouse_terminal_value(params)).policy(
            warm_start=greenhouse_recipe_plan(env, params)),
        params,
        True,
        "gradient-shooting MPC on the true model, 24-h horizon, weather known (the upper bound)",
    )
    return table


def greenhouse_recipe_plan(env: Any, params: Any) -> Callable[[Any, Any], jax.Array]:
    """Initial plan (horizon, 4) for the greenhouse MPC: the recipe's setpoints for the coming hours
    (evaluated on the true future weather in the state), so the planner starts from the grower's plan."""
    from jaxrl_ag.envs.greenhouse.env import recipe_plan

    return lambda state, horizon: recipe_plan(env, params, state, horizon, greenhouse_recipe)


_REFERENCES = {"cartpole": _cartpole_references, "greenhouse": _greenhouse_references}


def reference_names(env_name: str) -> list[str]:
    if env_name not in _REFERENCES:
        return []
    from jaxrl_ag.core.registry import make

    env, params = make(env_name)
    return sorted(_REFERENCES[env_name](env, params))


def make_reference(env_name: str, name: str, env: Any, params: Any) -> Reference:
    """The reference controller `name` for `env_name`; ValueError naming the valid ones otherwise."""
    table = _REFERENCES.get(env_name)
    if table is None:
        valid = ", ".join(sorted(_REFERENCES))
        raise ValueError(f"no reference controllers for {env_name!r}; envs that have them: {valid}")
    builders = table(env, params)
    if name not in builders:
        raise ValueError(f"unknown reference {name!r} for {env_name!r}; valid: {', '.join(sorted(builders))}")
    return builders[name]()
