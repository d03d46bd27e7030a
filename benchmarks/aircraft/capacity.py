"""Real-time capacity of the aircraft simulator, the thesis's measurement (Seppälä 2021, ch. 8.3): the largest
number N of aircraft whose policy inference (an MLP of ~100,000 parameters, thesis ch. 6.1.1: the best actor
had about 100k) plus env step fit in one 10-ms frame (a 100-Hz simulation), vectorised over the N aircraft
on one device; and the same for the MPC reference (MPPI, its samples x horizon x iterations per decision).

One frame = one jitted call: obs (N, 22) -> MLP 22-256-256-128-4 (tanh) -> actions (N, 4) -> N env steps ->
next state and obs (state buffers donated, nothing leaves the device). Latency = the median wall time of
`--repeats` such calls, each waited for (`block_until_ready`), after compile and warm-up. Search: N doubles
from `--start` until the median exceeds the budget (or `--max-n`, or an allocation fails), then bisects between
the last N that fit and the first that did not, to within 2 %. Random weights (the cost does not depend on
them); matmuls at the backend's default precision (TF32 on H100: a policy needs no more).

    python benchmarks/aircraft/capacity.py --out benchmarks/results           # CPU
    python benchmarks/aircraft/capacity.py --smoke --out /tmp/cap              # < 60 s
    python benchmarks/aircraft/capacity.py --out $OUT                          # GPU (same script)

Writes `aircraft_capacity_<device>.{json,md,csv}` to --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))

from benchmarks import RESULTS  # noqa: E402
from jaxrl_ag.envs.aircraft.env import OBS_DIM, AircraftEnv  # noqa: E402

HIDDEN = (256, 256, 128)


def device_tag() -> str:
    d = jax.devices()[0]
    return f"cpu-{os.cpu_count()}core" if d.platform == "cpu" else d.device_kind.replace(" ", "_")


def init_mlp(key: jax.Array, sizes=(OBS_DIM, *HIDDEN, 4)) -> list[tuple[jax.Array, jax.Array]]:
    """LeCun-normal weights, zero biases: [(W (in, out), b (out,)), ...]."""
    layers = []
    shapes = list(zip(sizes[:-1], sizes[1:], strict=True))
    for k, (n_in, n_out) in zip(jax.random.split(key, len(shapes)), shapes, strict=True):
        layers.append((jax.random.normal(k, (n_in, n_out), jnp.float32) / np.sqrt(n_in), jnp.zeros((n_out,))))
    return layers


def mlp(layers, obs: jax.Array) -> jax.Array:
    """(N, 22) -> (N, 4) actions in [-1, 1]: relu hidden layers, tanh output."""
    x = obs
    for w, b in layers[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = layers[-1]
    return jnp.tanh(x @ w + b)


def num_params(layers) -> int:
    return int(sum(w.size + b.size for w, b in layers))


def time_calls(fn, carry, repeats: int, warmup: int = 2):
    """Median and 90th-percentile seconds of `carry = fn(*carry)` calls (each waited for); carry is donated."""
    for _ in range(warmup):
        carry = jax.block_until_ready(fn(*carry))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        carry = jax.block_until_ready(fn(*carry))
        ts.append(time.perf_counter() - t0)
    ts.sort()
    return statistics.median(ts), ts[min(len(ts) - 1, int(0.9 * len(ts)))], carry


def search(measure, start: int, max_n: int, budget_s: float, log: list, label: str, quantum: int = 1) -> int:
    """Largest N (a multiple of `quantum`) with measure(N) <= budget: doubling, then bisection to 2 %."""

    def ok(n):
        try:
            med, p90 = measure(n)
        except Exception as e:  # an allocation failure ends the search like a missed deadline
            print(f"  {label} N={n}: failed ({type(e).__name__}: {str(e)[:80]})", flush=True)
            log.append({"what": label, "n": n, "median_ms": None, "p90_ms": None, "fits": False})
            return False
        fits = med <= budget_s
        log.append({"what": label, "n": n, "median_ms": round(med * 1e3, 4), "p90_ms": round(p90 * 1e3, 4),
                    "fits": fits})
        print(f"  {label} N={n}: median {med * 1e3:.3f} ms, p90 {p90 * 1e3:.3f} ms {'ok' if fits else 'over'}",
              flush=True)
        return fits

    n, good = start, 0
    while n <= max_n and ok(n):
        good, n = n, n * 2
    if good == 0:  # even `start` missed: halve until one fits
        hi = n
        while n > 1 and not good:
            n //= 2
            if ok(n):
                good = n
            else:
                hi = n
        if not good:
            return 0
        n = hi if hi > good else good * 2
    if n > max_n:
        return good  # the cap, not the budget, stopped the search
    lo, hi = good, n
    while hi - lo > max(quantum, int(0.02 * lo)):
        mid = (lo + hi) // 2 // quantum * quantum
        if mid <= lo:
            break
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=RESULTS)
    ap.add_argument("--smoke", action="store_true", help="small caps and few repeats: < 60 s on a CPU")
    ap.add_argument("--budget-ms", type=float, default=10.0, help="the frame: 10 ms = a 100-Hz simulation")
    ap.add_argument("--start", type=int, default=1024)
    ap.add_argument("--max-n", type=int, default=1 << 24)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--mpc-max-n", type=int, default=1 << 17)
    ap.add_argument("--skip-mpc", action="store_true")
    ap.add_argument("--learned", default=None, metavar="STEM",
                    help="time the stored learned pilot (STEM.msgpack + STEM.json, benchmarks/aircraft/learned.py: its "
                         "actor with its observation normalisation) instead of the random-weight MLP")
    args = ap.parse_args(argv)
    if args.smoke:
        args.max_n, args.repeats, args.mpc_max_n = min(args.max_n, 4096), 3, 2
    os.makedirs(args.out, exist_ok=True)
    budget = args.budget_ms / 1e3
    tag = device_tag() + ("_learned" if args.learned else "") + ("_smoke" if args.smoke else "")
    env = AircraftEnv()
    p = env.default_params
    layers = init_mlp(jax.random.key(0))
    n_par = num_params(layers)
    flops_per_aircraft = 2 * sum(w.size for w, _ in layers)
    mlp_layers, policy_name = [OBS_DIM, *HIDDEN, 4], "random-weight MLP"
    policy = mlp
    if args.learned:
        from jaxrl_ag.algos import get as get_algo
        from jaxrl_ag.algos.common.policy_file import load_policy

        # TD3/DDPG: PolicyParams (the actor and its obs statistics); PPO: {"actor", "critic"}
        algo, cfg, layers, _ = load_policy(args.learned)
        act = jax.vmap(get_algo(algo).make_act(cfg), in_axes=(None, 0, None))
        policy = lambda w, obs: act(w, obs, key)  # noqa: E731  (deterministic: the key is unused)
        actor = layers["actor"] if isinstance(layers, dict) else layers.actor
        kernels = [x for path, x in jax.tree_util.tree_leaves_with_path(actor)
                   if "kernel" in jax.tree_util.keystr(path)]
        n_par = int(sum(x.size for x in jax.tree.leaves(actor)))
        flops_per_aircraft = 2 * sum(int(x.size) for x in kernels)
        hidden = getattr(cfg, "actor_hidden", None) or cfg.hidden
        mlp_layers, policy_name = [OBS_DIM, *hidden, 4], f"learned {algo} pilot {args.learned}"
        # its training env's settings: a pursuit-assisted pilot's frame includes the pursuit pilot
        p = p.replace(**{**cfg.env_params, "reward_scale": 1.0})
    key = jax.random.key(1)
    print(f"device {jax.devices()[0].device_kind}, {policy_name}: {n_par} params, budget {args.budget_ms} ms",
          flush=True)
    log: list[dict] = []
    load0 = os.getloadavg()[0]  # other processes on the machine skew the CPU timings: recorded

    step = jax.vmap(env.step, in_axes=(None, 0, 0, None))

    @jax.jit
    def reset(n_keys):
        return jax.vmap(env.reset, in_axes=(0, None))(n_keys, p)

    def frame(w, state, obs):
        a = policy(w, obs)
        ts = step(key, state, a, p)
        return w, ts.state, ts.obs

    frame_j = jax.jit(frame, donate_argnums=(1, 2))
    # (the actions overwrite 4 obs columns so that the next call depends on this one: nothing is skipped)
    policy_j = jax.jit(lambda w, obs: (w, obs.at[:, :4].set(policy(w, obs))), donate_argnums=(1,))
    env_j = jax.jit(lambda state, a: (step(key, state, a, p).state, a), donate_argnums=(0,))

    def measure(n):
        obs, state = reset(jax.random.split(jax.random.key(2), n))
        med, p90, _ = time_calls(frame_j, (layers, state, obs), args.repeats)
        return med, p90

    t0 = time.perf_counter()
    cap = search(measure, args.start, args.max_n, budget, log, "policy+env", quantum=max(1, args.start // 16))
    search_s = time.perf_counter() - t0
    split = {}
    if cap:
        obs, state = reset(jax.random.split(jax.random.key(2), cap))
        a = jax.block_until_ready(policy(layers, obs))
        split["policy_ms"] = time_calls(policy_j, (layers, obs), args.repeats)[0] * 1e3  # donates obs
        split["env_step_ms"] = time_calls(env_j, (state, a), args.repeats)[0] * 1e3
        # Amortised: 10 frames in one scan (no per-call dispatch), per frame.
        obs, state = reset(jax.random.split(jax.random.key(2), cap))
        scan10 = jax.jit(lambda w, s, o: (w, *jax.lax.scan(lambda c, _: (frame(w, *c)[1:], None), (s, o), None, 10)[0]),
                         donate_argnums=(1, 2))
        split["frame_in_scan_ms"] = time_calls(scan10, (layers, state, obs), max(3, args.repeats // 5))[0] * 1e2
        split = {k: round(v, 4) for k, v in split.items()}
    gflops = cap * flops_per_aircraft / budget / 1e9 if cap else 0.0
    # The device's dense float32 matmul rate (default precision) for scale: the policy cannot beat it.
    m = 4096 if jax.devices()[0].platform != "cpu" else 1024
    xm = jax.random.normal(jax.random.key(5), (m, m), jnp.float32)
    mm = jax.jit(lambda a, b: (a, (a @ b) * (1.0 / m)))
    mm_s = time_calls(mm, (xm, xm), 10)[0]
    matmul_gflops = 2 * m**3 / mm_s / 1e9

    mpc = {}
    if not args.skip_mpc:
        from jaxrl_ag.algos.baselines import AIRCRAFT_MPC, aircraft_mpc
        from jaxrl_ag.envs.aircraft import scenarios as sc

        mppi = aircraft_mpc(env, p)
        s1 = sc.scenario_state("large_distance_ahead", p)

        def mpc_frame(plan, state, k):
            a, plan = jax.vmap(mppi.act, in_axes=(None, 0, None))(p, (state, plan), k)
            ts = step(key, state, a, p)
            return plan, ts.state, jax.random.fold_in(k, 1)

        mpc_j = jax.jit(mpc_frame, donate_argnums=(0, 1))

        def measure_mpc(n):
            state = jax.tree.map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), s1)
            plan = jnp.broadcast_to(mppi.initial_plan(p), (n, mppi.horizon, 4))
            med, p90, _ = time_calls(mpc_j, (plan, state, jax.random.key(3)), max(3, args.repeats // 5), warmup=1)
            return med, p90

        steps_per_decision = mppi.num_samples * mppi.horizon * mppi.iterations
        cap_frame = search(measure_mpc, 1, args.mpc_max_n, budget, log, "mpc@frame")
        cap_tick = search(measure_mpc, 1, args.mpc_max_n, float(p.dt), log, "mpc@tick")
        one = next((r for r in log if r["what"].startswith("mpc") and r["n"] == 1 and r["median_ms"]), None)
        mpc = {"settings": AIRCRAFT_MPC, "model_steps_per_decision": steps_per_decision,
               "capacity_at_budget": cap_frame, "capacity_at_1s_tick": cap_tick,
               "decision_ms_one_aircraft": one["median_ms"] if one else None}

    result = {"device": jax.devices()[0].device_kind, "tag": tag, "budget_ms": args.budget_ms,
              "policy": policy_name, "mlp_params": n_par, "mlp_layers": mlp_layers,
              "flops_per_aircraft": int(flops_per_aircraft),
              "capacity": cap, "capped_by_max_n": bool(cap and cap * 2 > args.max_n), "at_capacity": split,
              "policy_gflops_at_capacity": round(gflops, 1), "matmul_gflops": round(matmul_gflops, 1),
              "search_s": round(search_s, 1), "mpc": mpc,
              "repeats": args.repeats, "jax": jax.__version__,
              "load_average_1min_before_after": [round(load0, 2), round(os.getloadavg()[0], 2)]}
    with open(os.path.join(args.out, f"aircraft_capacity_{tag}.json"), "w") as f:
        json.dump({**result, "log": log}, f, indent=2)
    with open(os.path.join(args.out, f"aircraft_capacity_{tag}.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["what", "n", "median_ms", "p90_ms", "fits"])
        w.writeheader()
        w.writerows(log)
    lines = [f"# Aircraft real-time capacity ({result['device']}, tag {tag})", "",
             f"Largest N aircraft whose policy inference ({policy_name}, MLP {result['mlp_layers']}, {n_par} params) + "
             "env step "
             f"fit in {args.budget_ms:g} ms (median of {args.repeats} single-frame calls): **{cap:,}**"
             + (" (the --max-n cap)" if result["capped_by_max_n"] else "") + ". Load average (1 min) before/after: "
             f"{result['load_average_1min_before_after']} on {os.cpu_count()} cores.", "",
             f"At N = {cap:,}: " + ", ".join(f"{k} {v} ms" for k, v in split.items())
             + f"; policy arithmetic {gflops:.1f} GFLOP/s ({flops_per_aircraft:,} FLOP per aircraft); a dense "
             f"{m}x{m} float32 matmul on this device: {matmul_gflops:.1f} GFLOP/s.", ""]
    if mpc:
        lines += [f"MPC reference (MPPI {mpc['settings']['num_samples']} samples x {mpc['settings']['horizon']} s x "
                  f"{mpc['settings']['iterations']} iterations = {mpc['model_steps_per_decision']:,} model steps per "
                  f"decision): one aircraft's decision {mpc['decision_ms_one_aircraft']} ms; capacity "
                  f"{mpc['capacity_at_budget']} aircraft in {args.budget_ms:g} ms, {mpc['capacity_at_1s_tick']} in the "
                  "model's own 1-s tick.", ""]
    lines += ["Written by `benchmarks/aircraft/capacity.py`; every measured N is in the CSV."]
    with open(os.path.join(args.out, f"aircraft_capacity_{tag}.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
