"""Cheaper random draws for the hot path of simulators.

`jax.random.bits`/`uniform` spend one threefry block (a 20-round hash) on every 32-bit word: the block's two
output words are folded into one. A block's two words are independent pseudo-random words, and
`jax.random.split` returns them raw as the new key's data, so `words(key, n)` takes n words from ceil(n/2)
blocks. For random policies and per-step resets, the RNG is most of a simple simulator's cost (measured
in `benchmarks/throughput.py`), so this halves it. Keys of other implementations fall back to
`jax.random.bits`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _is_threefry(key: jax.Array) -> bool:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_impl(key) == jax.random.key_impl(jax.random.key(0))
    return key.shape[-1:] == (2,) and key.dtype == jnp.uint32  # a raw threefry key (jax.random.PRNGKey)


def words(key: jax.Array, n: int) -> jax.Array:
    """`n` independent uniform uint32 words from one (unbatched) key."""
    if not _is_threefry(key):
        return jax.random.bits(key, (n,), jnp.uint32)
    data = jax.random.key_data(jax.random.split(key, (n + 1) // 2))
    return data.reshape(-1)[:n]


def uniform(key: jax.Array, n: int, minval: float | jax.Array = 0.0, maxval: float | jax.Array = 1.0) -> jax.Array:
    """`n` float32 uniform on [minval, maxval), mapped from words as `jax.random.uniform` does (23 random
    mantissa bits)."""
    w = words(key, n)
    unit = jax.lax.bitcast_convert_type((w >> 9) | jnp.uint32(0x3F800000), jnp.float32) - 1.0
    return minval + (maxval - minval) * unit
