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
