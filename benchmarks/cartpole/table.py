"""The cartpole seed's table (`../shared/reference/seeds/002_*`, sec. 4-5), regenerated with our code.

Rows: the naive rule, policy gradient (REINFORCE with baseline), DQN, PPO and the enumeration MPC. Learned
methods: 16 seeds trained in one `jit(vmap(train))` with the library defaults, each final greedy policy
evaluated on `--episodes` episodes; references: `--episodes` episodes. Writes
`benchmarks/results/cartpole_table_<tag>.{md,json}`.

    python benchmarks/cartpole/table.py                 # CPU: takes a few minutes
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from benchmarks.training import DEFAULTS, run_ours  # noqa: E402
from jaxrl_ag.runs import evaluate_reference  # noqa: E402

SEED_TABLE = {  # mean return over 1000 episodes (100 for MPC) as the seed reports them
    "naive": 42.22,
    "pg": 141.91,
    "dqn": 88.90,
    "ppo": None,
    "mpc": 500.0,
}
LABELS = {"naive": "naive (push toward the lean)", "pg": "policy gradient (REINFORCE + baseline)",
          "dqn": "DQN (dueling double, replay, target net)", "ppo": "PPO", "mpc": "MPC (2^10 enumeration)"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seeds", type=int, default=16)
    p.add_argument("--out", default=RESULTS)
    p.add_argument("--tag", default=None)
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    device = jax.devices()[0].device_kind
    tag = args.tag or device.replace(" ", "_")
    md_path = os.path.join(args.out, f"cartpole_table_{tag}.md")
    if os.path.exists(md_path) and not args.overwrite:
        p.error(f"{md_path} exists; pass --overwrite or another --tag")

    rows = {}
    for name in ("naive", "mpc"):
        r = evaluate_reference("cartpole", name, episodes=args.episodes)
        rows[name] = {"mean": r["eval_return_mean"], "std": r["eval_return_std"], "min": r["min_return"],
                      "episodes": r["eval_episodes"], "wall_s": r["wall_s"]}
        print(name, rows[name], flush=True)
    for name in ("pg", "dqn", "ppo"):
        algo, cfg = DEFAULTS[name]
        t = time.perf_counter()
        r = run_ours(name, algo, cfg, args.seeds, args.episodes)
        key = f"eval{args.episodes}"
        rows[name] = {"mean": r[f"{key}_mean"], "seeds_ge_475": r[f"{key}_seeds_ge_475"], "seeds": args.seeds,
                      "episodes_per_seed": args.episodes, "env_steps_per_seed": r["env_steps"],
                      "train_s": r["total_s"], "wall_s": round(time.perf_counter() - t, 2)}
        print(name, rows[name], flush=True)

    lines = [f"# CartPole-v1: the seed's table regenerated ({device}, jax {jax.__version__})", "",
             "| method | seed's mean return | ours: mean return | ours: seeds >= 475 | env steps / seed | "
             "train s (16 seeds, compile incl.) |", "|---|---|---|---|---|---|"]
    for name in ("naive", "pg", "dqn", "ppo", "mpc"):
        r = rows[name]
        seed_val = SEED_TABLE[name]
        seed_txt = "-" if seed_val is None else f"{seed_val:.2f}"
        if "seeds" in r:
            ours = f"{r['mean']:.1f}"
            solved = f"{r['seeds_ge_475']}/{r['seeds']}"
            steps, train = f"{r['env_steps_per_seed']:,}", f"{r['train_s']:.1f}"
        else:
            ours = f"{r['mean']:.2f} +- {r['std']:.2f} (min {r['min']:.0f})"
            solved, steps, train = "-", "0", "-"
        lines.append(f"| {LABELS[name]} | {seed_txt} | {ours} | {solved} | {steps} | {train} |")
    lines += ["", f"Learned methods: {args.seeds} seeds trained in one jit(vmap(train)), each final greedy policy "
              f"evaluated on {args.episodes} episodes; references: {args.episodes} episodes. "
              "Regenerate: `python benchmarks/cartpole/table.py`."]
    os.makedirs(args.out, exist_ok=True)
    with open(md_path, "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(md_path[:-3] + ".json", "w") as f:
        json.dump({"device": device, "jax": jax.__version__, "rows": rows}, f, indent=1)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
