"""CONTRIBUTING.md stays true: a registered env or algorithm needs only its own files and one `register`
line, and every one of them runs through `train` (stopped at a checkpoint, then resumed), `eval` and
`baseline` from the command line with no table about it anywhere else."""

import json
import os
import re

import pytest

from jaxrl_ag.algos import get as get_algo
from jaxrl_ag.algos import list_algos
from jaxrl_ag.algos.baselines import make_reference, reference_names
from jaxrl_ag.cli import main
from jaxrl_ag.core.registry import list_envs, make
from jaxrl_ag.core.registry import spec as env_spec

ROOT = os.path.join(os.path.dirname(__file__), "..")
REQUIRED = {"env", "algo", "eval_return_mean", "eval_return_std", "eval_episodes", "env_steps", "wall_s"}


def _module_stem(module: str, package: str) -> str:
    """`jaxrl_ag.envs.croprow.env` -> `croprow`: the file or package right below `package`."""
    return module[len(package) + 1:].split(".")[0]


def _last_json(capsys) -> dict:
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("name", list_envs())
def test_every_env_has_its_docs_page_and_no_table_elsewhere(name):
    module = env_spec(name).entry_point.partition(":")[0]
    stem = _module_stem(module, "jaxrl_ag.envs")
    assert os.path.exists(os.path.join(ROOT, "docs", "envs", f"{stem}.md")), f"docs/envs/{stem}.md"
    for path in ("jaxrl_ag/cli.py", "jaxrl_ag/runs.py"):
        src = open(os.path.join(ROOT, path)).read()
        assert not re.search(rf'["\']{re.escape(name)}["\']\s*:', src), f"{path} keys a table by {name!r}"


@pytest.mark.parametrize("name", list_algos())
def test_every_algorithm_has_the_module_contract_and_its_docs_page(name):
    spec = get_algo(name)
    assert "tiny" in spec.presets, f"{name}'s config has no tiny preset"
    stem = _module_stem(spec.config.__module__, "jaxrl_ag.algos")
    assert os.path.exists(os.path.join(ROOT, "docs", "algos", f"{stem}.md")), f"docs/algos/{stem}.md"
    for path in ("jaxrl_ag/cli.py", "jaxrl_ag/runs.py"):
        src = open(os.path.join(ROOT, path)).read()
        assert not re.search(rf'["\']{re.escape(name)}["\']\s*:', src), f"{path} keys a table by {name!r}"


def _train_stop_resume(argv: list[str], out: str, capsys) -> dict:
    """Train one log interval, stop with a checkpoint, resume to the end; the resumed summary."""
    assert main([*argv, "--out", out, "--stop-after", "1", "--json"]) == 0, capsys.readouterr().err
    stopped = _last_json(capsys)
    assert stopped["stopped_at"] == 1
    assert os.path.exists(os.path.join(out, "checkpoint", "progress.json"))
    assert main([*argv, "--out", out, "--resume", "--json"]) == 0, capsys.readouterr().err
    summary = _last_json(capsys)
    for name in ("metrics.csv", "curve.png", "result.json", "checkpoint"):
        assert os.path.exists(os.path.join(out, name)), name
    return summary


# The commands are env-agnostic code: the suite CI runs (`make test`, under 12 minutes on 2 cores) takes
# them through cartpole and the aircraft (a non-MJX env with its own reference pilot); every other env
# runs here with `make test-all`, since its step compiles for minutes on a 2-core CPU (the MJX envs, the
# greenhouse's ODE, the planar crop row with its zero-size qpos in the checkpoint) and has its own tests.
CI_ENVS = {"cartpole", "aircraft"}


def _env_case(name: str, env_params: dict) -> object:
    cid = f"{name}{'-planar' if env_params else ''}"
    slow = name not in CI_ENVS
    return pytest.param(name, env_params, id=cid, marks=[pytest.mark.slow] if slow else [])


ENV_CASES = [_env_case(name, {}) for name in list_envs()] + [_env_case("croprow-gt", {"planar": True})]


@pytest.mark.parametrize("name, env_params", ENV_CASES)
def test_every_env_trains_resumes_evaluates_and_runs_its_baselines(name, env_params, tmp_path, capsys):
    figures = set(env_spec(name).figures)
    argv = ["train", name, "ppo", "--preset", "tiny"]
    if env_params:  # the planar crop-row robot has a zero-size qpos, which the checkpoint must take
        argv += ["--set", f"env_params={json.dumps(env_params)}"]
    summary = _train_stop_resume(argv, str(tmp_path / "run"), capsys)
    assert REQUIRED | figures <= set(summary), sorted(REQUIRED | figures - set(summary))

    # Episodes cut at a few steps: the contract is the records, not the returns (CPU time is short).
    assert main(["eval", str(tmp_path / "run"), "--episodes", "2", "--max-steps", "8", "--json"]) == 0
    ev = _last_json(capsys)
    assert REQUIRED | figures <= set(ev)
    assert 0 <= ev["eval_unfinished"] <= ev["eval_episodes"]

    # Every reference builds; the first one that is not a planner on the true model (MPC takes minutes per
    # episode on a CPU; the benchmarks run those) runs through the command line.
    refs = reference_names(name)
    for ref in refs:
        make_reference(name, ref, *make(name))
    runnable = [r for r in refs if "mpc" not in r]
    if runnable:
        assert main(["baseline", name, runnable[0], "--episodes", "1", "--max-steps", "8", "--json"]) == 0
        out = _last_json(capsys)
        assert REQUIRED | figures <= set(out), (runnable[0], sorted(REQUIRED | figures - set(out)))


# In the CI suite: PPO (on-policy) and TD3 (off-policy, continuous). The others run here with
# `make test-all`: TD-MPC2 compiles its planner, model and losses for minutes on 2 cores; DDPG is TD3's
# module with other flags; REINFORCE shares PPO's on-policy path; DQN goes through train, stop, resume
# and eval in tests/test_cli.py. DQN and PPO resume bit for bit in tests/test_algos.py, TD3 and TD-MPC2
# in their own files.
SLOW_ALGOS = {"tdmpc2", "ddpg", "pg", "dqn"}
ALGO_CASES = [pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_ALGOS else []) for n in list_algos()]


@pytest.mark.parametrize("name", ALGO_CASES)
def test_every_algorithm_trains_resumes_and_evaluates(name, tmp_path, capsys):
    spec = get_algo(name)
    try:  # an algorithm for any action space, or a discrete- or a continuous-only one
        spec.config(env="cartpole", **spec.presets["tiny"])
        env = "cartpole"
    except ValueError:
        env = "cartpole-continuous"
    summary = _train_stop_resume(["train", env, name, "--preset", "tiny"], str(tmp_path / "run"), capsys)
    assert REQUIRED <= set(summary) and summary["algo"] == name
    assert main(["eval", str(tmp_path / "run"), "--episodes", "2", "--json"]) == 0
    assert REQUIRED <= set(_last_json(capsys))
