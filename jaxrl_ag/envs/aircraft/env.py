"""`"aircraft"`: fly a fighter (point-mass model, `dynamics.py`) to a moving target (`target.py`)
under the thesis's pilot model (Seppälä 2021, ch. 5.4: reach the target while penalising input
changes, fuel use and non-level flight).

Action: a in [-1, 1]^4 -> Table 3 (pull g, throttle 0..2, roll deg, rudder deg/s), see
`dynamics.controls_from_action`. One step = one tick of `dt` (1 s).

Reward = -cost, with per-step cost (weights in `AircraftEnvParams`, ch. 5.4.1's terms; its exact
formula is missing from our copy, so the scales are our design):

    w_distance * d / distance_scale                       distance to target (d in m, 3-D)
  + w_input * mean_i (a_i - a_prev_i)^2                   input changes, in normalised action units
  + w_fuel * fuel burned this tick (kg)                   fuel consumption
  + w_level * (|pitch| + |roll|) / 90 deg                 non-level flight
  + crash_penalty on the tick that leaves the envelope    (below z_floor, or farther than
                                                          max_distance)

Termination: captured (the closest approach during the tick, on the straight segment between the
tick's end points of the relative position, is within `capture_radius`), or out of the envelope as
above. Truncation: `max_steps` ticks (the `TimeLimit` of `jaxrl_ag.make`). The speed envelope,
altitude ceiling, pitch and roll limits are hard clamps of the dynamics, not terminations.
`crash_penalty` exceeds the largest distance cost left in an episode
(max_steps * w_distance * max_distance / distance_scale = 3600 at the defaults), so crashing never
pays.

Observation (22 float32, all O(1)): the target relative to the aircraft, in the aircraft's heading
frame (forward, right, up), so the policy sees the same problem wherever and whichever way it flies
(translation and yaw invariance of the task):
   0-2  relative position / distance_scale (10 km), clipped to +-10
   3    distance / distance_scale, clipped to 10
   4-6  unit vector to the target (bearing and elevation at any range)
   7-9  target velocity minus aircraft velocity / v_mach
  10    altitude / z_max (ground and ceiling proximity)
  11    (v - v_min(z)) / (v_max(z) - v_min(z)): where the speed sits in the envelope
  12    v / v_mach (Mach)
  13-14 pitch / 90, roll / 90
  15-16 sin and cos of (target heading - aircraft heading)
  17-20 the previous action (the input-change cost depends on it: without it the reward is not
        Markov)
  21    target turn rate / 3 deg/s
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrl_ag.core import rng
from jaxrl_ag.core.env import Env, Timestep
from jaxrl_ag.core.spaces import Box
from jaxrl_ag.envs.aircraft import dynamics as dyn
from jaxrl_ag.envs.aircraft.dynamics import DEG, AircraftParams, AircraftState, Controls
from jaxrl_ag.envs.aircraft.pursuit import lead_pursuit
from jaxrl_ag.envs.aircraft.target import TargetState, target_step

OBS_DIM = 22


@struct.dataclass
class AircraftEnvParams(AircraftParams):
    """The physics of `AircraftParams` (Table 1) plus the pilot model, capture and reset settings
    [design]."""

    # Pilot model weights (ch. 5.4.1 terms; scales ours).
    w_distance: float = 1.0  # per distance_scale of distance, per tick
    w_input: float = 1.0  # per unit mean squared change of the normalised action
    w_fuel: float = 0.1  # per kg burned
    w_level: float = 0.1  # per 90 deg of |pitch| + |roll|
    distance_scale: float = 10_000.0  # m
    crash_penalty: float = 5_000.0  # cost on leaving the envelope
    capture_radius: float = 300.0  # m
    z_floor: float = 50.0  # m, below it the aircraft has hit the ground
    max_distance: float = 60_000.0  # m, farther than this the target is lost
    max_steps: int = 600  # ticks (10 min at dt = 1 s)
    # Multiplies the reward, not the cost terms in info (a learner's value scale: the crash
    # penalty would otherwise dominate its critic) [design]; 1 is the pilot-model cost itself.
    reward_scale: float = 1.0
    # The applied action is clip(action + pursuit_assist * lead_pursuit(state), -1, 1): at 1 a
    # policy learns a correction to the hand-written pilot (residual policy learning, Silver et al.
    # 2018, "Residual Policy Learning"; Johannink et al. 2019), at 0 (default) it flies alone.
    pursuit_assist: float = 0.0
    # The assisting pilot's options (`lead_pursuit`'s afterburner_distance, m, afterburner_max_error,
    # deg, and turn_lead): at these defaults it is the reference pursuit pilot [design].
    assist_afterburner_distance: float = 0.0
    assist_afterburner_max_error: float = 180.0
    assist_turn_lead: float = 0.0
    # Reset distribution (uniform ranges): the training scenarios. Its ranges contain the conditions
    # of every named benchmark scenario (scenarios.py), which are for evaluation only [design].
    reset_z: tuple = (2_000.0, 12_000.0)  # m, aircraft altitude
    reset_v: tuple = (200.0, 350.0)  # m/s, aircraft speed
    reset_distance: tuple = (2_000.0, 45_000.0)  # m, horizontal distance to the target
    reset_dz: tuple = (-7_000.0, 7_000.0)  # m, target altitude minus aircraft altitude
    # A fraction of the episodes draws the horizontal distance from reset_close_distance instead:
    # the thesis's "fine-tuning" scenario family (abstract) beside the "larger distance" one, so
    # that close engagements, whose costs are small, are not a rare corner of training [design].
    reset_close_fraction: float = 0.0
    reset_close_distance: tuple = (2_000.0, 12_000.0)  # m
    target_z: tuple = (500.0, 14_000.0)  # m, the target's altitude is clipped to this range
    target_v: tuple = (150.0, 250.0)  # m/s
    target_turn_max: float = 3.0  # deg/s; half the episodes turn at U(-max, max), half fly straight
    # m/s; independently, half the episodes climb at U(-max, max), half level
    target_climb_max: float = 25.0

    def validate(self) -> None:
        super().validate()
        for name in ("distance_scale", "capture_radius", "max_distance", "crash_penalty",
                     "reward_scale"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"aircraft parameter {name} must be > 0, got "
                                 f"{getattr(self, name)}")
        for name in ("w_distance", "w_input", "w_fuel", "w_level", "z_floor", "target_turn_max",
                     "target_climb_max", "pursuit_assist", "assist_afterburner_distance",
                     "assist_afterburner_max_error", "assist_turn_lead"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"aircraft parameter {name} must be >= 0, got "
                                 f"{getattr(self, name)}")
        if int(self.max_steps) < 1:
            raise ValueError(f"aircraft parameter max_steps must be >= 1, got {self.max_steps}")
        if not 0.0 <= float(self.reset_close_fraction) <= 1.0:
            raise ValueError("aircraft parameter reset_close_fraction must be in [0, 1], got "
                             f"{self.reset_close_fraction}")
        for name in ("reset_z", "reset_v", "reset_distance", "reset_close_distance", "reset_dz",
                     "target_z", "target_v"):
            lo, hi = (float(x) for x in getattr(self, name))
            if not lo <= hi:
                raise ValueError(f"aircraft parameter {name} must be (low, high) with low <= high, "
                                 f"got {(lo, hi)}")
        if not (float(self.z_floor) < float(self.reset_z[0])
                and float(self.reset_z[1]) <= float(self.z_max)):
            raise ValueError("reset_z must lie above z_floor and below z_max")
        if not min(float(self.reset_distance[0]),
                   float(self.reset_close_distance[0])) > float(self.capture_radius):
            raise ValueError("reset_distance and reset_close_distance must start beyond "
                             "capture_radius")


@struct.dataclass
class AircraftEnvState:
    aircraft: AircraftState
    target: TargetState
    prev_action: jax.Array  # (4,) the last applied normalised action
    captured: jax.Array  # bool: captured in an earlier tick


def level_throttle(v: jax.Array, z: jax.Array, p: AircraftParams) -> jax.Array:
    """Throttle in [0, 2] for level unaccelerated flight (n = 1, pitch 0) at speed v and altitude
    z."""
    d = dyn.drag(v, z, jnp.ones_like(v), p)
    t0 = d / (dyn.air_density(z, p) / dyn.DENSITY_KG_M3[0]) ** p.thrust_lapse
    tau = jnp.where(t0 <= p.thrust_mil, t0 / p.thrust_mil,
                    1.0 + (t0 - p.thrust_mil) / (p.thrust_full - p.thrust_mil))
    return jnp.clip(tau, 0.0, 2.0)


def trim_action(aircraft: AircraftState, p: AircraftParams) -> jax.Array:
    """The normalised action of level flight at the aircraft's speed and altitude (the initial
    prev_action)."""
    c = Controls(jnp.ones_like(aircraft.v), level_throttle(aircraft.v, aircraft.z, p),
                 jnp.zeros_like(aircraft.v), jnp.zeros_like(aircraft.v))
    return dyn.action_from_controls(c, p)


def initial_state(aircraft: AircraftState, target: TargetState,
                  p: AircraftParams) -> AircraftEnvState:
    """An env state from given aircraft and target states (scenarios use it); prev_action = level
    trim."""
    aircraft = dyn.clamp_state(aircraft, p)
    return AircraftEnvState(aircraft, target, trim_action(aircraft, p),
                            jnp.zeros(jnp.shape(aircraft.x), bool))


def heading_frame(vec: jax.Array, heading_deg: jax.Array) -> jax.Array:
    """World (east, north, up) vector -> (forward, right, up) of a compass heading."""
    h = heading_deg * DEG
    s, c = jnp.sin(h), jnp.cos(h)
    return jnp.stack([vec[..., 0] * s + vec[..., 1] * c, vec[..., 0] * c - vec[..., 1] * s,
                      vec[..., 2]], axis=-1)


def observation(state: AircraftEnvState, p: AircraftEnvParams) -> jax.Array:
    """The 22-vector documented in the module docstring."""
    a, t = state.aircraft, state.target
    rel = t.position - a.position
    dist = jnp.sqrt(jnp.sum(rel * rel, axis=-1))
    rel_h = heading_frame(rel, a.heading)
    vel_h = heading_frame(t.velocity - a.velocity, a.heading)
    vmin, vmax = dyn.speed_limits(a.z, p)
    dh = (t.heading - a.heading) * DEG
    parts = [
        jnp.clip(rel_h / p.distance_scale, -10.0, 10.0),
        jnp.clip(dist / p.distance_scale, 0.0, 10.0)[..., None],
        rel_h / jnp.maximum(dist, 1.0)[..., None],
        jnp.clip(vel_h / p.v_mach, -10.0, 10.0),
        jnp.stack([a.z / p.z_max, (a.v - vmin) / jnp.maximum(vmax - vmin, 1.0), a.v / p.v_mach,
                   a.pitch / 90.0, a.roll / 90.0, jnp.sin(dh), jnp.cos(dh)], axis=-1),
        state.prev_action,
        jnp.clip(t.turn_rate / 3.0, -10.0, 10.0)[..., None],
    ]
    return jnp.concatenate(parts, axis=-1).astype(jnp.float32)


def closest_approach(rel0: jax.Array, rel1: jax.Array) -> jax.Array:
    """min over s in [0, 1] of |rel0 + s (rel1 - rel0)|: the closest approach during a tick, taking
    the relative motion as straight (the aircraft moves up to 532 m per tick, more than the capture
    radius)."""
    d = rel1 - rel0
    s = jnp.clip(-jnp.sum(rel0 * d, -1) / jnp.maximum(jnp.sum(d * d, -1), 1e-6), 0.0, 1.0)
    c = rel0 + s[..., None] * d
    return jnp.sqrt(jnp.sum(c * c, -1))


def _no_fold(params: AircraftEnvParams) -> AircraftEnvParams:
    """`params` behind an optimisation barrier, so that XLA never constant-folds them.

    When a caller closes over concrete params inside `jit`, XLA's algebraic simplifier reassociates
    products of constants (m * g * n, x / DEG, ...) and the result differs in the last bit from the
    same program with params as arguments (or run op by op). The barrier makes both compile to the
    same arithmetic, so results are bit-identical however the env is called
    (tests/test_env_contract.py).
    """
    return jax.lax.optimization_barrier(params)


class AircraftEnv(Env[AircraftEnvState, AircraftEnvParams]):
    """The aircraft pursuit task. `substeps` (static) is the number of Euler sub-steps per tick."""

    deterministic_step = True  # the dynamics and the target use no randomness

    def __init__(self, substeps: int = 4):
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.substeps = int(substeps)

    @property
    def name(self) -> str:
        return "aircraft"

    @property
    def default_params(self) -> AircraftEnvParams:
        return AircraftEnvParams()

    def __repr__(self) -> str:
        return f"AircraftEnv(substeps={self.substeps})"

    def __hash__(self) -> int:
        return hash((type(self), self.substeps))

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and other.substeps == self.substeps

    def reset_env(self, key: jax.Array,
                  params: AircraftEnvParams) -> tuple[jax.Array, AircraftEnvState]:
        p = _no_fold(params)
        # the library's cheaper draws (jaxrl_ag.core.rng); word i depends on i only
        u = rng.uniform(key, 14)

        def lerp(i, bounds):
            return bounds[0] + (bounds[1] - bounds[0]) * u[i]

        z = lerp(0, p.reset_z)
        aircraft = AircraftState(jnp.zeros(()), jnp.zeros(()), z, lerp(1, p.reset_v), 360.0 * u[2],
                                 jnp.zeros(()), jnp.zeros(()), jnp.zeros(()))
        close = u[12] < p.reset_close_fraction
        dist = jnp.where(close, lerp(13, p.reset_close_distance), lerp(3, p.reset_distance))
        bearing = 2 * jnp.pi * u[4]
        tz = jnp.clip(z + lerp(5, p.reset_dz), p.target_z[0], p.target_z[1])
        turning = u[9] < 0.5
        turn = jnp.where(turning, p.target_turn_max * (2 * u[8] - 1), 0.0)
        climb = jnp.where(u[10] < 0.5, p.target_climb_max * (2 * u[11] - 1), 0.0)
        target = TargetState(dist * jnp.sin(bearing), dist * jnp.cos(bearing), tz,
                             lerp(6, p.target_v), 360.0 * u[7], turn, climb)
        state = initial_state(aircraft, target, p)
        return observation(state, p), state

    def step_env(self, key: jax.Array, state: AircraftEnvState, action: jax.Array,
                 params: AircraftEnvParams) -> Timestep:
        p = _no_fold(params)
        action = jnp.where(p.pursuit_assist > 0,  # at 0, the action as given (not clipped)
                           jnp.clip(action + p.pursuit_assist * lead_pursuit(
                               p, state, p.assist_afterburner_distance,
                               p.assist_afterburner_max_error, p.assist_turn_lead), -1.0, 1.0),
                           action)
        a0, t0 = state.aircraft, state.target
        a1, fuel_step = dyn.step_with_burn(a0, dyn.controls_from_action(action, p), p,
                                           self.substeps)
        t1 = target_step(t0, p.dt, p.target_z[0], p.target_z[1])
        rel1 = t1.position - a1.position
        dist = jnp.sqrt(jnp.sum(rel1 * rel1))
        captured = closest_approach(t0.position - a0.position, rel1) <= p.capture_radius
        crashed = a1.z < p.z_floor
        lost = dist > p.max_distance
        out = (crashed | lost) & ~captured
        du = action - state.prev_action
        costs = {
            "cost_distance": p.w_distance * dist / p.distance_scale,
            "cost_input": p.w_input * jnp.mean(du * du),
            "cost_fuel": p.w_fuel * fuel_step,
            "cost_level": p.w_level * (jnp.abs(a1.pitch) + jnp.abs(a1.roll)) / 90.0,
            "cost_terminal": jnp.where(out, p.crash_penalty, 0.0),
        }
        costs = {k: v.astype(jnp.float32) for k, v in costs.items()}
        reward = -p.reward_scale * (costs["cost_distance"] + costs["cost_input"]
                                    + costs["cost_fuel"] + costs["cost_level"]
                                    + costs["cost_terminal"])
        nxt = AircraftEnvState(a1, t1, action.astype(jnp.float32), state.captured | captured)
        info = {"distance": dist, "fuel_burned": a1.fuel, "fuel_step": fuel_step,
                "captured": captured, "crashed": crashed, "lost": lost, **costs}
        terminated = captured | out
        return Timestep(observation(nxt, p), nxt, reward.astype(jnp.float32), terminated,
                        jnp.zeros((), bool), info)

    def observation_space(self, params: AircraftEnvParams | None = None) -> Box:
        return Box(-np.inf, np.inf, (OBS_DIM,))

    def action_space(self, params: AircraftEnvParams | None = None) -> Box:
        # Neutral action (replaces NaN/inf): level pull (n = 1 at the default load limits), military
        # throttle, wings level, no rudder. From the defaults, not `params`, so that vmapped
        # (traced) params work.
        d = AircraftParams()
        neutral_pull = 2.0 * (1.0 - d.n_min) / (d.n_max - d.n_min) - 1.0
        return Box(-1.0, 1.0, (4,), neutral=np.array([neutral_pull, 0.0, 0.0, 0.0], np.float32))
