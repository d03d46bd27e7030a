"""MJX solver settings for the walker: agreement with MuJoCo C and cost of each variant.

A variant is `iterations:ls_iterations[:token...]`, the tokens (any order) a solver (`newton`, `cg`), a
contact set (`all`, `feet-legs`, `feet`: jaxrl_ag.envs.walker.CONTACT_SETS), an integrator (`rk4`: ours,
`jaxrl_ag.envs.walker.rk4_step`, the default; `rk4-mjx`: `mjx.step` with the model's RK4; `euler`,
`euler-nodamp` (eulerdamp disabled), `implicitfast`: `mjx.step` with that integrator), a Newton loop
(`scan`, the default, or `while`: jaxrl_ag.envs.walker.Physics.solver_loop) and `unroll`.

Accuracy. `--states` states visited by uniform-random-action episodes of Gymnasium's `Walker2d-v5`
(tests/walker_reference.py), each with its action and MuJoCo's warm start. Reference: Gymnasium's own step
from each (MuJoCo C, float64, the unchanged walker2d_v5.xml: Newton, 100 iterations, 50 line-search steps,
every geom colliding). For each variant, the MJX control step (4 physics steps, float32) from the same
state: max and 99th-percentile error of the observation (17 components; qvel clipped to 10 as the obs),
the number of states whose observation is off by more than 1e-3, the largest reward error, and the number
of states whose termination differs. `c_same_obs_err` is MuJoCo C (float64) run with the variant's settings
against the reference: the error of the settings alone, without float32.

Timing: the accuracy run's `jax.jit(jax.vmap(physics))` over all the states, one control step, first call
(compile + run) and best of `--repeats` after it; with `--n-envs` (comma-separated), the same over the states
tiled to each n. `--profile` adds the per-step
cost of the default settings at each n: one `mjx.forward`, one RK4 physics step, the control step's
physics, `Walker.step` and `AutoReset(TimeLimit(walker)).step` with random actions (as in
benchmarks/throughput.py).

    python benchmarks/studies/walker_solver_variants.py --out benchmarks/results/walker_solver_variants_cpu \\
        --repeats 1 --variants 5:2,5:4,6:2,5:3,6:4,5:4:all,5:4:feet,100:50:all:rk4-mjx,5:4:while,5:4:euler # run to 6:4
    python benchmarks/studies/walker_solver_variants.py --out /tmp/w --smoke                      # CPU, minutes
    python benchmarks/studies/walker_solver_variants.py --out benchmarks/results/walker_solver_c_sweep --c-only \
        --states 5000 --variants 3:1,4:2,4:4,5:1,5:2,5:4,6:2,5:2:feet,5:2:all,6:4:cg,20:4:cg
    python benchmarks/studies/walker_solver_variants.py --out DIR --n-envs 4096,32768 --profile \\
        --variants 5:2,5:2:while,5:2:unroll,6:2,5:2:all,100:50:all:rk4-mjx               # GPU

The JSON is rewritten after each variant (a run cut short keeps what it has), then an MD table.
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
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests"))

from benchmarks.studies.timing import first_and_best  # noqa: E402
from jaxrl_ag.envs import walker as W  # noqa: E402

INTEGRATORS = ("rk4", "rk4-mjx", "euler", "euler-nodamp", "implicitfast")
DEFAULT_VARIANTS = ("5:1,6:1,5:2,6:2,6:4,4:1,4:4,3:1,5:1:all,5:1:feet,100:50:all,100:50:all:rk4-mjx,6:4:cg,"
                    "5:1:euler,5:1:implicitfast")
TOL = 1e-3


def parse_variant(spec: str) -> dict:
    parts = spec.strip().split(":")
    if len(parts) < 2:
        raise ValueError(f"variant {spec!r}: expected iterations:ls_iterations[:token...]")
    v = {"iterations": int(parts[0]), "ls_iterations": int(parts[1]), "solver": "newton", "contacts":
         W.Physics.contacts, "integrator": "rk4", "unroll": False, "solver_loop": W.Physics.solver_loop}
    for tok in parts[2:]:
        if tok in W.SOLVERS:
            v["solver"] = tok
        elif tok in W.CONTACT_SETS:
            v["contacts"] = tok
        elif tok in INTEGRATORS:
            v["integrator"] = tok
        elif tok == "unroll":
            v["unroll"] = True
        elif tok in W.SOLVER_LOOPS:
            v["solver_loop"] = tok
        else:
            raise ValueError(f"variant {spec!r}: unknown token {tok!r}")
    physics(v)  # ValueError for bad settings
    return v


def name_of(v: dict) -> str:
    toks = [str(v["iterations"]), str(v["ls_iterations"])]
    toks += [t for t, d in ((v["solver"], "newton"), (v["contacts"], W.Physics.contacts), (v["integrator"], "rk4"),
                            (v["solver_loop"], W.Physics.solver_loop)) if t != d]
    return ":".join(toks + (["unroll"] if v["unroll"] else []))


def physics(v: dict) -> W.Physics:
    return W.Physics(v["iterations"], v["ls_iterations"], v["solver"], v["contacts"], v["unroll"], v["solver_loop"])


def c_model(v: dict):
    """MuJoCo C model with the variant's settings (its integrator included)."""
    import mujoco

    m = W.load_model(physics(v))
    integ = v["integrator"]
    if integ.startswith("euler"):
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        if integ == "euler-nodamp":
            m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    elif integ == "implicitfast":
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return m


def physics_fn(v: dict):
    """(qpos, qvel, qacc_warmstart, ctrl) -> (qpos, qvel, qacc_warmstart) of one control step, one env."""
    if v["integrator"] == "rk4":
        p = physics(v)
        return lambda q, qd, w, a: W.physics_step(p, q, qd, w, a)
    from mujoco import mjx

    with jax.ensure_compile_time_eval():
        mx = mjx.put_model(c_model(v))

    def step(q, qd, w, a):
        d = mjx.make_data(mx).replace(qpos=q, qvel=qd, qacc_warmstart=w, ctrl=a)
        d, _ = jax.lax.scan(lambda d, _: (mjx.step(mx, d), None), d, None, length=W.FRAME_SKIP,
                            unroll=W.FRAME_SKIP if v["unroll"] else 1)
        return d.qpos, d.qvel, d.qacc_warmstart

    return step


def obs_of(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    return np.concatenate([qpos[:, 1:], np.clip(qvel, -W.QVEL_CLIP, W.QVEL_CLIP)], 1)


def reward_of(q0: np.ndarray, q1: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gymnasium's reward and termination from qpos before/after (healthy ranges of walker2d_v5.py)."""
    healthy = (0.8 < q1[:, 1]) & (q1[:, 1] < 2.0) & (-1.0 < q1[:, 2]) & (q1[:, 2] < 1.0)
    r = (q1[:, 0] - q0[:, 0]) / (W.FRAME_SKIP * 0.002) + healthy - 1e-3 * np.sum(a**2, 1)
    return r, ~healthy


def c_same_settings(v: dict, s: dict) -> np.ndarray:
    """Obs after one control step of MuJoCo C (float64) run with the variant's settings."""
    import mujoco

    m = c_model(v)
    d = mujoco.MjData(m)
    q, qd = [], []
    for i in range(len(s["qpos"])):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.ctrl[:] = (s["qpos"][i], s["qvel"][i], s["qacc_warmstart"][i],
                                                               s["action"][i])
        mujoco.mj_step(m, d, nstep=W.FRAME_SKIP)
        q.append(d.qpos.copy())
        qd.append(d.qvel.copy())
    return obs_of(np.array(q), np.array(qd))


def accuracy(v: dict, s: dict, ref: dict, repeats: int) -> dict:
    """Errors against the reference; also the time of the control step over all the states (best of
    `repeats` after the first call)."""
    f = jax.jit(jax.vmap(physics_fn(v)))
    args = [jnp.asarray(s[k], jnp.float32) for k in ("qpos", "qvel", "qacc_warmstart", "action")]
    first, best = first_and_best(f, args, repeats)
    q, qd, _ = f(*args)
    q, qd = np.asarray(q, np.float64), np.asarray(qd, np.float64)
    finite = np.isfinite(q).all(1) & np.isfinite(qd).all(1)
    err = np.abs(obs_of(q, qd) - ref["obs"]).max(1)
    r, term = reward_of(s["qpos"], q, s["action"])
    rerr = np.abs(r - ref["reward"])
    c_err = np.abs(c_same_settings(v, s) - ref["obs"]).max(1)
    return {"obs_err_max": float(np.nanmax(err)), "obs_err_p99": float(np.nanquantile(err, 0.99)),
            "obs_err_median": float(np.nanmedian(err)), "n_obs_over_tol": int((~(err <= TOL)).sum()),
            "reward_err_max": float(np.nanmax(rerr)), "n_reward_over_tol": int((~(rerr <= TOL)).sum()),
            "n_termination_differs": int((term != ref["terminated"]).sum()), "n_nonfinite": int((~finite).sum()),
            "c_same_obs_err_max": float(c_err.max()), "c_same_n_over_tol": int((c_err > TOL).sum()),
            "first_call_s": first, "ms_per_control_step_all_states": 1e3 * best}


def _tile(s: dict, n: int) -> list[jax.Array]:
    idx = np.arange(n) % len(s["qpos"])
    return [jnp.asarray(s[k][idx], jnp.float32) for k in ("qpos", "qvel", "qacc_warmstart", "action")]


def timing(v: dict, s: dict, n: int, repeats: int) -> dict:
    first, best = first_and_best(jax.jit(jax.vmap(physics_fn(v))), _tile(s, n), repeats)
    return {"n_envs": n, "ms_per_control_step": 1e3 * best, "first_call_s": first,
            "physics_steps_per_s": n / best}


def profile(s: dict, n: int, repeats: int) -> dict:
    """Per-step cost of the default walker at n envs (ms per call over the batch)."""
    from mujoco import mjx

    import jaxrl_ag
    from jaxrl_ag.core import AutoReset

    p = W.Physics()
    _, mx = W.mjx_model(p)
    q, qd, w, a = _tile(s, n)

    def data(q, qd, w, a):
        return mjx.make_data(mx).replace(qpos=q, qvel=qd, qacc_warmstart=w, ctrl=a)

    out = {"n_envs": n}
    fns = {
        "forward": (jax.vmap(lambda *x: W.forward(mx, data(*x), p.solver_loop).qacc), (q, qd, w, a)),
        "rk4_step": (jax.vmap(lambda *x: W.rk4_step(mx, data(*x), p.unroll, p.solver_loop).qpos), (q, qd, w, a)),
        "physics_control_step": (jax.vmap(lambda *x: W.physics_step(p, *x)), (q, qd, w, a)),
    }
    env, params = jaxrl_ag.make("walker")
    ar = AutoReset(env)
    keys = jax.random.split(jax.random.key(0), n)
    _, st = jax.vmap(ar.reset, in_axes=(0, None))(keys, params)
    st = st.replace(env_state=W.WalkerState(q, qd, w))
    fns["env_step"] = (jax.vmap(lambda k, s_, a_: env.unwrapped.step(k, s_.env_state, a_, params).obs),
                       (keys, st, a))
    space = ar.action_space(params)

    def autoreset_random(k, s_):
        ka, ks = jax.random.split(k)
        return ar.step(ks, s_, space.sample(ka), params).obs

    fns["autoreset_step_random_action"] = (jax.vmap(autoreset_random), (keys, st))
    for name, (f, args) in fns.items():
        first, best = first_and_best(jax.jit(f), args, repeats)
        out[name + "_ms"] = 1e3 * best
        out[name + "_first_call_s"] = first
        print(f"profile n={n} {name:<30} {1e3 * best:9.3f} ms (first call {first:.1f} s)", flush=True)
    return out


def write(out: str, res: dict) -> None:
    with open(os.path.join(out, "walker_solver_variants.json"), "w") as fh:
        json.dump(res, fh, indent=1)
    ns = res["n_envs"]
    rows = [r for r in res["variants"] if "c_only" not in r]
    lines = [f"# Walker MJX solver variants ({res['device']}, jax {res['jax']}, mujoco {res['mujoco']}, "
             f"mujoco-mjx {res['mujoco_mjx']})", "",
             f"Accuracy: {res['n_states']} states of random-action episodes of Gymnasium's Walker2d-v5; reference: "
             "Gymnasium's step (MuJoCo C, float64, Newton 100:50, all contacts). One control step (4 physics "
             f"steps). Tolerance {TOL}. Timing: jit(vmap(physics)) over n envs, one control step, best of "
             f"{res['repeats']}." + (f" {res['note']}" if "note" in res else ""), "",
             "| variant | obs err max | obs err p99 | states obs > tol | reward err max | states reward > tol | "
             "termination differs | C same settings: obs err max | first call (s) | ms/step all states |"
             + "".join(f" ms/step n={n} |" for n in ns),
             "|---|---|---|---|---|---|---|---|---|---|" + "---|" * len(ns)]
    for r in rows:
        a = r.get("accuracy")
        acc = (f"{a['obs_err_max']:.1e} | {a['obs_err_p99']:.1e} | {a['n_obs_over_tol']} | {a['reward_err_max']:.1e} | "
               f"{a['n_reward_over_tol']} | {a['n_termination_differs']} | {a['c_same_obs_err_max']:.1e} | "
               f"{a['first_call_s']:.0f} | {a['ms_per_control_step_all_states']:.1f}") if a else " | ".join(["-"] * 9)
        t = {x["n_envs"]: x for x in r.get("timing", [])}
        tim = "".join(f" {t[n]['ms_per_control_step']:.2f} |" if n in t else " - |" for n in ns)
        lines.append(f"| {r['variant']} | {acc} |{tim}" + (f" {r['note']}" if "note" in r else ""))
    c_only = [r for r in res["variants"] if "c_only" in r]
    if c_only:
        lines += ["", f"MuJoCo C (float64) with each variant's settings against the reference, {res['n_states']} "
                  "states:", "", "| variant | obs err max | states > tol |", "|---|---|---|"]
        lines += [f"| {r['variant']} | {r['c_only']['c_same_obs_err_max']:.1e} | {r['c_only']['c_same_n_over_tol']} |"
                  for r in c_only]
    for p in res.get("profile", []):
        lines += ["", f"Per-step cost, default settings, {p['n_envs']} envs (ms per call over the batch):", ""]
        lines += [f"- {k[:-3]}: {v:.3f} ms" for k, v in p.items() if k.endswith("_ms")]
    with open(os.path.join(out, "walker_solver_variants.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="benchmarks/results/walker_solver_variants")
    ap.add_argument("--variants", default=None, help=f"comma-separated (default {DEFAULT_VARIANTS})")
    ap.add_argument("--states", type=int, default=5000, help="accuracy states (default 5000)")
    ap.add_argument("--n-envs", default="", help="timing batch sizes, comma-separated (default none: the accuracy "
                    "run's time over all states is reported)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1, help="of the states (tests/test_walker.py uses seed 0)")
    ap.add_argument("--skip-accuracy", action="store_true")
    ap.add_argument("--c-only", action="store_true", help="only MuJoCo C with each variant's settings (no MJX): "
                    "cheap, for many states")
    ap.add_argument("--profile", action="store_true", help="per-step cost breakdown of the default settings")
    ap.add_argument("--smoke", action="store_true", help="variants 5:1 and 3:1, 64 states")
    args = ap.parse_args(argv)
    variants = [parse_variant(x) for x in (args.variants or ("5:1,3:1" if args.smoke else DEFAULT_VARIANTS)).split(",")]
    n_states = 64 if args.smoke else args.states
    ns = [int(x) for x in args.n_envs.split(",") if x]
    repeats = 2 if args.smoke else args.repeats
    os.makedirs(args.out, exist_ok=True)
    import importlib.metadata

    import mujoco
    import walker_reference as ref_mod

    res = {"device": jax.devices()[0].device_kind, "platform": jax.devices()[0].platform, "jax": jax.__version__,
           "mujoco": mujoco.__version__, "mujoco_mjx": importlib.metadata.version("mujoco-mjx"),
           "n_states": n_states, "seed": args.seed, "n_envs": ns, "repeats": repeats, "tolerance": TOL,
           "variants": []}
    t_all = time.perf_counter()
    s = ref_mod.random_states(n_states, args.seed)
    ref = ref_mod.step_from(s)
    for v in variants:
        r = {"variant": name_of(v), **v}
        res["variants"].append(r)
        if args.c_only:
            e = np.abs(c_same_settings(v, s) - ref["obs"]).max(1)
            r["c_only"] = {"c_same_obs_err_max": float(e.max()), "c_same_n_over_tol": int((e > TOL).sum())}
            write(args.out, res)
            print(f"{r['variant']:<24} C same settings: obs err max {e.max():.2e}, {int((e > TOL).sum())} states > "
                  f"{TOL}", flush=True)
        elif not args.skip_accuracy:
            r["accuracy"] = a = accuracy(v, s, ref, repeats)
            write(args.out, res)
            print(f"{r['variant']:<24} obs err max {a['obs_err_max']:.2e} p99 {a['obs_err_p99']:.2e}, "
                  f"{a['n_obs_over_tol']} states > {TOL}; reward err max {a['reward_err_max']:.2e}; termination "
                  f"differs on {a['n_termination_differs']}; C same settings {a['c_same_obs_err_max']:.2e} "
                  f"(first call {a['first_call_s']:.0f} s; {a['ms_per_control_step_all_states']:.1f} ms a control "
                  f"step of all {n_states})", flush=True)
        if ns:
            r["timing"] = []
            for n in ns:
                t = timing(v, s, n, repeats)
                r["timing"].append(t)
                write(args.out, res)
                print(f"{r['variant']:<24} n={n}: {t['ms_per_control_step']:.3f} ms per control step "
                      f"(first call {t['first_call_s']:.0f} s)", flush=True)
    if args.profile:
        res["profile"] = [profile(s, n, repeats) for n in (ns or [n_states])]
    res["wall_s"] = time.perf_counter() - t_all
    write(args.out, res)
    print(f"wrote {args.out}/walker_solver_variants.{{json,md}} ({res['wall_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
