"""The crop-row PID references over held-out fields: completion, distance as the thesis's Table 1 reports it,
and how the episodes ended, for `croprow-gt` and `croprow` on 120 m rows and on the thesis's 57.5 m test rows.

    python benchmarks/croprow/pid_table.py --out benchmarks/results                  # wheeled MJX robot (CPU)
    python benchmarks/croprow/pid_table.py --out /tmp/pid --episodes 4 --planar      # smoke, < 2 min on a CPU
    python benchmarks/croprow/pid_table.py --out DIR --settings all                   # the harder fields

Each row is what `jaxrl-ag baseline ENV pid --episodes N --seed S` evaluates (`runs.evaluate_reference`: the
same `evaluate` call, fields drawn from `key(S)`), with each episode's collision cause kept as well. Writes
`croprow_pid_<tag>.json` and `.md` to `--out` (tag: `cpu-2core` by default).

`--settings` (names of `SETTINGS`, or `all`) evaluates instead the harder fields of `CropRowParams`, each on
held-out fields: `--episodes` episodes of 120 m rows (`--envs` default `croprow-gt,croprow`) from
`field.eval_key(0)` (a key range training never draws), the same fields under every setting, reporting
completion, distances, collisions by cause, the mean over episodes of each episode's mean |lateral error| and
mean forward speed. Writes `croprow_pid_fields_<tag>.json` and `.md`.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root

from jaxrl_ag.algos.baselines import make_reference  # noqa: E402
from jaxrl_ag.algos.common.evaluate import evaluate  # noqa: E402
from jaxrl_ag.core.registry import make, spec  # noqa: E402
from jaxrl_ag.envs.croprow.env import CAUSES  # noqa: E402
from jaxrl_ag.envs.croprow.field import eval_key  # noqa: E402

ENVS = ("croprow-gt", "croprow", "croprow-gt-57.5m", "croprow-57.5m")
INFO = ("completion", "row_distance", "distance", "collision_cause", "mean_abs_lateral_error", "mean_speed")
# The harder fields (`make` overrides; docs/envs/croprow.md "Harder fields"): the thesis's rotated rows
# (sec. 4.6, +-15 deg), curved rows (2 sinusoids of amplitude <= 0.25 m and wavelength 20-60 m: slope <= 0.157),
# 20 % of each row in gaps of 0.3-1.5 m, 2 weeds per m of lane, LiDAR noise 2 cm and 10 % dropout, corn, and
# all but corn at once.
SETTINGS = {
    "default": {},
    "heading15": {"heading_offset_max_deg": 15.0},
    "curvature": {"curvature_amp_max": 0.25},
    "gaps": {"gap_fraction": 0.2},
    "weeds": {"weed_density": 2.0},
    "noise": {"lidar_noise_std": 0.02, "lidar_dropout": 0.1},
    "corn": {"crop": "corn"},
    "combined": {"heading_offset_max_deg": 15.0, "curvature_amp_max": 0.25, "gap_fraction": 0.2, "weed_density": 2.0,
                 "lidar_noise_std": 0.02, "lidar_dropout": 0.1},  # every harder setting but corn at once
}


def pid_row(name: str, episodes: int, seed: int, key: jax.Array | None = None, **overrides) -> dict:
    """The `pid` reference of env `name` over `episodes` episodes from `key(seed)` (or `key`): figures and end
    causes."""
    env, params = make(name, **overrides)
    ref = make_reference(name, "pid", env, params)
    t0 = time.perf_counter()
    res = jax.jit(lambda k: evaluate(env, params, ref.act, ref.act_params, k, episodes, use_state=ref.use_state,
                                     final_info=INFO))(jax.random.key(seed) if key is None else key)
    info = {k: np.asarray(v) for k, v in jax.block_until_ready(res.final_info).items()}
    returns, lengths = np.asarray(res.returns), np.asarray(res.lengths)
    cause, completed = info["collision_cause"].astype(int), info["completion"] > 0.5
    return {"env": name, "row_length_m": env.unwrapped.row_length, "planar": env.unwrapped.planar,
            "lidar_mode": env.unwrapped.lidar_mode, "episodes": episodes, "seed": seed,
            "completion_rate": float(info["completion"].mean()),
            "mean_row_distance_m": float(info["row_distance"].mean()),
            "mean_distance_m": float(info["distance"].mean()), "eval_return_mean": float(returns.mean()),
            "mean_abs_lateral_error_m": float(info["mean_abs_lateral_error"].mean()),
            "mean_speed_m_s": float(info["mean_speed"].mean()),
            "mean_length_steps": float(lengths.mean()), "max_steps": int(params.max_steps),
            "time_limited": int(((cause == 0) & ~completed).sum()),  # neither row end nor collision
            "causes": {c: int((cause == i).sum()) for i, c in enumerate(CAUSES) if c != "none"},
            "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--envs", default=",".join(ENVS))
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0, help="the CLI's `baseline --seed` (default 0)")
    ap.add_argument("--planar", action="store_true", help="the kinematic planar base instead of the MJX robot")
    ap.add_argument("--tag", default="cpu-2core")
    ap.add_argument("--settings", default="", help=f"harder-field settings ({', '.join(SETTINGS)}) or 'all'")
    ap.add_argument("--lidar-mode", default=None, help="the LiDAR kernel (default: the env's "
                    "'auto': 'atomic' on an NVIDIA GPU, 'tiered' elsewhere)")
    args = ap.parse_args(argv)
    overrides = {"planar": True} if args.planar else {}
    if args.lidar_mode:
        overrides["lidar_mode"] = args.lidar_mode
    if args.settings:
        return fields_table(args, overrides)
    dev = jax.devices()[0]
    res = {"device": getattr(dev, "device_kind", dev.platform), "jax": jax.__version__, "rows": []}
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f"croprow_pid_{args.tag}{'_planar' if args.planar else ''}"
    for name in filter(None, args.envs.split(",")):
        spec(name)  # ValueError for an unknown name, before any work
        row = pid_row(name, args.episodes, args.seed, **overrides)
        res["rows"].append(row)
        print(row, flush=True)
        stem.with_suffix(".json").write_text(json.dumps(res, indent=1))
    lines = [f"# Crop-row PID references ({res['device']}, jax {res['jax']})", "",
             f"`python benchmarks/croprow/pid_table.py --out DIR{' --planar' if args.planar else ''}`; each row "
             f"equals `jaxrl-ag baseline ENV pid --episodes {args.episodes} --seed {args.seed}`"
             f"{' (with planar=True)' if args.planar else ''}.", "",
             "| env | observation | row m | episodes | completion | mean distance m (Table 1's: reached along "
             "the row) | mean travelled m (from the start) | ended by (lateral / tilt / stall / contact) | time "
             "limit | wall s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        lines.append(f"| `{r['env']}` | {_observation(r)} | {r['row_length_m']:g} | {_outcome_cells(r)} | "
                     f"{r['wall_s']:.0f} |")
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def _observation(r: dict) -> str:
    return "ground truth" if "-gt" in r["env"] else f"LiDAR ({r['lidar_mode']})"


def _outcome_cells(r: dict) -> str:
    """Both tables' cells from episodes to the time-limit count, for one result row."""
    c = r["causes"]
    return (f"{r['episodes']} | {r['completion_rate']:.2f} | {r['mean_row_distance_m']:.1f} | "
            f"{r['mean_distance_m']:.1f} | {c['lateral']} / {c['tilt']} / {c['stall']} / {c['contact']} | "
            f"{r['time_limited']}")


def fields_markdown(res: dict, flags: str) -> str:
    """The `--settings` table of `res` (the JSON it writes) as markdown; `flags` the command's flags."""
    lines = [f"# Crop-row PID references on harder held-out fields ({res['device']}, jax {res['jax']})", "",
             f"`python benchmarks/croprow/pid_table.py --out DIR {flags}`: fields from `eval_key(0)`.", "",
             "| setting | env | observation | episodes | completion | mean distance m (reached) | mean travelled m | "
             "ended by (lateral / tilt / stall / contact) | time limit | mean abs lateral error m | mean speed m/s "
             "| wall s |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        lines.append(f"| {r['setting']} | `{r['env']}` | {_observation(r)} | {_outcome_cells(r)} | "
                     f"{r['mean_abs_lateral_error_m']:.4f} | {r['mean_speed_m_s']:.2f} | {r['wall_s']:.0f} |")
    return "\n".join(lines) + "\n"


def fields_table(args, overrides: dict) -> int:
    """The `--settings` table: each setting x env on the held-out fields of `eval_key(0)`."""
    names = list(SETTINGS) if args.settings == "all" else args.settings.split(",")
    for n in names:
        if n not in SETTINGS:
            raise ValueError(f"unknown setting {n!r}; valid: {', '.join(SETTINGS)}, all")
    envs = [e for e in args.envs.split(",") if e] if args.envs != ",".join(ENVS) else ["croprow-gt", "croprow"]
    dev = jax.devices()[0]
    res = {"device": getattr(dev, "device_kind", dev.platform), "jax": jax.__version__,
           "fields": "eval_key(0) = fold_in(key(EVAL_SEED_BASE), 0)", "rows": []}
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / f"croprow_pid_fields_{args.tag}{'_planar' if args.planar else ''}"
    for setting in names:
        for name in envs:
            spec(name)
            row = pid_row(name, args.episodes, -1, key=eval_key(0), **SETTINGS[setting], **overrides)
            row["setting"], row["overrides"], row["seed"] = setting, SETTINGS[setting], "eval_key(0)"
            res["rows"].append(row)
            print(row, flush=True)
            stem.with_suffix(".json").write_text(json.dumps(res, indent=1))
    md = fields_markdown(res, f"--settings {args.settings} --episodes {args.episodes}"
                              f"{' --planar' if args.planar else ''}")
    stem.with_suffix(".md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
