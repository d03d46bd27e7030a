"""Two processes joined by `jax.distributed` (a local coordinator, CPU collectives through gloo) train one
PPO run split over their 2 + 2 CPU devices, and end where one process with 4 devices ends.

This is the multi-host wiring of docs/scaling.md (`examples/multihost_train.py`) on one machine: the mesh
spans both processes, the gradients' all-reduce crosses them, and the replicated parameters come out equal
in both layouts up to the order of the cross-device sums.
"""

import json
import os
import socket
import subprocess
import sys

import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..")
SCRIPT = os.path.join(ROOT, "examples", "multihost_train.py")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _launch(num_processes: int, local_devices: int) -> list[subprocess.Popen]:
    env = {**os.environ, "JAX_PLATFORMS": "cpu",
           "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={local_devices}"}
    coordinator = f"localhost:{_free_port()}"
    return [subprocess.Popen([sys.executable, SCRIPT, "--coordinator", coordinator, "--num-processes",
                              str(num_processes), "--process-id", str(i), "--tiny"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
            for i in range(num_processes)]


def _result(procs: list[subprocess.Popen]) -> dict:
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail("a process of the distributed run did not finish in 600 s")
        assert p.returncode == 0, err[-3000:]
        outs.append(out)
    return json.loads(outs[0].strip().splitlines()[-1])  # process 0 prints the result


def test_two_processes_train_one_split_run_as_one_process_does():
    two_procs, one_proc = _launch(num_processes=2, local_devices=2), _launch(num_processes=1, local_devices=4)
    two, one = _result(two_procs), _result(one_proc)
    assert two["processes"] == 2 and two["devices"] == 4 and two["local_devices"] == 2, two
    assert one["processes"] == 1 and one["devices"] == 4, one
    assert two["num_envs"] == one["num_envs"] == 4 and two["env_steps"] == one["env_steps"]
    assert abs(two["params_l1"] - one["params_l1"]) <= 1e-5 * one["params_l1"], (two, one)
