"""Top-down picture of a crop-row field with the robot and its LiDAR hits (matplotlib, CPU).

    python benchmarks/croprow/plot.py --out benchmarks/results

Draws one field (key `--seed`) after the GT PID has driven `--steps` control steps on the planar base:
left, the whole 120 m x 4 rows (squeezed); right, 9 m around the robot with stalks to scale, the chassis
footprint, the 1081 beams' hit points (red: stalks, brown: soil) and the beams' reach. Writes
`croprow_topdown.png` (< 500 KB). `draw_field` and `draw_scan` are what examples/croprow.ipynb draws with.
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

from benchmarks import RESULTS  # noqa: E402
from jaxrl_ag.algos.croprow_pid import PIDGains, gt_pid  # noqa: E402
from jaxrl_ag.envs.croprow import lidar as L  # noqa: E402
from jaxrl_ag.envs.croprow import mjcf as M  # noqa: E402
from jaxrl_ag.envs.croprow.env import CropRow  # noqa: E402


@functools.lru_cache(maxsize=8)
def _jitted(env: CropRow):
    """`env.pose` and `env.scan` compiled once per env (eager, the scan dispatches thousands of ops)."""
    return jax.jit(env.pose), jax.jit(env.scan)


def scan_points(env: CropRow, s, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 1081 beams' end points (1081, 3) in world m at state `s`, and which of them hit (1081,) bool and
    which of the hits are soil (1081,) bool (the rest of the hits are stalks)."""
    pose, scan = _jitted(env)
    x, y, z, yaw, pitch, roll = (float(a) for a in pose(s))
    origin, dirs = L.beam_rays(jnp.array([x, y, z]), L.rotation(yaw, pitch, roll),
                               jnp.asarray(M.LIDAR_MOUNT, jnp.float32), jnp.asarray(L.beam_angles()))
    r = np.asarray(scan(s, p))
    pts = np.asarray(origin)[None] + r[:, None] * np.asarray(dirs)
    hit = r < L.RANGE_MAX
    return pts, hit, hit & (pts[:, 2] < 1e-3)


def draw_field(ax, env: CropRow, s) -> None:
    """The whole field of `s` top-down (stalk centres) with the robot's position."""
    f = s.field
    fx, fy, fv = (np.asarray(a) for a in (f.x, f.y, f.valid))
    x, y = float(s.robot.x), float(s.robot.y)
    ax.scatter(fx[fv], fy[fv], s=0.3, c="green")
    ax.plot([x], [y], "s", c="tab:orange", ms=5)
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"field: spacing {float(f.spacing):.2f} m, "
           f"{float(f.density):.1f} plants/m, soil RMS slope {np.degrees(float(f.rms_slope)):.1f} deg")


def draw_scan(ax, env: CropRow, s, p, behind: float = 3.0, ahead: float = 6.0) -> None:
    """From `behind` m behind to `ahead` m ahead of the robot: stalks to scale, the chassis footprint and
    the LiDAR's end points (grey: no return within range; red: stalks; brown: soil)."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Polygon

    x, y, yaw = float(s.robot.x), float(s.robot.y), float(_jitted(env)[0](s)[3])
    pts, hit, soil = scan_points(env, s, p)
    f = s.field
    fx, fy, fr, fv = (np.asarray(a) for a in (f.x, f.y, f.r, f.valid))
    win = (fx > x - behind) & (fx < x + ahead) & fv
    stalks = [Circle((cx, cy), cr) for cx, cy, cr in zip(fx[win], fy[win], fr[win], strict=True)]
    ax.add_collection(PatchCollection(stalks, color="green"))
    lc, wc = M.CHASSIS_SIZE[0] / 2, M.CHASSIS_SIZE[1] / 2
    corners = np.array([[lc, wc], [lc, -wc], [-lc, -wc], [-lc, wc]])
    c, sn = np.cos(yaw), np.sin(yaw)
    body = np.c_[x + c * corners[:, 0] - sn * corners[:, 1], y + sn * corners[:, 0] + c * corners[:, 1]]
    ax.add_patch(Polygon(body, color="tab:orange", alpha=0.8))
    ax.scatter(pts[~hit, 0], pts[~hit, 1], s=0.5, c="lightgrey")
    ax.scatter(pts[hit & ~soil, 0], pts[hit & ~soil, 1], s=2, c="red", label="LiDAR hits: stalks")
    ax.scatter(pts[soil, 0], pts[soil, 1], s=2, c="saddlebrown", label="LiDAR hits: soil")
    ax.set(xlim=(x - behind, x + ahead), ylim=(-2, 2), aspect="equal", xlabel="x (m)", ylabel="y (m)",
           title=f"robot at x = {x:.1f} m, {len(hit)} beams, {hit.sum()} returns")
    ax.legend(loc="upper right", fontsize=7)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(RESULTS))
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = CropRow(gt=True, planar=True)
    p = env.default_params.replace(soil_rms_slope_max_deg=5.0)
    obs, s = env.reset(jax.random.key(args.seed), p)
    g = PIDGains()
    step = jax.jit(lambda s, o, k: env.step(k, s, gt_pid(g, o, k), p))
    for t in range(args.steps):
        ts = step(s, obs, jax.random.key(t))
        s, obs = ts.state, ts.obs

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.3, 1]})
    draw_field(a0, env, s)
    draw_scan(a1, env, s, p)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "croprow_topdown.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
