"""Training across devices (algos/common/sharding.py) on 8 CPU devices, in a fresh process since the device
count is fixed when JAX starts.

- A run with each seed's env batch split across 8 devices equals the one-device run up to the order of the
  cross-device sums (gradient and loss means): the parameters after a tiny run agree to 1e-5 (measured
  differences are one or two float32 ulps, 6e-8).
- Cut at a checkpoint and resumed, a split run equals the uncut split run bit for bit, and the restored
  state keeps its sharding.
- Through `runs.train` (`jaxrl-ag train --devices 8`, `--shard seeds`), a run cut at a checkpoint and
  resumed ends with the uncut run's curve and evaluation, with envs and with seeds split.
- Seeds split across devices need no cross-device sums, but each device's program then holds one seed
  instead of eight, and XLA's CPU kernels for that shape may sum in another order: the parameters agree to
  1e-5 as well.
"""

import json
import os
import subprocess
import sys

import jax
import pytest

from jaxrl_ag.algos import list_algos
from jaxrl_ag.algos.common import sharding

HERE = os.path.dirname(__file__)
# TD-MPC2 refuses devices > 1 (docs/algos/tdmpc2.md): its plans pick elites by rank, so a run whose
# gradient sums are ordered otherwise does not stay within 1e-5 of the one-device run.
ALGOS = [name for name in list_algos() if name != "tdmpc2"]


# PPO in `make test`; the others share its sharding code and run with `make test-all` (the 8-device CPU
# process compiles each algorithm's programs three times: minutes on 2 cores).
# Each 8-device process is built once: all of this file on one xdist worker (`--dist loadgroup`).
pytestmark = pytest.mark.xdist_group("sharding")

FAST = [name for name in ("ppo",) if name in ALGOS]
CASES = [pytest.param(a, marks=[] if a in FAST else [pytest.mark.slow]) for a in ALGOS]


def _sharded_runs(algos: list[str], xla_defaults: bool = False) -> dict:
    # The 8 devices are threads of one process; on a loaded 2-core machine one of them can reach an
    # all-reduce more than XLA's default 40 s after the others, which aborts the process.
    flags = ("--xla_force_host_platform_device_count=8 --xla_cpu_collective_call_terminate_timeout_seconds=900 "
             "--xla_cpu_collective_timeout_seconds=900")
    env = {**os.environ, "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " " + flags).strip()}
    if xla_defaults:  # as users compile (tests/conftest.py's fast-compile settings off)
        env["XLA_FLAGS"] = " ".join(f for f in env["XLA_FLAGS"].split()
                                    if not f.startswith("--xla_cpu_use_fusion_emitters"))
        env["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "0"
    if jax.config.jax_compilation_cache_dir:  # the suite's persistent cache (tests/conftest.py)
        env["JAX_COMPILATION_CACHE_DIR"] = jax.config.jax_compilation_cache_dir
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
    proc = subprocess.run([sys.executable, os.path.join(HERE, "sharded_runs.py"), *algos],
                          capture_output=True, text=True, timeout=1800, env=env, cwd=os.path.join(HERE, ".."))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fast_results():
    return _sharded_runs(FAST)


@pytest.fixture(scope="module")
def slow_results():
    # XLA's defaults: TD3's seeds split drift past 1e-5 from the one-device seeds under the suite's
    # fast-compile settings (3.1e-6 with the defaults).
    return _sharded_runs([a for a in ALGOS if a not in FAST], xla_defaults=True)


@pytest.fixture
def results(request, algo):
    return request.getfixturevalue("fast_results" if algo in FAST else "slow_results")


@pytest.mark.parametrize("algo", CASES)
def test_split_env_batch_equals_one_device(results, algo):
    r = results[algo]
    assert r["param_max_diff"] < 1e-5, r
    assert r["obs_sharding"] == "" or "batch" in r["obs_sharding"], r


@pytest.mark.parametrize("algo", CASES)
def test_split_run_resumes_bit_for_bit(results, algo):
    assert results[algo]["resume_bit_identical"] and results[algo]["restored_sharding_kept"], results[algo]


@pytest.mark.parametrize("algo", CASES)
def test_split_command_line_runs_resume_as_the_uncut_run(results, algo):
    r = results[algo]
    assert r["runs_envs_resume_equal"] and r["runs_seeds_resume_equal"], r


@pytest.mark.parametrize("algo", CASES)
def test_split_seeds_equal_one_device(results, algo):
    assert results[algo]["seeds_split_param_max_diff"] < 1e-5, results[algo]


def test_device_counts_are_checked_at_the_boundary():
    with pytest.raises(ValueError, match="this process sees 1 device"):
        sharding.resolve_devices(2)
    with pytest.raises(ValueError, match="positive integer or 'all'"):
        sharding.resolve_devices("many")
    with pytest.raises(ValueError, match="multiple of devices=3"):
        sharding.check_divisible("num_envs", 64, 3)
    assert sharding.resolve_devices("all") == 1
