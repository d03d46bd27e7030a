"""dm_control itself, as the reference the MJX ports are checked against (needs `dm-control`, a dev
extra).

`suite_rollout` steps the real suite task (MuJoCo C, float64, the XML's own solver settings) the way
TD-MPC2's wrapper does (each action `action_repeat` times, rewards summed) and records, before every
agent step, the state our `DMCState` holds (`qpos`, `qvel`, `qacc_warmstart`, its observation), then
the action and what followed: the flattened observation and the summed reward. Feeding the recorded
state and action to our `step` must give the recorded observation and reward (tests/test_dmc.py,
benchmarks/walker/dmc_solver.py). `suite_resets` samples the suite's reset distribution.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np

# registered name -> (dm_control domain, task)
SUITE_TASKS = {
    "pendulum-swingup": ("pendulum", "swingup"),
    "cartpole-swingup": ("cartpole", "swingup"),
    "walker-walk": ("walker", "walk"),
}


class SuiteRollout(NamedTuple):
    """One dm_control trajectory of `T` agent steps (float64 NumPy arrays)."""

    qpos: np.ndarray  # (T, nq), before each agent step
    qvel: np.ndarray  # (T, nv)
    qacc_warmstart: np.ndarray  # (T, nv)
    state_obs: np.ndarray  # (T, obs_size), the observation of that state
    action: np.ndarray  # (T, nu), in [-1, 1]
    obs: np.ndarray  # (T, obs_size), after each agent step, flattened in the suite's key order
    reward: np.ndarray  # (T,), summed over the action repeat
    reset_obs: np.ndarray  # (obs_size,), the observation `reset` returned


def load(name: str, seed: int):
    """The dm_control environment of registered task `name` (`suite.load`, `random=seed`), as
    TD-MPC2 makes it (`tdmpc2/envs/dmcontrol.py`: `task_kwargs={'random': seed}`)."""
    if name not in SUITE_TASKS:
        raise ValueError(f"unknown Control Suite task {name!r}; valid: {', '.join(SUITE_TASKS)}")
    os.environ.setdefault("MUJOCO_GL", "disable")  # no rendering: do not look for an OpenGL context
    from dm_control import suite

    domain, task = SUITE_TASKS[name]
    return suite.load(domain, task, task_kwargs={"random": seed})


def flatten(observation: dict) -> np.ndarray:
    """TD-MPC2's `_obs_to_array`: the observation dict's values, flattened, in key order."""
    return np.concatenate([np.asarray(v, np.float64).ravel() for v in observation.values()])


def suite_rollout(name: str, steps: int, seed: int = 0, action_repeat: int = 2,
                  hold: int = 1) -> SuiteRollout:
    """`steps` agent steps of dm_control's task `name` from its reset, under uniform random actions
    in [-1, 1] (each held for `hold` agent steps: longer holds reach the cart's rail ends and faster
    motions), drawn from `numpy.random.default_rng(seed)`. Episodes longer than the suite's limit
    are not followed: `steps * action_repeat` must stay within it."""
    env = load(name, seed)
    limit = env._step_limit  # control steps an episode (1,000 for the three tasks)
    if steps * action_repeat > limit:
        raise ValueError(f"{steps} agent steps x {action_repeat} exceed the suite's "
                         f"{limit:g} control steps")
    rng = np.random.default_rng(seed)
    ts = env.reset()
    reset_obs = flatten(ts.observation)
    nu = env.action_spec().shape[0]
    rec = {k: [] for k in ("qpos", "qvel", "qacc_warmstart", "state_obs", "action", "obs",
                           "reward")}
    action = np.zeros(nu)
    for t in range(steps):
        d = env.physics.data
        rec["qpos"].append(d.qpos.copy())
        rec["qvel"].append(d.qvel.copy())
        rec["qacc_warmstart"].append(d.qacc_warmstart.copy())
        rec["state_obs"].append(flatten(ts.observation))
        if t % hold == 0:
            action = rng.uniform(-1.0, 1.0, nu)
        reward = 0.0
        for _ in range(action_repeat):
            ts = env.step(action)
            reward += ts.reward
        rec["action"].append(action.copy())
        rec["obs"].append(flatten(ts.observation))
        rec["reward"].append(reward)
    return SuiteRollout(**{k: np.asarray(v, np.float64) for k, v in rec.items()},
                        reset_obs=reset_obs)


def suite_resets(name: str, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """`(qpos, qvel)`, shapes (n, nq) and (n, nv): `n` draws of the task's reset distribution."""
    env = load(name, seed)
    qpos, qvel = [], []
    for _ in range(n):
        env.reset()
        qpos.append(env.physics.data.qpos.copy())
        qvel.append(env.physics.data.qvel.copy())
    return np.asarray(qpos), np.asarray(qvel)
