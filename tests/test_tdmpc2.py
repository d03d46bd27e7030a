"""TD-MPC2: the discrete-regression transforms against the official formulas, SimNorm, Mish and LayerNorm,
MPPI on a known quadratic reward and for a batch of envs (bfloat16 against float32), the losses against a
float64 NumPy transcription of the official PyTorch `_update`, the sub-trajectory sampler, config refusal,
and a short run on cartpole-continuous that learns and resumes bit for bit from a checkpoint."""

from __future__ import annotations

import dataclasses

import chex
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_ag.algos import tdmpc2
from jaxrl_ag.algos.common import checkpoint
from jaxrl_ag.algos.common.loop import COMPILER_OPTIONS
from jaxrl_ag.algos.tdmpc2 import buffer as replay
from jaxrl_ag.algos.tdmpc2 import loss as L
from jaxrl_ag.algos.tdmpc2 import model as M
from jaxrl_ag.algos.tdmpc2 import planner as P
from jaxrl_ag.core.registry import make

TINY = tdmpc2.Config.PRESETS["tiny"]


def _compile(f, *args):
    """`f` jitted and compiled for `args` with LLVM at -O0: these checks each run a program once on small
    arrays, where compiling is nearly all the time and LLVM's optimisations are most of compiling."""
    return jax.jit(f).lower(*args).compile(compiler_options={"xla_backend_optimization_level": 0})

# --- NumPy transcriptions of the official code (nicklashansen/tdmpc2, tdmpc2/common/math.py, layers.py) ---


def _np(x):
    return np.asarray(x, np.float64)


def _np_symlog(x):
    return np.sign(x) * np.log(1 + np.abs(x))


def _np_symexp(x):
    return np.sign(x) * (np.exp(np.abs(x)) - 1)


def _np_two_hot(x, nb, lo, hi):
    """Official `two_hot`: clamp symlog(x), (1 - offset) on the bin below, offset on the next (mod nb)."""
    size = (hi - lo) / (nb - 1)
    s = np.clip(_np_symlog(x), lo, hi)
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


def _np_two_hot_inv(logits, nb, lo, hi):
    return _np_symexp((np.exp(_np_log_softmax(logits)) * np.linspace(lo, hi, nb)).sum(-1))


def _np_mlp(p, x, n_hidden, simnorm=0, keep=None, dropout=0.0):
    """The official `layers.mlp` forward (NormedLinear: Linear, dropout, LayerNorm, Mish)."""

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


def _np_pi(p, z, eps, d):
    """Official `WorldModel.pi`: squashed Gaussian, its log-probability and `scaled_entropy`."""
    out = _np_mlp(p, z, 2)
    mu, raw = out[..., : d.action_dim], out[..., d.action_dim:]
    log_std = d.log_std_min + 0.5 * (d.log_std_max - d.log_std_min) * (np.tanh(raw) + 1)
    log_prob = (-0.5 * eps**2 - log_std - 0.9189385175704956).sum(-1)
    scaled = log_prob * d.action_dim
    a = np.tanh(mu + eps * np.exp(log_std))
    log_prob = log_prob - np.log(np.maximum(1 - a**2, 0) + 1e-6).sum(-1)
    return a, -log_prob * (scaled / (log_prob + 1e-8))


# --- discrete regression, SimNorm, Mish, LayerNorm ------------------------------------------------------


def test_symlog_and_two_hot_match_the_official_formulas_and_invert():
    nb, lo, hi = 101, -10.0, 10.0
    x = np.concatenate([np.linspace(-2e4, 2e4, 4001), np.linspace(-3, 3, 601), np.logspace(-6, 4, 200),
                        [0.0, np.expm1(10.0), -np.expm1(10.0), 1e6, -1e6]]).astype(np.float32)
    y = np.linspace(-12.0, 12.0, 1001, dtype=np.float32)
    logits = (np.random.default_rng(0).normal(size=(64, nb)) * 3).astype(np.float32)
    targets = x[:64] / 7.0

    def transforms(x, y, logits, targets):
        enc = M.two_hot(x, nb, lo, hi)
        return (M.symlog(x), M.symexp(y), M.symexp(M.symlog(x)), enc, M.two_hot_inv(jnp.log(enc), nb, lo, hi),
                M.two_hot_inv(logits, nb, lo, hi), M.soft_ce(logits, targets, nb, lo, hi))

    sl, se, round_trip, enc, back, decoded, ce = _compile(transforms, x, y, logits, targets)(x, y, logits, targets)
    np.testing.assert_allclose(sl, _np_symlog(_np(x)), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(se, _np_symexp(_np(y)), rtol=2e-6)
    np.testing.assert_allclose(round_trip, x, rtol=2e-6, atol=1e-7)
    chex.assert_shape(enc, (x.size, nb))
    np.testing.assert_allclose(enc, _np_two_hot(_np(x), nb, lo, hi), atol=2e-5)  # f32 bin offsets
    np.testing.assert_allclose(enc.sum(-1), 1.0, rtol=1e-6)
    # decoding the encoding gives the scalar back inside the support, and saturates outside it
    inside = np.abs(x) <= np.expm1(10.0) * (1 - 1e-6)
    np.testing.assert_allclose(back[inside], x[inside], rtol=2e-4, atol=2e-5)
    np.testing.assert_allclose(back[~inside], np.sign(x[~inside]) * np.expm1(10.0), rtol=1e-4)
    np.testing.assert_allclose(decoded, _np_two_hot_inv(_np(logits), nb, lo, hi), rtol=1e-4, atol=1e-5)
    # soft cross-entropy = -sum(two_hot * log_softmax), as the official soft_ce
    ref = -(_np_two_hot(_np(targets), nb, lo, hi) * _np_log_softmax(_np(logits))).sum(-1)
    np.testing.assert_allclose(ce, ref, rtol=1e-5)


def test_simnorm_groups_are_softmaxes_that_sum_to_one():
    x = (np.random.default_rng(0).normal(size=(3, 5, 64)) * 10).astype(np.float32)
    y = _compile(lambda v: M.simnorm(v, 8), x)(x)
    chex.assert_shape(y, x.shape)
    groups = np.asarray(y).reshape(3, 5, 8, 8)
    np.testing.assert_allclose(groups.sum(-1), 1.0, rtol=1e-6)
    g = _np(x).reshape(3, 5, 8, 8)
    ref = np.exp(g - g.max(-1, keepdims=True))
    np.testing.assert_allclose(groups, ref / ref.sum(-1, keepdims=True), rtol=1e-5, atol=1e-7)


def test_mish_and_layer_norm_equal_their_textbook_forms_with_gradients():
    def plain_ln(h, scale, bias):  # torch.nn.LayerNorm(eps=1e-5)
        mu = h.mean(-1, keepdims=True)
        return (h - mu) / jnp.sqrt(((h - mu) ** 2).mean(-1, keepdims=True) + 1e-5) * scale + bias

    def both(x, h, scale, bias, w):
        loss = lambda f: lambda *a: jnp.sum(jnp.sin(f(*a)) * w)  # noqa: E731
        grad_ln = lambda f: jax.grad(loss(f), (0, 1, 2))(h, scale, bias)  # noqa: E731
        return (M.mish(x), jax.grad(lambda v: M.mish(v).sum())(x), jax.grad(lambda v: jax.nn.mish(v).sum())(x),
                M.layer_norm(h, scale, bias), plain_ln(h, scale, bias), grad_ln(M.layer_norm), grad_ln(plain_ln))

    rng = np.random.default_rng(1)
    x = np.concatenate([np.linspace(-60, 60, 24001), rng.normal(size=5000) * 3]).astype(np.float32)
    h = (rng.normal(size=(3, 5, 16)) * 3 + 1).astype(np.float32)
    scale, bias, w = (rng.normal(size=s).astype(np.float32) for s in [(16,), (16,), h.shape])
    args = (x, h, scale, bias, w)
    mish, g_mish, g_ref, ln, ln_ref, g_ln, g_ln_ref = _compile(both, *args)(*args)
    np.testing.assert_allclose(mish, _np(x) * np.tanh(np.logaddexp(0.0, _np(x))), rtol=3e-6, atol=1e-6)
    np.testing.assert_allclose(g_mish, g_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ln, ln_ref, atol=2e-6)
    for ours, auto in zip(g_ln, g_ln_ref, strict=True):
        np.testing.assert_allclose(ours, auto, rtol=1e-5, atol=5e-6)


# --- MPPI ---------------------------------------------------------------------------------------------

_GOAL = jnp.array([0.5, -0.3])


def _quadratic_model() -> P.LatentModel:
    """z' = z + a, r = -|z' - goal|^2, no value beyond the horizon: the best 3-step plan from z = 0 is
    a_0 = goal, a_1 = a_2 = 0 (return 0); every other plan returns less."""
    return P.LatentModel(
        next=lambda z, a: z + a,
        reward=lambda z, a: -jnp.sum((z + a - _GOAL) ** 2, -1),
        policy=lambda z, eps: jnp.tanh(eps),
        value=lambda z, a, heads: jnp.zeros(z.shape[:-1]),
    )


def test_mppi_finds_the_optimum_of_a_known_quadratic_reward():
    m, optimum = _quadratic_model(), jnp.stack([_GOAL, jnp.zeros(2), jnp.zeros(2)])
    z0, prev = jnp.zeros(2), jnp.zeros((3, 2))

    def error(key):
        errs = []
        for it in (1, 6, 12):
            s = P.MPPISettings(iterations=it, discount=1.0)  # the official 512 samples, 64 elites
            p = P.plan(m, s, z0, prev, key, eval_mode=True)
            errs.append(jnp.max(jnp.abs(p.mean - optimum)))
        return jnp.stack(errs)

    keys = jax.random.split(jax.random.key(0), 8)
    errs = np.asarray(_compile(jax.vmap(error), keys)(keys))  # 8 seeds x 3 budgets
    # One iteration leaves ~0.2 of error (median over 32 seeds); the official 6 iterations ~0.04 (worst
    # of 32: 0.15), 12 iterations ~0.01 (worst of 32: 0.027).
    assert np.median(errs[:, 1]) < 0.06 and errs[:, 1].max() < 0.2, errs
    assert errs[:, 2].max() < 0.04, errs
    assert np.all(np.median(errs, 0)[1:] < np.median(errs, 0)[:-1]), errs  # more iterations, closer


def _perturbed(params, key, scale):
    """Random weights around the initialisation (its zero last layers would make every value equal)."""
    flat, unflatten = jax.flatten_util.ravel_pytree(params)
    return unflatten(flat + scale * jax.random.normal(key, flat.shape))


def test_mppi_plans_for_a_batch_of_envs_and_bfloat16_matches_float32():
    """A plan per env for 16 envs at once (vmapped, as training acts), in bfloat16 matmuls against the
    float32 plan of the same model and draws."""
    cfg = tdmpc2.Config(**{**TINY, "num_samples": 128, "num_elites": 16, "num_pi_trajs": 8, "iterations": 4,
                           "latent_dim": 32, "mlp_dim": 32})
    n, obs_dim, a_dim, h = 16, 5, 2, cfg.horizon
    dims = cfg.model_dims(obs_dim, a_dim)
    f32, b16 = M.WorldModel(dims), M.WorldModel(dims, jnp.bfloat16)
    s = cfg.mppi(a_dim, 0.99)

    def plans(key):
        k_init, k_perturb, k_obs, k_prev, k_plan = jax.random.split(key, 5)
        params = _perturbed(f32.init(k_init), k_perturb, 0.3)
        obs = jax.random.normal(k_obs, (n, obs_dim))
        prev = jax.random.uniform(k_prev, (n, h, a_dim), minval=-1, maxval=1)
        keys = jax.random.split(k_plan, n)
        out = []
        for m in (f32, b16):
            lm = P.latent_model(m, params)
            out.append(jax.vmap(lambda o, pm, k, m=m, lm=lm: P.plan(lm, s, m.encode(params, o), pm, k))(
                obs, prev, keys))
        return out

    key = jax.random.key(0)
    p32, p16 = _compile(plans, key)(key)
    chex.assert_shape([p32.action, p16.action], (n, a_dim))
    chex.assert_shape([p32.mean, p32.std, p16.mean, p16.std], (n, h, a_dim))
    for p in (p32, p16):
        assert bool(jnp.all(jnp.abs(p.action) <= 1.0))
        assert bool(jnp.all((p.std >= cfg.min_std) & (p.std <= cfg.max_std)))
    # The envs' latents differ, so do their plans. With the same draws, the bfloat16 plan's first step (the
    # one acted on) is within 0.011 of the float32 one (median over envs; 0.039 at worst) and the actions
    # within 0.02; the later steps of the refitted mean, which the elites barely constrain, differ more.
    assert float(jnp.std(p32.mean[:, 0], axis=0).min()) > 0.05
    d_first, d_action = np.abs(p16.mean[:, 0] - p32.mean[:, 0]), np.abs(p16.action - p32.action)
    assert float(np.median(d_first)) < 0.03 and float(d_first.max()) < 0.1, d_first
    assert float(np.median(d_action)) < 0.05, d_action


@pytest.mark.parametrize("preset, obs_dim, episodic", [("tiny", 5, True), ("5M", 24, False)])
def test_plan_flop_count_equals_the_traced_programs_matmuls(preset, obs_dim, episodic):
    """`plan_matmul_flops` (the planner benchmark's FLOP count) against every matmul of the traced plan,
    each scan body times its trip count. Tracing only: nothing is compiled."""
    cfg = tdmpc2.Config(**{**tdmpc2.Config.PRESETS[preset], "episodic": episodic})
    a_dim = 6
    dims = cfg.model_dims(obs_dim, a_dim)
    model, s = M.WorldModel(dims), cfg.mppi(a_dim, 0.99)
    params = jax.eval_shape(model.init, jax.random.key(0))

    def one_plan(params, obs, key):
        return P.plan(P.latent_model(model, params), s, model.encode(params, obs), jnp.zeros((s.horizon, a_dim)), key)

    traced = P.traced_matmul_flops(one_plan, params, jnp.zeros(obs_dim), jax.random.key(1))
    assert traced == P.plan_matmul_flops(dims, s)["total"]


# --- the losses against NumPy ---------------------------------------------------------------------------


def _np_losses(params, target_qs, batch, noise, d, gamma, rho, prior_coef):
    """A transcription of the official `TDMPC2._update` / `update_pi` (loops as in the PyTorch code), with
    the crop-row source's behaviour-cloning term (eq. 3.8-3.9) added to the policy loss."""
    obs, act, rew, term = (_np(x) for x in batch)
    H = act.shape[0]
    enc = lambda o: _np_mlp(params["encoder"], o, 1, simnorm=d.simnorm_dim)  # noqa: E731
    head = lambda tree, k: jax.tree.map(lambda x: x[int(k)], tree)  # noqa: E731
    next_z = enc(obs[1:])
    a_next, _ = _np_pi(params["pi"], next_z, _np(noise.td_eps), d)
    za_next = np.concatenate([next_z, a_next], -1)
    q_next = [_np_two_hot_inv(_np_mlp(head(target_qs, k), za_next, 2), d.num_bins, d.vmin, d.vmax)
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
    ce = lambda logits, y: -(_np_two_hot(y, d.num_bins, d.vmin, d.vmax) * _np_log_softmax(logits)).sum(-1)  # noqa: E731
    for t in range(H):
        za = np.concatenate([zs[t], act[t]], -1)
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
    qs = [_np_two_hot_inv(_np_mlp(head(params["qs"], k), za, 2, keep=np.asarray(noise.pi_keep[i]),
                                  dropout=d.dropout), d.num_bins, d.vmin, d.vmax)
          for i, k in enumerate(noise.pi_heads)]
    q = (qs[0] + qs[1]) / 2
    p5, p95 = np.percentile(q[0], [5, 95])
    scale = 1.0 + 0.01 * (max(p95 - p5, 1.0) - 1.0)
    q = q / scale
    w = rho ** np.arange(H + 1)
    pi_loss = ((-(1e-4 * scaled_entropy + q)).mean(1) * w).mean()
    bc = np.mean(w[:H] * np.mean(np.sum((a[:H] - act) ** 2, -1), 1))
    return {"consistency_loss": cons, "reward_loss": r_loss, "value_loss": v_loss, "termination_loss": t_loss,
            "total_loss": total, "pi_loss": pi_loss + prior_coef * bc, "pi_scale": scale, "bc_loss": bc}


def test_losses_equal_a_numpy_transcription_of_the_official_update():
    cfg = tdmpc2.Config(**{**TINY, "dropout": 0.3})
    H, B, obs_dim, A = cfg.horizon, 16, 5, 2
    d = cfg.model_dims(obs_dim, A)
    assert d.episodic and d.num_q == 2
    model = M.WorldModel(d)
    coefs = lambda prior: L.LossCoefs(*(jnp.float32(v) for v in (20.0, 0.1, 0.1, 1.0, 1e-4, prior)))  # noqa: E731

    def losses(key):
        k = jax.random.split(key, 8)
        terminated = jnp.zeros((H, B)).at[H - 1, : B // 2].set(1.0)  # terminal transitions end their slices
        batch = replay.Batch(jax.random.normal(k[0], (H + 1, B, obs_dim)),
                             jax.random.uniform(k[1], (H, B, A), minval=-1, maxval=1),
                             jax.random.uniform(k[2], (H, B), minval=-2, maxval=3), terminated)
        params = _perturbed(model.init(k[3]), k[4], 0.2)
        target_qs = _perturbed(params["qs"], k[5], 0.05)
        noise = L.draw_noise(k[6], model, H, B)
        _, (metrics, zs) = L.world_model_loss(params, target_qs, model, batch, noise, 0.99, 0.5, coefs(0.0))
        _, (pi_metrics, _) = L.policy_loss(params["pi"], params, model, zs, batch.action, jnp.float32(1.0),
                                           noise, 0.5, jnp.float32(0.01), coefs(2.0))
        return batch, params, target_qs, noise, {**metrics, **pi_metrics}

    key = jax.random.key(3)
    batch, params, target_qs, noise, ours = _compile(losses, key)(key)
    chex.assert_shape([noise.td_eps, noise.pi_eps[1:]], (H, B, A))
    chex.assert_shape(noise.value_keep, (d.num_q, H, B, d.mlp_dim))
    assert 0.6 < float(noise.value_keep.mean()) < 0.8  # keep probability 1 - dropout
    assert int(noise.td_heads[0]) != int(noise.td_heads[1]) and int(noise.pi_heads[0]) != int(noise.pi_heads[1])
    ref = _np_losses(params, target_qs, batch, noise, d, 0.99, 0.5, prior_coef=2.0)
    for name, value in ref.items():
        np.testing.assert_allclose(float(ours[name]), value, rtol=2e-4, atol=1e-6, err_msg=name)
    assert ref["value_loss"] > 0.1 and ref["termination_loss"] > 0.1 and ref["consistency_loss"] > 1e-4
    assert ref["bc_loss"] > 0.1  # the prior term is exercised, not zero


# --- the sub-trajectory sampler ---------------------------------------------------------------------------


def test_sampler_never_crosses_an_episode_boundary():
    rng = np.random.default_rng(0)
    n, cap, steps, h = 3, 20, 57, 3
    buf = replay.init(n, cap, 3, 1)
    row = (np.zeros((n, 3), np.float32), np.zeros((n, 1)), np.zeros(n), np.zeros((n, 3), np.float32),
           np.zeros(n, bool), np.zeros(n, np.int32))
    add = _compile(replay.add, buf, *row)
    ep_id, ep_step = np.zeros(n, int), np.zeros(n, int)
    for t in range(steps):
        done = rng.random(n) < 0.2
        # obs_t = (env, time, episode); s'_t = (env, time + 1, episode), the final obs where it ends
        obs = np.stack([np.arange(n), np.full(n, t), ep_id], -1).astype(np.float32)
        buf = add(buf, obs, np.zeros((n, 1)), np.zeros(n), obs + np.array([0, 1, 0], np.float32), done,
                  ep_step.astype(np.int32))
        ep_id, ep_step = np.where(done, ep_id + 1, ep_id), np.where(done, 0, ep_step + 1)
    # the valid starts, by brute force over the kept window [steps - cap, steps)
    data_obs = np.asarray(buf.obs)
    expected = set()
    for e in range(n):
        for t0 in range(steps - cap, steps - h + 1):
            if len({int(data_obs[e, (t0 + k) % cap, 2]) for k in range(h)}) == 1:
                expected.add((e, t0))
    key = jax.random.key(0)
    batch, total = _compile(lambda b, k: replay.sample(b, k, 4000, h), buf, key)(buf, key)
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
    ({"seed_steps": 200}, "leaves no update"),  # 200 random steps = the whole tiny run
    ({"total_steps": 203, "seed_steps": 200}, "leaves no update"),  # 203 rounds down to 200 steps taken
    ({"plan_dtype": "float16"}, "plan_dtype"),
    ({"latent_dim": 30}, "simnorm_dim"),
    ({"num_q": 1}, "num_q"),
    ({"encoder": "conv1d"}, "too short"),
    ({"total_steps": 3}, "too small"),
    ({"devices": 2}, "sees 1 device"),  # more devices than this process has
    ({"lr": 0.0}, "lr must be > 0"),
    ({"obs_proximity": -0.1}, "obs_proximity must be >= 0"),
])
def test_bad_config_is_refused_before_compiling(overrides, needle):
    with pytest.raises(ValueError, match=needle):
        tdmpc2.Config(**{**TINY, "env": "cartpole-continuous", **overrides})


def test_obs_proximity_encodes_exp_of_minus_the_scaled_observation():
    """`obs_proximity` changes the encoder's input, nothing else: the same parameters encode obs with it
    as they encode exp(-obs / obs_proximity) without it (a near return of 0.05 -> 0.55; 1.0 -> 6e-6)."""
    off = M.ModelDims(obs_dim=6, action_dim=1, latent_dim=16, mlp_dim=8, enc_dim=8, num_q=2, num_bins=5)
    on = dataclasses.replace(off, obs_proximity=1 / 12)
    params = M.WorldModel(off).init(jax.random.key(0))
    obs = jnp.array([[0.05, 0.2, 0.5, 1.0, 0.0, 0.33]])
    z_on = M.WorldModel(on).encode(params, obs)
    np.testing.assert_array_equal(z_on, M.WorldModel(off).encode(params, jnp.exp(-obs / on.obs_proximity)))
    assert not np.allclose(z_on, M.WorldModel(off).encode(params, obs))
    assert tdmpc2.Config(**{**TINY, "env": "cartpole-continuous", "obs_proximity": 0.1}).model_dims(4, 1) \
        .obs_proximity == 0.1


def test_splitting_a_seed_across_devices_is_refused_with_the_alternative(monkeypatch):
    from jaxrl_ag.algos.common import sharding

    monkeypatch.setattr(sharding, "resolve_devices", lambda devices: 8 if devices == "all" else int(devices))
    with pytest.raises(ValueError, match=r"devices=all: .* --shard seeds"):
        tdmpc2.Config(**{**TINY, "devices": "all"})
    assert tdmpc2.Config(**{**TINY, "devices": 1}).devices == 1


def test_discount_from_episode_length_and_official_defaults():
    cfg = tdmpc2.Config()
    _, params = make("cartpole-continuous")
    assert cfg.resolved_discount(params) == pytest.approx(0.99)  # 500 steps: (100 - 1) / 100
    assert cfg.resolved_seed_steps(params) == 2500 and cfg.resolved_pretrain_updates(params) == 2500
    assert dataclasses.replace(cfg, env_params={"max_steps": 50}).resolved_discount(
        make("cartpole-continuous", max_steps=50)[1]) == pytest.approx(0.95)  # clipped below
    count = lambda d: M.param_count(jax.eval_shape(M.WorldModel(d).init, jax.random.key(0)))  # noqa: E731
    n5 = count(cfg.model_dims(24, 6))
    assert 4.5e6 < n5 < 5.5e6, n5  # the official default is the "5M" model (walker-walk's sizes)
    n1 = count(tdmpc2.Config(**tdmpc2.Config.PRESETS["1M"]).model_dims(24, 6))
    assert 0.9e6 < n1 < 1.5e6, n1


# --- training: learning and resume ------------------------------------------------------------------------

def _chunked_run(cfg, evaluate=True, options=COMPILER_OPTIONS):
    """`cfg` on cartpole-continuous in chunks of one log interval, keeping every chunk's state and
    metrics, then (if `evaluate`) 8 evaluation episodes of the final parameters (the official protocol).
    The chunk compiles with `options` (COMPILER_OPTIONS: as runs.train compiles, LLVM at -O1)."""
    loop, _ = tdmpc2.make_loop(cfg)
    k = loop.iters_per_log

    def chunk(state, it0):
        return jax.lax.scan(loop.iteration, state, it0 + jnp.arange(k, dtype=jnp.int32))

    state = jax.jit(loop.init)(jax.random.key(0))
    run = jax.jit(chunk).lower(state, jnp.int32(0)).compile(compiler_options=options)
    states, metrics = [state], []
    for i in range(cfg.num_logs):
        state, m = run(state, jnp.int32(i * k))
        states.append(state)
        metrics.append(m)
    result = None
    if evaluate:
        result = jax.jit(lambda p, key: tdmpc2.make_evaluate(cfg)(p, key, 8))(state.params, jax.random.key(7))
    return cfg, run, k, states, metrics, result


@pytest.fixture(scope="module")
def learned():
    """The cpu-small preset: 4,000 env steps."""
    return _chunked_run(tdmpc2.Config(**tdmpc2.Config.PRESETS["cpu-small"]))


@pytest.fixture(scope="module")
def tiny_run():
    """The tiny preset in 4 chunks: seeding, the pretraining burst, then online updates. No evaluation (the
    resume test compares states and metrics; it would compile the planner once more), and the chunk compiles
    at the suite's settings (tests/conftest.py): it runs for a fraction of a second."""
    return _chunked_run(tdmpc2.Config(**{**tdmpc2.Config.PRESETS["tiny"], "num_logs": 4}), evaluate=False,
                        options=None)


# Minutes of compiling and 4,000 planned steps on 2 cores: with `make test-all` (the CPU bar is
# benchmarks/cartpole/tdmpc2_cpu.py); the resume test below runs in the CI suite on the tiny preset.
@pytest.mark.slow
def test_short_run_learns_cartpole_continuous(learned):
    cfg, _, k, states, metrics, result = learned
    returns = np.asarray(result.returns)
    chex.assert_shape(result.returns, (8,))
    # Uniform random forces keep the pole up 20-25 steps (the seeding phase's episodes); the planner with
    # the learned model must hold it well over twice as long. Over 8 runs of this preset (seeds, and one
    # seed vmapped with others) the evaluation means at 4,000 steps were 85-311 (docs/algos/tdmpc2.md).
    seeding = np.asarray(metrics[0]["episode_return_sum"]).sum() / np.asarray(metrics[0]["episodes"]).sum()
    assert 15 < seeding < 30, seeding
    assert returns.mean() > 60.0 and returns.mean() > 2.5 * seeding, (returns, seeding)
    losses = np.concatenate([np.asarray(m["total_loss_sum"]) for m in metrics])
    assert np.all(np.isfinite(losses))
    learn_iters = sum(int(np.asarray(m["update_iters"]).sum()) for m in metrics)
    first = cfg.seed_iters_for(500) - 1  # the pretraining burst's iteration, then every later one
    assert learn_iters == cfg.num_iters - first
    burst, per_step = cfg.pretrain_updates, cfg.updates_per_iter
    assert int(states[-1].updates) == burst + (cfg.num_iters - first - 1) * per_step


def test_resume_from_checkpoint_is_bit_identical(tiny_run, tmp_path):
    cfg, run, k, states, metrics, _ = tiny_run
    assert int(states[-2].updates) > cfg.pretrain_updates  # the cut comes after online updates began
    i = len(metrics) - 1  # cut before the last interval, well into online learning
    path = checkpoint.save(tmp_path / "ckpt", states[i])
    resumed, m = run(checkpoint.restore(path, states[0]), jnp.int32(i * k))
    for a, b in zip(jax.tree.leaves(m), jax.tree.leaves(metrics[i]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    raw = lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x  # noqa: E731
    for a, b in zip(jax.tree.leaves(resumed), jax.tree.leaves(states[i + 1]), strict=True):
        np.testing.assert_array_equal(np.asarray(raw(a)), np.asarray(raw(b)))
