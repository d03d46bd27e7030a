"""Where the aircraft pilots' costs go: pursuit, the fuel-aware pursuit (`lead_pursuit` with
afterburner_distance 10 km and afterburner_max_error 45 deg, an assist option of the env) and the MPC,
flown on named scenarios with the pilot-model cost split into its terms.

First the two pursuit pilots on all eight scenarios x the mass/drag/thrust sweep (`fly_all` of
`benchmarks/aircraft/scenarios.py`: nominal cost per scenario, its sum, captures); then per (scenario,
pilot), for the scenarios asked: ticks to capture, total cost, the distance / input / fuel / level terms, the ticks on
afterburner (applied throttle above military) and the lowest pitch. The MPC is receding horizon with the
shifted previous plan as warm start, as in `benchmarks/aircraft/scenarios.py`, with its own per-tick keys,
so its totals can differ from that table's by up to about 2. Writes `aircraft_cost_terms_<device>.md` to
`--out`.

    python benchmarks/aircraft/cost_terms.py --out DIR          # CPU: about 4 minutes
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from benchmarks.aircraft.scenarios import device_tag  # noqa: E402
from jaxrl_ag.algos.baselines import aircraft_mpc, aircraft_pursuit_plan  # noqa: E402
from jaxrl_ag.envs.aircraft import scenarios as sc  # noqa: E402
from jaxrl_ag.envs.aircraft.env import AircraftEnv  # noqa: E402
from jaxrl_ag.envs.aircraft.pursuit import lead_pursuit  # noqa: E402

TERMS = ("cost_distance", "cost_input", "cost_fuel", "cost_level")
# the fuel-aware pursuit: no afterburner within 10 km or more than 45 deg off the aim heading
FUEL_AWARE = (10_000.0, 45.0)
MISSED = ("large_distance_behind", "altitude_dive", "turning_target", "turning_climbing_target")


def jitted_pilots(env, p, mppi) -> tuple[dict, object, object]:
    """The two pursuit pilots, the MPC's act and the env's step, jitted once for every episode."""
    pilots = {"pursuit": jax.jit(lambda s: lead_pursuit(p, s)),
              "fuel-aware pursuit": jax.jit(lambda s: lead_pursuit(p, s, *FUEL_AWARE))}
    return pilots, jax.jit(mppi.act), jax.jit(env.step)


def fly(env, p, name: str, pilot: str, mppi, max_steps: int, jitted) -> dict[str, float]:
    """One episode, tick by tick (`jitted`: `jitted_pilots`' step and pilots), with the cost terms
    summed."""
    pilots, act, step = jitted
    s = sc.scenario_state(name, p)
    plan = aircraft_pursuit_plan(env, p, s, mppi.horizon) if pilot == "mpc" else None
    out = {k: 0.0 for k in TERMS} | {"afterburner": 0, "min_pitch": 0.0, "ticks": 0}
    for t in range(max_steps):
        k = jax.random.fold_in(jax.random.key(0), t)
        if pilot == "mpc":
            a, plan = act(p, (s, plan), k)
        else:
            a = pilots[pilot](s)
        ts = step(k, s, a, p)
        for term in TERMS:
            out[term] += float(ts.info[term])
        out["afterburner"] += int(float(jnp.clip(a, -1.0, 1.0)[1]) > 0.0)
        out["min_pitch"] = min(out["min_pitch"], float(ts.state.aircraft.pitch))
        out["ticks"] = t + 1
        s = ts.state
        if bool(ts.terminated):
            break
    out["total"] = sum(out[term] for term in TERMS) + float(ts.info["cost_terminal"])
    out["captured"] = bool(ts.info["captured"])
    return out


def sweep_rows(env, p) -> list[str]:
    """Nominal cost per scenario, the sum and the sweep's captures of pursuit and fuel-aware pursuit."""
    from benchmarks.aircraft.scenarios import fly_all

    params_list = [sc.perturbed(p, o) for _, o in sc.PERTURBATIONS]
    rows = ["| pilot | nominal sum | captures | " + " | ".join(sc.SCENARIO_NAMES) + " |",
            "|---|---:|---:|" + "---:|" * len(sc.SCENARIO_NAMES)]
    for label, opts in (("pursuit", ()), ("fuel-aware pursuit", FUEL_AWARE)):
        out, _ = fly_all(env, label, params_list, sc.SCENARIO_NAMES, None, int(p.max_steps),
                         policy=lambda q, s, k, o=opts: lead_pursuit(q, s, *o))
        c = out["total_cost"][0]
        rows.append(f"| {label} | {c.sum():.1f} | {int(out['captured'].sum())}/{out['captured'].size} | "
                    + " | ".join(f"{x:.1f}" for x in c) + " |")
        print(rows[-1], flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--scenarios", nargs="+", default=list(MISSED), choices=sc.SCENARIO_NAMES)
    args = ap.parse_args(argv)
    env = AircraftEnv()
    p = env.default_params
    mppi = aircraft_mpc(env, p)
    lines = [f"# Aircraft pilots' cost terms ({jax.devices()[0].device_kind}, jax {jax.__version__})", "",
             *sweep_rows(env, p), "",
             "| scenario | pilot | ticks | captured | cost | distance | input | fuel | level | afterburner ticks "
             "| lowest pitch |", "|---|---|---:|:---:|---:|---:|---:|---:|---:|---:|---:|"]
    jitted = jitted_pilots(env, p, mppi)
    for name in args.scenarios:
        for pilot in ("pursuit", "fuel-aware pursuit", "mpc"):
            r = fly(env, p, name, pilot, mppi, int(p.max_steps), jitted)
            lines.append(f"| {name} | {pilot} | {r['ticks']} | {'yes' if r['captured'] else 'NO'} | "
                         f"{r['total']:.1f} | " + " | ".join(f"{r[t]:.1f}" for t in TERMS)
                         + f" | {r['afterburner']} | {r['min_pitch']:.0f} |")
            print(lines[-1], flush=True)
    lines += ["", "Written by `python benchmarks/aircraft/cost_terms.py`."]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, f"aircraft_cost_terms_{device_tag()}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
