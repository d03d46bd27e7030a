"""The aircraft MPC references (and the pursuit pilot) on every benchmark scenario and the perturbation sweep.

Thesis ch. 6.2-6.3 / 8.2: the model-optimisation reference flies each benchmark scenario on the true model
with a 21-s horizon; its total cost per scenario is the number a learned pilot is held against, and the
scenarios are flown again with perturbed parameters (mass, equipment drag, thrust) to test generalisation.
Two MPC rows: ours (`aircraft_mpc`: the 21-s MPPI plus a cost-to-go terminal cost) and the thesis's plain
21-s horizon (`aircraft_mpc_plain`, no terminal cost), beside the pursuit pilot.

All (perturbation x scenario) episodes fly at once: one `jit(vmap(episode))`, a `while_loop` that stops
when every episode has ended (capture, envelope exit or `max_steps`). The MPC is receding horizon with the
shifted previous plan as warm start (the first plan from the pursuit pilot's rollout). Writes
`aircraft_mpc_<device>.{md,json}` and, where matplotlib exists, one PNG per nominal scenario (3-D and top-down
trajectories of aircraft and target, controls over time) to `--out`.

    python benchmarks/aircraft/scenarios.py                 # CPU: a few minutes
    python benchmarks/aircraft/scenarios.py --smoke         # tiny planner, 2 perturbations: < 1 min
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
from jaxrl_ag.algos.baselines import (  # noqa: E402
    AIRCRAFT_MPC,
    aircraft_mpc,
    aircraft_mpc_plain,
    aircraft_pursuit,
    aircraft_pursuit_plan,
)
from jaxrl_ag.envs.aircraft import dynamics as dyn  # noqa: E402
from jaxrl_ag.envs.aircraft import scenarios as sc  # noqa: E402
from jaxrl_ag.envs.aircraft.env import AircraftEnv, AircraftEnvParams  # noqa: E402


def device_tag() -> str:
    d = jax.devices()[0]
    return f"cpu-{os.cpu_count()}core" if d.platform == "cpu" else d.device_kind.replace(" ", "_")


def make_episode(env: AircraftEnv, controller: str, mppi=None, max_steps: int = 600, policy=None):
    """episode(params, state0, key) -> per-step records (max_steps, ...) and totals; one episode (vmap it).
    The pilot: `mppi` if given, else `policy(params, state, key) -> action` if given, else pursuit."""

    def episode(p: AircraftEnvParams, s0, key):
        plan0 = aircraft_pursuit_plan(env, p, s0, mppi.horizon) if mppi is not None else jnp.zeros((1, 4))
        rec0 = {"aircraft": jnp.zeros((max_steps, 3)), "target": jnp.zeros((max_steps, 3)),
                "controls": jnp.zeros((max_steps, 4)), "cost": jnp.zeros((max_steps,))}

        def body(c):
            t, s, plan, done, total, captured, crashed, steps, rec = c
            k = jax.random.fold_in(key, t)
            if mppi is not None:
                a, plan = mppi.act(p, (s, plan), k)
            elif policy is not None:
                a = policy(p, s, k)
            else:
                a = aircraft_pursuit(p, s, k)
            ts = env.step(k, s, a, p)
            a = jnp.clip(a, -1.0, 1.0)
            live = ~done
            cost = jnp.where(live, -ts.reward, 0.0)
            ctl = dyn.controls_from_action(a, p)
            rec = {"aircraft": rec["aircraft"].at[t].set(ts.state.aircraft.position),
                   "target": rec["target"].at[t].set(ts.state.target.position),
                   "controls": rec["controls"].at[t].set(jnp.stack([ctl.pull, ctl.throttle, ctl.roll, ctl.rudder])),
                   "cost": rec["cost"].at[t].set(cost)}
            return (t + 1, ts.state, plan, done | ts.terminated, total + cost, captured | (live & ts.info["captured"]),
                    crashed | (live & (ts.info["crashed"] | ts.info["lost"])), steps + live, rec)

        def cond(c):
            return (c[0] < max_steps) & ~c[3]

        z = jnp.zeros(())
        c0 = (0, s0, plan0, jnp.zeros((), bool), z, jnp.zeros((), bool), jnp.zeros((), bool), jnp.zeros((), jnp.int32),
              rec0)
        _, s, _, _, total, captured, crashed, steps, rec = jax.lax.while_loop(cond, body, c0)
        return {"total_cost": total, "captured": captured, "crashed": crashed, "steps": steps,
                "fuel": s.aircraft.fuel, "rec": rec}

    return episode


def fly_all(env, controller, params_list, names, mppi, max_steps, policy=None):
    """Every (params, scenario) pair in one compiled call. Returns numpy dicts shaped (len(params), len(names))."""
    states = [sc.scenario_batch(p, names)[1] for p in params_list]
    s0 = jax.tree.map(lambda *xs: jnp.concatenate(xs), *states)
    pp = jax.tree.map(lambda *xs: jnp.repeat(jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), len(names), 0),
                      *params_list)
    n = len(params_list) * len(names)
    fn = jax.jit(jax.vmap(make_episode(env, controller, mppi, max_steps, policy)))
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(pp, s0, jax.random.split(jax.random.key(0), n)))
    wall = time.perf_counter() - t0
    out = jax.tree.map(lambda x: np.asarray(x).reshape((len(params_list), len(names)) + x.shape[1:]), out)
    return out, wall


def scenario_figure(name, desc, runs):
    """3-D and top-down trajectories of aircraft and target, and the MPC's controls over time.
    runs: {label: (rec, steps)}, labels among mpc, mpc-plain, pursuit, learned; the target is drawn from
    the longest run's record (every pilot chases the same target); x marks where each run ended."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(13, 4.2), dpi=72)
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax2 = fig.add_subplot(1, 3, 2)
    axc = fig.add_subplot(1, 3, 3)
    styles = {"mpc": "-", "mpc-plain": ":", "pursuit": "--", "learned": "-."}
    colors = {"mpc": "C0", "mpc-plain": "C2", "pursuit": "C1", "learned": "C4"}
    for label, (rec, steps) in runs.items():
        a, t = rec["aircraft"][:steps] / 1000, rec["target"][:steps] / 1000
        ax3.plot(a[:, 0], a[:, 1], a[:, 2], styles[label], color=colors[label], label=f"aircraft ({label})")
        ax2.plot(a[:, 0], a[:, 1], styles[label], color=colors[label], label=f"aircraft ({label})")
        if label == max(runs, key=lambda k: runs[k][1]):
            ax3.plot(t[:, 0], t[:, 1], t[:, 2], color="C3", label="target")
            ax2.plot(t[:, 0], t[:, 1], color="C3", label="target")
        ax2.plot(a[-1:, 0], a[-1:, 1], "kx")
        if label == "mpc":
            c = rec["controls"][:steps]
            tt = np.arange(1, steps + 1)
            axc.plot(tt, c[:, 0], label="pull (g)")
            axc.plot(tt, c[:, 1], label="throttle (0-2)")
            axc.plot(tt, c[:, 2] / 30, label="roll (deg / 30)")
            axc.plot(tt, c[:, 3], label="rudder (deg/s)")
    ax3.set_xlabel("x east (km)")
    ax3.set_ylabel("y north (km)")
    ax3.set_zlabel("z (km)")
    ax2.set_xlabel("x east (km)")
    ax2.set_ylabel("y north (km)")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.legend(fontsize=7)
    axc.set_xlabel("t (s)")
    axc.set_title("MPC controls", fontsize=9)
    axc.legend(fontsize=7)
    fig.suptitle(f"{name}: {desc}", fontsize=10)
    fig.tight_layout()
    return fig


def plot_scenario(path, name, desc, runs):
    """`scenario_figure` written to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = scenario_figure(name, desc, runs)
    fig.savefig(path)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--smoke", action="store_true", help="16 samples x 1 iteration, 2 perturbations, 200 steps")
    ap.add_argument("--samples", type=int, default=AIRCRAFT_MPC["num_samples"])
    ap.add_argument("--iterations", type=int, default=AIRCRAFT_MPC["iterations"])
    ap.add_argument("--learned", default=None, metavar="STEM",
                    help="a stored pilot (STEM.msgpack + STEM.json, benchmarks/aircraft/learned.py): a learned column")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    env = AircraftEnv()
    base = env.default_params
    samples, iters = (16, 1) if args.smoke else (args.samples, args.iterations)
    perts = sc.PERTURBATIONS[:2] if args.smoke else sc.PERTURBATIONS
    max_steps = 200 if args.smoke else int(base.max_steps)
    planners = {"mpc": aircraft_mpc(env, base, num_samples=samples, iterations=iters),
                "mpc-plain": aircraft_mpc_plain(env, base, num_samples=samples, iterations=iters)}
    mppi = planners["mpc"]
    params_list = [sc.perturbed(base, o) for _, o in perts]
    names = sc.SCENARIO_NAMES
    tag = device_tag() + ("_smoke" if args.smoke else "")
    ctls = ("pursuit", "mpc", "mpc-plain") + (("learned",) if args.learned else ())
    shown = ("mpc", "mpc-plain", "pursuit") + (("learned",) if args.learned else ())  # the table's column order
    policy = None
    if args.learned:
        from jaxrl_ag.algos import get as get_algo
        from jaxrl_ag.algos.common.policy_file import load_policy
        from jaxrl_ag.envs.aircraft.env import observation

        algo, cfg, pp, _ = load_policy(args.learned)
        act = get_algo(algo).make_act(cfg)
        # flown with its training env's settings (a pursuit-assisted pilot with the pursuit pilot under
        # it), the reward in the pilot model's own units
        learned_params = [p.replace(**{**cfg.env_params, "reward_scale": 1.0}) for p in params_list]

        def policy(p, s, k):
            return act(pp, observation(s, p), k)

    results, walls = {}, {}
    for ctl in ctls:
        results[ctl], walls[ctl] = fly_all(env, ctl, learned_params if ctl == "learned" else params_list, names,
                                           planners.get(ctl), max_steps, policy if ctl == "learned" else None)
        r = results[ctl]
        print(f"{ctl}: {r['captured'].sum()}/{r['captured'].size} captured, {walls[ctl]:.1f} s", flush=True)

    summary = {"device": jax.devices()[0].device_kind, "jax": jax.__version__, "tag": tag,
               "mpc": {**AIRCRAFT_MPC, "num_samples": samples, "iterations": iters,
                       "terminal_cost": "aircraft_cost_to_go"},
               "mpc-plain": {**AIRCRAFT_MPC, "num_samples": samples, "iterations": iters, "terminal_cost": None},
               "max_steps": max_steps, "wall_s": {k: round(v, 1) for k, v in walls.items()}, "scenarios": {},
               "perturbations": {}}
    for j, n in enumerate(names):
        summary["scenarios"][n] = {
            "kind": sc.get(n).kind, "kind_source": sc.get(n).kind_source, "description": sc.get(n).description,
            **{f"{ctl}_{k}": (bool(v[0, j]) if v.dtype == bool else round(float(v[0, j]), 2))
               for ctl in ctls for k, v in results[ctl].items() if k != "rec"}}
    for i, (label, _) in enumerate(perts):
        summary["perturbations"][label] = {
            n: {f"{ctl}_{k}": (bool(results[ctl][k][i, j]) if k == "captured"
                               else round(float(results[ctl][k][i, j]), 2))
                for ctl in ctls for k in ("total_cost", "captured")} for j, n in enumerate(names)}
    for ctl in ctls:
        summary[f"{ctl}_captures"] = f"{int(results[ctl]['captured'].sum())}/{results[ctl]['captured'].size}"

    def cap(v):
        return "yes" if v else "NO"

    lines = [f"# Aircraft: reference pilots' total cost per benchmark scenario ({summary['device']}, tag {tag})", "",
             f"MPPI on the true model, horizon {mppi.horizon} s, {samples} samples x {iters} iterations, temperature "
             f"{mppi.temperature}, noise {mppi.noise_std}, pursuit warm start: **MPC (ours)** adds a cost-to-go "
             "terminal cost (`aircraft_cost_to_go`); **MPC plain (thesis)** is the thesis's plain 21-s horizon. "
             "Cost = -(return): the pilot model (distance, input change, fuel, non-level flight) summed until "
             f"capture (radius {base.capture_radius:.0f} m) or {max_steps} s. Kind: the thesis's two kinds "
             "(fine-tuning, larger distance) or ours; every initial condition is ours (the thesis's are missing "
             "from our copy). Written by `python benchmarks/aircraft/scenarios.py`.", "",
             "| scenario | kind (whose) | MPC (ours) cost | capt. | time s | MPC plain (thesis) cost | capt. | "
             "time s | pursuit cost | capt. | time s |" + (" learned cost | capt. | time s |" if args.learned else ""),
             "|---|---|---:|:---:|---:|---:|:---:|---:|---:|:---:|---:|" + ("---:|:---:|---:|" if args.learned else "")]
    for n, r in summary["scenarios"].items():
        cells = [f"{r[f'{c}_total_cost']:.1f} | {cap(r[f'{c}_captured'])} | {r[f'{c}_steps']:.0f}" for c in shown]
        lines.append(f"| {n} | {r['kind']} ({r['kind_source']}) | " + " | ".join(cells) + " |")
    tot = {c: sum(r[f"{c}_total_cost"] for r in summary["scenarios"].values()) for c in ctls}
    sums = " | | | ".join(f"**{tot[c]:.1f}**" for c in shown)
    lines += [f"| **sum** | | {sums} | | |",
              "", f"Captures over scenarios x sweep: MPC (ours) {summary['mpc_captures']}, MPC plain (thesis) "
              f"{summary['mpc-plain_captures']}, pursuit {summary['pursuit_captures']}"
              f"{', learned ' + summary['learned_captures'] + ' (' + args.learned + ')' if args.learned else ''}.", "",
              "## Perturbation sweep: total cost, MPC (ours) / MPC plain (thesis) / pursuit"
              f"{' / learned' if args.learned else ''}; * = not captured", "",
              "| perturbation | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for label, row in summary["perturbations"].items():
        cells = [" / ".join(f"{v[f'{c}_total_cost']:.1f}{'' if v[f'{c}_captured'] else '*'}"
                            for c in shown) for v in row.values()]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "Wall time (all episodes of a pilot at once, compile included): " + ", ".join(
        f"{c} {walls[c]:.1f} s" for c in ctls) + "."]
    with open(os.path.join(args.out, f"aircraft_mpc_{tag}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, f"aircraft_mpc_{tag}.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print("\n".join(lines))

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("matplotlib missing: no plots")
        return 0
    for j, n in enumerate(names):
        runs = {ctl: ({k: v[0, j] for k, v in results[ctl]["rec"].items()}, int(results[ctl]["steps"][0, j]))
                for ctl in ctls}
        plot_scenario(os.path.join(args.out, f"aircraft_{n}{'_smoke' if args.smoke else ''}.png"), n,
                      sc.get(n).description, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
