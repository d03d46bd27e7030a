"""Side-view video of the walker from MuJoCo's renderer (needs an OpenGL backend: MUJOCO_GL=egl works on a
GPU machine and, through Mesa, on a headless CPU box; MUJOCO_GL=osmesa needs libosmesa6).

    MUJOCO_GL=egl python benchmarks/walker/video.py --out benchmarks/results
    MUJOCO_GL=egl python benchmarks/walker/video.py --policy sine --seconds 4

Runs `AutoReset(make("walker"))` (MJX) for `--seconds` under the policy (`random`: uniform actions, the
episodes fall and restart; `sine`: an open-loop gait, hips and knees in antiphase; `actions`: an .npy of
shape (steps, 6), e.g. a trained policy's), then renders every `--every`-th control step by writing the
MJX qpos into Gymnasium's walker2d_v5.xml and looking from the side with Gymnasium's tracking camera
(walker2d_v5.py DEFAULT_CAMERA_CONFIG: distance 4, elevation -20, look-at z 1.15, following the torso).
Writes `walker_video.gif` (PIL, 320 x 240, real time by default).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

import jaxrl_ag  # noqa: E402
from benchmarks import RESULTS  # noqa: E402
from jaxrl_ag.core import AutoReset  # noqa: E402
from jaxrl_ag.envs import walker as W  # noqa: E402


def policy_actions(kind: str, steps: int, seed: int, path: str | None) -> np.ndarray:
    """(steps, 6) actions: thigh, leg, foot, thigh_left, leg_left, foot_left."""
    if kind == "random":
        return np.random.default_rng(seed).uniform(-1, 1, (steps, 6)).astype(np.float32)
    if kind == "sine":
        t = np.arange(steps)[:, None] * 0.008
        phase = np.array([0.0, 0.5, 0.0, np.pi, np.pi + 0.5, np.pi])  # left leg half a period behind
        amp = np.array([0.6, 0.5, 0.3, 0.6, 0.5, 0.3])
        return (amp * np.sin(2 * np.pi * 1.5 * t + phase)).astype(np.float32)
    a = np.load(path)
    if a.ndim != 2 or a.shape[1] != 6:
        raise ValueError(f"--actions must hold an array of shape (steps, 6), got {a.shape}")
    return np.resize(a.astype(np.float32), (steps, 6))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path(RESULTS))
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--policy", choices=("random", "sine", "actions"), default="random")
    ap.add_argument("--actions", default=None, help="an .npy of shape (steps, 6) for --policy actions")
    ap.add_argument("--every", type=int, default=4, help="render every n-th control step (4: 32 ms, real time)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--name", default="walker_video.gif")
    args = ap.parse_args(argv)
    if args.policy == "actions" and not args.actions:
        ap.error("--policy actions needs --actions PATH")
    import mujoco

    env, params = jaxrl_ag.make("walker")
    env = AutoReset(env)
    steps = int(round(args.seconds / 0.008))
    acts = jnp.asarray(policy_actions(args.policy, steps, args.seed, args.actions))

    @jax.jit
    def rollout(key):
        _, s = env.reset(key, params)

        def body(s, x):
            a, k = x
            ts = env.step(k, s, a, params)
            return ts.state, (ts.state.env_state.qpos, ts.done)

        return jax.lax.scan(body, s, (acts, jax.random.split(jax.random.fold_in(key, 1), steps)))[1]

    qpos, done = (np.asarray(x) for x in rollout(jax.random.key(args.seed)))
    print(f"{steps} control steps, {int(done.sum())} episode ends", flush=True)
    m = W.load_model(reference=True)
    m.vis.global_.offwidth, m.vis.global_.offheight = 320, 240
    d = mujoco.MjData(m)
    try:
        r = mujoco.Renderer(m, 240, 320)
    except Exception as e:  # no OpenGL context
        print(f"MuJoCo renderer unavailable here ({type(e).__name__}: {e}); set MUJOCO_GL=egl (a GPU box, or Mesa's "
              "EGL on a CPU box), or MUJOCO_GL=osmesa with libosmesa6 installed")
        return 1
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    cam.trackbodyid = 2  # DEFAULT_CAMERA_CONFIG of walker2d_v5.py
    cam.distance, cam.elevation, cam.azimuth = 4.0, -20.0, 90.0
    cam.lookat[:] = (0.0, 0.0, 1.15)
    frames = []
    for t in range(0, steps, args.every):
        d.qpos[:] = qpos[t]
        mujoco.mj_forward(m, d)
        r.update_scene(d, camera=cam)
        frames.append(r.render().copy())
    from PIL import Image

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / args.name
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=int(8 * args.every), loop=0, optimize=True)
    print(f"wrote {path} ({len(frames)} frames, {path.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
