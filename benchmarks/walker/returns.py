"""Random-action episode returns of the walker against Gymnasium's Walker2d-v5 on the same episodes.

`--episodes` envs of `AutoReset(make("walker"))` start from our resets and take uniform random actions for
`--steps` control steps (jitted scan); each env's first episode is then replayed in Gymnasium
(tests/walker_reference.py: MuJoCo C, float64, the default solver) from the same initial qpos/qvel with the
same actions. Common random numbers: both sides see the same starts and actions, so the comparison is not
swamped by the return's spread (std ~5.7 around a mean ~1.6 over random episodes). Reports both means, their
relative difference (tests/test_walker.py asserts <= 5% on 100 episodes), the share of episodes ending on
the same step and the per-episode differences.

    python benchmarks/walker/returns.py --out benchmarks/results            # CPU, minutes
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests"))

import jaxrl_ag  # noqa: E402
from jaxrl_ag.core import AutoReset  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=100, help="control steps run (random episodes last 7-70)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    import walker_reference as ref

    env, params = jaxrl_ag.make("walker")
    env = AutoReset(env)
    b, n = args.episodes, args.steps
    actions = np.random.default_rng(args.seed).uniform(-1, 1, (n, b, 6)).astype(np.float32)

    @jax.jit
    def run(key, actions):
        _, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(key, b), params)

        def body(s, x):
            a, k = x
            ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k, b), s, a, params)
            return ts.state, (ts.reward, ts.done)

        keys = jax.random.split(jax.random.fold_in(key, 1), n)
        return s.env_state.qpos, s.env_state.qvel, jax.lax.scan(body, s, (actions, keys))[1]

    t0 = time.perf_counter()
    q0, v0, (reward, done) = jax.block_until_ready(run(jax.random.key(args.seed), actions))
    wall = time.perf_counter() - t0
    reward, done = np.asarray(reward), np.asarray(done)
    ended = done.any(0)
    length = np.where(ended, done.argmax(0) + 1, n)
    ret = (reward * (np.arange(n)[:, None] < length[None])).sum(0)
    g_ret, g_len, g_term = ref.episodes(np.asarray(q0), np.asarray(v0), [actions[:, i] for i in range(b)])
    diff = ret - g_ret
    res = {"device": jax.devices()[0].device_kind, "jax": jax.__version__, "episodes": b, "steps": n,
           "seed": args.seed, "all_ended": bool(ended.all()), "gymnasium_all_terminated": bool(g_term.all()),
           "mean_return": float(ret.mean()), "gymnasium_mean_return": float(g_ret.mean()),
           "relative_difference": float(abs(ret.mean() - g_ret.mean()) / abs(g_ret.mean())),
           "return_std": float(ret.std()), "gymnasium_return_std": float(g_ret.std()),
           "mean_length": float(length.mean()), "gymnasium_mean_length": float(g_len.mean()),
           "same_length_share": float((length == g_len).mean()),
           "abs_return_diff_median": float(np.median(np.abs(diff))), "abs_return_diff_max": float(np.abs(diff).max()),
           "ours_wall_s_with_compile": wall}
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, f"walker_returns_{res['device'].replace(' ', '_')}.json")
    with open(path, "w") as fh:
        json.dump(res, fh, indent=1)
    print(json.dumps(res, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
