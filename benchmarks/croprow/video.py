"""Short video of the crop-row robot from MuJoCo's renderer (needs an OpenGL backend: MUJOCO_GL=egl on a GPU
machine, or OSMesa on a headless CPU box; without either MuJoCo cannot create a context and this script says so).

    MUJOCO_GL=egl python benchmarks/croprow/video.py --out benchmarks/results
    apt-get install libosmesa6 && MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa python benchmarks/croprow/video.py

Drives the wheeled robot with the GT PID for `--seconds` on one field, exports the scene once with
`CropRow.to_mjcf` (the robot as a free body), and renders a chase-camera frame per control step by
writing the robot's pose into qpos. Writes `croprow_video.gif` (PIL; ~10 fps, 320 x 240) or, without PIL,
`croprow_video_frames.npz`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

from benchmarks import RESULTS  # noqa: E402
from jaxrl_ag.algos.croprow_pid import PIDGains, gt_pid  # noqa: E402
from jaxrl_ag.envs.croprow.env import CropRow  # noqa: E402
from jaxrl_ag.envs.croprow.mjcf import _quat_zyx  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=Path(RESULTS))
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    import mujoco

    env = CropRow(gt=True, planar=False)
    p = env.default_params
    obs, s = env.reset(jax.random.key(args.seed), p)
    g = PIDGains()
    step = jax.jit(lambda s, o, k: env.step(k, s, gt_pid(g, o, k), p))
    poses = []
    for t in range(int(args.seconds / 0.1)):
        ts = step(s, obs, jax.random.key(t))
        s, obs = ts.state, ts.obs
        poses.append([float(a) for a in env.pose(s)])
    m = mujoco.MjModel.from_xml_string(env.to_mjcf(s).replace('<worldbody>', '<visual><global offwidth="320" '
                                                                 'offheight="240"/></visual><worldbody>', 1))
    d = mujoco.MjData(m)
    try:
        r = mujoco.Renderer(m, 240, 320)
    except Exception as e:  # no OpenGL context (headless without EGL/OSMesa)
        print(f"MuJoCo renderer unavailable here ({type(e).__name__}: {e}); set MUJOCO_GL=egl on a GPU box, "
              "or MUJOCO_GL=osmesa with libosmesa6 installed")
        return 1
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation, cam.azimuth = 2.5, -25.0, 180.0
    frames = []
    for x, y, z, yaw, pitch, roll in poses:
        d.qpos[:3] = (x, y, z)
        d.qpos[3:7] = _quat_zyx(yaw, pitch, roll)
        mujoco.mj_forward(m, d)
        cam.lookat[:] = (x + 0.8, y, 0.3)
        r.update_scene(d, cam)
        frames.append(r.render().copy())
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        from PIL import Image

        imgs = [Image.fromarray(f).convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for f in frames]
        path = args.out / "croprow_video.gif"
        imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=100, loop=0, optimize=True)
    except ImportError:
        path = args.out / "croprow_video_frames.npz"
        np.savez_compressed(path, frames=np.stack(frames))
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} KB, {len(frames)} frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
