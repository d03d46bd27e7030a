"""TD-MPC2: the discrete-regression pieces, SimNorm, MPPI on a known quadratic cost, the losses against a
float64 NumPy transcription of the official PyTorch `_update`, the sub-trajectory sampler, bf16 planning
against float32, config refusal, bit-identical resume, and a tiny preset learning cartpole-continuous."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_ag.algos import tdmpc2
from jaxrl_ag.algos.common import checkpoint
from jaxrl_ag.algos.tdmpc2 import buffer as replay
from jaxrl_ag.algos.tdmpc2 import loss as L
from jaxrl_ag.algos.tdmpc2 import model as M
from jaxrl_ag.algos.tdmpc2 import planner as P

# --- discrete regression, SimNorm, Mish ---------------------------------------------------------------


def test_symlog_and_symexp_are_inverse():
    x = np.concatenate([np.linspace(-1e4, 1e4, 2001), np.logspace(-6, 4, 200), -np.logspace(-6, 4, 200)])
    x = jnp.asarray(x, jnp.float32)
    np.testing.assert_allclose(M.symexp(M.symlog(x)), x, rtol=2e-6, atol=1e-7)
    y = jnp.linspace(-12.0, 12.0, 1001)
    np.testing.assert_allclose(M.symlog(M.symexp(y)), y, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(M.symlog(jnp.float32(np.e - 1)), 1.0, rtol=1e-6)


def test_two_hot_round_trip():
    nb, lo, hi = 101, -10.0, 10.0
    x = jnp.asarray(np.concatenate([np.linspace(-2e4, 2e4, 4001), np.linspace(-3, 3, 601)]), jnp.float32)
    p = M.two_hot(x, nb, lo, hi)
    chex.assert_shape(p, (x.shape[0], nb))
    np.testing.assert_allclose(p.sum(-1), 1.0, rtol=1e-6)
    assert int(jnp.max(jnp.sum(p > 0, -1))) <= 2  # mass on at most two neighbouring bins
    # decoding the encoding (logits = log p) gives the scalar back, inside the support
    back = M.two_hot_inv(jnp.log(p), nb, lo, hi)
    np.testing.assert_allclose(back, x, rtol=2e-4, atol=2e-5)
    # outside symexp([vmin, vmax]) it saturates at the support's ends
    big = M.two_hot_inv(jnp.log(M.two_hot(jnp.array([1e6, -1e6]), nb, lo, hi)), nb, lo, hi)
    np.testing.assert_allclose(big, [np.expm1(10.0), -np.expm1(10.0)], rtol=1e-4)


def test_simnorm_groups_sum_to_one():
    x = jax.random.normal(jax.random.key(0), (3, 5, 64)) * 10
    y = M.simnorm(x, 8)
    chex.assert_shape(y, x.shape)
    groups = y.reshape(3, 5, 8, 8)
    np.testing.assert_allclose(groups.sum(-1), 1.0, rtol=1e-6)
    assert bool(jnp.all(y >= 0))


def test_one_exponential_mish_equals_the_textbook_form():
    x = jnp.concatenate([jnp.linspace(-60, 60, 24001), jax.random.normal(jax.random.key(1), (5000,)) * 3])
    ref = np.asarray(x, np.float64) * np.tanh(np.logaddexp(0.0, np.asarray(x, np.float64)))
    np.testing.assert_allclose(np.asarray(M.mish(x)), ref, rtol=3e-6, atol=1e-6)
    np.testing.assert_allclose(jax.grad(lambda v: M.mish(v).sum())(x), jax.grad(lambda v: jax.nn.mish(v).sum())(x),
                               rtol=1e-5, atol=1e-5)


# --- MPPI ---------------------------------------------------------------------------------------------

_GOAL = jnp.array([0.5, -0.3])


def _quadratic_model() -> P.LatentModel:
    """z' = z + a, r = -|z'  - goal|^2, no value beyond the horizon: the best 3-step plan from z = 0 is
    a_0 = goal, a_1 = a_2 = 0 (return 0); every other plan returns less."""
    return P.LatentModel(
        next=lambda z, a: z + a,
        reward=lambda z, a: -jnp.sum((z + a - _GOAL) ** 2, -1),
        policy=lambda z, k: jax.random.uniform(k, z.shape, minval=-1, maxval=1),
        value=lambda z, a, k: jnp.zeros(z.shape[:-1]),
    )


def test_mppi_converges_on_a_known_quadratic_cost():
    m, optimum = _quadratic_model(), jnp.stack([_GOAL, jnp.zeros(2), jnp.zeros(2)])
    z0, prev = jnp.zeros(2), jnp.zeros((3, 2))

    @jax.jit
    def error(key):
        errs = []
        for it in (1, 3, 6, 12):
            s = P.MPPISettings(iterations=it, num_pi_trajs=24, discount=1.0)
            p = P.plan(m, s, z0, prev, key, eval_mode=True)
            errs.append(jnp.max(jnp.abs(p.mean - optimum)))
        return jnp.stack(errs)

    errs = np.asarray(jax.vmap(error)(jax.random.split(jax.random.key(0), 8)))  # 8 seeds x 4 budgets
    # the official 6 iterations land within 0.1 of the optimum on every seed (median 0.03), 12 within 0.02
    assert errs[:, 2].max() < 0.1 and np.median(errs[:, 2]) < 0.05, errs
    assert errs[:, 3].max() < 0.02, errs
    assert np.all(np.median(errs, 0)[1:] < np.median(errs, 0)[:-1]), errs  # more iterations, closer


def test_plan_in_bfloat16_matches_float32():
    cfg = tdmpc2.Config(**{**tdmpc2.Config.PRESETS["cpu-small"], "num_samples": 256, "num_elites": 32})
    dims = cfg.model_dims(4, 1)
    f32, b16 = M.WorldModel(dims), M.WorldModel(dims, jnp.bfloat16)
    s = cfg.mppi(1, 0.99)

    @jax.jit
    def both(params, obs, acts, key):
        z = f32.encode(params, obs)
        zs = jnp.broadcast_to(z, (acts.shape[1], z.shape[0]))
        values = [P.estimate_value(P.latent_model(m, params), zs, acts, 0.99, key) for m in (f32, b16)]
        means = [jax.vmap(lambda k, m=m: P.plan(P.latent_model(m, params), s, z, jnp.zeros((3, 1)), k, True).mean)(
            jax.random.split(key, 16)) for m in (f32, b16)]
        return values, means

    params = _perturbed(f32.init(jax.random.key(0)), jax.random.key(1), 0.3)
    acts = jax.random.uniform(jax.random.key(3), (3, 256, 1), minval=-1, maxval=1)
    (v32, v16), (a32, a16) = both(params, jax.random.normal(jax.random.key(2), (4,)), acts, jax.random.key(4))
    spread = float(v32.max() - v32.min())
    assert spread > 0.1  # a model whose values differ between sequences
    assert float(jnp.max(jnp.abs(v16 - v32))) < 0.02 * spread
    assert float(jnp.median(jnp.abs(a16 - a32))) < 0.05


# --- the losses against NumPy ---------------------------------------------------------------------------


def _perturbed(params, key, scale):
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    noisy = [x + scale * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
    return jax.tree.unflatten(tree, noisy)


def _np(x):
    return np.asarray(x, np.float64)


def _np_mlp(p, x, n_hidden, simnorm=0, keep=None, dropout=0.0):
    """The official `layers.mlp` forward in float64."""

    def ln(q, h):
        mu = h.mean(-1, keepdims=True)
        var = ((h - mu) ** 2).mean(-1, keepdims=True)
        return (h - mu) / np.sqrt(var + 1e-5) * _np(q["scale"]) + _np(q["bias"])

    for i in range(n_hidden + 1):
        q = p[f"layer_{i}"]
        last = i == n_hidden
        if last and not simnorm:
            return x @ _np(q["kernel"]) + _np(q["bias"])
        h = x @ _np(q["linear"]["kernel"]) + _np(q["linear"]["bias"])
        if i == 0 and keep is not None:
            h = np.where(keep, h / (1 - dropout), 0.0)
        h = ln(q["ln"], h)
        if last:
            g = h.reshape(*h.shape[:-1], -1, simnorm)
            e = np.exp(g - g.max(-1, keepdims=True))
            return (e / e.sum(-1, keepdims=True)).reshape(h.shape)
        x = h * np.tanh(np.logaddexp(0.0, h))


def _np_two_hot(x, nb, lo, hi):
    size = (hi - lo) / (nb - 1)
    s = np.clip(np.sign(x) * np.log1p(np.abs(x)), lo, hi)
    idx = np.floor((s - lo) / size)
    off = (s - lo) / size - idx
    out = np.zeros(x.shape + (nb,))
    idx = idx.astype(int)
    np.put_along_axis(out, idx[..., None], (1 - off)[..., None], -1)
    np.put_along_axis(out, ((idx + 1) % nb)[..., None], off[..., None], -1)
    return out


def _np_log_softmax(x):
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def _np_decode(logits, nb, lo, hi):
    p = np.exp(_np_log_softmax(logits))
    y = (p * np.linspace(lo, hi, nb)).sum(-1)
    return np.sign(y) * np.expm1(np.abs(y))


def _np_pi(p, z, eps, d):
    out = _np_mlp(p, z, 2)
    mu, raw = out[..., : d.action_dim], out[..., d.action_dim:]
    log_std = d.log_std_min + 0.5 * (d.log_std_max - d.log_std_min) * (np.tanh(raw) + 1)
    log_prob = (-0.5 * eps**2 - log_std - 0.9189385175704956).sum(-1)
    scaled = log_prob * d.action_dim
    a = np.tanh(mu + eps * np.exp(log_std))
    log_prob = log_prob - np.log(np.maximum(1 - a**2, 0) + 1e-6).sum(-1)
    return a, -log_prob * (scaled / (log_prob + 1e-8))


def _np_losses(params, target_qs, batch, noise, d, gamma, rho):
    """A transcription of the official `TDMPC2._update` / `update_pi` (loops as in the PyTorch code)."""
    obs, act, rew, term = (_np(x) for x in batch)
    H = act.shape[0]
    enc = lambda o: _np_mlp(params["encoder"], o, 1, simnorm=d.simnorm_dim)  # noqa: E731
    head = lambda tree, k: jax.tree.map(lambda x: x[int(k)], tree)  # noqa: E731
    next_z = enc(obs[1:])
    a_next, _ = _np_pi(params["pi"], next_z, _np(noise.td_eps), d)
    za_next = np.concatenate([next_z, a_next], -1)
    q_next = [_np_decode(_np_mlp(head(target_qs, k), za_next, 2), d.num_bins, d.vmin, d.vmax)
              for k in noise.td_heads]
    td = rew + gamma * (1 - term) * np.minimum(*q_next)
    z = enc(obs[0])
    zs, cons = [z], 0.0
    for t in range(H):
        z = _np_mlp(params["dynamics"], np.concatenate([z, act[t]], -1), 2, simnorm=d.simnorm_dim)
        cons += ((z - next_z[t]) ** 2).mean() * rho**t
        zs.append(z)
    zs = np.stack(zs)
    r_loss, v_loss = 0.0, 0.0
    for t in range(H):
        za = np.concatenate([zs[t], act[t]], -1)
        ce = lambda logits, y: -(_np_two_hot(y, d.num_bins, d.vmin, d.vmax) * _np_log_softmax(logits)).sum(-1)  # noqa: E731
        r_loss += ce(_np_mlp(params["reward"], za, 2), rew[t]).mean() * rho**t
        for k in range(d.num_q):
            keep = np.asarray(noise.value_keep[k, t])
            v_loss += ce(_np_mlp(head(params["qs"], k), za, 2, keep=keep, dropout=d.dropout), td[t]).mean() * rho**t
    logit = _np_mlp(params["termination"], zs[1:], 2)[..., 0]
    t_loss = np.mean(np.maximum(logit, 0) - logit * term + np.log1p(np.exp(-np.abs(logit))))
    cons, r_loss, v_loss = cons / H, r_loss / H, v_loss / (H * d.num_q)
    total = 20 * cons + 0.1 * r_loss + 1.0 * t_loss + 0.1 * v_loss
    # update_pi on the same zs (here the Q heads are not updated in between)
    a, scaled_entropy = _np_pi(params["pi"], zs, _np(noise.pi_eps), d)
    za = np.concatenate([zs, a], -1)
    qs = [_np_decode(_np_mlp(head(params["qs"], k), za, 2, keep=np.asarray(noise.pi_keep[i]), dropout=d.dropout),
                     d.num_bins, d.vmin, d.vmax) for i, k in enumerate(noise.pi_heads)]
    q = (qs[0] + qs[1]) / 2
    p5, p95 = np.percentile(q[0], [5, 95])
    scale = 1.0 + 0.01 * (max(p95 - p5, 1.0) - 1.0)
    q = q / scale
    w = rho ** np.arange(H + 1)
    pi_loss = ((-(1e-4 * scaled_entropy + q)).mean(1) * w).mean()
    return {"consistency_loss": cons, "reward_loss": r_loss, "value_loss": v_loss, "termination_loss": t_loss,
            "total_loss": total, "pi_loss": pi_loss, "pi_scale": scale}


def test_losses_equal_a_numpy_transcription_of_the_official_update():
    cfg = tdmpc2.Config(**{**tdmpc2.Config.PRESETS["cpu-small"], "dropout": 0.3})
    H, B, obs_dim, A = cfg.horizon, 16, 5, 2
    d = cfg.model_dims(obs_dim, A)
    model = M.WorldModel(d)
    params = _perturbed(model.init(jax.random.key(0)), jax.random.key(1), 0.2)
    target_qs = _perturbed(params["qs"], jax.random.key(2), 0.05)
    k = jax.random.split(jax.random.key(3), 4)
    terminated = jnp.zeros((H, B)).at[H - 1, : B // 2].set(1.0)  # terminal transitions end their slices
    batch = replay.Batch(jax.random.normal(k[0], (H + 1, B, obs_dim)),
                         jax.random.uniform(k[1], (H, B, A), minval=-1, maxval=1),
                         jax.random.uniform(k[2], (H, B), minval=-2, maxval=3), terminated)
    noise = L.draw_noise(k[3], model, H, B)
    coefs = L.LossCoefs(*(jnp.float32(v) for v in (20.0, 0.1, 0.1, 1.0, 1e-4, 0.0)))

    @jax.jit
    def losses(params, target_qs, batch, noise):
        _, (metrics, zs) = L.world_model_loss(params, target_qs, model, batch, noise, 0.99, 0.5, coefs)
        _, (pi_metrics, _) = L.policy_loss(params["pi"], params, model, zs, batch.action, jnp.float32(1.0),
                                           noise, 0.5, jnp.float32(0.01), coefs)
        return {**metrics, **pi_metrics}

    ours = losses(params, target_qs, batch, noise)
    ref = _np_losses(params, target_qs, batch, noise, d, 0.99, 0.5)
    for name, value in ref.items():
        np.testing.assert_allclose(float(ours[name]), value, rtol=2e-4, atol=1e-6, err_msg=name)
    assert ref["value_loss"] > 0.1 and ref["termination_loss"] > 0.1 and ref["consistency_loss"] > 1e-4


def test_behaviour_cloning_prior_adds_the_weighted_squared_action_error():
    cfg = tdmpc2.Config(**tdmpc2.Config.PRESETS["cpu-small"])
    H, B = cfg.horizon, 8
    model = M.WorldModel(cfg.model_dims(4, 1))
    params = _perturbed(model.init(jax.random.key(0)), jax.random.key(1), 0.2)
    zs = jax.nn.softmax(jax.random.normal(jax.random.key(2), (H + 1, B, cfg.latent_dim)))
    data = jax.random.uniform(jax.random.key(3), (H, B, 1), minval=-1, maxval=1)
    noise = L.draw_noise(jax.random.key(4), model, H, B)
    coefs = lambda prior: L.LossCoefs(*(jnp.float32(v) for v in (20.0, 0.1, 0.1, 1.0, 1e-4, prior)))  # noqa: E731

    @jax.jit
    def run(params, zs, data, noise):
        args = (params["pi"], params, model, zs, data, jnp.float32(1.0), noise, 0.5, jnp.float32(0.01))
        return L.policy_loss(*args, coefs(0.0))[0], L.policy_loss(*args, coefs(2.0))[0], model.pi(
            params, zs, noise.pi_eps)[0]

    l0, l1, a = run(params, zs, data, noise)
    bc = np.mean(0.5 ** np.arange(H) * np.mean(np.sum((_np(a[:H]) - _np(data)) ** 2, -1), 1))
    np.testing.assert_allclose(float(l1 - l0), 2.0 * bc, rtol=1e-4)


# --- the sub-trajectory sampler ---------------------------------------------------------------------------


def test_sampler_never_crosses_an_episode_boundary():
    rng = np.random.default_rng(0)
    n, cap, steps, h = 3, 20, 57, 3
    buf = replay.init(n, cap, 3, 1)
    ep_id, ep_step = np.zeros(n, int), np.zeros(n, int)
    for t in range(steps):
        done = rng.random(n) < 0.2
        # obs_t = (env, time, episode); s'_t = (env, time + 1, episode), the final obs where it ends
        obs = np.stack([np.arange(n), np.full(n, t), ep_id], -1).astype(np.float32)
        nxt = obs + np.array([0, 1, 0], np.float32)
        buf = replay.add(buf, jnp.asarray(obs), jnp.zeros((n, 1)), jnp.zeros(n), jnp.asarray(nxt),
                         jnp.asarray(done), jnp.asarray(ep_step))
        ep_id, ep_step = np.where(done, ep_id + 1, ep_id), np.where(done, 0, ep_step + 1)
    # the valid starts, by brute force over the kept window [steps - cap, steps)
    data_obs = np.asarray(buf.obs)
    expected = set()
    for e in range(n):
        for t0 in range(steps - cap, steps - h + 1):
            ids = {int(data_obs[e, (t0 + k) % cap, 2]) for k in range(h)}
            if len(ids) == 1:
                expected.add((e, t0))
    valid = np.asarray(replay.valid_starts(buf, h))
    assert valid.sum() == len(expected)
    batch, total = jax.jit(lambda b, k: replay.sample(b, k, 4000, h))(buf, jax.random.key(0))
    assert int(total) == len(expected)
    o = np.asarray(batch.obs)  # (h + 1, B, 3)
    chex.assert_shape(batch.obs, (h + 1, 4000, 3))
    assert np.all(o[:, :, 0] == o[:1, :, 0])  # one env
    assert np.all(o[:, :, 2] == o[:1, :, 2])  # one episode
    np.testing.assert_array_equal(o[1:, :, 1] - o[:-1, :, 1], 1)  # consecutive steps
    starts = {(int(e), int(t)) for e, t in zip(o[0, :, 0], o[0, :, 1], strict=True)}
    assert starts == expected  # every valid start is drawn, none other
    counts = np.unique(o[0, :, 0] * 1000 + o[0, :, 1], return_counts=True)[1]
    assert counts.min() > 0.4 * 4000 / len(expected) and counts.max() < 1.8 * 4000 / len(expected)


# --- configs --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("overrides, needle", [
    ({"env": "cartpole"}, "continuous"),
    ({"num_elites": 600}, "num_elites"),
    ({"num_envs": 16, "buffer_size": 8}, "buffer_size"),
    ({"num_envs": 3, "utd_ratio": 0.5}, "whole number"),
    ({"seed_steps": 20_000}, "never plan"),
    ({"plan_dtype": "float16"}, "plan_dtype"),
    ({"latent_dim": 30}, "simnorm_dim"),
    ({"num_q": 1}, "num_q"),
    ({"encoder": "conv1d"}, "too short"),
    ({"total_steps": 10}, "too small"),
])
def test_bad_config_is_refused_before_compiling(overrides, needle):
    with pytest.raises(ValueError, match=needle):
        tdmpc2.Config(**{**tdmpc2.Config.PRESETS["cpu-small"], **overrides})


def test_discount_from_episode_length_and_official_defaults():
    cfg = tdmpc2.Config()
    _, params = jaxrl_make("cartpole-continuous")
    assert cfg.resolved_discount(params) == pytest.approx(0.99)  # 500 steps: (100 - 1) / 100
    assert cfg.resolved_seed_steps(params) == 2500 and cfg.resolved_pretrain_updates(params) == 2500
    assert dataclasses.replace(cfg, env_params={"max_steps": 50}).resolved_discount(
        jaxrl_make("cartpole-continuous", max_steps=50)[1]) == pytest.approx(0.95)  # clipped below
    count = lambda d: M.param_count(jax.eval_shape(M.WorldModel(d).init, jax.random.key(0)))  # noqa: E731
    n5 = count(cfg.model_dims(24, 6))
    assert 4.5e6 < n5 < 5.5e6, n5  # the official default is the "5M" model (walker-walk's sizes)
    n1 = count(tdmpc2.Config(**tdmpc2.Config.PRESETS["1M"]).model_dims(24, 6))
    assert 0.9e6 < n1 < 1.5e6, n1


def jaxrl_make(name, **kw):
    from jaxrl_ag.core.registry import make

    return make(name, **kw)


# --- training: learning and resume ------------------------------------------------------------------------

# The tiny preset, shortened: 6,000 env steps over 4 envs, in 6 chunks of 250 vector steps.
_LEARN = {**tdmpc2.Config.PRESETS["cpu-small"], "total_steps": 6_000, "num_logs": 6}
_CHUNK = 250


@pytest.fixture(scope="module")
def learned():
    cfg = tdmpc2.Config(**_LEARN)
    loop, finish = tdmpc2.make_loop(cfg)
    assert loop.iters_per_log == _CHUNK

    @jax.jit
    def chunk(state, it0):
        return jax.lax.scan(loop.iteration, state, it0 + jnp.arange(_CHUNK, dtype=jnp.int32))

    state = jax.jit(loop.init)(jax.random.key(0))
    states, metrics = [state], []
    for i in range(cfg.num_logs):
        state, m = chunk(state, jnp.int32(i * _CHUNK))
        states.append(state)
        metrics.append(m)
    evaluate = jax.jit(lambda p, k: tdmpc2.make_evaluate(cfg)(p, k, 8))
    return cfg, chunk, states, metrics, evaluate(state.params, jax.random.key(7))


def test_tiny_preset_learns_cartpole_continuous(learned):
    cfg, _, states, metrics, result = learned
    returns = np.asarray(result.returns)
    chex.assert_shape(result.returns, (8,))
    # Uniform random forces keep the pole up ~20 steps; the learned planner must hold it far longer.
    assert returns.mean() > 300.0, returns
    ep = np.concatenate([np.asarray(m["episode_return_sum"]) for m in metrics])
    assert np.all(np.isfinite(np.concatenate([np.asarray(m["total_loss"]) for m in metrics])))
    assert int(states[-1].updates) == 500 + (cfg.num_iters - 250) * 2
    assert ep.size == cfg.num_iters


def test_resume_from_checkpoint_is_bit_identical(learned, tmp_path):
    _, chunk, states, metrics, _ = learned
    path = checkpoint.save(tmp_path / "ckpt", states[2])
    resumed = checkpoint.restore(path, states[0])
    for i in (2, 3):
        resumed, m = chunk(resumed, jnp.int32(i * _CHUNK))
        for a, b in zip(jax.tree.leaves(m), jax.tree.leaves(metrics[i]), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(jax.random.key_data(resumed.key)), jax.tree.leaves(
            jax.random.key_data(states[4].key)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    leaves = lambda s: [x for x in jax.tree.leaves(s.replace(key=jnp.zeros(())))]  # noqa: E731
    for a, b in zip(leaves(resumed), leaves(states[4]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
