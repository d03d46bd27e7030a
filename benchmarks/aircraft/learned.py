"""The aircraft's learned pilot, trained over the reset distribution and flown on the eight named scenarios
and the mass/drag/thrust sweep beside the pursuit pilot.

`--algo ppo` (default): `ppo.Config.PRESETS["aircraft"]`, a correction to the lead-pursuit pilot (the env's
`pursuit_assist`). `--algo td3|ddpg`: `TD3Config.PRESETS["aircraft"]`, a pilot flying alone. Trains `--seeds`
seeds on the env's training scenarios (its reset distribution, which contains every named scenario's
conditions but never the exact ones), then flies every seed's deterministic policy on every (perturbation x
scenario) pair with `fly_all` of `benchmarks/aircraft/scenarios.py` (the same episodes, costs and capture rule
as the MPC and pursuit rows). Writes `aircraft_learned_<tag>.json/.md` and the best seed's policy (lowest
summed nominal cost among the seeds with the most captures) as `aircraft_<algo>_<tag>.msgpack` + `.json`
(`jaxrl_ag.algos.common.policy_file`) to `--out`; `aircraft/scenarios.py --learned STEM` and
`aircraft/capacity.py --learned STEM` read it.

    python benchmarks/aircraft/learned.py --smoke                               # CPU, seconds
    python benchmarks/aircraft/learned.py --seeds 1                             # CPU, 2.5-6 minutes
    python benchmarks/aircraft/learned.py --seeds 1 --set gamma=0.995           # a config field overridden
    python benchmarks/aircraft/learned.py --seeds 5 --vmap-seeds --num-envs 256 --total-steps 5120000 \
        --time-limit-s 480                                                       # GPU
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys

import jax
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from benchmarks.train_chunks import add_set_argument, parse_set  # noqa: E402

PURSUIT_SUM, MPC_SUM = 754.5, 786.5  # the reference rows' summed nominal cost (aircraft_mpc_cpu-2core.md)


def make_policy(algo: str, cfg):
    """`policy(policy_params, env_params, env_state, key) -> action` flying from the env state."""
    from jaxrl_ag.algos import get
    from jaxrl_ag.envs.aircraft.env import observation

    act = get(algo).make_act(cfg)
    return lambda pp, p, s, key: act(pp, observation(s, p), key)


def fly(algo, cfg, policy_params, smoke: bool):
    """Totals of every (perturbation x scenario) episode for one seed's policy: numpy dict (perts, names)."""
    from benchmarks.aircraft.scenarios import fly_all
    from jaxrl_ag.envs.aircraft import scenarios as sc
    from jaxrl_ag.envs.aircraft.env import AircraftEnv

    env = AircraftEnv()
    # the training env's settings (a pursuit-assisted pilot flies with the pursuit pilot under it),
    # with the reward in the pilot model's own units
    base = env.default_params.replace(**{**cfg.env_params, "reward_scale": 1.0})
    perts = sc.PERTURBATIONS[:2] if smoke else sc.PERTURBATIONS
    params_list = [sc.perturbed(base, o) for _, o in perts]
    policy = make_policy(algo, cfg)
    out, wall = fly_all(env, "learned", params_list, sc.SCENARIO_NAMES, None, 200 if smoke else int(base.max_steps),
                        policy=lambda p, s, k: policy(policy_params, p, s, k))
    return {k: v for k, v in out.items() if k != "rec"}, wall, [label for label, _ in perts]


def main() -> None:
    from benchmarks.train_chunks import train_seeds
    from jaxrl_ag.algos import ddpg, ppo
    from jaxrl_ag.algos.common.policy_file import save_policy
    from jaxrl_ag.envs.aircraft import scenarios as sc

    ap = argparse.ArgumentParser()
    ap.add_argument("--algo", choices=["ppo", "td3", "ddpg"], default="ppo",
                    help="ppo: its aircraft preset, a correction to the pursuit pilot; td3/ddpg: TD3's "
                         "aircraft preset, flying alone")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--num-envs", type=int, default=None)
    ap.add_argument("--total-steps", type=int, default=None)
    ap.add_argument("--updates-per-iter", type=int, default=None)
    ap.add_argument("--buffer-size", type=int, default=None)
    ap.add_argument("--time-limit-s", type=float, default=0.0, help="stop training before this; 0: none")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--vmap-seeds", action="store_true",
                    help="train the seeds in one vmap (default: one after another; see train_chunks.train_seeds)")
    add_set_argument(ap)
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--tag", default=None)
    args = ap.parse_args()
    over = {k: v for k, v in {"num_envs": args.num_envs, "total_steps": args.total_steps,
                               "updates_per_iter": args.updates_per_iter, "buffer_size": args.buffer_size}.items()
            if v is not None}
    over.update(parse_set(ap, args.set))
    preset = (ppo.Config if args.algo == "ppo" else ddpg.TD3Config).PRESETS["aircraft"]
    over["env_params"] = {**preset.get("env_params", {}), **over.get("env_params", {})}
    if args.algo == "ppo":
        if {"updates_per_iter", "buffer_size"} & set(over):
            ap.error("--updates-per-iter and --buffer-size are TD3/DDPG settings")
        if args.smoke:
            over = {**over, "num_envs": 4, "num_steps": 16, "total_steps": 320, "num_logs": 5, "num_minibatches": 2,
                    "update_epochs": 1}
        cfg = ppo.Config(env="aircraft", **{**preset, **over})
    else:
        if args.smoke:
            over = {**over, "num_envs": 4, "total_steps": 2_000, "learning_starts": 200, "buffer_size": 2_000,
                    "batch_size": 32, "updates_per_iter": 2, "num_logs": 5}
        cls = ddpg.TD3Config if args.algo == "td3" else ddpg.DDPGConfig
        cfg = cls(env="aircraft", **{**preset, **over})
    device = jax.devices()[0].device_kind
    tag = args.tag or ("cpu-2core" if device == "cpu" and (os.cpu_count() or 0) <= 2 else device.replace(" ", "_"))
    tag += "_smoke" if args.smoke else ""
    t = train_seeds(args.algo, cfg, args.seeds, args.seed, args.time_limit_s, log=lambda m: print(m, flush=True),
                    sequential=not args.vmap_seeds)
    print(f"trained {args.seeds} seeds x {t['env_steps']} env steps in {t['train_s']:.1f} s "
          f"(+{t['compile_s']:.1f} s compile)", flush=True)
    per_seed, walls = [], []
    for i in range(args.seeds):
        pp = jax.tree.map(lambda x, i=i: x[i], t["state"].params)
        out, wall, labels = fly(args.algo, cfg, pp, args.smoke)
        per_seed.append(out)
        walls.append(wall)
        print(f"seed {i}: nominal sum {out['total_cost'][0].sum():.1f}, captures {int(out['captured'].sum())}/"
              f"{out['captured'].size}", flush=True)
    score = [(-int(o["captured"].sum()), float(o["total_cost"][0].sum())) for o in per_seed]
    best = min(range(args.seeds), key=lambda i: score[i])
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, f"aircraft_{args.algo}_{tag}")
    b = per_seed[best]
    names = sc.SCENARIO_NAMES
    row = {n: {"cost": round(float(b["total_cost"][0, j]), 2), "captured": bool(b["captured"][0, j]),
               "steps": int(b["steps"][0, j])} for j, n in enumerate(names)}
    save_policy(stem, args.algo, cfg, jax.tree.map(lambda x: x[best], t["state"].params),
                {"best_seed": best, "nominal": row, "captures": f"{int(b['captured'].sum())}/{b['captured'].size}",
                 "command": shlex.join(sys.argv), "seed": args.seed})
    lines = [f"# Aircraft learned pilot ({args.algo}, {device}, jax {jax.__version__})", "",
             f"{args.seeds} seeds x {t['env_steps']} env steps, trained in {t['train_s']:.1f} s (+{t['compile_s']:.1f}"
             f" s compile). Goal: summed nominal cost below pursuit ({PURSUIT_SUM}) and MPC ({MPC_SUM}), 80/80 "
             "captures over scenarios x sweep.", "",
             "| seed | nominal cost sum | captures (scenarios x sweep) | " + " | ".join(names) + " |",
             "|---|---:|---:|" + "---:|" * len(names)]
    for i, o in enumerate(per_seed):
        cells = [f"{o['total_cost'][0, j]:.1f}{'' if o['captured'][0, j] else '*'}" for j in range(len(names))]
        lines.append(f"| {i}{' (best)' if i == best else ''} | {o['total_cost'][0].sum():.1f} | "
                     f"{int(o['captured'].sum())}/{o['captured'].size} | " + " | ".join(cells) + " |")
    lines += ["", "* = not captured. Best seed's policy: "
              f"`{os.path.basename(stem)}.msgpack`. Regenerate: `python benchmarks/aircraft/learned.py "
              f"{shlex.join(sys.argv[1:])}`."]
    with open(os.path.join(args.out, f"aircraft_learned_{tag}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, f"aircraft_learned_{tag}.json"), "w") as f:
        json.dump({"device": device, "jax": jax.__version__, "args": vars(args), "env_steps": t["env_steps"],
                   "train_s": t["train_s"], "compile_s": t["compile_s"], "best_seed": best, "perturbations": labels,
                   "per_seed": [jax.tree.map(lambda x: np.asarray(x).tolist(), o) for o in per_seed]}, f)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
