"""The greenhouse season table (like the source's Table III) and a season plot, one command.

Rows: the grower recipe, its variants (high CO2, warm, cool) and the gradient-shooting MPC on the true model
with known weather (the upper bound), each over the same held-out synthetic weather years
(`randomization.EVAL_WEATHER_YEARS`, which training never samples), in the source's setting (three setpoint
actions, lamps on the grower's schedule). Columns: CUM-FW, CUM-DW [kg m^-2], net profit [EUR m^-2], heating
[MJ m^-2], CO2 [kg m^-2], electricity [kWh m^-2], water [m^3 m^-2], hours above 95 % RH. Writes
`greenhouse_table_<device>.md/.json` and `greenhouse_season_<device>.png` (climate, setpoints, actuators and
harvest of the recipe and the MPC side by side) to `--out`.

    python benchmarks/greenhouse/table.py                        # CPU: recipes on 4 years, MPC on 1 (~10 min)
    python benchmarks/greenhouse/table.py --seeds 8 --no-mpc     # recipes on all 8 held-out years
    python benchmarks/greenhouse/table.py --mpc-seeds 4 --mpc-replan 1   # the full MPC (GPU)
    python benchmarks/greenhouse/table.py --smoke                # 3-day season, seconds
    python benchmarks/greenhouse/table.py --no-mpc --learned benchmarks/results/policies/greenhouse_td3
                                                                 # + the learned row from a stored policy

`--learned STEM` adds the row of a policy stored by `benchmarks/greenhouse/learned.py` (STEM.msgpack and
STEM.json, `jaxrl_ag.algos.common.policy_file`), flown on the same held-out years with the same humidity
term (training it: `benchmarks/greenhouse/learned.py`).

The MPC re-plans every `--mpc-replan` hours (24-h horizon, `--mpc-iters` Adam steps on the action sequence,
started from the better of its shifted previous plan and the recipe's plan for the coming hours).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402

SOURCE_TABLE_III = {  # source Table III (CUM-FW, CUM-DW), kg m^-2
    "Sonoma": (42.89, 0.727), "Human": (35.047, 1.017), "iGrow": (42.02, 1.241), "Croperators": (38.39, 1.119),
    "AiCu": (39.86, 1.174), "Deep Greens": (37.19, 0.902), "DDPG (on policy)": (44.46, 1.198),
}
HIST = ("t_in", "rh_in", "co2_ppm", "heat_w", "vent_pct", "co2_dose_mg", "lamp", "cum_fw")


def recipe_season(env, params, over, steps):
    """The recipe with overrides `over` over a season, vmapped over the leading axis of `params`."""
    from jaxrl_ag.algos.baselines import GREENHOUSE_RECIPE

    over = {k: jnp.float32(v) for k, v in {**GREENHOUSE_RECIPE, **over}.items()}  # traced: one compile for all
    return _recipe_run(env, steps)(params, over)


_RUNS: dict = {}


def _recipe_run(env, steps):
    from jaxrl_ag.algos.baselines import greenhouse_recipe_act

    if steps in _RUNS:
        return _RUNS[steps]
    act = greenhouse_recipe_act(env)

    def one(params, over):
        key = jax.random.key(0)  # the weather is the params' weather year; steps use no randomness
        obs, s = env.reset(key, params)

        def body(c, _):
            obs, s = c
            a = act(over, obs, key)
            ts = env.step(key, s, a, params)
            return (ts.obs, ts.state), ({k: ts.info[k] for k in HIST}, a, ts.reward, obs)

        (_, s), (hist, acts, rew, obs_h) = jax.lax.scan(body, (obs, s), None, length=steps)
        return s, hist, acts, rew, obs_h

    _RUNS[steps] = jax.jit(jax.vmap(one, in_axes=(0, None)))
    return _RUNS[steps]


def mpc_season(env, params, base, steps, horizon, iters, replan):
    """The gradient MPC over a season, vmapped over the leading axis of `params` (weather years of `base`)."""
    from jaxrl_ag.algos.baselines import greenhouse_recipe_act
    from jaxrl_ag.algos.mpc import GradientMPC
    from jaxrl_ag.envs.greenhouse.env import greenhouse_terminal_value, recipe_plan

    mpc = GradientMPC(env, horizon=horizon, iterations=iters, terminal_value=greenhouse_terminal_value(base))
    act = greenhouse_recipe_act(env)
    n_dec = -(-steps // replan)

    def one(p):
        key = jax.random.key(0)
        obs, s = env.reset(key, p)
        warm = lambda s: recipe_plan(env, p, s, horizon, act)  # noqa: E731
        plan0 = warm(s)

        def decision(c, k):
            obs, s, plan = c
            # Start from the better of the shifted previous plan and the recipe's plan: the setpoint model has
            # flat regions (no dosing below the current CO2, no heating above it) where gradients vanish.
            rec = warm(s)
            better = mpc.objective(p, s, rec, k) < mpc.objective(p, s, plan, k)
            seq, _ = mpc.plan(p, s, jnp.where(better, rec, plan), k)

            def body(c2, a):
                obs, s = c2
                ts = env.step(k, s, a, p)
                return (ts.obs, ts.state), ({n: ts.info[n] for n in HIST}, a, ts.reward, obs)

            (obs, s), out = jax.lax.scan(body, (obs, s), seq[:replan])
            nxt = jnp.concatenate([seq[replan:], jnp.repeat(seq[-1:], replan, axis=0)], axis=0)
            return (obs, s, nxt), out

        (_, s, _), out = jax.lax.scan(decision, (obs, s, plan0), jax.random.split(key, n_dec))
        out = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:])[:steps], out)
        return (s,) + out

    return jax.jit(jax.vmap(one))(params)


def learned_season(stem, params, batch, steps, humidity_cost):
    """The stored policy's seasons on `batch` (held-out years). Returns (final states, history, actions,
    rewards, name). The policy must have been trained with this humidity term."""
    from jaxrl_ag.algos import get as get_algo
    from jaxrl_ag.algos.common.policy_file import load_policy

    algo, cfg, pp, meta = load_policy(stem)
    if abs(float(meta.get("humidity_cost", 0.0)) - humidity_cost) > 1e-9:
        raise SystemExit(f"{stem} was trained with humidity cost {meta.get('humidity_cost')}, the table runs "
                         f"{humidity_cost}: pass the policy trained for this setting")
    import jaxrl_ag

    env_params = {k: v for k, v in cfg.env_params.items()
                  if k not in ("domain_randomization", "reward_crop_value", "reward_scale", "unroll")}
    env = jaxrl_ag.make("greenhouse", **env_params)[0].unwrapped
    act = get_algo(algo).make_act(cfg)

    def one(p):
        key = jax.random.key(0)
        obs, s = env.reset(key, p)

        def body(c, _):
            obs, s = c
            a = act(pp, obs, key)
            ts = env.step(key, s, a, p)
            sp = env.setpoints(s, a, p)  # physical setpoints (the actions may be offsets): for the plot
            return (ts.obs, ts.state), ({k: ts.info[k] for k in HIST}, sp, ts.reward, obs)

        (_, s), (hist, acts, rew, obs_h) = jax.lax.scan(body, (obs, s), None, length=steps)
        return s, hist, acts, rew

    s, hist, acts, rew = jax.jit(jax.vmap(one))(batch)
    return s, hist, acts, rew, f"learned ({algo}, {os.path.basename(stem)})"


def summarise(name, s, rew, dmc):
    from jaxrl_ag.envs.greenhouse.env import K

    inner = s.env_state if hasattr(s, "env_state") else s
    tot = np.asarray(inner.totals, np.float64)  # (seeds, n_totals)
    cols = {
        "cum_fw": tot[:, K["harvest_dw_kg"]] / dmc, "cum_dw": tot[:, K["harvest_dw_kg"]],
        "humid_h": tot[:, K["humid_h"]],
        "net_profit": tot[:, K["revenue_eur"]] - tot[:, K["cost_eur"]], "heat_mj": tot[:, K["heat_mj"]],
        "co2_kg": tot[:, K["co2_dosed_kg"]], "elec_kwh": tot[:, K["elec_kwh"]],
        "water_m3": tot[:, K["irrigation_l"]] * 1e-3, "return": np.asarray(rew, np.float64).sum(-1),
    }
    row = {"policy": name, "seeds": int(tot.shape[0])}
    for k, v in cols.items():
        row[k] = float(v.mean())
        row[k + "_std"] = float(v.std())
    return row


def season_figure(hists, titles):
    """Climate, setpoints, actuators and harvest of each season side by side: one column per
    (history, actions) pair of `hists` (the `HIST` records and the (steps, 3+) setpoint actions)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, len(hists), figsize=(6.5 * len(hists), 10), sharex=True, squeeze=False)
    for j, ((h, acts), title) in enumerate(zip(hists, titles, strict=True)):
        days = np.arange(len(h["t_in"])) / 24.0
        ax = axes[:, j]
        ax[0].plot(days, h["t_in"], lw=0.4, label="T in")
        ax[0].plot(days, acts[:, 1], lw=0.4, alpha=0.7, label="T setpoint")
        ax[0].set_ylabel("degC")
        ax[0].set_title(title)
        ax[1].plot(days, h["co2_ppm"], lw=0.4, label="CO2")
        ax[1].plot(days, acts[:, 0], lw=0.4, alpha=0.7, label="CO2 setpoint")
        ax[1].set_ylabel("ppm")
        ax[2].plot(days, h["rh_in"], lw=0.4, label="RH")
        ax[2].plot(days, acts[:, 2], lw=0.4, alpha=0.7, label="RH setpoint")
        ax[2].set_ylabel("%")
        ax[3].plot(days, h["heat_w"], lw=0.4, label="heating W m-2")
        ax[3].plot(days, h["vent_pct"], lw=0.4, label="vent %")
        ax[3].plot(days, 100 * h["lamp"], lw=0.4, label="lamp %")
        ax[3].plot(days, 50 * h["co2_dose_mg"], lw=0.4, label="CO2 dose x50 mg m-2 s-1")
        ax[4].plot(days, h["cum_fw"], label="CUM-FW")
        ax[4].set_ylabel("kg FW m-2")
        ax[4].set_xlabel("day of season")
        for a in ax:
            a.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    return fig


def plot(path, hists, titles):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no plot")
        return
    fig = season_figure(hists, titles)
    fig.savefig(path, dpi=60)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4, help="weather years for the recipe rows")
    ap.add_argument("--mpc-seeds", type=int, default=1, help="weather years for the MPC row (the first N)")
    ap.add_argument("--mpc-horizon", type=int, default=24)
    ap.add_argument("--mpc-iters", type=int, default=20)
    ap.add_argument("--mpc-replan", type=int, default=4, help="hours between MPC re-plans")
    ap.add_argument("--no-mpc", action="store_true")
    ap.add_argument("--learned", nargs="*", default=[], metavar="STEM",
                    help="stored policies (STEM.msgpack + STEM.json) to add as learned rows")
    ap.add_argument("--humidity-cost", type=float, default=0.0,
                    help="EUR m^-2 per hour above 95 %% RH (economics.HUMIDITY_COST_ON = 0.4; default 0: off)")
    ap.add_argument("--smoke", action="store_true", help="3-day season, small MPC")
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--tag", default=None)
    ap.add_argument("--unroll", choices=["auto", "0", "1"], default="auto",
                    help="unroll the sub-step and RK4-stage loops (auto: on GPU/TPU; fewer, larger kernels there)")
    args = ap.parse_args()
    unroll = jax.default_backend() != "cpu" if args.unroll == "auto" else args.unroll == "1"

    import jaxrl_ag
    from jaxrl_ag.algos.baselines import GREENHOUSE_VARIANTS
    from jaxrl_ag.envs.greenhouse.randomization import EVAL_WEATHER_YEARS, eval_batch

    env, params = jaxrl_ag.make("greenhouse", unroll=unroll)
    params = params.replace(econ=params.econ.replace(humidity_cost=args.humidity_cost))
    env = env.unwrapped  # seasons of exactly `steps` hours, no TimeLimit state
    steps = 72 if args.smoke else int(params.max_steps)
    if args.smoke:
        args.mpc_iters, args.mpc_horizon, args.seeds = 3, 6, 2
    if not 1 <= args.seeds <= len(EVAL_WEATHER_YEARS) or not 1 <= args.mpc_seeds <= args.seeds:
        ap.error(f"--seeds must be in 1..{len(EVAL_WEATHER_YEARS)} (the held-out years) and --mpc-seeds in 1..seeds")
    years = EVAL_WEATHER_YEARS[: args.seeds]
    batch = eval_batch(params, years)
    dmc = float(params.crop.dmc)
    device = jax.devices()[0].device_kind
    tag = args.tag or ("cpu-2core" if device == "cpu" and (os.cpu_count() or 0) <= 2 else device.replace(" ", "_"))
    rows, hists = [], {}
    for name, over in GREENHOUSE_VARIANTS.items():
        t0 = time.perf_counter()
        s, hist, acts, rew, _ = recipe_season(env, batch, over, steps)
        row = summarise(name, s, rew, dmc)
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        hists[name] = (jax.tree.map(lambda x: np.asarray(x[0]), hist), np.asarray(acts[0]))
        if name == "recipe":
            sub = summarise("recipe (MPC's years)", jax.tree.map(lambda x: x[: args.mpc_seeds], s),
                            rew[: args.mpc_seeds], dmc)
        print(json.dumps(row))
    if not args.no_mpc:
        t0 = time.perf_counter()
        sub_batch = jax.tree.map(lambda x: x[: args.mpc_seeds], batch)
        s, hist, acts, rew, _ = mpc_season(env, sub_batch, params, steps, args.mpc_horizon, args.mpc_iters,
                                           args.mpc_replan)
        row = summarise(f"MPC ({args.mpc_horizon} h, replan {args.mpc_replan} h, {args.mpc_iters} it)", s, rew, dmc)
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(sub)
        rows.append(row)
        hists["mpc"] = (jax.tree.map(lambda x: np.asarray(x[0]), hist), np.asarray(acts[0]))
        print(json.dumps(row))

    for stem in args.learned:
        t0 = time.perf_counter()
        s, hist, acts, rew, name = learned_season(stem, params, batch, steps, args.humidity_cost)
        row = summarise(name, s, rew, dmc)
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        hists["learned"] = (jax.tree.map(lambda x: np.asarray(x[0]), hist), np.asarray(acts[0]))
        print(json.dumps(row))

    os.makedirs(args.out, exist_ok=True)
    suffix = ("_humidity" if args.humidity_cost > 0 else "") + ("_smoke" if args.smoke else "")
    stem = os.path.join(args.out, f"greenhouse_table_{tag}" + suffix)
    c = params.control
    lines = [f"# Greenhouse season table ({device}, jax {jax.__version__}, {steps} h season)", "",
             "The source's setting: three hourly setpoint actions (CO2, T, RH); lamps on the grower's schedule "
             f"({c.lamp_w_max:.0f} W m^-2 HPS, {c.lamp_on_h:.0f}-{c.lamp_off_h:.0f} h while the sun gives < "
             f"{c.lamp_off_sun_w:.0f} W m^-2). Held-out weather years {list(years)}; CUM-DW = {dmc} x CUM-FW. "
             f"Humidity term: {args.humidity_cost} EUR m^-2 per hour above 95 % RH"
             f"{' (off, as the source)' if args.humidity_cost == 0 else ''}; net profit excludes it.", "",
             "| policy | years | CUM-FW kg/m2 | CUM-DW kg/m2 | net profit EUR/m2 | heating MJ/m2 | CO2 kg/m2 "
             "| electricity kWh/m2 | water m3/m2 | h above 95 % RH | return EUR/m2 | wall s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['policy']} | {r['seeds']} | {r['cum_fw']:.2f} +- {r['cum_fw_std']:.2f} | "
                     f"{r['cum_dw']:.3f} | {r['net_profit']:.2f} +- {r['net_profit_std']:.2f} | {r['heat_mj']:.0f} | "
                     f"{r['co2_kg']:.2f} | {r['elec_kwh']:.0f} | {r['water_m3']:.3f} | {r['humid_h']:.0f} | "
                     f"{r['return']:.2f} | {r.get('wall_s', '-')} |")
    lines += ["", "Source Table III (their closed simulator, one season): " + ", ".join(
        f"{k} {v[0]:.2f} / {v[1]:.3f}" for k, v in SOURCE_TABLE_III.items()) + " (CUM-FW / CUM-DW kg m^-2).", "",
        "+- is the standard deviation over weather years; wall s includes compilation. Regenerate: "
        f"`python benchmarks/greenhouse/table.py{' --smoke' if args.smoke else ''}"
        f"{f' --humidity-cost {args.humidity_cost}' if args.humidity_cost else ''}"
        f"{' --no-mpc' if args.no_mpc else ''}{(' --learned ' + ' '.join(args.learned)) if args.learned else ''}`."]
    with open(stem + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(stem + ".json", "w") as f:
        json.dump({"device": device, "jax": jax.__version__, "steps": steps, "weather_years": list(years),
                   "rows": rows, "args": vars(args)}, f, indent=1)
    pair = ["recipe", "learned" if "learned" in hists else "mpc" if "mpc" in hists else "high-co2"]
    plot(stem.replace("greenhouse_table", "greenhouse_season") + ".png", [hists[p] for p in pair],
         [f"{p} (weather year {years[0]})" for p in pair])
    print("\n".join(lines))


if __name__ == "__main__":
    main()
