"""What the on-policy algorithms share: an actor-critic for any action space and a batched rollout.

`ActorCritic` picks a categorical actor for a `Discrete` space and a diagonal Gaussian for a `Box`
(the env clips samples to its box); `rollout` steps `num_envs` envs for `num_steps` steps under the
current policy and returns the time-major `Transition` record that REINFORCE and PPO learn from.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from jaxrl_ag.algos.common.networks import (
    CategoricalActor,
    GaussianActor,
    ValueNetwork,
    gaussian_entropy,
    gaussian_log_prob,
)
from jaxrl_ag.core.env import Env
from jaxrl_ag.core.spaces import Discrete


class Transition(NamedTuple):
    """One rollout step of every env; under `rollout` each leaf is (num_steps, num_envs, ...)."""

    obs: jax.Array  # the observation the action was chosen from
    action: jax.Array
    logp: jax.Array  # log-probability of `action` under the acting policy
    reward: jax.Array
    terminated: jax.Array  # float32 1.0 where the task ended (no bootstrap)
    done: jax.Array  # float32 1.0 where the episode ended either way
    final_obs: jax.Array  # s' of this step (the last real observation where the episode ended)
    episode_done: jax.Array  # bool, from `EpisodeStats`
    episode_return: jax.Array  # return of the episode that ended here (read where episode_done)
    episode_length: jax.Array


class ActorCritic:
    """Actor and critic networks for an action space: sample, log-prob, entropy and greedy action.

    `params` is `{"actor": ..., "critic": ...}`. A distribution is logits (discrete) or
    `(mean, log_std)`.
    """

    def __init__(self, space: Any, hidden: tuple[int, ...], activation: str,
                 log_std_init: float = 0.0):
        self.discrete = isinstance(space, Discrete)
        if self.discrete:
            self.actor = CategoricalActor(space.n, hidden, activation)
        else:
            self.actor = GaussianActor(space.shape[0], hidden, activation, log_std_init)
        self.critic = ValueNetwork(hidden, activation)

    def init(self, key: jax.Array, obs: jax.Array) -> dict[str, Any]:
        ka, kc = jax.random.split(key)
        return {"actor": self.actor.init(ka, obs), "critic": self.critic.init(kc, obs)}

    def dist(self, params: dict[str, Any], obs: jax.Array) -> Any:
        return self.actor.apply(params["actor"], obs)

    def value(self, params: dict[str, Any], obs: jax.Array) -> jax.Array:
        return self.critic.apply(params["critic"], obs)

    def sample(self, dist: Any, key: jax.Array) -> jax.Array:
        if self.discrete:
            return jax.random.categorical(key, dist).astype(jnp.int32)
        mean, log_std = dist
        return mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)

    def log_prob(self, dist: Any, action: jax.Array) -> jax.Array:
        if self.discrete:
            return jnp.take_along_axis(jax.nn.log_softmax(dist), action[..., None], axis=-1)[..., 0]
        return gaussian_log_prob(*dist, action)

    def entropy(self, dist: Any) -> jax.Array:
        if self.discrete:
            logp = jax.nn.log_softmax(dist)
            return -jnp.sum(jnp.exp(logp) * logp, axis=-1)
        mean, log_std = dist
        return jnp.broadcast_to(gaussian_entropy(log_std), mean.shape[:-1])

    def greedy(self, dist: Any) -> jax.Array:
        if self.discrete:
            return jnp.argmax(dist, axis=-1).astype(jnp.int32)
        return dist[0]


def make_act(policy: ActorCritic, deterministic: bool = True):
    """`act(params, obs, key) -> action` for one observation: the mode, or a sample."""

    def act(params, obs, key):
        dist = policy.dist(params, obs)
        return policy.greedy(dist) if deterministic else policy.sample(dist, key)

    return act


def rollout(env: Env, env_params: Any, policy: ActorCritic, params: Any, env_state: Any,
            obs: jax.Array, key: jax.Array,
            num_steps: int) -> tuple[tuple[Any, jax.Array], Transition]:
    """Step the batch of envs (`EpisodeStats(AutoReset(...))`, leading axis num_envs) `num_steps`
    times.

    Returns `((env_state, obs), traj)` with `traj` a `Transition` of (num_steps, num_envs, ...)
    leaves.
    """
    n = obs.shape[0]

    def step(carry, k):
        env_state, obs = carry
        k_act, k_env = jax.random.split(k)
        dist = policy.dist(params, obs)
        action = policy.sample(dist, k_act)
        ts = jax.vmap(env.step, in_axes=(0, 0, 0, None))(jax.random.split(k_env, n), env_state,
                                                         action, env_params)
        tr = Transition(obs, action, policy.log_prob(dist, action), ts.reward,
                        ts.terminated.astype(jnp.float32), ts.done.astype(jnp.float32),
                        ts.info["final_obs"], ts.info["episode_done"], ts.info["episode_return"],
                        ts.info["episode_length"])
        return (ts.state, ts.obs), tr

    return jax.lax.scan(step, (env_state, obs), jax.random.split(key, num_steps))
