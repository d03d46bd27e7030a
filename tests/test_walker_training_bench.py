"""The bookkeeping of benchmarks/walker/training.py: compile-time accounting, the budget rule, the
summary figures and the merge guard (the learners run on a GPU; `--smoke` runs them tiny)."""

import importlib.util
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "walker" / "training.py"
_spec = importlib.util.spec_from_file_location("walker_training", _PATH)
wt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wt)


def test_compile_spans_union_matches_a_fine_grid():
    rng = np.random.default_rng(0)
    spans = wt.CompileSpans()
    starts = rng.uniform(0.0, 10.0, 40)
    spans.spans = [
        (float(s), float(s + d)) for s, d in zip(starts, rng.uniform(0.0, 1.5, 40), strict=True)
    ]
    grid = np.linspace(-1.0, 13.0, 1_400_001)  # 1e-5 s cells
    covered = np.zeros_like(grid, bool)
    for s, e in spans.spans:
        covered |= (grid >= s) & (grid < e)
    for a, b in [(-1.0, 13.0), (2.0, 5.5), (9.9, 12.0), (11.9, 12.5)]:
        inside = (grid >= a) & (grid < b)
        assert spans.within(a, b) == pytest.approx(covered[inside].sum() * 1e-5, abs=2e-4)


def test_compile_spans_see_a_compile_and_not_a_cached_call():
    f = jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)
    x = jnp.arange(7.0)
    with wt.CompileSpans() as spans:
        a = time.time()
        jax.block_until_ready(f(x))
        b = time.time()
    assert 0.0 < spans.within(a, b) <= b - a
    with wt.CompileSpans() as again:
        a = time.time()
        jax.block_until_ready(f(x))
        b = time.time()
    assert again.within(a, b) == 0.0


def test_budget_runs_a_chunk_only_if_it_should_end_within_the_budget():
    budget = wt.Budget(1.0)
    assert budget.allows_next()  # the first chunk always runs
    budget.chunks, budget.train_s = [0.4], 0.4
    assert budget.allows_next()  # 0.4 + 0.4 <= 1
    budget.chunks, budget.train_s = [0.4, 0.45], 0.85
    assert not budget.allows_next()  # 0.85 + median 0.425 > 1


def _learner(name, impl, returns, walls, steps, budget=10.0):
    curves = [
        {
            "seed": s,
            "env_steps": list(steps),
            "wall_s": list(walls),
            "wall_s_all_seeds": list(walls),
            "eval_return": list(r),
        }
        for s, r in enumerate(returns)
    ]
    return {
        "learner": name,
        "impl": impl,
        "algo": name.split("-")[-1],
        "env": "walker",
        "seeds": len(returns),
        "budget_s": budget,
        "configured_env_steps": steps[-1],
        "env_steps": steps[-1],
        "stopped_by": "budget",
        "train_s": walls[-1],
        "eval_s": 1.0,
        "compile_s": {"total": 2.0},
        "curves": curves,
    }


def test_time_to_reach_uses_the_seed_mean_curve():
    ours = _learner(
        "ours-td3",
        "jaxrl_ag",
        [[0, 100, 300, 500], [0, 300, 300, 700]],
        [0, 2, 4, 6],
        [0, 10, 20, 30],
    )
    assert wt.time_to_reach(ours, 200.0) == (2.0, 10)  # mean 200 at the second point
    assert wt.time_to_reach(ours, 600.0) == (6.0, 30)
    assert wt.time_to_reach(ours, 601.0) == (None, None)
    np.testing.assert_array_equal(wt.final_returns(ours), [500.0, 700.0])
    peer = _learner(
        "rejax-td3", "rejax 0.1.3", [[0, 50, 250], [0, 150, 350]], [0, 5, 10], [0, 5, 10]
    )
    text = wt.summary_markdown(
        {
            "meta": {
                "device_kind": "cpu",
                "backend": "cpu",
                "date": "d",
                "command": "c",
                "versions": {},
            },
            "learners": [ours, peer],
            "throughput": [],
        }
    )
    assert (
        "| ours-td3 | rejax-td3 | 300.0 | 4.0 | 0.40 | 20 |" in text
    )  # 300 first reached at 4 s of 10


def test_merge_refuses_two_cards(tmp_path):
    for i, kind in enumerate(["NVIDIA H100 80GB HBM3", "NVIDIA H200"]):
        meta = {
            "device_kind": kind,
            "backend": "gpu",
            "date": "d",
            "command": f"c{i}",
            "versions": {},
        }
        (tmp_path / f"{i}.json").write_text(
            json.dumps({"meta": meta, "learners": [], "throughput": []})
        )
    with pytest.raises(ValueError, match="different cards"):
        wt.merge([str(tmp_path / "0.json"), str(tmp_path / "1.json")], tmp_path / "out", None)
