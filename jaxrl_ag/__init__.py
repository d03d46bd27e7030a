"""jaxrl_ag: JAX-native vectorised simulators and fully jitted RL training loops.

import jax, jaxrl_ag
env, params = jaxrl_ag.make("cartpole")
obs, state = env.reset(jax.random.key(0), params)
"""

__version__ = "0.1.0"

from jaxrl_ag import _xla_flags

_xla_flags.apply()

from jaxrl_ag import envs as _envs  # noqa: E402, F401  (registers the simulators)
from jaxrl_ag.core import (  # noqa: E402
    AutoReset,
    Box,
    Discrete,
    Env,
    EpisodeStats,
    TimeLimit,
    Timestep,
    list_envs,
    make,
    register,
)

__all__ = [
    "AutoReset",
    "Box",
    "Discrete",
    "Env",
    "EpisodeStats",
    "TimeLimit",
    "Timestep",
    "__version__",
    "list_envs",
    "make",
    "register",
]
