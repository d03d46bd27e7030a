"""The tiered LiDAR's ray-stalk tests as fused Pallas (Triton) kernels: `lidar.cast(..., mode="blocks")` and
`mode="atomic"`.

The `"tiered"` kernel (lidar.py) tests each candidate stalk against the `W` beams around its bearing and
combines the tests with a scatter-min. XLA materialises every test's gathered beam data and its index in
memory before the scatter (on the CPU; `benchmarks/lidar_hlo.py` lists it), and on one H200 the scan reached
2.8e9 beams/s against a goal of 1e10 (issue 3). Two kernels run the same tests in registers instead.

`"blocks"` regroups them by beam, with no atomics:
- the candidates of each tier are sorted by their bearing beam k0 (skipped ones last);
- a candidate's beams k0 - W//2 .. k0 + W - W//2 - 1 meet a block of `BLOCK` consecutive beams only if k0 lies
  in an interval, so each block's candidates are one contiguous run of the sorted list (two `searchsorted`);
- one kernel program per block loads its beams, runs through its run of candidates `CHUNK` at a time,
  computes the tests in registers (`lidar._hit_t`, the same compensated arithmetic) and min-reduces them.
It tests every beam of a block against the whole run (masked), more tests than needed, in exchange for no
scatter.

`"atomic"` keeps the tiered kernel's grouping: one program per `CAND` candidates of a tier, each against its
`W` beams (gathered from the beam arrays, which stay in cache), and an atomic min into the ranges for the hits
under the range limit only (most tests miss). No sort, exactly the tiered tests.

Each beam meets exactly the candidates whose window covers it, so both give the min over the same tests as
`"tiered"` (and on the CPU equal `"dense"`'s bit for bit; where float rounding differs between XLA fusions,
`"tiered"` and `"dense"` differ by up to a few ulp). Off the GPU the kernels run in Pallas's interpret mode
(correct, slow: use `"tiered"` on a CPU).

On one H100, 8,192 scans (benchmarks/lidar_blocks_sweep.py, seventh session): `"atomic"` 3.05 ms, `"blocks"`
3.62 ms at BLOCK = CHUNK = 16 (5.33 at CHUNK = 32), `"tiered"` 3.44 ms: the tests are not what bounds the scan
(see the README's crop-row section).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt

from jaxrl_ag.envs.croprow import lidar as L

BLOCK = 16  # beams per kernel program
CHUNK = 16  # candidates per inner step (16: 3.62 ms per 8,192 scans on an H100, 32: 5.33)
NUM_WARPS = 4  # warps per program (BLOCK x CHUNK tests per inner step)
_SKIPPED = 1 << 20  # bearing index of a candidate that cannot be hit: sorts last, meets no block


def _bearing_beam(off: tuple[jax.Array, ...], rot: jax.Array) -> jax.Array:
    """Each candidate's bearing beam k0 (`lidar.bearing_beam`, the tiered kernel's), `_SKIPPED` where the
    candidate cannot be hit, (C,) int32."""
    return jnp.where(off[6], _SKIPPED, L.bearing_beam(off, rot))


def _interpret(interpret: bool | None) -> bool:
    """Pallas interpret mode unless on a GPU (or as asked)."""
    return jax.default_backend() != "gpu" if interpret is None else interpret


def _exact_ops(compiled: bool) -> dict:
    """`lidar._hit_t`'s sqrt and div: correctly rounded PTX when compiled, XLA's own in interpret mode."""
    return dict(sqrt=_sqrt_rn, div=_div_rn) if compiled else {}


def _runs(off: tuple[jax.Array, ...], rot: jax.Array, width: int, n: int) -> list[jax.Array]:
    """The tier's candidate fields (rx, rxe, ry, rye, r, h) and bearing beam k0 (`_bearing_beam`), sorted by k0,
    then each block's [lo, hi)."""
    k0 = _bearing_beam(off, rot)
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
    best = jnp.full((BLOCK,), jnp.inf, jnp.float32)
    for tier, width in zip((tiers[:9], tiers[9:]), widths, strict=True):
        best = _tier_min(best, tier, width, m, k, beams, oz_ref[0], _exact_ops(compiled))
    plt.store(out_ref.at[pl.ds(m * BLOCK, BLOCK)], best, mask=in_scan)


def tests_min(oz: jax.Array, beams: tuple[jax.Array, ...], far: tuple[jax.Array, ...], near: tuple[jax.Array, ...],
              rot: jax.Array, widths: tuple[int, int], interpret: bool | None = None) -> jax.Array:
    """Per beam, the min entry t over the far and near tiers' tests (+inf where none hits), (R,).

    `beams` = (dx, dy, dz, a, sa), each (R,); `far` and `near` are `lidar._offsets` tuples; `widths` the beams
    each tier tests around a candidate's bearing. One scan; vmap it (the batch becomes a grid axis)."""
    n = beams[0].shape[0]
    args = [oz[None], *beams, *_runs(far, rot, widths[0], n), *_runs(near, rot, widths[1], n)]
    interpret = _interpret(interpret)
    return pl.pallas_call(lambda *refs: _kernel(widths, n, not interpret, *refs),
                          out_shape=jax.ShapeDtypeStruct((n,), jnp.float32),
                          grid=(-(-n // BLOCK),), interpret=interpret,
                          compiler_params=plt.CompilerParams(num_warps=NUM_WARPS, num_stages=1))(*args)


# --- "atomic": the tiered tests per candidate chunk, combined with atomic mins -----------------------------
CAND = 32  # candidates per program of the "atomic" kernel, CAND x width tests (H100: 32 3.05 ms, 64 4.13)
ATOMIC_WARPS = 4


def _atomic_kernel(width: int, n: int, rmax: float, compiled: bool, oz_ref, dx_ref, dy_ref, dz_ref, a_ref, sa_ref,
                   rx_r, rxe_r, ry_r, rye_r, r_r, h_r, k0_r, init_ref, out_ref):
    """One program: `CAND` candidates x their `width` beams around the bearing beam k0, in registers; the hits
    nearer than `rmax` go to the output by atomic min (the others cannot change the clipped range)."""
    del init_ref  # aliased to out_ref
    i = pl.program_id(0)
    c = i * CAND + jnp.arange(CAND, dtype=jnp.int32)
    n_cand = k0_r.shape[0]
    valid = c < n_cand

    def load(r, other):
        return plt.load(r.at[pl.ds(i * CAND, CAND)], mask=valid, other=other)[:, None]

    rx, rxe, ry, rye, cr, ch = (load(r, 0.0) for r in (rx_r, rxe_r, ry_r, rye_r, r_r, h_r))
    k = load(k0_r, _SKIPPED) + jnp.arange(-(width // 2), width - width // 2, dtype=jnp.int32)[None, :]
    inb = valid[:, None] & (k >= 0) & (k < n)
    kc = k % n  # in range; unlike a clip, distinct along a candidate's beams (interpret mode's atomics need it)
    dx, dy, dz, a, sa = (plt.load(r.at[kc], mask=inb, other=0.0) for r in (dx_ref, dy_ref, dz_ref, a_ref, sa_ref))
    t = L._hit_t(rx, rxe, ry, rye, cr, ch, oz_ref[0], dx, dy, dz, a, sa, **_exact_ops(compiled))
    hit = inb & (t < rmax)
    # Float atomics: Pallas lowers them to integer min/max on the bits (for t > 0 an int32 min); its own int32
    # path mistakes a block of ints for floats (jax 0.10-0.11). +inf is a no-op for the min.
    val = jnp.where(hit, t, jnp.inf)
    if compiled:  # the misses skip their atomics
        plt.atomic_min(out_ref, kc, val, mask=hit)
    else:  # interpret mode's atomic is a gather-min-scatter (no masks, and duplicate indices in one call
        for j in range(CAND):  # would lose all but one): one candidate's distinct beams per call
            plt.atomic_min(out_ref, kc[j], val[j])


def tests_min_atomic(oz: jax.Array, beams: tuple[jax.Array, ...], far: tuple[jax.Array, ...],
                     near: tuple[jax.Array, ...], rot: jax.Array, widths: tuple[int, int], rmax: float,
                     interpret: bool | None = None) -> jax.Array:
    """Per beam, the min entry t below `rmax` over the far and near tiers' tests (+inf where none), (R,): the
    same tests as `tests_min` (and `"tiered"`), one Pallas call per tier, unsorted, combined by atomic min."""
    n = beams[0].shape[0]
    interpret = _interpret(interpret)
    out = jnp.full((n,), jnp.inf, jnp.float32)
    for off, width in zip((far, near), widths, strict=True):
        k0 = _bearing_beam(off, rot)
        args = [oz[None], *beams, *off[:6], k0, out]
        out = pl.pallas_call(lambda *refs, w=width: _atomic_kernel(w, n, rmax, not interpret, *refs),
                             out_shape=jax.ShapeDtypeStruct((n,), jnp.float32), grid=(-(-k0.shape[0] // CAND),),
                             input_output_aliases={len(args) - 1: 0}, interpret=interpret,
                             compiler_params=plt.CompilerParams(num_warps=ATOMIC_WARPS, num_stages=1))(*args)
    return out
