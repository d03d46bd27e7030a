"""MJX solver settings of the Control Suite ports against MuJoCo C (dm_control), step for step.

    python benchmarks/walker/dmc_solver.py --out benchmarks/results/dmc_solver_cpu
    python benchmarks/walker/dmc_solver.py --tasks walker-walk --settings 100:50,4:8,2:5 --steps 200 --out /tmp/s

For each task it records dm_control trajectories (`jaxrl_ag.envs.dmc.reference.suite_rollout`: uniform
random actions, held 1 and 5 agent steps, `--seeds` seeds of `--steps` agent steps each, and with
`--held` one more of 500 steps held 20; MuJoCo C in float64 with the XML's Newton solver, 100 iterations
x 50 line-search steps), then for each MJX setting
`ITERATIONS:LS_ITERATIONS` steps our env once from every recorded state with the recorded action (one
vmapped, jitted call over all states) and compares the observation and the reward with dm_control's.
It reports the largest and the 99th-percentile absolute observation error, per observation group
(positions/orientations against velocities), the largest reward error, and the CPU time of one batched
agent step (a relative cost: on a GPU the solver's iterations weigh more). `100:50` is the XML's own cap:
its errors are float32's floor for this comparison.

Writes `<out>/dmc_solver.json` and `<out>/dmc_solver.md`.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

import jaxrl_ag  # noqa: E402
from jaxrl_ag.envs.dmc.base import DMCState  # noqa: E402
from jaxrl_ag.envs.dmc.reference import suite_rollout  # noqa: E402

DEFAULT_SETTINGS = {
    "pendulum-swingup": [(1, 1)],  # no constraint ever exists: the solver never runs
    "cartpole-swingup": [(100, 50), (2, 4), (1, 1)],
    "walker-walk": [(100, 50), (4, 8), (2, 5), (1, 4)],
}
# Observation entries that are velocities (the rest are positions, orientations, heights).
VELOCITY_SLICE = {"pendulum-swingup": slice(2, 3), "cartpole-swingup": slice(3, 5), "walker-walk": slice(15, 24)}


def _settings(text: str) -> list[tuple[int, int]]:
    try:
        out = [tuple(int(v) for v in s.split(":")) for s in text.split(",") if s]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ITER:LS[,ITER:LS...], got {text!r}") from None
    if not out or any(len(s) != 2 or min(s) < 1 for s in out):
        raise argparse.ArgumentTypeError(f"expected ITER:LS pairs of positive integers, got {text!r}")
    return out


def reference(name: str, seeds: int, steps: int, held: bool) -> dict[str, np.ndarray]:
    rolls = [suite_rollout(name, steps, seed=s, hold=1 + 4 * (s % 2)) for s in range(seeds)]
    if held:  # a full episode of actions held 20 agent steps: the cart reaches its rail's soft limit
        rolls.append(suite_rollout(name, 500, seed=seeds, hold=20))
    fields = ("qpos", "qvel", "qacc_warmstart", "state_obs", "action", "obs", "reward")
    return {k: np.concatenate([getattr(r, k) for r in rolls]) for k in fields}


def measure(name: str, iterations: int, ls_iterations: int, ref: dict[str, np.ndarray]) -> dict:
    env, params = jaxrl_ag.make(name, solver_iterations=iterations, ls_iterations=ls_iterations)
    env = env.unwrapped
    state = DMCState(*(jnp.asarray(ref[k], jnp.float32) for k in ("qpos", "qvel", "qacc_warmstart", "state_obs")))
    action = jnp.asarray(ref["action"], jnp.float32)
    step = jax.jit(jax.vmap(lambda s, a: env.step(jax.random.key(0), s, a, params)))
    t0 = time.perf_counter()
    ts = jax.block_until_ready(step(state, action))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    reps = 2
    for _ in range(reps):
        jax.block_until_ready(step(state, action))
    step_ms = (time.perf_counter() - t0) / reps * 1e3
    err = np.abs(np.asarray(ts.obs, np.float64) - ref["obs"])
    vel = VELOCITY_SLICE[name]
    pos_err = np.delete(err, np.arange(err.shape[1])[vel], axis=1)
    vel_err = err[:, vel]
    rew_err = np.abs(np.asarray(ts.reward, np.float64) - ref["reward"])
    return {
        "task": name,
        "iterations": iterations,
        "ls_iterations": ls_iterations,
        "states": int(err.shape[0]),
        "pos_err_max": float(pos_err.max()),
        "pos_err_p99": float(np.quantile(pos_err.max(1), 0.99)),
        "vel_err_max": float(vel_err.max()),
        "vel_err_p99": float(np.quantile(vel_err.max(1), 0.99)),
        "vel_scale_p99": float(np.quantile(np.abs(ref["obs"][:, vel]).max(1), 0.99)),
        "reward_err_max": float(rew_err.max()),
        "reward_err_p99": float(np.quantile(rew_err, 0.99)),
        "diverged": int(np.asarray(ts.terminated).sum()),
        "step_ms_cpu_batch": step_ms,
        "compile_s": compile_s,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tasks", default=",".join(DEFAULT_SETTINGS), help="comma-separated registered task names")
    p.add_argument("--settings", type=_settings, default=None,
                   help="ITER:LS[,ITER:LS...] for every task (default: per task, see DEFAULT_SETTINGS)")
    p.add_argument("--seeds", type=int, default=2, help="dm_control trajectories per task")
    p.add_argument("--steps", type=int, default=128, help="agent steps per trajectory (<= 500)")
    p.add_argument("--held", action=argparse.BooleanOptionalAction, default=True,
                   help="also a 500-step trajectory of actions held 20 steps (default: on)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    args = p.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    unknown = [t for t in tasks if t not in DEFAULT_SETTINGS]
    if unknown:
        p.error(f"unknown task(s) {', '.join(unknown)}; valid: {', '.join(DEFAULT_SETTINGS)}")
    if args.seeds < 1 or not 1 <= args.steps <= 500:
        p.error("--seeds must be >= 1 and --steps in [1, 500]")
    args.out.mkdir(parents=True, exist_ok=True)
    import mujoco

    meta = {"device": jax.devices()[0].device_kind, "cpu": platform.processor() or platform.machine(),
            "jax": jax.__version__, "mujoco": mujoco.__version__, "date": time.strftime("%Y-%m-%d"),
            "seeds": args.seeds, "steps": args.steps, "held": args.held}
    rows = []
    for name in tasks:
        ref = reference(name, args.seeds, args.steps, args.held)
        for it, ls in args.settings or DEFAULT_SETTINGS[name]:
            row = measure(name, it, ls, ref)
            rows.append(row)
            print(json.dumps(row), flush=True)
            (args.out / "dmc_solver.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    cols = ["task", "iterations", "ls_iterations", "states", "pos_err_max", "pos_err_p99", "vel_err_max",
            "vel_err_p99", "vel_scale_p99", "reward_err_max", "reward_err_p99", "diverged", "step_ms_cpu_batch"]
    lines = [f"MJX solver caps against dm_control (MuJoCo C, float64, 100 x 50), one agent step from each "
             f"recorded state. {meta}", "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(f"{r[c]:.3g}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    (args.out / "dmc_solver.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
