"""Training algorithms. Each module exposes `Config`-style dataclasses, `make_loop(cfg)` (the resumable
pieces of a run), `make_train(cfg)` (a whole run, `key -> Result`) and `make_act(cfg)` (the policy)."""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class AlgoSpec:
    name: str
    config: type
    make_loop: Callable[[Any], Any]
    make_train: Callable[[Any], Any]
    make_act: Callable[[Any], Any]
    description: str


def _specs() -> dict[str, AlgoSpec]:
    from jaxrl_ag.algos import dqn, pg

    return {
        "dqn": AlgoSpec("dqn", dqn.Config, dqn.make_loop, dqn.make_train, dqn.make_act,
                        "DQN with replay, target network, double/dueling options"),
        "pg": AlgoSpec("pg", pg.ReinforceConfig, pg.make_loop, pg.make_train, pg.make_act,
                       "REINFORCE with a learned baseline (the cartpole seed's policy gradient)"),
        "ppo": AlgoSpec("ppo", pg.PPOConfig, pg.make_loop, pg.make_train, pg.make_act,
                        "PPO: clipped surrogate, GAE"),
    }


ALGORITHM_NAMES = ("dqn", "pg", "ppo")


def get(name: str) -> AlgoSpec:
    """The algorithm registered as `name`; ValueError naming the valid ones otherwise."""
    specs = _specs()
    if name not in specs:
        close = difflib.get_close_matches(str(name), specs, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown algorithm {name!r}{hint}; valid: {', '.join(sorted(specs))}")
    return specs[name]
