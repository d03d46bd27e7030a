"""The tiered LiDAR's ray-stalk tests as one fused Pallas (Triton) kernel: `lidar.cast(..., mode="blocks")`.

The `"tiered"` kernel (lidar.py) tests each candidate stalk against the `W` beams around its bearing and
combines the tests with a scatter-min. XLA materialises every test's gathered beam data and its index in
memory before the scatter (on the CPU; `benchmarks/lidar_hlo.py` lists it), and on one H200 the scan reached
2.8e9 beams/s against a goal of 1e10 (issue 3). Here the same tests are regrouped by beam instead:
- the candidates of each tier are sorted by their bearing beam k0 (skipped ones last);
- a candidate's beams k0 - W//2 .. k0 + W - W//2 - 1 meet a block of `BLOCK` consecutive beams only if k0 lies
  in an interval, so each block's candidates are one contiguous run of the sorted list (two `searchsorted`);
- one kernel program per block loads its beams, runs through its run of candidates `CHUNK` at a time,
  computes the tests in registers (`lidar._hit_t`, the same compensated arithmetic) and min-reduces them.
No scatter and no per-test array in memory. Each beam meets exactly the candidates whose window covers it, so
the ranges are the min over the same tests as `"tiered"` (and on the CPU equal `"dense"`'s bit for bit;
where float rounding differs between XLA fusions, `"tiered"` and `"dense"` differ by up to ~5e-7 m).

Off the GPU the kernel runs in Pallas's interpret mode (correct, slow: use `"tiered"` on a CPU). Its speed on
a GPU is not measured yet.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt

from jaxrl_ag.envs.croprow import lidar as L

BLOCK = 16  # beams per kernel program
CHUNK = 32  # candidates per inner step
NUM_WARPS = 4  # warps per program (BLOCK x CHUNK tests per inner step)
_SKIPPED = 1 << 20  # bearing index of a candidate that cannot be hit: sorts last, meets no block


def _runs(off: tuple[jax.Array, ...], rot: jax.Array, width: int, n: int) -> list[jax.Array]:
    """The tier's candidate fields (rx, rxe, ry, rye, r, h) and bearing beam k0 (`lidar.bearing_beam`, the
    tiered kernel's; `_SKIPPED` where the candidate cannot be hit), sorted by k0, then each block's [lo, hi)."""
    k0 = jnp.where(off[6], _SKIPPED, L.bearing_beam(off, rot))
    order = jnp.argsort(k0)
    k0 = k0[order]
    start = jnp.arange(0, n, BLOCK, dtype=jnp.int32)
    lo = jnp.searchsorted(k0, start - (width - width // 2 - 1), side="left").astype(jnp.int32)
    hi = jnp.searchsorted(k0, start + BLOCK - 1 + width // 2, side="right").astype(jnp.int32)
    return [f[order] for f in off[:6]] + [k0, lo, hi]


def _ieee(asm: str, *args: jax.Array) -> jax.Array:
    """A correctly rounded f32 op as inline PTX: Triton's own f32 division is `div.full` (2 ulp) and
    libdevice's sqrt may take the approximate path, where XLA and `mj_ray` round correctly."""
    (out,) = plt.elementwise_inline_asm(asm, args=args, constraints="=f," + ",".join("f" * len(args)), pack=1,
                                        result_shape_dtypes=[jax.ShapeDtypeStruct(args[0].shape, jnp.float32)])
    return out


def _sqrt_rn(x):
    return _ieee("sqrt.rn.f32 $0, $1;", x)


def _div_rn(x, y):
    x, y = jnp.broadcast_arrays(x, y)
    return _ieee("div.rn.f32 $0, $1, $2;", x, y)


def _tier_min(best, refs, width: int, m, k, beams, oz, exact: dict) -> jax.Array:
    """`best` (BLOCK,) lowered by the tests of one tier's candidates run [lo, hi) of block `m`."""
    rx_r, rxe_r, ry_r, rye_r, r_r, h_r, k0_r, lo_r, hi_r = refs
    dx, dy, dz, a, sa = beams
    lo, hi = lo_r[m], hi_r[m]

    def step(i, best):
        first = lo + i * CHUNK
        valid = first + jnp.arange(CHUNK, dtype=jnp.int32) < hi

        def load(r, other):
            return plt.load(r.at[pl.ds(first, CHUNK)], mask=valid, other=other)[:, None]

        rx, rxe, ry, rye, cr, ch = (load(r, 0.0) for r in (rx_r, rxe_r, ry_r, rye_r, r_r, h_r))
        offset = k[None, :] - load(k0_r, _SKIPPED)
        covered = valid[:, None] & (offset >= -(width // 2)) & (offset <= width - width // 2 - 1)
        t = L._hit_t(rx, rxe, ry, rye, cr, ch, oz, dx, dy, dz, a, sa, **exact)
        return jnp.minimum(best, jnp.where(covered, t, jnp.inf).min(axis=0))

    return jax.lax.fori_loop(0, (hi - lo + CHUNK - 1) // CHUNK, step, best)


def _kernel(widths: tuple[int, int], n: int, compiled: bool, oz_ref, dx_ref, dy_ref, dz_ref, a_ref, sa_ref, *refs):
    *tiers, out_ref = refs
    m = pl.program_id(0)
    k = m * BLOCK + jnp.arange(BLOCK, dtype=jnp.int32)
    in_scan = k < n
    beams = tuple(plt.load(r.at[pl.ds(m * BLOCK, BLOCK)], mask=in_scan, other=0.0)[None, :]
                  for r in (dx_ref, dy_ref, dz_ref, a_ref, sa_ref))
    exact = dict(sqrt=_sqrt_rn, div=_div_rn) if compiled else {}  # interpret mode: XLA's own ops
    best = jnp.full((BLOCK,), jnp.inf, jnp.float32)
    for tier, width in zip((tiers[:9], tiers[9:]), widths, strict=True):
        best = _tier_min(best, tier, width, m, k, beams, oz_ref[0], exact)
    plt.store(out_ref.at[pl.ds(m * BLOCK, BLOCK)], best, mask=in_scan)


def tests_min(oz: jax.Array, beams: tuple[jax.Array, ...], far: tuple[jax.Array, ...], near: tuple[jax.Array, ...],
              rot: jax.Array, widths: tuple[int, int], interpret: bool | None = None) -> jax.Array:
    """Per beam, the min entry t over the far and near tiers' tests (+inf where none hits), (R,).

    `beams` = (dx, dy, dz, a, sa), each (R,); `far` and `near` are `lidar._offsets` tuples; `widths` the beams
    each tier tests around a candidate's bearing. One scan; vmap it (the batch becomes a grid axis)."""
    n = beams[0].shape[0]
    args = [oz[None], *beams, *_runs(far, rot, widths[0], n), *_runs(near, rot, widths[1], n)]
    interpret = jax.default_backend() != "gpu" if interpret is None else interpret
    return pl.pallas_call(lambda *refs: _kernel(widths, n, not interpret, *refs),
                          out_shape=jax.ShapeDtypeStruct((n,), jnp.float32),
                          grid=(-(-n // BLOCK),), interpret=interpret,
                          compiler_params=plt.CompilerParams(num_warps=NUM_WARPS, num_stages=1))(*args)
