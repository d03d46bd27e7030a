"""The cheap word generator of `core/rng.py`: uniform, balanced and decorrelated, also for non-random keys."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from jaxrl_ag.core import Box, Discrete, rng

N = 1 << 16
Z = 5.0  # z-score bound: a 5-sigma test fails by chance with probability ~6e-7


def _keysets():
    return {
        "split": jax.random.split(jax.random.key(123), N),
        "sequential": jax.vmap(jax.random.key)(jnp.arange(N)),  # key data [0, i]: structured, not random
        "raw": jax.random.split(jax.random.PRNGKey(7), N),  # old-style uint32[2] keys
    }


@pytest.fixture(scope="module", params=["split", "sequential", "raw"])
def draws(request):
    keys = _keysets()[request.param]
    w = np.asarray(jax.jit(jax.vmap(lambda k: rng.words(k, 4)))(keys))
    chex.assert_shape(w, (N, 4))
    return w


def test_every_bit_is_balanced(draws):
    bits = (draws[..., None] >> np.arange(32, dtype=np.uint32)) & 1  # (N, 4, 32)
    z = (bits.mean(0) - 0.5) / np.sqrt(0.25 / N)
    assert np.abs(z).max() < Z + 1.0  # 128 positions: allow for the max of 128 normals


def test_words_are_uniform(draws):
    u = (draws >> 8).astype(np.float64) / (1 << 24)
    for j in range(4):
        assert stats.kstest(u[:, j], "uniform").pvalue > 1e-4
        counts = np.bincount(draws[:, j] >> 24, minlength=256)
        assert stats.chisquare(counts).pvalue > 1e-4


def test_words_are_uncorrelated(draws):
    u = (draws >> 8).astype(np.float64) / (1 << 24) - 0.5
    c = np.corrcoef(u.T)
    off = c[~np.eye(4, dtype=bool)]
    assert np.abs(off).max() < Z / np.sqrt(N)
    lag = np.corrcoef(u[:-1, 0], u[1:, 0])[0, 1]  # neighbouring keys
    assert abs(lag) < Z / np.sqrt(N)


def test_salts_give_different_streams():
    keys = jax.random.split(jax.random.key(0), N)
    a = np.asarray(jax.vmap(lambda k: rng.words(k, 1, rng.SALT_RESET))(keys))[:, 0]
    b = np.asarray(jax.vmap(lambda k: rng.words(k, 1, rng.SALT_SAMPLE))(keys))[:, 0]
    assert (a == b).mean() < 1e-3
    assert abs(np.corrcoef(a.astype(np.float64), b.astype(np.float64))[0, 1]) < Z / np.sqrt(N)


def test_deterministic_and_jit_invariant():
    key = jax.random.key(42)
    np.testing.assert_array_equal(rng.words(key, 7), jax.jit(lambda k: rng.words(k, 7))(key))
    u = np.asarray(rng.uniform(key, 1000, -0.05, 0.05))
    assert u.min() >= -0.05 and u.max() < 0.05


def test_float_draws_do_not_depend_on_fusion():
    """Eager (op by op, no FMA) and jitted (fused) give the same bits: the contract's jitted == eager."""
    keys = jax.random.split(jax.random.key(5), 256)
    for f in (lambda k: rng.symmetric(k, 4, 0.05), lambda k: rng.uniform(k, 4, 400.0, 1200.0),
              lambda k: rng.uniform(k, 4, jnp.array([0.1, -2.0, 3.0, 7.0]), 9.5)):
        np.testing.assert_array_equal(np.asarray(jax.vmap(f)(keys)), np.asarray(jax.jit(jax.vmap(f))(keys)))
    s = np.asarray(jax.vmap(lambda k: rng.symmetric(k, 4, 0.05))(jax.random.split(jax.random.key(6), N)))
    assert s.min() >= -0.05 and s.max() < 0.05
    assert stats.kstest((s.reshape(-1) + 0.05) / 0.1, "uniform").pvalue > 1e-4


@pytest.mark.parametrize("n", [2, 4, 3])
def test_discrete_sample_is_uniform(n):
    space = Discrete(n)
    a = np.asarray(jax.vmap(space.sample)(jax.random.split(jax.random.key(1), N)))
    counts = np.bincount(a, minlength=n)
    assert counts.size == n and stats.chisquare(counts).pvalue > 1e-4


def test_box_sample_is_uniform_in_bounds():
    space = Box(-2.0, 3.0, (3,))
    x = np.asarray(jax.vmap(space.sample)(jax.random.split(jax.random.key(2), N)))
    chex.assert_shape(x, (N, 3))
    assert x.min() >= -2.0 and x.max() <= 3.0
    for j in range(3):
        assert stats.kstest((x[:, j] + 2.0) / 5.0, "uniform").pvalue > 1e-4
