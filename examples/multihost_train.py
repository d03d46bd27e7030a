"""Train one PPO run across several hosts: one process per host, every process runs this same script.

    # on host i of N (i = 0 .. N-1); HOST0 is host 0's address, reachable from every host
    python examples/multihost_train.py --coordinator HOST0:12345 --num-processes N --process-id i

`jax.distributed.initialize` connects the processes before anything touches a device; `jax.devices()` then
lists every host's devices, and a config with `devices=jax.device_count()` splits each seed's env batch
over all of them (`jaxrl_ag/algos/common/sharding.py`), parameters replicated, XLA's all-reduces crossing
hosts. Every process runs the same program; process 0 prints the result.

To try the wiring on one machine, two processes with 2 CPU devices each (docs/scaling.md):

    export JAX_PLATFORMS=cpu XLA_FLAGS=--xla_force_host_platform_device_count=2
    python examples/multihost_train.py --coordinator localhost:12345 --num-processes 2 --process-id 0 --tiny &
    python examples/multihost_train.py --coordinator localhost:12345 --num-processes 2 --process-id 1 --tiny
"""

from __future__ import annotations

import argparse
import json


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--coordinator", required=True, help="HOST:PORT of process 0")
    p.add_argument("--num-processes", type=int, required=True)
    p.add_argument("--process-id", type=int, required=True)
    p.add_argument("--env", default="cartpole")
    p.add_argument("--envs-per-device", type=int, default=64)
    p.add_argument("--tiny", action="store_true", help="the config's tiny preset (a check of the wiring)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import jax

    if jax.config.jax_platforms == "cpu":  # CPU processes exchange their all-reduces through gloo
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)

    from jax.experimental import multihost_utils

    from jaxrl_ag.algos import ppo

    n = jax.device_count()  # all hosts' devices
    over = dict(ppo.Config.PRESETS["tiny"]) if args.tiny else {}
    over["num_envs"] = n * (1 if args.tiny else args.envs_per_device)
    if args.tiny:  # one rollout per log interval
        over["total_steps"] = over["num_envs"] * over["num_steps"] * over["num_logs"]
    else:  # the default run's 150 rollouts
        over["total_steps"] = over["num_envs"] * ppo.Config().num_steps * 150
    cfg = ppo.Config(env=args.env, devices=n, **over)
    result = jax.jit(ppo.make_train(cfg))(jax.random.key(args.seed))
    returns = multihost_utils.process_allgather(result.eval.returns, tiled=True)
    # Parameters are replicated: every process holds all of them. Their L1 norm identifies the run.
    params_l1 = sum(float(jax.numpy.abs(x).sum()) for x in jax.tree.leaves(result.state.params))
    if jax.process_index() == 0:
        print(json.dumps({"processes": jax.process_count(), "devices": n, "local_devices": jax.local_device_count(),
                          "num_envs": cfg.num_envs, "env_steps": cfg.env_steps,
                          "eval_return_mean": float(returns.mean()), "params_l1": params_l1}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
