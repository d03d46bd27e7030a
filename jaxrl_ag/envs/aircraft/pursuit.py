"""The lead-pursuit pilot: the aircraft's hand-written reference, and the base of the env's
`pursuit_assist` (a learned action added to it; residual policy learning, Silver et al. 2018)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxrl_ag.envs.aircraft import dynamics as dyn


def lead_displacement(target: Any, lead: jax.Array, turn_lead: Any = 0.0) -> jax.Array:
    """(3,) m: where a `TargetState` will be `lead` s from now relative to where it is, with its
    turn rate scaled by `turn_lead`: at 1 along its arc (the exact arc of `target.target_step`,
    ignoring the altitude limits), at 0 on the straight line of its current velocity (bit for bit
    `target.velocity * lead`, the reference pilot's)."""
    t = target
    half = 0.5 * turn_lead * t.turn_rate * dyn.DEG * lead
    chord = t.v * lead * jnp.sinc(half / jnp.pi)  # jnp.sinc(x) = sin(pi x)/(pi x)
    mid = t.heading * dyn.DEG + half
    arc = jnp.stack([chord * jnp.sin(mid), chord * jnp.cos(mid), t.climb_rate * lead])
    return jnp.where(turn_lead == 0, t.velocity * lead, arc)


def lead_pursuit(params: Any, state: Any, afterburner_distance: Any = 0.0,
                 afterburner_max_error: Any = 180.0, turn_lead: Any = 0.0) -> jax.Array:
    """A hand-written lead-pursuit pilot: the normalised action (4,) in [-1, 1] for the true env
    state (an `AircraftEnvState`) under the env params.

    Aims at where the target will be in min(d / 400 m/s, 15 s): banks toward that bearing (roll = 2
    x the heading error, at most 80 deg, plus rudder), pulls the load factor that holds the flight
    path in the banked turn plus a first-order correction toward the elevation of the aim point (at
    most +-30 deg), and sets the throttle to close at d / 10 s faster than the target (at least 30,
    at most 400 m/s). A ground guard never descends faster than reaches 300 m in 15 s, climbs below
    600 m and banks at most 60 deg below 1.5 km. It captures the target in all 80 episodes of
    benchmarks/aircraft/scenarios.py (8 scenarios x 10 parameter perturbations).

    `turn_lead` = 1 extrapolates the target along its arc (its turn rate held over the lead time,
    the target model's own motion, `target.target_step`) instead of the straight line of the
    reference pilot (0); in between, the turn rate is scaled by it.
    The afterburner (throttle above 1) is used only while the target is at least
    `afterburner_distance` m away and within `afterburner_max_error` deg of the aim heading; at the
    defaults (0 m, 180 deg) always, which is the reference pilot. Raising them gives a fuel-aware
    variant (afterburner thrust costs about four times military thrust's fuel per newton, Table 1's
    c_full T_full vs c_mil T_mil), the base of the env's `pursuit_assist` in PPO's `aircraft` preset.
    """
    p = params
    a, t = state.aircraft, state.target
    rel0 = t.position - a.position
    d = jnp.sqrt(jnp.sum(rel0 * rel0))
    lead = jnp.clip(d / 400.0, 0.0, 15.0)
    rel = rel0 + lead_displacement(t, lead, turn_lead)
    horiz = jnp.sqrt(rel[0] ** 2 + rel[1] ** 2)
    err = jnp.mod(jnp.degrees(jnp.arctan2(rel[0], rel[1])) - a.heading + 180.0, 360.0) - 180.0
    des_pitch = jnp.clip(jnp.degrees(jnp.arctan2(rel[2], horiz)), -30.0, 30.0)
    # Ground guard: descend no faster than reaches 300 m in 15 s, climb below 600 m, bank at most 60
    # deg below 1.5 km (so that the pull keeps a margin to hold the flight path).
    min_pitch = -jnp.degrees(jnp.arcsin(jnp.clip((a.z - 300.0) / (15.0 * a.v), 0.0, 0.5)))
    des_pitch = jnp.where(a.z < 600.0, jnp.maximum(des_pitch, 10.0),
                          jnp.maximum(des_pitch, min_pitch))
    max_roll = jnp.where(a.z < 1500.0, 60.0, 80.0)
    roll = jnp.clip(2.0 * err, -max_roll, max_roll)
    gamma, phi = jnp.radians(a.pitch), jnp.radians(roll)
    gamma_rate = jnp.radians(0.4 * (des_pitch - a.pitch))  # rad/s
    pull = (jnp.cos(gamma) + a.v / p.gravity * gamma_rate) / jnp.maximum(jnp.cos(phi), 0.15)
    v_des = jnp.sqrt(jnp.sum(t.velocity**2)) + jnp.clip(d / 10.0, 30.0, 400.0)
    afterburner = (d >= afterburner_distance) & (jnp.abs(err) <= afterburner_max_error)
    throttle = jnp.clip(1.0 + (v_des - a.v) / 30.0, 0.0, jnp.where(afterburner, 2.0, 1.0))
    rudder = jnp.clip(err / 5.0, -1.0, 1.0) * p.rudder_max
    c = dyn.Controls(pull, throttle, roll, rudder)
    return jnp.clip(dyn.action_from_controls(dyn.clip_controls(c, p), p), -1.0, 1.0)


