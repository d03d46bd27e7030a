"""Top-down picture of a crop-row field with the robot and its LiDAR hits (matplotlib, CPU).

    python benchmarks/croprow_plot.py --out benchmarks/results

Draws one field (key `--seed`) after the GT PID has driven `--steps` control steps on the planar base:
left, the whole 120 m x 4 rows (squeezed); right, 9 m around the robot with stalks to scale, the chassis
footprint, the 1081 beams' hit points (red: stalks, brown: soil) and the beams' reach. Writes
`croprow_topdown.png` (< 500 KB).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_ag.algos.croprow_pid import PIDGains, gt_pid
from jaxrl_ag.envs.croprow import lidar as L
from jaxrl_ag.envs.croprow import mjcf as M
from jaxrl_ag.envs.croprow.env import CropRow


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    env = CropRow(gt=True, planar=True)
    p = env.default_params.replace(soil_rms_slope_max_deg=5.0)
    obs, s = env.reset(jax.random.key(args.seed), p)
    g = PIDGains()
    step = jax.jit(lambda s, o, k: env.step(k, s, gt_pid(g, o, k), p))
    for t in range(args.steps):
        ts = step(s, obs, jax.random.key(t))
        s, obs = ts.state, ts.obs
    x, y, z, yaw, pitch, roll = (float(a) for a in env.pose(s))
    rot = L.rotation(yaw, pitch, roll)
    origin, dirs = L.beam_rays(jnp.array([x, y, z]), rot, jnp.asarray(M.LIDAR_MOUNT, jnp.float32),
                               jnp.asarray(L.beam_angles()))
    r = np.asarray(env.scan(s, p))
    o, d = np.asarray(origin), np.asarray(dirs)
    pts = o[None] + r[:, None] * d
    hit = r < L.RANGE_MAX
    soil = hit & (pts[:, 2] < 1e-3)
    f = s.field
    fx, fy, fr, fv = (np.asarray(a) for a in (f.x, f.y, f.r, f.valid))

    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [1.3, 1]})
    a0.scatter(fx[fv], fy[fv], s=0.3, c="green")
    a0.plot([x], [y], "s", c="tab:orange", ms=5)
    a0.set(xlabel="x (m)", ylabel="y (m)", title=f"field: spacing {float(f.spacing):.2f} m, "
           f"{float(f.density):.1f} plants/m, soil RMS slope {np.degrees(float(f.rms_slope)):.1f} deg")
    win = (fx > x - 3) & (fx < x + 6) & fv
    for cx, cy, cr in zip(fx[win], fy[win], fr[win], strict=True):
        a1.add_patch(Circle((cx, cy), cr, color="green"))
    Lc, Wc = M.CHASSIS_SIZE[0] / 2, M.CHASSIS_SIZE[1] / 2
    corners = np.array([[Lc, Wc], [Lc, -Wc], [-Lc, -Wc], [-Lc, Wc]])
    c, sn = np.cos(yaw), np.sin(yaw)
    a1.add_patch(Polygon(np.c_[x + c * corners[:, 0] - sn * corners[:, 1], y + sn * corners[:, 0] + c * corners[:, 1]],
                         color="tab:orange", alpha=0.8))
    miss = ~hit
    a1.scatter(pts[miss, 0], pts[miss, 1], s=0.5, c="lightgrey")
    a1.scatter(pts[hit & ~soil, 0], pts[hit & ~soil, 1], s=2, c="red", label="LiDAR hits: stalks")
    a1.scatter(pts[soil, 0], pts[soil, 1], s=2, c="saddlebrown", label="LiDAR hits: soil")
    a1.set(xlim=(x - 3, x + 6), ylim=(-2, 2), aspect="equal", xlabel="x (m)", ylabel="y (m)",
           title=f"robot at x = {x:.1f} m, 1081 beams, {hit.sum()} returns")
    a1.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "croprow_topdown.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
