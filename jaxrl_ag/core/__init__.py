"""The contract every simulator and algorithm shares. Imports nothing above `core`."""

from jaxrl_ag.core.batch import BatchAutoReset
from jaxrl_ag.core.env import Env, Timestep
from jaxrl_ag.core.registry import list_envs, make, register, spec
from jaxrl_ag.core.spaces import Box, Discrete, Space
from jaxrl_ag.core.wrappers import AutoReset, EpisodeStats, TimeLimit, Wrapper

__all__ = [
    "AutoReset",
    "BatchAutoReset",
    "Box",
    "Discrete",
    "Env",
    "EpisodeStats",
    "Space",
    "TimeLimit",
    "Timestep",
    "Wrapper",
    "list_envs",
    "make",
    "register",
    "spec",
]
