"""The environment contract: `Env` and `Timestep`.

Environments are functional and stateless, in the style of gymnax: an `Env` object holds only static
configuration (sizes that fix array shapes), every dynamic quantity lives in `state` or `params`, and both
are pytrees, so `reset` and `step` compose with `jit`, `vmap`, `lax.scan` and `grad`.

    env, params = jaxrl_ag.make("cartpole")
    obs, state = env.reset(key, params)
    ts = env.step(key, state, action, params)   # Timestep(obs, state, reward, terminated, truncated, info)
"""

from __future__ import annotations

import functools
from typing import Any, Generic, TypeVar

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_ag.core.spaces import Space

TState = TypeVar("TState")
TParams = TypeVar("TParams")


@struct.dataclass
class Timestep:
    """What one `step` returns (one environment; leading batch axes under `vmap`).

    obs: the observation after the step (after an automatic reset, the first observation of the next
        episode; the last real one is then in `info["final_obs"]`).
    state: the environment state after the step.
    reward: float32 scalar.
    terminated: bool scalar, the task ended (do not bootstrap).
    truncated: bool scalar, the episode was cut by a time limit (bootstrap from the final observation).
    info: dict of arrays with a fixed set of keys; always holds `invalid_action` (int32, the number of
        action components that were NaN/inf or out of a discrete range and were replaced).
    """

    obs: Any
    state: Any
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    info: dict[str, Any]

    @property
    def done(self) -> jax.Array:
        """`terminated | truncated`: the episode is over either way."""
        return jnp.logical_or(self.terminated, self.truncated)


def _jit_method(fn):
    """`jax.jit` a method with `self` static, as gymnax does for `reset` and `step`.

    Calls outside any `jit` then run one compiled XLA computation instead of op by op. That is faster, and
    it makes results bit-identical whether or not the caller jits: XLA contracts a*b+c into one fused
    multiply-add inside a compiled computation but not across separately dispatched ops, so op-by-op and
    compiled float results would otherwise differ in the last bit.
    """
    jitted = jax.jit(fn, static_argnums=0)

    @functools.wraps(fn)
    def method(self, *args, **kwargs):
        return jitted(self, *args, **kwargs)

    method.__wrapped_jit__ = True
    return method


class Env(Generic[TState, TParams]):
    """Base class of all simulators.

    Subclasses implement `default_params`, `reset_env`, `step_env`, `observation_space` and `action_space`.
    `step` sanitises the action first (clips out-of-range values, replaces NaN/inf by the neutral action and
    counts them in `info["invalid_action"]`), so `step_env` always sees a valid action of the space's
    dtype. Public `reset` and `step` of every subclass are jitted (static `self`): an `Env` object must
    therefore stay immutable after construction.
    """

    # True where `step_env` ignores its key (deterministic dynamics): `AutoReset` then hands the step key to
    # the reset directly instead of deriving a fresh one (each env-step already has its own key).
    deterministic_step: bool = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for name in ("reset", "step"):
            fn = cls.__dict__.get(name)
            if fn is not None and not getattr(fn, "__wrapped_jit__", False):
                setattr(cls, name, _jit_method(fn))

    @property
    def name(self) -> str:
        return type(self).__name__

    @property
    def default_params(self) -> TParams:
        raise NotImplementedError

    @property
    def unwrapped(self) -> Env:
        return self

    def check_params(self, params: TParams) -> None:
        """Raise `ValueError` unless `params` suit this env (Python side, concrete params; `make` calls it).
        The default runs `params.validate()`; envs with static settings that params must agree with (a row
        length, a grid) extend it."""
        if hasattr(params, "validate"):
            params.validate()

    @_jit_method
    def reset(self, key: jax.Array, params: TParams | None = None) -> tuple[jax.Array, TState]:
        """Start an episode. Returns `(obs, state)`."""
        params = self.default_params if params is None else params
        return self.reset_env(key, params)

    @_jit_method
    def step(self, key: jax.Array, state: TState, action: Any, params: TParams | None = None) -> Timestep:
        """Advance one control step. `key` drives any randomness of the transition."""
        params = self.default_params if params is None else params
        action, n_invalid = self.action_space(params).sanitize(action)
        ts = self.step_env(key, state, action, params)
        return ts.replace(info={**ts.info, "invalid_action": n_invalid})

    def observe(self, state: TState, params: TParams) -> Any | None:
        """The observation that `reset` and `step` return with `state`, where it is a pure function of the
        state (cartpole: the state variables); `None` (the default) where it is not (a noisy LiDAR scan).
        `AutoReset` uses it to read the obs back from the state it keeps."""
        return None

    def reset_env(self, key: jax.Array, params: TParams) -> tuple[jax.Array, TState]:
        raise NotImplementedError

    def step_env(self, key: jax.Array, state: TState, action: jax.Array, params: TParams) -> Timestep:
        raise NotImplementedError

    def observation_space(self, params: TParams | None = None) -> Space:
        raise NotImplementedError

    def action_space(self, params: TParams | None = None) -> Space:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{self.name}()"
