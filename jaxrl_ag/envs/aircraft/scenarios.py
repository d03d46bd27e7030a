"""Benchmark scenarios (thesis ch. 6.3.1, whose exact initial conditions are missing from our copy [design]):
fixed, named initial conditions of the four kinds the thesis names (fine-tuning with the target close, large
distance, altitude change, turning target), and a parameter-perturbation sweep (mass, equipment drag, thrust)
for generalisation tests (thesis ch. 6.1.6).

The aircraft starts at the origin in level flight (pitch 0, roll 0, trimmed throttle as the previous action);
positions are in m (x east, y north, z up), headings are compass degrees, speeds m/s.

    state = scenario_state("close_behind", params)          # an AircraftEnvState
    names, batch = scenario_batch(params)                     # all of them, stacked on a leading axis
    for label, overrides in PERTURBATIONS: params.replace(**perturbed(params, overrides))
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from jaxrl_ag.envs.aircraft.dynamics import AircraftState
from jaxrl_ag.envs.aircraft.env import AircraftEnvParams, AircraftEnvState, initial_state
from jaxrl_ag.envs.aircraft.target import TargetState


@dataclass(frozen=True)
class Scenario:
    name: str
    kind: str  # "close", "large_distance", "altitude_change", "turning"
    description: str
    aircraft: tuple[float, float, float]  # (z m, v m/s, heading deg); at x = y = 0, level
    target: tuple[float, float, float, float, float, float, float]  # (x, y, z, v, heading, turn deg/s, climb m/s)


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("close_behind", "close", "target 2 km dead ahead, same heading and altitude, 30 m/s slower",
             (6_000.0, 250.0, 0.0), (0.0, 2_000.0, 6_000.0, 220.0, 0.0, 0.0, 0.0)),
    Scenario("close_offset", "close", "target 4 km at 45 deg right and 500 m above, crossing left to right",
             (6_000.0, 250.0, 0.0), (2_828.0, 2_828.0, 6_500.0, 200.0, 90.0, 0.0, 0.0)),
    Scenario("large_distance_ahead", "large_distance", "target 40 km ahead, flying away at 200 m/s",
             (8_000.0, 280.0, 0.0), (0.0, 40_000.0, 8_000.0, 200.0, 0.0, 0.0, 0.0)),
    Scenario("large_distance_behind", "large_distance", "target 25 km behind and to the left, crossing",
             (8_000.0, 280.0, 0.0), (-15_000.0, -20_000.0, 7_000.0, 200.0, 60.0, 0.0, 0.0)),
    Scenario("altitude_climb", "altitude_change", "target 10 km ahead and 5 km above",
             (3_000.0, 250.0, 90.0), (10_000.0, 0.0, 8_000.0, 200.0, 90.0, 0.0, 0.0)),
    Scenario("altitude_dive", "altitude_change", "target 8 km ahead and 6 km below, head-on",
             (10_000.0, 250.0, 0.0), (0.0, 8_000.0, 4_000.0, 200.0, 180.0, 0.0, 0.0)),
    Scenario("turning_target", "turning", "target 6 km ahead turning right at 3 deg/s",
             (6_000.0, 250.0, 0.0), (1_000.0, 6_000.0, 6_000.0, 200.0, 90.0, 3.0, 0.0)),
    Scenario("turning_climbing_target", "turning", "target 10 km right, turning left 2 deg/s and climbing 20 m/s",
             (5_000.0, 250.0, 0.0), (10_000.0, 2_000.0, 5_000.0, 220.0, 0.0, -2.0, 20.0)),
)

SCENARIO_NAMES = tuple(s.name for s in SCENARIOS)

# (label, overrides): multiplicative factors for mass and the two thrusts, absolute % for equipment drag.
PERTURBATIONS: tuple[tuple[str, dict[str, float]], ...] = (
    ("nominal", {}),
    ("mass x0.8", {"mass": 0.8}),
    ("mass x1.3", {"mass": 1.3}),
    ("mass x1.6", {"mass": 1.6}),
    ("drag +25%", {"equipment_drag_pct": 25.0}),
    ("drag +50%", {"equipment_drag_pct": 50.0}),
    ("drag +100%", {"equipment_drag_pct": 100.0}),
    ("thrust x0.7", {"thrust": 0.7}),
    ("thrust x0.85", {"thrust": 0.85}),
    ("thrust x1.2", {"thrust": 1.2}),
)


def get(name: str) -> Scenario:
    for s in SCENARIOS:
        if s.name == name:
            return s
    raise ValueError(f"unknown aircraft scenario {name!r}; valid: {', '.join(SCENARIO_NAMES)}")


def perturbed(params: AircraftEnvParams, overrides: dict[str, float]) -> AircraftEnvParams:
    """`params` with a PERTURBATIONS entry applied (validated)."""
    kw = {}
    for key, value in overrides.items():
        if key == "mass":
            kw["mass"] = float(params.mass) * value
        elif key == "thrust":
            kw["thrust_mil"] = float(params.thrust_mil) * value
            kw["thrust_full"] = float(params.thrust_full) * value
        elif key == "equipment_drag_pct":
            kw["equipment_drag_pct"] = float(value)
        else:
            raise ValueError(f"unknown perturbation {key!r}; valid: mass, thrust, equipment_drag_pct")
    out = params.replace(**kw)
    out.validate()
    return out


def scenario_state(name: str, params: AircraftEnvParams) -> AircraftEnvState:
    """The named scenario's initial env state (float32 scalars)."""
    s = get(name)
    f = jnp.float32
    z, v, heading = s.aircraft
    aircraft = AircraftState(f(0), f(0), f(z), f(v), f(heading), f(0), f(0), f(0))
    target = TargetState(*(f(x) for x in s.target))
    return initial_state(aircraft, target, params)


def scenario_batch(params: AircraftEnvParams, names: tuple[str, ...] = SCENARIO_NAMES
                   ) -> tuple[tuple[str, ...], AircraftEnvState]:
    """All (or the named) scenarios stacked on a leading axis."""
    states = [scenario_state(n, params) for n in names]
    return tuple(names), jax.tree.map(lambda *xs: jnp.stack(xs), *states)
