"""The `jaxrl-ag` command: one-line errors with exit status 2, run directories, JSON output."""

import json
import os
import subprocess
import sys

import pytest

from jaxrl_ag.cli import main

REQUIRED = {"env", "algo", "eval_return_mean", "eval_return_std", "eval_episodes", "env_steps", "wall_s"}


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "jaxrl_ag.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["train", "nope", "dqn"], "unknown environment 'nope'"),
        (["train", "cartpole", "sac"], "unknown algorithm 'sac'"),
        (["train", "cartpole", "dqn", "--bogus"], "unrecognized arguments: --bogus"),
        (["train", "cartpole", "dqn", "--seeds", "zero"], "expected a positive integer"),
        (["train", "cartpole", "dqn", "--set", "learning_rate=-1"], "learning_rate must be > 0"),
        (["train", "cartpole", "dqn", "--set", "gamma=abc"], "bad value for gamma"),
        (["train", "cartpole-continuous", "dqn"], "discrete action space"),
        (["bench", "nope"], "unknown environment 'nope'"),
        (["baseline", "cartpole", "lqr"], "unknown reference 'lqr'"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_prints_one_line_and_exits_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err


def test_bad_input_through_the_installed_entry_point():
    proc = _cli("train", "nope", "dqn")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr


def test_envs_lists_the_registry(capsys):
    assert main(["envs", "--json"]) == 0
    names = {e["name"] for e in json.loads(capsys.readouterr().out.strip().splitlines()[-1])["envs"]}
    assert {"cartpole", "cartpole-continuous"} <= names


def test_train_eval_and_run_directory(tmp_path, capsys):
    out = str(tmp_path / "run")
    argv = ["train", "cartpole", "ppo", "--total-steps", "20480", "--set", "num_logs=5", "--seeds", "2",
            "--out", out, "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert REQUIRED <= set(summary)
    assert summary["env_steps"] == 20480 and summary["seeds"] == 2
    assert len(summary["eval_return_mean_per_seed"]) == 2
    for name in ("config.json", "metrics.csv", "curve.png", "result.json", "checkpoint"):
        assert os.path.exists(os.path.join(out, name)), name
    with open(os.path.join(out, "metrics.csv")) as f:
        rows = f.read().strip().splitlines()
    assert rows[0].startswith("env_steps,seed,") and len(rows) == 1 + 5 * 2

    # A run directory is never replaced without being asked.
    assert main(argv) == 2
    assert "exists" in capsys.readouterr().err

    assert main(["eval", out, "--episodes", "20", "--json"]) == 0
    ev = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert REQUIRED <= set(ev) and ev["eval_episodes"] == 40
    # Evaluating the restored policy reproduces the final policy's quality.
    assert abs(ev["eval_return_mean"] - summary["eval_return_mean"]) < 0.35 * summary["eval_return_mean"] + 20


def test_baseline_naive(capsys):
    assert main(["baseline", "cartpole", "naive", "--episodes", "200", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert REQUIRED <= set(out) and out["eval_episodes"] == 200
    assert 38 < out["eval_return_mean"] < 47


def test_resume_continues_a_checkpointed_run(tmp_path):
    """A job stopped after a checkpoint and resumed ends exactly where the uncut run ends."""
    from jaxrl_ag import runs

    cfg = runs.build_config("dqn", "cartpole", {"total_steps": 6000, "learning_starts": 500, "buffer_size": 2000,
                                                "num_logs": 6, "eval_episodes": 8})
    quiet = lambda *a: None  # noqa: E731
    # the same chunks of 3 intervals as the cut run: one compiled program serves all three runs
    uncut = runs.train("dqn", cfg, seeds=2, out=str(tmp_path / "uncut"), checkpoint_every=3, log=quiet)
    cut = str(tmp_path / "cut")
    stopped = runs.train("dqn", cfg, seeds=2, out=cut, checkpoint_every=3, stop_after=3, log=quiet)
    assert stopped["stopped_at"] == 3 and not os.path.exists(os.path.join(cut, "result.json"))
    resumed = runs.train("dqn", cfg, seeds=2, out=cut, checkpoint_every=3, resume=True, log=quiet)
    assert resumed["eval_return_mean_per_seed"] == uncut["eval_return_mean_per_seed"]
    with open(os.path.join(cut, "metrics.csv")) as a, open(os.path.join(tmp_path / "uncut", "metrics.csv")) as b:
        assert a.read() == b.read()


def test_baseline_reports_the_simulators_own_figures(capsys):
    """DESIGN.md's --json contract: aircraft adds total_cost (= -return) and capture_rate."""
    assert main(["baseline", "aircraft", "pursuit", "--episodes", "3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["eval_episodes"] == 3
    assert out["total_cost"] == pytest.approx(-out["eval_return_mean"], rel=1e-4)
    assert out["capture_rate"] == 1.0  # pursuit captured all 80 benchmark episodes (aircraft_mpc_cpu-2core.md)


def test_max_steps_cuts_episodes_and_counts_them(capsys):
    # The naive controller keeps CartPole up for more than 5 steps from every reset (|theta0| <= 0.05 rad),
    # so at 5 steps each episode is cut: return 5, all three counted unfinished.
    assert main(["baseline", "cartpole", "naive", "--episodes", "3", "--max-steps", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["eval_unfinished"] == 3 and out["eval_return_mean"] == 5.0
    assert main(["baseline", "cartpole", "naive", "--max-steps", "0"]) == 2


def test_train_names_the_backend_and_warns_when_a_gpu_was_expected(monkeypatch, capsys):
    import jax

    from jaxrl_ag import cli

    monkeypatch.delenv("JAX_PLATFORMS", raising=False)
    cli._report_backend()
    line = capsys.readouterr().err.strip().splitlines()
    assert line[0].startswith(f"jax {jax.__version__}: backend {jax.default_backend()}")
    monkeypatch.setenv("JAX_PLATFORMS", "cuda")  # read by the check only: this process's JAX is set up
    assert cli._gpu_expected() == "JAX_PLATFORMS=cuda"
    cli._report_backend()
    err = capsys.readouterr().err
    assert ("warning: running on the CPU although JAX_PLATFORMS=cuda" in err) == (jax.default_backend() == "cpu")
