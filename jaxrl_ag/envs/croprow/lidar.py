"""A 2-D scanning LiDAR against vertical stalk cylinders and the soil plane, exact in float32.

Beams (thesis `seeds/004_*` sec. 3.3): 1081 beams from -3pi/4 to +3pi/4 in steps of pi/720 in the sensor's
plane, ranges clipped at 6 m. The sensor frame is the robot's body frame, so when the chassis pitches or
rolls the beams tilt and can hit the ground (modelled as the mean soil plane z = 0; see `scan`).

Method: each beam is intersected exactly with every stalk of a window of nearby stalks (rows are sorted
by x: `first_stalk` + `dynamic_slice` of `window` stalks per row around the sensor), as the analytic
ray-circle test of a vertical cylinder, plus the z range [0, h] of the stalk. Everything is elementwise
(no matmul: on an H100 a float32 matmul is TF32 by default, which broke a 1 cm tangency test, croprow.md).

Float32 accuracy: the hit test |rel x d| <= |d_xy| r is ill-conditioned near tangency, where the float32
cross product's rounding (~1e-6 m at 6 m) would flip hit/miss for grazing beams. The cross product is
therefore computed error-compensated: the sensor-to-stalk offset as an exact two-term sum (Knuth's TwoSum)
and each product exactly from 12-bit halves (Dekker's split, done by masking mantissa bits, so FMA
contraction cannot break it). The result is accurate to ~1e-9 m, and grazing beams agree with MuJoCo's
float64 `mj_ray` (tests/test_croprow.py).

Two kernels give identical ranges where both apply:
- `"dense"`: beams x candidates (1081 x 4*window tests per scan), branch-free, GPU-friendly.
- `"sparse"`: per stalk, only the `sparse_width` beams around its bearing (a stalk at distance d and radius
  r spans asin(r/d) rad, a few beams), combined with a scatter-min: ~1081*4*window/`sparse_width` times
  fewer tests. Exact while every stalk is farther than r_max / (cos(tilt) sin((sparse_width/2 - 1.5) pi/720))
  from the sensor (0.15 m for 2 x 32 beams, 1.8 cm stalks and a tilt of `TILT_EXACT`; see `TIER_FAR_WIDTH`).
- `"tiered"`: `"sparse"` with the width set by distance: every candidate gets `TIER_FAR_WIDTH` beams (enough
  from `TIER_NEAR_REACH` on, for stalks up to `TIER_RADIUS_MAX`), and the stalks of a second, short window
  around the sensor (`TIER_NEAR_WINDOW` per row, all those within `TIER_NEAR_REACH`) get `sparse_width`.
  A stalk in both sets is tested twice, which a min does not notice, so the ranges equal `"sparse"`'s
  bit for bit, with ~2.3x fewer tests and scatter updates.
The scatter-min runs on the ranges' int32 bit patterns (for non-negative floats and +inf the integer order is
the float order), which GPUs do with a native atomic min instead of a compare-and-swap loop.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_ag.envs.croprow.field import N_ROWS, Field

N_BEAMS = 1081
ANGLE_MIN = -3 * math.pi / 4
ANGLE_STEP = math.pi / 720
RANGE_MAX = 6.0
# "tiered" kernel (see the module docstring). The beam plane, tilted by tau, cuts a stalk of radius r in an
# ellipse of semi-axes up to r / cos(tau) around the point where it crosses the stalk's axis, at distance >= d (the
# horizontal distance), whose bearing (`crossing_bearing`) lies within half a beam of beam k0. The ellipse spans
# at most asin(r / (d cos tau)) / ANGLE_STEP beams either side, so beams k0 - W/2 .. k0 + W/2 - 1 cover it while
# that is <= W/2 - 1.5. The tiers are exact up to tau = TILT_EXACT: at W = 16, r = 1.8 cm, d = 1 m, 4.7 <= 6.5.
TILT_EXACT = 0.5  # rad, angle of the body z axis from the vertical (the env ends episodes at 0.25 on each axis)
TIER_FAR_WIDTH = 16
TIER_NEAR_REACH = 1.0  # m
TIER_RADIUS_MAX = 0.018  # m, the largest stalk radius the far tier is exact for (CropRowParams default)
# Stalks per row within +-TIER_NEAR_REACH: field.py puts stalk i at (i + 0.5 + u_i) / density, |u_i| < 1/2,
# so an interval of length l holds fewer than density * l + 2 of them: at most 19 for l = 2 m, 9 plants/m.
TIER_NEAR_WINDOW = 20
# `cast`'s kernels (see the module docstring; "blocks" and "atomic" are Pallas kernels, lidar_blocks.py)
MODES = ("dense", "sparse", "tiered", "blocks", "atomic")
TIERED_MODES = ("tiered", "blocks", "atomic")  # the ones that test the two tiers (they need the `near` candidates)


def beam_angles(n_beams: int = N_BEAMS) -> np.ndarray:
    """Beam angles (rad) in the sensor frame, float32, (n_beams,)."""
    return (ANGLE_MIN + ANGLE_STEP * np.arange(n_beams)).astype(np.float32)


def _bar(*xs):
    """Materialise products before they are summed, so no compiler can contract a*b + c into an FMA.

    Whether XLA fuses a multiply-add depends on the surrounding computation (a step jitted alone vs inside
    a scan), which would make results differ in the last bit between the two; the contract requires them
    bit-identical. Used only on small per-env arrays (poses, beam directions), never per beam-stalk pair.
    """
    return jax.lax.optimization_barrier(xs)


def rotation(yaw: jax.Array, pitch: jax.Array, roll: jax.Array) -> jax.Array:
    """Body-to-world rotation R = Rz(yaw) Ry(pitch) Rx(roll), (3, 3), built elementwise (FMA-free)."""
    cy, sy, cp, sp, cr, sr = jnp.cos(yaw), jnp.sin(yaw), jnp.cos(pitch), jnp.sin(pitch), jnp.cos(roll), jnp.sin(roll)
    cysp, sysp = _bar(cy * sp, sy * sp)
    a1, b1, a2, b2, a3, b3, a4, b4 = _bar(cysp * sr, sy * cr, cysp * cr, sy * sr, sysp * sr, cy * cr, sysp * cr,
                                          cy * sr)
    return jnp.stack([
        jnp.stack([cy * cp, a1 - b1, a2 + b2]),
        jnp.stack([sy * cp, a3 + b3, a4 - b4]),
        jnp.stack([-sp, cp * sr, cp * cr]),
    ])


def beam_rays(base: jax.Array, rot: jax.Array, mount: jax.Array, angles: jax.Array) -> tuple[jax.Array, jax.Array]:
    """World origin (3,) and directions (R, 3) of the beams for a body at `base` (3,) with rotation `rot`,
    the sensor at `mount` (3,) in the body frame. Elementwise products (no matmul)."""
    (pm,) = _bar(rot * mount[None, :])
    origin = base + ((pm[:, 0] + pm[:, 1]) + pm[:, 2])
    ca, sa = jnp.cos(angles), jnp.sin(angles)
    u, v = _bar(rot[None, :, 0] * ca[:, None], rot[None, :, 1] * sa[:, None])
    return origin, u + v


def _split(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """a = hi + lo exactly, hi and lo with <= 12 significant bits (mantissa masking)."""
    hi = jax.lax.bitcast_convert_type(
        jax.lax.bitcast_convert_type(a, jnp.uint32) & jnp.uint32(0xFFFFF000), jnp.float32)
    return hi, a - hi


def _two_diff(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """a - b = s + e exactly (Knuth's TwoSum)."""
    s = a - b
    bb = s - a
    e = (a - (s - bb)) + (-b - bb)
    return s, e


def _cross(rx, rxe, ry, rye, dx, dy):
    """rel x d = (rx + rxe) * dy - (ry + rye) * dx, compensated (see module docstring)."""
    rxh, rxl = _split(rx)
    ryh, ryl = _split(ry)
    dxh, dxl = _split(dx)
    dyh, dyl = _split(dy)
    a = rxh * dyh - ryh * dxh
    b = (rxh * dyl + rxl * dyh) - (ryh * dxl + ryl * dxh)
    c = (rxl * dyl - ryl * dxl) + (rxe * dy - rye * dx)
    return a + (b + c)


def _prod(a, b):
    """a * b as a sum of exact partial products (12-bit halves): the same bits fused into an FMA or not."""
    ah, al = _split(a)
    bh, bl = _split(b)
    return ah * bh + ((ah * bl + al * bh) + al * bl)


def _hit_t(rx, rxe, ry, rye, cr, ch, ox_z, dx, dy, dz, a, sa, sqrt=jnp.sqrt, div=jnp.divide):
    """Ray parameter of the entry into a vertical cylinder (radius cr, z in [0, ch]) or +inf (broadcasts).
    `a` = dx^2 + dy^2 and `sa` = sqrt(a) per beam. Every sum of products is FMA-invariant (see `_bar`).
    `sqrt` and `div` must round correctly (IEEE); a Triton kernel passes its own (lidar_blocks.py)."""
    cross = _cross(rx, rxe, ry, rye, dx, dy)
    ac = jnp.abs(cross)
    p = _prod(sa, cr)
    q = (p - ac) * (p + ac)  # = a r^2 - cross^2 = discriminant, well conditioned
    b = _prod(rx, dx) + _prod(ry, dy)
    t = div(b - sqrt(jnp.maximum(q, 0.0)), jnp.maximum(a, 1e-30))
    tz = t * dz  # compared, never added to: z = ox_z + t dz in [0, ch]
    ok = (q >= 0) & (t > 0) & (tz >= -ox_z) & (tz <= ch - ox_z) & (a > 0)
    return jnp.where(ok, t, jnp.inf)


# How `window` finds a row's first stalk: "pitch" (`first_stalk`, O(1)) or a jnp.searchsorted method (read when
# traced; benchmarks set others). jnp.searchsorted's default binary search compiles to a while loop of 11
# sequential iterations of small kernels (twice per scan, once per contact check; benchmarks/lidar_hlo.py on an
# H100); its "compare_all" reads every stalk of the row: the wheeled env at 8,192 on one H100 ran 992k steps/s
# with it, 934k with the binary search (croprow_NVIDIA_H100_window_search_session8a.json), and in the LiDAR alone
# it took 55 of 1,140 us (kernel_times.py, eighth session). With "pitch", same H100 run: 1,277,700 env steps/s
# against 1,242,600 with "compare_all" (8,192 envs spread along the row, croprow_NVIDIA_H100_atomic_session9b.json).
WINDOW_SEARCH = "pitch"


def first_stalk(row_x: jax.Array, q: jax.Array, density: jax.Array, count: jax.Array) -> jax.Array:
    """The number of stalks of a `field.sample_field` row with x < q, as `jnp.searchsorted(row_x, q)`, from 5 of
    them: there stalk i lies within ((i + 1/2) +- along_jitter/2) / density, along_jitter < 1, so strictly between
    i and i + 1 pitches. Every stalk below floor(q density) - 2 lies left of q and every one from floor(q density)
    + 3 right of it (2 pitches of margin for rounding), so only the 5 between are compared; past the row's last
    valid stalk (`count`) the slots hold PAD_X (q must lie below it). `row_x` (S,) sorted, the rest scalars; returns
    int32."""
    j = jnp.clip(jnp.floor(q * density).astype(jnp.int32) - 2, 0, row_x.shape[0] - 5)
    between = jax.lax.dynamic_slice(row_x, (j,), (5,))
    return jnp.minimum(j + jnp.sum(between < q, dtype=jnp.int32), count)


def window(f: Field, x0: jax.Array, size: int, reach: float) -> tuple[jax.Array, ...]:
    """The `size` stalks per row from the first with x >= x0 - reach: (cx, cy, r, h, valid), each (4*size,).
    The default search relies on `field.sample_field`'s layout; for a field laid out otherwise set
    `WINDOW_SEARCH = "compare_all"`."""
    def one(row_x, row_y, row_r, row_h, row_v, count):
        q = x0 - reach
        if WINDOW_SEARCH == "pitch":
            i0 = first_stalk(row_x, q, f.density, count)
        else:
            i0 = jnp.searchsorted(row_x, q, method=WINDOW_SEARCH).astype(jnp.int32)
        i0 = jnp.clip(i0, 0, row_x.shape[0] - size)
        return tuple(jax.lax.dynamic_slice(a, (i0,), (size,)) for a in (row_x, row_y, row_r, row_h, row_v))
    cols = jax.vmap(one)(f.x, f.y, f.r, f.h, f.valid, f.count)
    return tuple(c.reshape(N_ROWS * size) for c in cols)


def _offsets(cand: tuple[jax.Array, ...], origin: jax.Array, rmax: float) -> tuple[jax.Array, ...]:
    """Sensor-to-stalk offsets as exact two-term sums, and which candidates cannot be hit (out of reach or
    invalid): (rx, rxe, ry, rye, r, h, skip), each like the candidates."""
    cx, cy, cr, ch, cv = cand
    rx, rxe = _two_diff(cx, origin[0])
    ry, rye = _two_diff(cy, origin[1])
    return rx, rxe, ry, rye, cr, ch, (jnp.abs(rx) > rmax + cr + 0.01) | ~cv


def min_distance(width: int, r: float = TIER_RADIUS_MAX, tilt: float = TILT_EXACT) -> float:
    """The least horizontal distance (m) from the sensor at which `width` beams around a stalk's bearing beam cover
    a stalk of radius `r` (m) with the beam plane tilted up to `tilt` (rad): the rule of `TIER_FAR_WIDTH`. For
    r = 1.8 cm, tilt 0.5 rad: 8 beams 1.88 m, 16 0.72 m, 32 0.32 m, 64 0.15 m."""
    half = width // 2 - 1.5
    if half <= 0:
        raise ValueError(f"a window of {width} beams covers no stalk")
    return r / (math.cos(tilt) * math.sin(half * ANGLE_STEP))


def crossing_bearing(px: jax.Array, py: jax.Array, rot_at, mul=jnp.multiply) -> jax.Array:
    """Body-frame bearing (rad) of the point where a vertical stalk at horizontal offset (px, py) (m) from the
    sensor crosses the beam plane (body z = 0); `rot_at(i, j)` gives the body-to-world rotation's element (i, j).

    Tilted by tau, the plane meets the stalk's line off the line's projection onto it, by up to tau^2 / 2 rad in
    bearing (about 0.063 rad, 14 beams, at tilt_max = 0.25 rad on both axes), so the tiers' windows are centred here."""
    bx = mul(rot_at(0, 0), px) + mul(rot_at(1, 0), py)  # the offset in the body frame, R^T (px, py, 0)
    by = mul(rot_at(0, 1), px) + mul(rot_at(1, 1), py)
    bz = mul(rot_at(0, 2), px) + mul(rot_at(1, 2), py)
    s = bz / jnp.maximum(rot_at(2, 2), 0.1)  # the line p_b + s R^T e_z crosses z = 0 at s = -bz / R22
    return jnp.arctan2(by - mul(s, rot_at(2, 1)), bx - mul(s, rot_at(2, 0)))


def bearing_beam(off: tuple[jax.Array, ...], rot: jax.Array) -> jax.Array:
    """Index of the beam nearest each candidate's `crossing_bearing` (may lie outside [0, R)), (C,) int32. Its
    rounding does not matter: the tiers' widths leave beams of slack (`TIER_FAR_WIDTH`)."""
    rx, rxe, ry, rye = off[:4]
    # products behind barriers: k0 must not depend on how XLA fuses (and contracts) the program, where a stalk
    # nearer than the tiers' exact domain makes the window matter
    bearing = crossing_bearing(rx + rxe, ry + rye, lambda i, j: rot[i, j], lambda a, b: _bar(a * b)[0])
    return nearest_beam(bearing)


def nearest_beam(bearing: jax.Array) -> jax.Array:
    """Index of the beam nearest a body-frame bearing (rad), possibly outside [0, R); int32 like `bearing`."""
    return jnp.floor((bearing - ANGLE_MIN) / ANGLE_STEP + 0.5).astype(jnp.int32)


def _beam_tests(off, oz, rot, width: int, n: int, beams) -> tuple[jax.Array, jax.Array]:
    """For each candidate, the `width` beams around its bearing: (beam indices, entry t or +inf), (C, width)."""
    rx, rxe, ry, rye, cr, ch, skip = off
    dx, dy, dz, a, sa = beams
    k0 = bearing_beam(off, rot)
    k = k0[:, None] + jnp.arange(-(width // 2), width - width // 2)[None, :]
    inb = (k >= 0) & (k < n)
    kc = jnp.clip(k, 0, n - 1)
    ts = _hit_t(rx[:, None], rxe[:, None], ry[:, None], rye[:, None], cr[:, None], ch[:, None], oz,
                dx[kc], dy[kc], dz[kc], a[kc], sa[kc])
    return kc, jnp.where(inb & ~skip[:, None], ts, jnp.inf)


def _scatter_min(n: int, tests: list[tuple[jax.Array, jax.Array]], int_keys: bool,
                 drop_at: float | None) -> jax.Array:
    """out[k] = min(+inf, t[j] for idx[j] == k) over every (idx, t) in `tests`, (n,).

    Where `drop_at` is given, only tests with t < `drop_at` are scattered: the others (misses, +inf, and hits
    the caller clips to the range limit anyway) get the out-of-range index n, which the scatter drops without
    an atomic. Most tests miss (a stalk spans a few of the beams it is tested against), so this removes most
    of the atomics, but it was no faster: on one H200, 8192 tiered scans took 3.42 ms with the misses dropped
    and 3.20 ms without (the atomics are not what bounds the kernel), so `cast` does not drop by default. `t` > 0
    or +inf, so its int32 bit patterns order as the floats do and the min can run as an integer atomic; the
    result is the same bits either way. One scatter per entry of `tests` (no concatenated copy)."""
    # 0x7F800000: the bits of +inf
    out = jnp.full((n,), 0x7F800000 if int_keys else jnp.inf, jnp.int32 if int_keys else jnp.float32)
    for idx, t in tests:
        idx, t = idx.reshape(-1), t.reshape(-1).astype(jnp.float32)
        if drop_at is not None:
            idx = jnp.where(t < drop_at, idx, n)
        upd = jax.lax.bitcast_convert_type(t, jnp.int32) if int_keys else t
        out = out.at[idx].min(upd, mode="drop")
    return jax.lax.bitcast_convert_type(out, jnp.float32) if int_keys else out


def cast(origin: jax.Array, dirs: jax.Array, cand: tuple[jax.Array, ...], rmax: float = RANGE_MAX,
         mode: str = "dense", sparse_width: int = 64, angles: jax.Array | None = None,
         rot: jax.Array | None = None, near: tuple[jax.Array, ...] | None = None,
         int_keys: bool = True, drop_misses: bool = False) -> jax.Array:
    """Exact ranges (m) of rays from `origin` (3,) along `dirs` (R, 3) (units of |dir|) against candidate
    stalks `cand` = (cx, cy, r, h, valid) and the soil plane z = 0; misses and hits beyond `rmax` give
    `rmax`. Returns (R,) float32. `mode="sparse"` and `"tiered"` need the beam `angles` (R,) and the body
    rotation `rot` (3, 3); `"tiered"`, `"blocks"` and `"atomic"` (the tiered tests in Pallas kernels,
    lidar_blocks.py) also the `near` candidates (`window(f, x, TIER_NEAR_WINDOW, TIER_NEAR_REACH)`).
    `"atomic"` computes the beam directions from `rot` and `angles` (default: `beam_angles()`) as `beam_rays`
    does, and ignores `dirs`.
    `int_keys` picks the scatter-min's key type and `drop_misses` whether tests that cannot change the result
    skip the scatter (same result either way; speed knobs, see `_scatter_min`)."""
    if mode not in MODES:
        raise ValueError(f"unknown lidar mode {mode!r}; valid: {', '.join(MODES)}")
    if mode in TIERED_MODES and near is None:
        raise ValueError(f"lidar mode {mode!r} needs the `near` candidates")
    if mode == "atomic":  # Pallas kernels that compute the beam directions themselves (lidar_blocks.py)
        from jaxrl_ag.envs.croprow import lidar_blocks

        angles = jnp.asarray(beam_angles(dirs.shape[0]) if angles is None else angles)
        return lidar_blocks.scan_atomic(origin, rot, angles, cand, near, (TIER_FAR_WIDTH, sparse_width), rmax)
    oz = origin[2]
    off = _offsets(cand, origin, rmax)
    dx, dy, dz = dirs[:, 0], dirs[:, 1], dirs[:, 2]
    ax, ay = _bar(dx * dx, dy * dy)
    (a,) = _bar(ax + ay)
    sa = jnp.sqrt(a)
    (t_ground,) = _bar(jnp.where((dz < 0) & (oz > 0), -oz / jnp.where(dz < 0, dz, -1.0), jnp.inf))
    n = dirs.shape[0]
    beams = (dx, dy, dz, a, sa)
    near_off = _offsets(near, origin, rmax) if mode in TIERED_MODES else None
    if mode == "dense":
        rx, rxe, ry, rye, cr, ch, skip = off
        t = _hit_t(rx[None], rxe[None], ry[None], rye[None], cr[None], ch[None], oz,
                   dx[:, None], dy[:, None], dz[:, None], a[:, None], sa[:, None])
        t = jnp.where(skip[None], jnp.inf, t).min(1)
    elif mode == "blocks":  # the tiered tests in a Pallas kernel (lidar_blocks.py)
        from jaxrl_ag.envs.croprow import lidar_blocks

        t = lidar_blocks.tests_min(oz, beams, off, near_off, rot, (TIER_FAR_WIDTH, sparse_width))
    else:
        if mode == "sparse":
            tests = [_beam_tests(off, oz, rot, sparse_width, n, beams)]
        else:
            tests = [_beam_tests(off, oz, rot, TIER_FAR_WIDTH, n, beams),
                     _beam_tests(near_off, oz, rot, sparse_width, n, beams)]
        t = _scatter_min(n, tests, int_keys, rmax if drop_misses else None)
    t = jnp.minimum(t, t_ground)
    return jnp.where(t < rmax, t, rmax).astype(jnp.float32)


def add_noise(key: jax.Array, ranges: jax.Array, sigma: jax.Array, dropout: jax.Array,
              rmax: float = RANGE_MAX) -> jax.Array:
    """Gaussian range noise N(0, sigma^2) (m) on returns, and dropout (probability) to `rmax`; clipped."""
    k1, k2 = jax.random.split(key)
    hit = ranges < rmax
    (dn,) = _bar(sigma * jax.random.normal(k1, ranges.shape, jnp.float32))
    noisy = ranges + dn
    drop = jax.random.uniform(k2, ranges.shape) < dropout
    out = jnp.where(hit & ~drop, noisy, rmax)
    return jnp.clip(out, 0.0, rmax)
