"""The greenhouse's learned row: TD3 (or DDPG) trained over randomised seasons, evaluated on held-out years.

Trains `--seeds` seeds at once (one vmapped, jitted run) with `TD3Config.PRESETS["greenhouse"]` (every reset
draws a training weather year, prices and planted crop; the reward credits crop growth when it happens),
then runs every seed's deterministic policy over full seasons of the held-out weather years
(`randomization.EVAL_WEATHER_YEARS`, never drawn in training) at the base prices, beside the grower recipe on
the same years. Writes `greenhouse_learned_<tag>.json/.md` and the best seed's policy (by net profit on the
held-out years) as `greenhouse_<algo>_<tag>.msgpack` + `.json` (its config) to `--out`; `load_policy` reads
them back (`jaxrl_ag.algos.common.policy_file.load_policy`) and `evaluate_policy` reproduces the row
(`benchmarks/greenhouse/table.py --learned STEM`).

    python benchmarks/greenhouse/learned.py --smoke                      # CPU, tiny sizes, seconds
    python benchmarks/greenhouse/learned.py --seeds 1 --total-steps 300000 --eval-years 4   # CPU, minutes
    python benchmarks/greenhouse/learned.py --seeds 5 --num-envs 128 --total-steps 3000000 \\
        --updates-per-iter 16 --humidity-cost 0 0.4                        # GPU

`--humidity-cost` takes one value per setting (0: the source's reward; 0.4 = economics.HUMIDITY_COST_ON:
every hour above 95 % RH costs more than any hour can earn); each setting trains its own seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from benchmarks.train_chunks import add_set_argument, parse_set  # noqa: E402

TARGET_PROFIT_X = 1.2  # the learned net profit's goal, x the recipe's on the same years
TARGET_CUM_FW = 44.46  # kg m^-2, the source's DDPG (Table III)


def make_config(algo: str, humidity_cost: float, unroll: bool, **overrides):
    """The algorithm's config with the greenhouse preset, the humidity term and `overrides`."""
    from jaxrl_ag.algos import ddpg

    cls = ddpg.TD3Config if algo == "td3" else ddpg.DDPGConfig
    preset = dict(ddpg.TD3Config.PRESETS["greenhouse"])
    env_params = {**preset.pop("env_params"), **overrides.pop("env_params", {}),
                  "econ.humidity_cost": float(humidity_cost)}
    if unroll:
        env_params["unroll"] = True
    return cls(env="greenhouse", env_params=env_params, **{**preset, **overrides})


def eval_env(cfg, plain_actions: bool = False):
    """The evaluation env: the training env's statics and humidity term, no randomisation, no TimeLimit
    (`plain_actions`: physical setpoints, not offsets, for the recipe)."""
    import jaxrl_ag

    env_params = dict(cfg.env_params)
    for k in ("domain_randomization", "reward_crop_value", "reward_scale") + (("offset_actions",) * plain_actions):
        env_params.pop(k, None)
    env, params = jaxrl_ag.make("greenhouse", **env_params)
    return env.unwrapped, params


def season_rollout(env, act, steps: int):
    """`run(policy_params, year_params) -> (final state, rewards (steps,))` of one season, jittable."""

    def run(pp, p):
        key = jax.random.key(0)  # the weather is the params' year; the policy is deterministic
        obs, s = env.reset(key, p)

        def body(c, _):
            obs, s = c
            ts = env.step(key, s, act(pp, obs, key), p)
            return (ts.obs, ts.state), (ts.reward, ts.info["t_in"], ts.info["rh_in"], ts.info["co2_ppm"])

        (_, s), out = jax.lax.scan(body, (obs, s), None, length=steps)
        return s, out

    return run


def totals_row(name: str, totals: np.ndarray, dmc: float) -> dict:
    """totals: (..., n_totals) over seasons; mean and std of the table's columns."""
    from jaxrl_ag.envs.greenhouse.env import K

    tot = np.asarray(totals, np.float64).reshape(-1, totals.shape[-1])
    cols = {"cum_fw": tot[:, K["harvest_dw_kg"]] / dmc, "cum_dw": tot[:, K["harvest_dw_kg"]],
            "net_profit": tot[:, K["revenue_eur"]] - tot[:, K["cost_eur"]], "heat_mj": tot[:, K["heat_mj"]],
            "co2_kg": tot[:, K["co2_dosed_kg"]], "elec_kwh": tot[:, K["elec_kwh"]],
            "water_m3": tot[:, K["irrigation_l"]] * 1e-3, "humid_h": tot[:, K["humid_h"]]}
    row = {"policy": name, "seasons": int(tot.shape[0])}
    for k, v in cols.items():
        row[k], row[k + "_std"] = float(v.mean()), float(v.std())
    return row


def evaluate_policy(cfg, policy_params, years, steps: int | None = None):
    """Totals (seeds..., years, n_totals) of the deterministic policy on the held-out `years`; policy_params
    may carry leading seed axes (vmapped)."""
    from jaxrl_ag.algos import ddpg
    from jaxrl_ag.envs.greenhouse.randomization import eval_batch

    env, params = eval_env(cfg)
    steps = int(params.max_steps) if steps is None else steps
    run = season_rollout(env, ddpg.make_act(cfg), steps)
    per_year = jax.vmap(run, in_axes=(None, 0))
    batch = eval_batch(params, tuple(years))
    lead = jax.tree.leaves(policy_params.obs_stats)[0].ndim - 1  # seed axes in front of the stats' (d,)
    fn = per_year
    for _ in range(lead):
        fn = jax.vmap(fn, in_axes=(0, None))
    s, out = jax.jit(fn)(policy_params, batch)
    return np.asarray(s.totals), out


def recipe_totals(cfg, years, steps: int | None = None):
    from jaxrl_ag.algos.baselines import GREENHOUSE_RECIPE, greenhouse_recipe_act
    from jaxrl_ag.envs.greenhouse.randomization import eval_batch

    env, params = eval_env(cfg, plain_actions=True)
    steps = int(params.max_steps) if steps is None else steps
    over = {k: jnp.float32(v) for k, v in GREENHOUSE_RECIPE.items()}
    run = season_rollout(env, greenhouse_recipe_act(env), steps)
    s, _ = jax.jit(jax.vmap(run, in_axes=(None, 0)))(over, eval_batch(params, tuple(years)))
    return np.asarray(s.totals)


def train_setting(args, humidity_cost: float, unroll: bool) -> dict:

    over = {k: v for k, v in {"num_envs": args.num_envs, "total_steps": args.total_steps,
                               "updates_per_iter": args.updates_per_iter, "buffer_size": args.buffer_size,
                               "learning_starts": args.learning_starts, "batch_size": args.batch_size}.items()
            if v is not None}
    over.update(args.overrides)
    if args.smoke:
        over = {**over, "num_envs": 4, "total_steps": 2_000, "learning_starts": 200, "buffer_size": 2_000,
                "batch_size": 32, "updates_per_iter": 2, "num_logs": 5, "eval_episodes": 2,
                "env_params": {"domain_randomization": True, "offset_actions": True, "reward_crop_value": 1.0,
                               "reward_scale": 100.0,
                               "econ.humidity_cost": float(humidity_cost), "max_steps": 72}}
    cfg = make_config(args.algo, humidity_cost, unroll, **over)
    from benchmarks.train_chunks import train_seeds

    t = train_seeds(args.algo, cfg, args.seeds, args.seed, args.time_limit_s, log=lambda m: print(m, flush=True))
    state, done, env_steps = t["state"], t["logs_done"], t["env_steps"]
    train_s, compile_s = t["train_s"], t["compile_s"]
    print(f"humidity {humidity_cost}: trained {args.seeds} seeds x {env_steps} env steps in {train_s:.1f} s "
          f"(+{compile_s:.1f} s compile)", flush=True)
    m = t["metrics"]
    curve = (m["episode_return_sum"] / np.maximum(m["episodes"], 1)).tolist()
    years = args.years
    steps = 72 if args.smoke else None
    t0 = time.perf_counter()
    totals, _ = evaluate_policy(cfg, state.params, years, steps)  # (seeds, years, n)
    rec = recipe_totals(cfg, years, steps)
    eval_s = time.perf_counter() - t0
    env, params = eval_env(cfg)
    dmc = float(params.crop.dmc)
    seed_rows = [totals_row(f"{args.algo} seed {i}", totals[i], dmc) for i in range(args.seeds)]
    best = int(np.argmax([r["net_profit"] for r in seed_rows]))
    recipe = totals_row("recipe", rec, dmc)
    learned = totals_row(f"{args.algo} (all {args.seeds} seeds)", totals, dmc)
    return {"humidity_cost": humidity_cost, "config": cfg, "rows": [recipe, learned, seed_rows[best]],
            "seed_rows": seed_rows, "best_seed": best, "train_s": train_s, "compile_s": compile_s,
            "eval_s": eval_s, "curve": curve, "env_steps": env_steps,
            "env_steps_axis": [(i + 1) * cfg.iters_per_log * cfg.num_envs for i in range(done)],
            "best_params": jax.tree.map(lambda x: x[best], state.params)}


def main() -> None:
    from jaxrl_ag.algos.common.policy_file import save_policy
    from jaxrl_ag.envs.greenhouse.randomization import EVAL_WEATHER_YEARS

    ap = argparse.ArgumentParser()
    ap.add_argument("--algo", choices=["td3", "ddpg"], default="td3")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--num-envs", type=int, default=None)
    ap.add_argument("--total-steps", type=int, default=None)
    ap.add_argument("--updates-per-iter", type=int, default=None)
    ap.add_argument("--buffer-size", type=int, default=None)
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--learning-starts", type=int, default=None)
    ap.add_argument("--time-limit-s", type=float, default=0.0,
                    help="stop training (per humidity setting) before this many seconds, compile apart; 0: none")
    ap.add_argument("--eval-years", type=int, default=8, help="held-out weather years (the first N)")
    ap.add_argument("--humidity-cost", type=float, nargs="+", default=[0.0])
    ap.add_argument("--unroll", choices=["auto", "0", "1"], default="auto")
    ap.add_argument("--smoke", action="store_true", help="72-h seasons, tiny sizes: seconds on a CPU")
    add_set_argument(ap)
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--tag", default=None)
    args = ap.parse_args()
    args.overrides = parse_set(ap, args.set)
    if not 1 <= args.eval_years <= len(EVAL_WEATHER_YEARS):
        ap.error(f"--eval-years must be in 1..{len(EVAL_WEATHER_YEARS)}")
    if args.smoke:
        args.eval_years = min(args.eval_years, 2)
    args.years = EVAL_WEATHER_YEARS[: args.eval_years]
    unroll = jax.default_backend() != "cpu" if args.unroll == "auto" else args.unroll == "1"
    device = jax.devices()[0].device_kind
    tag = args.tag or ("cpu-2core" if device == "cpu" and (os.cpu_count() or 0) <= 2 else device.replace(" ", "_"))
    tag += "_smoke" if args.smoke else ""
    os.makedirs(args.out, exist_ok=True)
    settings, lines = [], [f"# Greenhouse learned row ({args.algo}, {device}, jax {jax.__version__})", ""]
    for hc in args.humidity_cost:
        r = train_setting(args, hc, unroll)
        cfg = r.pop("config")
        best_params = r.pop("best_params")
        suffix = f"_humidity{hc:g}" if hc > 0 else ""
        stem = os.path.join(args.out, f"greenhouse_{args.algo}_{tag}{suffix}")
        recipe = r["rows"][0]["net_profit"]
        save_policy(stem, args.algo, cfg, best_params, {"humidity_cost": hc, "eval_years": list(args.years),
                                             "best_seed": r["best_seed"], "row": r["rows"][2],
                                             "recipe_row": r["rows"][0], "seed": args.seed,
                                             "command": shlex.join(sys.argv)})
        settings.append(r)
        lines += [f"## Humidity term {hc:g} EUR m^-2 per hour above 95 % RH", "",
                  f"{args.seeds} seeds x {r['env_steps']} env steps, trained in {r['train_s']:.1f} s "
                  f"(+{r['compile_s']:.1f} s compile); evaluated on held-out years {list(args.years)} in "
                  f"{r['eval_s']:.1f} s. Goal: net profit >= {TARGET_PROFIT_X} x recipe = "
                  f"{TARGET_PROFIT_X * recipe:.2f} EUR/m2 and CUM-FW >= {TARGET_CUM_FW} kg/m2.", "",
                  "| policy | seasons | CUM-FW kg/m2 | net profit EUR/m2 | x recipe | heating MJ/m2 | CO2 kg/m2 | "
                  "water m3/m2 | h above 95 % RH |", "|---|---|---|---|---|---|---|---|---|"]
        for row in r["rows"][:2] + r["seed_rows"]:
            lines.append(f"| {row['policy']} | {row['seasons']} | {row['cum_fw']:.2f} +- {row['cum_fw_std']:.2f} | "
                         f"{row['net_profit']:.2f} +- {row['net_profit_std']:.2f} | "
                         f"{row['net_profit'] / recipe:.3f} | {row['heat_mj']:.0f} | {row['co2_kg']:.2f} | "
                         f"{row['water_m3']:.3f} | {row['humid_h']:.0f} |")
        lines += ["", f"Best seed ({r['best_seed']}) policy: `{os.path.basename(stem)}.msgpack`.", ""]
    lines += ["+- is the standard deviation over seasons (years, and seeds in the all-seeds row). "
              f"Regenerate: `python benchmarks/greenhouse/learned.py {shlex.join(sys.argv[1:])}`."]
    stem = os.path.join(args.out, f"greenhouse_learned_{tag}")
    with open(stem + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(stem + ".json", "w") as f:
        json.dump({"device": device, "jax": jax.__version__, "args": {k: v for k, v in vars(args).items()},
                   "settings": settings}, f, indent=1, default=str)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
