"""What the Control Suite tasks share: the suite's MJCF on MJX, dm_control's stepping, action
repeat.

One agent step of a `DMCEnv` is what the official TD-MPC2 wrapper does (nicklashansen/tdmpc2
`tdmpc2/envs/dmcontrol.py`, `DMControlWrapper.step`): the same action for `action_repeat` (2)
control steps of the dm_control environment, their rewards summed. One control step is dm_control's
`control.Environment.step`: `ctrl = action`, `n_sub` physics steps of the model's timestep (`n_sub`
from the task's control timestep), then the position- and velocity-dependent quantities brought up
to date for the new state (dm_control's `Physics.step` ends with `mj_step1`; `sync` here) before the
task reads its observation and reward. An episode is the suite's time limit in control steps (1,000
for the three tasks), i.e. `1000 / action_repeat` agent steps (`params.max_steps`, 500), the TD-MPC2
`Timeout`; the tasks never terminate, so every episode ends by truncation with a return of at most
1,000.

State: `qpos`, `qvel` and `qacc_warmstart` (MuJoCo's full dynamic state for these models, which have
no actuator activations, plus the solver's warm start) in float32, and the observation they give (so
that `observe` reads it back, and a diverged step can return the last finite one); everything else
is recomputed. A control step that produced a non-finite state is undone and ends the episode
(`terminated`, with `info["physics_diverged"]`), as dm_control raises `PhysicsError`.

Solver settings: the suite's XML asks for MuJoCo's Newton solver with 100 iterations and 50
line-search steps. In MJX the line search is a fixed-length scan (under `vmap` all its steps run)
and the Newton loop runs until every env of the batch has converged, so each task caps both
(`SOLVER`), at the smallest caps measured to keep float32's agreement with MuJoCo C
(benchmarks/walker/dmc_solver.py, docs/envs/dmc.md).
"""

from __future__ import annotations

import functools
import os
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrl_ag.core.env import Env, Timestep
from jaxrl_ag.core.spaces import Box

XML_DIR = os.path.join(os.path.dirname(__file__), "xml")
# dm_control/suite/common/__init__.py: the assets every suite XML includes.
COMMON_ASSETS = ("./common/materials.xml", "./common/skybox.xml", "./common/visual.xml")
# TD-MPC2's DMControlWrapper repeats each action twice (tdmpc2/envs/dmcontrol.py,
# `for _ in range(2)`).
ACTION_REPEAT = 2


def read_xml(name: str) -> tuple[str, dict[str, bytes]]:
    """The suite's XML `name` (e.g. "walker.xml") and its include assets, as dm_control loads
    them."""
    with open(os.path.join(XML_DIR, name)) as f:
        xml = f.read()
    assets = {}
    for a in COMMON_ASSETS:
        with open(os.path.join(XML_DIR, a), "rb") as f:
            assets[a] = f.read()
    return xml, assets


@functools.lru_cache(maxsize=32)
def mj_models(name: str, iterations: int, ls_iterations: int):
    """`(mujoco.MjModel, mjx.Model)` of the suite's XML `name` with the solver capped at
    `iterations` Newton iterations of at most `ls_iterations` line-search steps. Imports MuJoCo
    lazily."""
    import mujoco
    from mujoco import mjx

    m = mujoco.MjModel.from_xml_string(*read_xml(name))
    m.opt.iterations = int(iterations)
    m.opt.ls_iterations = int(ls_iterations)
    # pendulum.xml and cartpole.xml enable energy: MuJoCo then only reports potential and kinetic
    # energy (d.energy, read by nothing here); MJX refuses the flag, so it is cleared. The dynamics
    # are unchanged.
    m.opt.enableflags &= ~int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    with jax.ensure_compile_time_eval():  # concrete arrays even when first called under a trace
        return m, mjx.put_model(m)


@struct.dataclass
class DMCParams:
    """Episode settings. `max_steps`: agent steps an episode (the suite's 1,000 control steps /
    action repeat; `make(name, max_steps=N)` shortens it)."""

    max_steps: int = 500

    def validate(self) -> None:
        if int(self.max_steps) < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")


@struct.dataclass
class DMCState:
    qpos: jax.Array  # (nq,) float32, generalised positions (m, rad)
    qvel: jax.Array  # (nv,) float32, generalised velocities (m/s, rad/s)
    qacc_warmstart: jax.Array  # (nv,) float32, the constraint solver's warm start (last qacc)
    obs: jax.Array  # (obs_size,) float32, the observation of (qpos, qvel)


class DMCEnv(Env[DMCState, DMCParams]):
    """Base of the Control Suite tasks. Subclasses set the class constants and implement
    `reset_qpos`, `observation` and `reward` (on an up-to-date `mjx.Data`).

    Static settings: `action_repeat` (control steps per agent step, TD-MPC2's 2),
    `solver_iterations` and `ls_iterations` (MJX's Newton-iteration and line-search caps; None: the
    task's measured default).
    """

    xml: ClassVar[str]  # file in xml/, verbatim from dm_control/suite/
    control_timestep: ClassVar[float]  # s, dm_control's control timestep of the task
    time_limit: ClassVar[float]  # s, the suite's _DEFAULT_TIME_LIMIT
    obs_size: ClassVar[int]
    task_name: ClassVar[str]
    SOLVER: ClassVar[tuple[int, int]]  # (iterations, ls_iterations), see the module docstring
    deterministic_step = True  # the dynamics use no randomness

    def __init__(self, action_repeat: int = ACTION_REPEAT, solver_iterations: int | None = None,
                 ls_iterations: int | None = None):
        for name, v in (("action_repeat", action_repeat), ("solver_iterations", solver_iterations),
                        ("ls_iterations", ls_iterations)):
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | np.integer)
                                  or v < 1):
                raise ValueError(f"{self.task_name}: {name} must be an int >= 1, got {v!r}")
        self.action_repeat = int(action_repeat)
        it, ls = self.SOLVER
        self.solver_iterations = int(it if solver_iterations is None else solver_iterations)
        self.ls_iterations = int(ls if ls_iterations is None else ls_iterations)
        m, _ = self.models
        self.physics_timestep = float(m.opt.timestep)
        # dm_control.rl.control.compute_n_steps: the control timestep in whole physics steps
        self.n_sub = int(round(self.control_timestep / self.physics_timestep))
        # 1,000 for all three tasks
        self.control_steps = int(round(self.time_limit / self.control_timestep))
        self.setup(m)

    def setup(self, m) -> None:
        """Read indices the task needs from the compiled `mujoco.MjModel` (body ids, sensor
        addresses)."""

    @property
    def models(self):
        return mj_models(self.xml, self.solver_iterations, self.ls_iterations)

    @property
    def name(self) -> str:
        return self.task_name

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(action_repeat={self.action_repeat}, "
                f"solver_iterations={self.solver_iterations}, ls_iterations={self.ls_iterations})")

    @property
    def default_params(self) -> DMCParams:
        # the suite's episode in agent steps (rounded up: a last partial repeat still counts)
        return DMCParams(max_steps=-(-self.control_steps // self.action_repeat))

    # -- the task ----------------------------------------------------------------------------------
    def reset_qpos_qvel(self, key: jax.Array, qpos0: jax.Array,
                        nv: int) -> tuple[jax.Array, jax.Array]:
        """The task's `initialize_episode`: initial (qpos, qvel) drawn with `key`."""
        raise NotImplementedError

    def observation(self, d) -> jax.Array:
        """The task's `get_observation`, flattened in the suite's key order (float32,
        (obs_size,))."""
        raise NotImplementedError

    def reward(self, d, action: jax.Array) -> jax.Array:
        """The task's `get_reward` after one control step (float32 scalar in [0, 1])."""
        raise NotImplementedError

    def sync(self, mx, d):
        """Bring the quantities `observation` and `reward` read up to date with `d.qpos`, `d.qvel`
        (what dm_control's closing `mj_step1` does for them): here the body poses; tasks add what
        they read."""
        from mujoco import mjx

        return mjx.kinematics(mx, d)

    # -- physics -----------------------------------------------------------------------------------
    def data(self, state: DMCState):
        """An `mjx.Data` holding `state`'s physics, not yet synced."""
        from mujoco import mjx

        _, mx = self.models
        return mjx.make_data(mx).replace(qpos=state.qpos, qvel=state.qvel,
                                         qacc_warmstart=state.qacc_warmstart)

    def control_step(self, d, action: jax.Array):
        """One dm_control control step from a synced `d` under `action` (nu,): `(d', reward)`."""
        from mujoco import mjx

        _, mx = self.models
        d = d.replace(ctrl=action)
        d = (jax.lax.fori_loop(0, self.n_sub, lambda _, x: mjx.step(mx, x), d) if self.n_sub > 1
             else mjx.step(mx, d))
        d = self.sync(mx, d)
        return d, self.reward(d, action)

    # -- contract ----------------------------------------------------------------------------------
    def state_of(self, qpos: jax.Array, qvel: jax.Array,
                 qacc_warmstart: jax.Array | None = None) -> DMCState:
        """The state at (qpos, qvel), its observation computed (warm start: zeros unless given)."""
        m, mx = self.models
        qpos, qvel = jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)
        warm = (jnp.zeros_like(qvel) if qacc_warmstart is None
                else jnp.asarray(qacc_warmstart, jnp.float32))
        state = DMCState(qpos, qvel, warm, jnp.zeros((self.obs_size,), jnp.float32))
        return state.replace(obs=self.observation(self.sync(mx, self.data(state))))

    def reset_env(self, key: jax.Array, params: DMCParams) -> tuple[jax.Array, DMCState]:
        m, _ = self.models
        qpos, qvel = self.reset_qpos_qvel(key, jnp.asarray(m.qpos0, jnp.float32), m.nv)
        state = self.state_of(qpos, qvel)  # mj_resetData zeroes the warm start
        return state.obs, state

    def observe(self, state: DMCState, params: DMCParams) -> jax.Array:
        return state.obs

    def step_env(self, key: jax.Array, state: DMCState, action: jax.Array,
                 params: DMCParams) -> Timestep:
        def repeat(carry, _):
            d, obs, ok, total = carry
            d1, r = self.control_step(d, action)
            ok1 = (ok & jnp.isfinite(d1.qpos).all() & jnp.isfinite(d1.qvel).all()
                   & jnp.isfinite(d1.qacc_warmstart).all())
            # never carry a non-finite state
            d = jax.tree.map(lambda a, b: jnp.where(ok1, a, b), d1, d)
            obs = jnp.where(ok1, self.observation(d1), obs)
            return (d, obs, ok1, total + jnp.where(ok1, r, 0.0)), None

        init = (self.data(state), state.obs, jnp.ones((), bool), jnp.zeros((), jnp.float32))
        (d, obs, ok, reward), _ = jax.lax.scan(repeat, init, None, length=self.action_repeat)
        obs = jnp.nan_to_num(obs).astype(jnp.float32)
        nxt = DMCState(d.qpos, d.qvel, d.qacc_warmstart, obs)
        info = {"physics_diverged": ~ok}
        return Timestep(obs, nxt, reward.astype(jnp.float32), ~ok, jnp.zeros((), bool), info)

    def observation_space(self, params: DMCParams | None = None) -> Box:
        # TD-MPC2's DMControlWrapper: Box(-inf, inf) of the flattened observation
        return Box(-np.inf, np.inf, (self.obs_size,))

    def action_space(self, params: DMCParams | None = None) -> Box:
        m, _ = self.models
        # the suite's actuators are all ctrlrange [-1, 1] (TD-MPC2 also rescales to [-1, 1])
        return Box(m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
