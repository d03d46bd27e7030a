"""Crop-row benchmark: env steps/s with the 1081-beam LiDAR, LiDAR rays/s, mjx.ray comparison, compile time.

    python benchmarks/croprow/throughput.py --out benchmarks/results            # full (GPU)
    python benchmarks/croprow/throughput.py --smoke --out /tmp/croprow_smoke    # tiny sizes, CPU < ~90 s

Measures, in one process on one device:
1. env steps/s of `AutoReset(CropRow(gt=False))` (LiDAR observation) under uniform random actions, vmap over
   envs + `lax.scan` over steps, for the wheeled MJX robot and the planar base, each LiDAR mode, at 1024, 8192
   and 32768 envs (a config that runs out of memory is recorded as such);
2. the LiDAR alone (`env.scan` on a batch of states) in rays/s (beams x envs / s);
3. the same env with the LiDAR done by `mjx.ray` against the 4 x `window` nearest stalks as capsules
   (plus the ground plane) at smaller batches, to show what the fast path buys;
4. compile time of reset + step (first call of the jitted reset and of the jitted step, wheeled).
Jobs run most wanted first and the JSON is rewritten after each, so a run cut short keeps what it measured.
Writes `croprow_<tag>.json` and `croprow_<tag>.md` to `--out` (tag = device kind, or `--tag`). The PID
references' table is `benchmarks/croprow/pid_table.py`.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

from benchmarks import RESULTS  # noqa: E402
from benchmarks.croprow.shared import SPREAD_END, bench_params, set_atomic_shape  # noqa: E402
from jaxrl_ag.core import AutoReset, BatchAutoReset  # noqa: E402
from jaxrl_ag.envs.croprow import lidar as L  # noqa: E402
from jaxrl_ag.envs.croprow import mjcf as M  # noqa: E402
from jaxrl_ag.envs.croprow.env import CropRow  # noqa: E402


def _block(x):
    return jax.block_until_ready(x)


def env_throughput(env, n_envs: int, steps: int, repeats: int = 3, max_resets: int | None = None,
                   spread: bool = False) -> dict:
    """Env steps/s of AutoReset(env) with random actions (or, with `max_resets`, of
    `BatchAutoReset(env, n_envs, max_resets)`, which gives the same results); compile timed apart."""
    wrapped = AutoReset(env)
    batched = BatchAutoReset(env, n_envs, max_resets) if max_resets else None
    p = bench_params(env, spread)

    @jax.jit
    def init(key):
        return jax.vmap(wrapped.reset, in_axes=(0, None))(jax.random.split(key, n_envs), p)[1]

    @jax.jit
    def run(state, key):
        def body(s, k):
            ka, ks = jax.random.split(k)
            a = jax.random.uniform(ka, (n_envs, 2), minval=-1.0, maxval=1.0)
            if batched is not None:
                ts = batched.step(jax.random.split(ks, n_envs), s, a, p)
            else:
                ts = jax.vmap(wrapped.step, in_axes=(0, 0, 0, None))(jax.random.split(ks, n_envs), s, a, p)
            return ts.state, (ts.reward.sum() + ts.obs.sum(), ts.done.sum())  # consume obs: else XLA drops the LiDAR
        s, (r, done) = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s, (r.sum(), done)

    t0 = time.perf_counter()
    state = _block(init(jax.random.key(0)))
    t_reset = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, _ = _block(run(state, jax.random.key(1)))
    t_first = time.perf_counter() - t0
    best, done = float("inf"), []
    for i in range(repeats):
        t0 = time.perf_counter()
        state, (_, d) = _block(run(state, jax.random.key(2 + i)))
        best = min(best, time.perf_counter() - t0)
        done.append(np.asarray(d))
    done = np.concatenate(done)
    out = {"n_envs": n_envs, "steps": steps, "run_s": best, "steps_per_s": n_envs * steps / best,
           "ms_per_step": 1e3 * best / steps, "first_call_s": t_first, "reset_first_call_s": t_reset,
           "episode_ends_per_step_mean": float(done.mean()), "episode_ends_per_step_max": int(done.max())}
    if max_resets:  # how often BatchAutoReset had to take its reset-everything path
        out["steps_over_max_resets"] = int((done > max_resets).sum())
    return out


def lidar_throughput(env, n_envs: int, repeats: int = 5, spread: bool = False) -> dict:
    """LiDAR scans alone (`env.scan` over a batch of reset states, `bench_params`): ms per batch and rays/s."""
    p = bench_params(env, spread)
    _, states = jax.jit(jax.vmap(env.reset, in_axes=(0, None)))(jax.random.split(jax.random.key(0), n_envs), p)
    scan = jax.jit(jax.vmap(lambda s: env.scan(s, p))).lower(states).compile()
    _block(scan(states))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        _block(scan(states))
        best = min(best, time.perf_counter() - t0)
    return {"n_envs": n_envs, "scan_ms": 1e3 * best, "rays_per_s": n_envs * L.N_BEAMS / best}


class CropRowMJXRay(CropRow):
    """The same env with the LiDAR cast by `mjx.ray`: the 4 x window nearest stalks as capsules in an MJX
    model (positions and sizes written per env into Data / Model), plus the ground plane."""

    def __init__(self, **kw):
        super().__init__(**kw)
        import mujoco
        from mujoco import mjx

        n = 4 * self.window
        geoms = "".join('<body mocap="true" pos="0 0 -10"><geom type="capsule" size="0.01 0.5" '
                        'contype="0" conaffinity="0" rgba="0 1 0 1"/></body>' for _ in range(n))
        xml = ('<mujoco><asset><material name="m"/></asset><worldbody>'
               '<geom type="plane" size="500 500 1" contype="0" conaffinity="0"/>' + geoms + "</worldbody></mujoco>")
        self._m = mujoco.MjModel.from_xml_string(xml)
        with jax.ensure_compile_time_eval():
            self._mx = mjx.put_model(self._m)
            self._d = mjx.make_data(self._mx)

    def scan(self, s, params, key=None):
        from mujoco import mjx

        x, y, z, yaw, pitch, roll = self.pose(s)
        rot = L.rotation(yaw, pitch, roll)
        origin, dirs = L.beam_rays(jnp.stack([x, y, z]), rot, jnp.asarray(M.LIDAR_MOUNT, jnp.float32),
                                   jnp.asarray(self._angles))
        cx, cy, cr, ch, cv = L.window(s.field, origin[0], self.window, L.RANGE_MAX + 0.1)
        pos = jnp.stack([cx, cy, jnp.where(cv, ch / 2, -100.0)], -1)
        size = jnp.stack([cr, jnp.maximum(ch / 2 - cr, 1e-3), jnp.zeros_like(cr)], -1)
        mx = self._mx.replace(geom_size=self._mx.geom_size.at[1:].set(size))
        xmat = jnp.broadcast_to(jnp.eye(3), (self._m.ngeom, 3, 3))
        d = self._d.replace(geom_xpos=jnp.concatenate([jnp.zeros((1, 3)), pos]), geom_xmat=xmat)
        dist, _ = jax.vmap(mjx.ray, in_axes=(None, None, None, 0))(mx, d, origin, dirs)
        return jnp.where((dist >= 0) & (dist < L.RANGE_MAX), dist, L.RANGE_MAX).astype(jnp.float32)


# BatchAutoReset's reset budget per step as a fraction of the batch. Under the benchmark's uniform random
# actions 2.2% of the envs end an episode per step (mean of steps 100-300, at most 4.1%; 512 planar envs on the
# CPU, all by the stall rule once a stalk has stopped the robot), so n / 8 keeps to the path that resets only
# the envs that are done.
BATCH_RESET_FRACTION = 8


def _safe(fn, *a, **kw):
    try:
        return fn(*a, **kw)
    except Exception as e:  # out of memory etc.: record and go on
        msg = str(e).splitlines()[0][:200]
        print(f"  failed: {type(e).__name__}: {msg}", flush=True)
        return {"error": f"{type(e).__name__}: {msg}"}


JOB_FLAGS = {"planar", "spread"}  # --jobs flags after the LiDAR mode


def _starts(row: dict) -> str:
    return f"whole row (x0 < end - {SPREAD_END:g} m)" if row.get("spread") else "first 4 m"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--smoke", action="store_true", help="tiny sizes (CPU check of the script)")
    ap.add_argument("--out", type=Path, default=Path(RESULTS))
    ap.add_argument("--tag", default=None)
    ap.add_argument("--jobs", default=None,
                    help="only these jobs, in this order: a comma list of KIND:ENVS[:LIDAR_MODE[:planar][:spread]] "
                         "(e.g. env_batch:8192,lidar:32768:atomic,env:8192:tiered:planar; the mode defaults to "
                         "tiered, the robot to the wheeled one; spread: episodes start anywhere along the row)")
    ap.add_argument("--atomic-shape", default=None,
                    help='FAR_CAND:FAR_WARPS:NEAR_CAND:NEAR_WARPS of the "atomic" kernels (lidar_blocks.py)')
    args = ap.parse_args(argv)
    if args.atomic_shape:
        set_atomic_shape(args.atomic_shape)
    dev = jax.devices()[0]
    tag = args.tag or re.sub(r"[^A-Za-z0-9]+", "_", getattr(dev, "device_kind", dev.platform)).strip("_")
    if args.smoke:
        tag += "_smoke"
        steps = 3
        jobs = [("env", False, "sparse", 8), ("env_batch", False, "sparse", 8), ("lidar", "sparse", 8),
                ("lidar", "tiered", 8), ("env", True, "tiered", 8), ("mjx_ray", True, 4)]
    else:
        # Most wanted first, so that a run cut short still has them.
        steps = 20
        jobs = [("lidar", "atomic", 8192), ("lidar", "atomic", 32768), ("lidar", "tiered", 8192),
                ("env_batch", False, "atomic", 8192), ("env_batch", False, "atomic", 32768),
                ("lidar", "tiered", 32768),
                ("env_batch", False, "tiered", 8192), ("env", False, "atomic", 8192),
                ("env_batch", False, "atomic", 1024), ("env", False, "atomic", 1024),
                ("env_batch", True, "atomic", 8192), ("env", True, "atomic", 8192), ("mjx_ray", False, 1024),
                ("lidar", "sparse", 8192), ("env_batch", False, "sparse", 8192), ("lidar", "sparse", 32768),
                ("lidar", "dense", 32768), ("env", False, "dense", 8192), ("env", True, "sparse", 8192),
                ("mjx_ray", True, 1024), ("env", True, "dense", 8192), ("lidar", "dense", 8192),
                ("mjx_ray", True, 256), ("mjx_ray", True, 4096)]
    spread = set()  # indices of the jobs whose episodes start anywhere along the row (`bench_params`)
    if args.jobs:  # exactly these jobs, in this order
        jobs = []
        for spec in filter(None, args.jobs.split(",")):
            kind, n, *rest = spec.split(":")
            if rest and rest[0] in JOB_FLAGS:  # the mode left out: KIND:ENVS:FLAG...
                rest = ["tiered", *rest]
            if set(rest[1:]) - JOB_FLAGS:
                ap.error(f"unknown flag in {spec!r}; valid: {', '.join(sorted(JOB_FLAGS))}")
            mode, planar = (rest[0] if rest else "tiered"), "planar" in rest[1:]
            if "spread" in rest[1:]:
                spread.add(len(jobs))
            if kind in ("env", "env_batch"):
                jobs.append((kind, planar, mode, int(n)))
            elif kind == "lidar":
                jobs.append((kind, mode, int(n)))
            elif kind == "mjx_ray":
                jobs.append((kind, planar, int(n)))
            else:
                ap.error(f"unknown job kind {kind!r} in {spec!r}; valid: env, env_batch, mjx_ray, lidar")
    args.out.mkdir(parents=True, exist_ok=True)
    res = {"device": str(dev.device_kind if hasattr(dev, "device_kind") else dev), "jax": jax.__version__,
           "env": [], "lidar": [], "mjx_ray_env": []}
    out_json = args.out / f"croprow_{tag}.json"

    def save():
        out_json.write_text(json.dumps(res, indent=1))

    t_all = time.perf_counter()
    for i, job in enumerate(jobs):
        kind, *a = job
        sp = i in spread
        print(f"{kind} {a}", flush=True)
        if kind == "env":
            planar, mode, n = a
            env = CropRow(planar=planar, lidar_mode=mode)  # "auto" resolves to the backend's mode
            r = _safe(env_throughput, env, n, steps, spread=sp)
            res["env"].append({"planar": planar, "lidar_mode": env.lidar_mode, "requested_mode": mode,
                               "n_envs": n, "spread": sp, **r})
        elif kind == "env_batch":  # BatchAutoReset, at most n / BATCH_RESET_FRACTION resets a step (same results)
            planar, mode, n = a
            k = max(1, n // BATCH_RESET_FRACTION)
            r = _safe(env_throughput, CropRow(planar=planar, lidar_mode=mode), n, steps, max_resets=k, spread=sp)
            res["env"].append({"planar": planar, "lidar_mode": mode, "n_envs": n, "batch_autoreset": k,
                               "spread": sp, **r})
        elif kind == "lidar":
            mode, n = a
            r = _safe(lidar_throughput, CropRow(planar=True, lidar_mode=mode), n, spread=sp)
            res["lidar"].append({"lidar_mode": mode, "spread": sp, **r})
        else:
            planar, n = a
            r = _safe(env_throughput, CropRowMJXRay(planar=planar), n, max(2, steps // 4), 2, spread=sp)
            res["mjx_ray_env"].append({"planar": planar, "n_envs": n, "spread": sp, **r})
        print("  ", r, flush=True)
        save()
    res["total_s"] = time.perf_counter() - t_all
    save()
    lines = [f"# croprow benchmark on {res['device']} (jax {res['jax']})", "",
             "| robot | lidar | autoreset | starts | envs | env steps/s | ms/step | first call (compile+run) s | "
             "episode ends per step (mean, max) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for e in res["env"]:
        ar = f"batch ({e['batch_autoreset']})" if "batch_autoreset" in e else "per env"
        mode = e["lidar_mode"] + (" (auto)" if e.get("requested_mode") == "auto" else "")
        row = f"| {'planar' if e['planar'] else 'wheeled'} | {mode} | {ar} | {_starts(e)} | {e['n_envs']} | "
        if "error" in e:
            lines.append(row + f"{e['error'][:60]} | | | |")
        else:
            lines.append(row +
                         f"{e['steps_per_s']:.3g} | {e['ms_per_step']:.3g} | {e['first_call_s']:.1f} | "
                         f"{e['episode_ends_per_step_mean']:.0f}, {e['episode_ends_per_step_max']} |")
    lines += ["", "| LiDAR alone | starts | envs | ms per batch of scans | rays/s |", "|---|---|---|---|---|"]
    for e in res["lidar"]:
        lines.append(f"| {e['lidar_mode']} | {_starts(e)} | {e.get('n_envs', '')} | "
                     f"{e.get('scan_ms', float('nan')):.3g} | {e.get('rays_per_s', float('nan')):.3g} |")
    lines += ["", "| env with mjx.ray LiDAR (capsules) | envs | env steps/s | ms/step |", "|---|---|---|---|"]
    for e in res["mjx_ray_env"]:
        lines.append(f"| {'planar' if e['planar'] else 'wheeled'} | {e['n_envs']} | "
                     f"{e.get('steps_per_s', float('nan')):.3g} | {e.get('ms_per_step', float('nan')):.3g} |")
    (args.out / f"croprow_{tag}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {out_json} ({res['total_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
