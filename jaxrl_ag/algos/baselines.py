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


_REFERENCES = {"cartpole": _cartpole_references}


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
