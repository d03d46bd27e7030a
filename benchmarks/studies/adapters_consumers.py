"""Third-party trainers on the jaxrl_ag adapters, each for a short but real budget.

    python benchmarks/studies/adapters_consumers.py            # writes benchmarks/results/adapters_consumers.txt
    python benchmarks/studies/adapters_consumers.py --quick    # tiny budgets (smoke run)

- Stable-Baselines3 PPO on `to_gymnasium(cartpole)` (single env, NumPy), evaluated on 10 episodes.
- Gymnasium vector throughput: `to_gymnasium(cartpole, num_envs=N)` against Gymnasium's own
  `make_vec("CartPole-v1", N, "sync")`, random actions.
- rejax PPO on `to_gymnax(cartpole)`, fully jitted; rejax's own evaluation (128 episodes).
- brax PPO on `to_brax(cartpole-continuous)`; brax's own evaluation.

Wall times include compilation (reported separately where the library allows). CartPole's maximum
return is 500.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

import jaxrl_ag  # noqa: E402
from benchmarks import RESULTS as RESULTS_DIR  # noqa: E402
from jaxrl_ag.core.adapters import to_brax, to_gymnasium, to_gymnax  # noqa: E402

RESULTS = Path(RESULTS_DIR) / "adapters_consumers.txt"


def sb3_ppo(total: int) -> dict:
    import stable_baselines3
    import torch

    torch.set_num_threads(1)
    env, params = jaxrl_ag.make("cartpole")
    adapter = to_gymnasium(env, params=params, seed=0)
    t0 = time.perf_counter()
    model = stable_baselines3.PPO("MlpPolicy", adapter, seed=0, device="cpu", verbose=0)
    model.learn(total)
    train_s = time.perf_counter() - t0
    returns = []
    for ep in range(10):
        obs, _ = adapter.reset(seed=1000 + ep)
        done, ret = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, r, term, trunc, _ = adapter.step(action)
            ret += r
            done = term or trunc
        returns.append(ret)
    return {
        "budget": f"{total} env steps (SB3 PPO defaults: n_steps=2048, batch 64, 10 epochs)",
        "wall_s": train_s,
        "env_steps_per_s": total / train_s,
        "eval": f"return {np.mean(returns):.1f} +- {np.std(returns):.1f} over 10 episodes",
    }


def vector_throughput(num_envs: int, steps: int) -> dict:
    import gymnasium

    env, params = jaxrl_ag.make("cartpole")
    ours = to_gymnasium(env, num_envs=num_envs, params=params, seed=0)
    ref = gymnasium.make_vec("CartPole-v1", num_envs=num_envs, vectorization_mode="sync")
    out = {}
    for label, vec in (("jaxrl_ag", ours), ("gymnasium_sync", ref)):
        vec.reset(seed=0)
        vec.action_space.seed(0)
        vec.step(vec.action_space.sample())  # compile
        t0 = time.perf_counter()
        for _ in range(steps):
            vec.step(vec.action_space.sample())
        dt = time.perf_counter() - t0
        out[label] = num_envs * steps / dt
    ref.close()
    return {
        "budget": f"{steps} vector steps x {num_envs} envs, random actions",
        "env_steps_per_s": f"jaxrl_ag {out['jaxrl_ag']:.0f}, gymnasium sync {out['gymnasium_sync']:.0f}",
    }


def rejax_ppo(total: int) -> dict:
    from rejax import PPO

    env, params = jaxrl_ag.make("cartpole")
    gx = to_gymnax(env, params)
    algo = PPO.create(
        env=gx,
        env_params=gx.default_params,
        total_timesteps=total,
        num_envs=16,
        num_steps=128,
        num_epochs=4,
        num_minibatches=4,
        learning_rate=2.5e-3,
        eval_freq=max(total // 4, 2048),
    )
    train = jax.jit(algo.train)
    t0 = time.perf_counter()
    compiled = train.lower(jax.random.PRNGKey(0)).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    _, (lengths, returns) = compiled(jax.random.PRNGKey(0))
    returns = np.asarray(jax.block_until_ready(returns))
    run_s = time.perf_counter() - t0
    curve = ", ".join(f"{r:.1f}" for r in returns.mean(axis=1))
    return {
        "budget": f"{total} env steps, 16 envs x 128 steps, 4 epochs x 4 minibatches, lr 2.5e-3",
        "compile_s": compile_s,
        "wall_s": run_s,
        "env_steps_per_s": total / run_s,
        "eval": f"mean return of 128 episodes at each evaluation: {curve}",
    }


def brax_ppo(total: int) -> dict:
    from brax.training.agents.ppo import train as ppo

    env, params = jaxrl_ag.make("cartpole-continuous")
    brax_env = to_brax(env, params)
    times, curve = [time.perf_counter()], []

    def progress(step, metrics):
        times.append(time.perf_counter())
        curve.append((step, float(metrics["eval/episode_reward"])))

    ppo.train(
        environment=brax_env,
        num_timesteps=total,
        episode_length=brax_env.episode_length,
        num_envs=64,
        batch_size=64,
        unroll_length=16,
        num_minibatches=4,
        num_updates_per_batch=4,
        learning_rate=3e-3,
        entropy_cost=1e-3,
        discounting=0.99,
        num_evals=5,
        num_eval_envs=32,
        seed=0,
        progress_fn=progress,
    )
    wall = times[-1] - times[0]
    return {
        "budget": f"{total} env steps, 64 envs, unroll 16, 4 minibatches x 4 updates, episode_length 500",
        "wall_s": wall,
        "eval": "eval/episode_reward (32 envs) by step: " + ", ".join(f"{s}: {r:.1f}" for s, r in curve),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets (smoke run)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    q = args.quick
    runs = {
        "Stable-Baselines3 PPO on to_gymnasium('cartpole')": lambda: sb3_ppo(2048 if q else 40_960),
        "Gymnasium vector env throughput (cartpole)": lambda: vector_throughput(64, 50 if q else 1000),
        "rejax PPO on to_gymnax('cartpole')": lambda: rejax_ppo(8192 if q else 200_000),
        "brax PPO on to_brax('cartpole-continuous')": lambda: brax_ppo(8192 if q else 300_000),
    }
    lines = [
        f"# benchmarks/studies/adapters_consumers.py{' --quick' if q else ''}  ({time.strftime('%Y-%m-%d %H:%M:%S')})",
        f"# {platform.platform()}, python {platform.python_version()}, {os.cpu_count()} CPU cores, "
        f"jax {jax.__version__} ({jax.default_backend()})",
        "# " + ", ".join(f"{p} {version(p)}" for p in ("gymnasium", "gymnax", "rejax", "brax", "stable-baselines3")),
        "",
    ]
    print("\n".join(lines), flush=True)
    for title, fn in runs.items():
        t0 = time.perf_counter()
        result = fn()
        block = [f"## {title}", f"total_s: {time.perf_counter() - t0:.1f}"]
        for k, v in result.items():
            block.append(f"{k}: {v:.1f}" if isinstance(v, float) else f"{k}: {v}")
        block.append("")
        print("\n".join(block), flush=True)
        lines += block
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
