"""The README's first Python example runs as written."""

import os
import re

import numpy as np
import pytest


@pytest.mark.optimized
def test_readme_example_runs():
    path = os.path.join(os.path.dirname(__file__), "..", "README.md")
    blocks = re.findall(r"```python\n(.*?)```", open(path).read(), flags=re.S)
    scope: dict = {}
    exec(blocks[0], scope)  # noqa: S102
    rewards = np.asarray(scope["rewards"])
    assert rewards.shape == (1000, 4096)
    assert np.all(rewards == 1.0)  # CartPole pays 1 per step, resets included


def _simulator_rows(path: str) -> dict[str, list[str]]:
    """{registered name: cells} of the page's simulator table (the one with an "episode" column)."""
    rows, in_table = {}, False
    for line in open(path):
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
        if not cells:
            in_table = False
        elif cells[0] == "name":
            in_table = any(c.startswith("episode") for c in cells)
        elif in_table and (m := re.match(r"`([a-z0-9.-]+)`", cells[0])):
            rows[m.group(1)] = cells
    return rows


@pytest.mark.parametrize("page", ["README.md", "docs/envs/index.md"])
def test_simulator_tables_give_each_env_s_episode_length(page):
    """The "episode" column of the simulator tables is each registered env's own TimeLimit."""
    import jaxrl_ag

    root = os.path.join(os.path.dirname(__file__), "..")
    rows = _simulator_rows(os.path.join(root, page))
    names = [n for n in jaxrl_ag.list_envs() if not n.endswith("-57.5m")]  # the presets: the same row
    assert sorted(n for n in rows if n in names) == sorted(names), f"{page} misses an env"
    for name in names:
        cell = rows[name][3]
        steps = int(re.match(r"([\d,]+) steps", cell).group(1).replace(",", ""))
        _, params = jaxrl_ag.make(name, **({"planar": True} if name.startswith("croprow") else {}))
        assert steps == int(params.max_steps), (page, name, cell, int(params.max_steps))
