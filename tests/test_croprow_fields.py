"""The crop row's harder fields (heading offset, curvature, gaps, weeds, crop presets) and their defaults."""

import functools
import importlib.util
import json
import math
from pathlib import Path

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_ag.core.registry import make
from jaxrl_ag.envs.croprow import field as F
from jaxrl_ag.envs.croprow import lidar as L
from jaxrl_ag.envs.croprow import mjcf as M
from jaxrl_ag.envs.croprow import robot as R
from jaxrl_ag.envs.croprow.env import CAUSES, CROPS, CropRow, CropRowParams, CropRowState

mujoco = pytest.importorskip("mujoco")

DATA = Path(__file__).parent / "data"
ROW = 30.0
NMAX = F.max_per_row(ROW)
GROUP = np.array([1, 0, 1, 0, 0, 0], np.uint8)  # stalks and weeds (0) and ground (2); not the robot (1)
# one instance of each env for the whole module: its jitted reset/step/scan compile once per params structure
GT_ENV = CropRow(gt=True, planar=True, row_length=ROW)
LIDAR_ENV = CropRow(gt=False, planar=True, row_length=ROW)  # the default "tiered" LiDAR


@jax.jit
def _sample_fields(keys, p):
    return jax.vmap(lambda k: F.sample_field(k, p, ROW, NMAX))(keys)


def _fields(p, n, seed=0):
    """`n` fields of FieldParams `p` (its static switches pick the compiled program)."""
    return _sample_fields(jax.random.split(jax.random.key(seed), n), p)


def _one(fs, i):
    return jax.tree.map(lambda a: a[i], fs)


# The ground-truth case shares the fields and robot with the LiDAR one (its own part is the observation);
# it runs with `make test-all`.
@pytest.mark.optimized
@pytest.mark.parametrize("tag", ["lidar", pytest.param("gt", marks=pytest.mark.slow)])
def test_defaults_bit_identical_to_before(tag):
    """With every new option off, the default envs draw and return the same bits as before the options existed:
    the sha256 of fields, LiDAR scans (`croprow`) or GT observations (`croprow-gt`), robot states, rewards and
    info over 12 planar steps of 3 envs equal those that tests/data/croprow_fingerprint.py recorded with the
    code before them (an x86-64 CPU, jax 0.10.2)."""
    spec = importlib.util.spec_from_file_location("croprow_fingerprint", DATA / "croprow_fingerprint.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    want = {k: v for k, v in json.loads((DATA / "croprow_default_fingerprint.json").read_text()).items()
            if k.startswith(tag + "/")}
    got = mod.fingerprint((tag,))
    assert got.keys() == want.keys() and len(want) == 48
    assert {k for k in want if got[k] != want[k]} == set()


_weed_window = jax.jit(L.weed_window, static_argnums=2)


@functools.cache
def _jitted(env, name):
    return jax.jit(getattr(env, name))


def _scan(env, s, p):
    return np.asarray(_jitted(env, "scan")(s, p))


def _contact(env, rb, f):
    return bool(_jitted(env, "contact")(rb, f))


def _mj_scan(env, s):
    """MuJoCo's ranges (m, clipped to the range limit) and hit geom ids (1081,) on the exported scene of a state."""
    m = M.scene_model(env.to_mjcf(s))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    x, y, z, yaw, pitch, roll = env.pose(s)
    o, dirs = L.beam_rays(jnp.stack([x, y, z]), L.rotation(yaw, pitch, roll),
                          jnp.asarray(M.LIDAR_MOUNT, jnp.float32), jnp.asarray(L.beam_angles()))
    gid = np.zeros(L.N_BEAMS, np.int32)
    dist = np.zeros(L.N_BEAMS)
    mujoco.mj_multiRay(m, d, np.asarray(o, np.float64), np.asarray(dirs, np.float64).reshape(-1), GROUP, 1, -1,
                       gid, dist, None, L.N_BEAMS, L.RANGE_MAX)
    return np.where((dist >= 0) & (dist < L.RANGE_MAX), dist, L.RANGE_MAX), gid


def test_heading_offset_within_bounds_and_seen_by_gt():
    """heading_offset_max_deg = 15: start yaws spread over (and stay within) +-15 deg (+ yaw0_max), and
    croprow-gt's heading error reads the yaw relative to the rows."""
    env = GT_ENV
    p = env.default_params.replace(heading_offset_max_deg=15.0, yaw0_max=0.0)
    obs, s = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), 256), p)
    yaw = np.degrees(np.asarray(s.robot.yaw))
    assert np.abs(yaw).max() <= 15.0 + 1e-4 and yaw.min() < -13 and yaw.max() > 13
    np.testing.assert_allclose(np.asarray(obs[:, 2]) * 180.0, yaw, atol=1e-4)
    p2 = p.replace(yaw0_max=0.1)
    _, s2 = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.key(3), 256), p2)
    assert np.abs(np.asarray(s2.robot.yaw)).max() <= math.radians(15.0) + 0.1 + 1e-6


def test_curvature_rows_follow_the_centreline_and_errors_are_relative_to_it():
    """Curved rows: the straight layout shifted across by y_c(x) (x unchanged, rows sorted), the slope within
    its bound; the GT observation's distance and heading errors are zero on the centreline along its heading
    and equal to a perpendicular offset off it; the lateral rule is measured from the curve."""
    env = GT_ENV
    pp = env.default_params.replace(curvature_amp_max=0.25, d_max=0.1, y0_max=0.05, yaw0_max=0.0)
    keys = jax.random.split(jax.random.key(5), 8)
    resets = [env.reset(k, pp) for k in keys]
    obs = jnp.stack([o for o, _ in resets])
    s = jax.tree.map(lambda *a: jnp.stack(a), *[st for _, st in resets])
    chex.assert_shape(obs, (8, 4))
    # the reset's start pose is relative to the centreline: |distance error| <= y0_max, heading error 0
    assert np.abs(np.asarray(obs[:, 3])).max() <= 0.05 + 1e-6 and np.abs(np.asarray(obs[:, 2])).max() < 1e-6
    fs = s.field
    straight = _sample_fields(jax.vmap(lambda k: jax.random.split(k, 5)[0])(keys), F.FieldParams())  # reset's
    np.testing.assert_array_equal(np.asarray(fs.x), np.asarray(straight.x))
    assert np.all(np.diff(np.asarray(fs.x), axis=-1) >= 0)
    yc = jax.vmap(F.centre_y)(fs, fs.x)
    # y_c from float32 sines of arguments up to ~20 rad, in two programs: equal to ~1e-5 m
    np.testing.assert_allclose(np.asarray(fs.y - yc), np.asarray(straight.y), atol=3e-5)
    grid = jnp.broadcast_to(jnp.linspace(0.0, ROW, 3001), (8, 3001))
    slope = np.asarray(jax.vmap(F.centre_slope)(fs, grid))
    assert np.abs(slope).max() <= F.curve_slope_bound(0.25, 20.0) and np.abs(slope).max() > 0.02
    # finite differences of centre_y agree with centre_slope (float64 reference)
    a, k, ph = (np.asarray(t, np.float64) for t in (fs.curve_amp, fs.curve_k, fs.curve_phase))
    g = np.asarray(grid, np.float64)
    ref = np.sum(a[:, None] * k[:, None] * np.cos(k[:, None] * g[..., None] + ph[:, None]), -1)
    np.testing.assert_allclose(slope, ref, atol=1e-5)

    xs = jnp.linspace(1.0, ROW - 1.0, 200)
    ycs = np.abs(np.asarray(jax.vmap(F.centre_y, in_axes=(0, None))(s.field, xs)))
    one = _one(s, int(np.argmax(ycs.max(1))))  # the field that strays farthest from y = 0
    f = one.field
    far = int(np.argmax(np.abs(np.asarray(F.centre_y(f, xs)))))
    assert abs(float(F.centre_y(f, xs[far]))) > 0.15  # so the straight rule (|y| > 0.1) would end the episode
    for x in (xs[far], xs[17]):
        psi = jnp.arctan(F.centre_slope(f, x))
        for d in (0.0, 0.07, -0.07):  # perpendicular offsets, + = left
            px, py = x - d * jnp.sin(psi), F.centre_y(f, x) + d * jnp.cos(psi)
            rb = one.robot.replace(x=px, y=py, yaw=psi)
            e, head = _jitted(env, "lane_errors")(rb, f, pp)
            np.testing.assert_allclose(float(e), d, atol=2e-3)  # tangent vs curve: kappa d^2 / 2
            assert abs(float(head)) < 1e-3  # psi_c at px, not x: kappa d sin(psi) apart
            o = _jitted(env, "_obs")(one.replace(robot=rb), pp, jax.random.key(0))
            np.testing.assert_allclose(float(o[3]), -d, atol=2e-3)
    # on the centreline where |y_c| > 0.15 no lateral collision; 0.15 m off it, one
    psi = jnp.arctan(F.centre_slope(f, xs[far]))
    on = one.replace(robot=one.robot.replace(x=xs[far], y=F.centre_y(f, xs[far]), yaw=psi))
    ts = env.step(jax.random.key(0), on, jnp.array([-1.0, 0.0]), pp)
    assert int(ts.info["collision_cause"]) != CAUSES.index("lateral")
    off = on.replace(robot=on.robot.replace(y=on.robot.y + 0.15 / jnp.cos(psi)))
    ts = env.step(jax.random.key(0), off, jnp.array([-1.0, 0.0]), pp)
    assert int(ts.info["collision_cause"]) == CAUSES.index("lateral")


def test_gaps_remove_stalks_in_runs_keeping_rows_sorted():
    """gap_fraction 0.2: about 20 % of each row's stalks are missing, in runs; every other number of the field
    (positions, radii, slot counts) is the gap-free field's, so the rows stay sorted and searchsorted-exact."""
    fs, full = _fields(F.FieldParams(gap_fraction=0.2), 8), _fields(F.FieldParams(), 8)
    for n in ("x", "y", "r", "h", "count"):
        np.testing.assert_array_equal(np.asarray(getattr(fs, n)), np.asarray(getattr(full, n)))
    v, v0 = np.asarray(fs.valid), np.asarray(full.valid)
    assert np.all(v <= v0)
    frac = 1 - v.sum() / v0.sum()
    assert 0.15 < frac < 0.25, frac
    missing = v0 & ~v
    starts = (missing[..., 1:] & ~missing[..., :-1]).sum()
    assert missing.sum() / starts > 2.0  # runs of missing plants (gaps of 0.3-1.5 m at 4-9 plants/m)
    q = jnp.asarray(np.random.default_rng(0).uniform(0.0, ROW, (8, 32)), jnp.float32)

    def per_field(f, qs):
        return jax.vmap(lambda row, c: jax.vmap(lambda t: L.first_stalk(row, t, f.density, c))(qs))(f.x, f.count)

    got = jax.jit(jax.vmap(per_field))(fs, q)
    ref = jax.vmap(lambda f, qs: jax.vmap(lambda row: jnp.searchsorted(row, qs))(f.x))(fs, q)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(ref))


def test_gap_stalks_invisible_to_lidar_and_contact():
    """A gap's stalks vanish for the LiDAR and for contact: on the same field without gaps MuJoCo's mj_ray hits
    them; our scan of the gapped field passes through them (a farther range) and equals mj_ray on the gapped
    field's export; a robot placed on a gap stalk is not in contact, on the same stalk without the gap it is."""
    env = LIDAR_ENV
    p = env.default_params
    gapped, full = _fields(F.FieldParams(gap_fraction=0.2), 8), _fields(F.FieldParams(), 8)
    rng = np.random.default_rng(0)
    n_through = 0
    for i in range(2):
        fg, f0 = _one(gapped, i), _one(full, i)
        v0, vg = np.asarray(f0.valid).reshape(-1), np.asarray(fg.valid).reshape(-1)
        for x, y, yaw in zip(rng.uniform(1.0, 25.0, 2), rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.4, 0.4, 2),
                             strict=True):
            sg, s0 = _state(fg, x, y, yaw), _state(f0, x, y, yaw)
            ours = _scan(env, sg, p)
            ref, _ = _mj_scan(env, sg)
            np.testing.assert_array_equal(ours < L.RANGE_MAX, ref < L.RANGE_MAX)
            np.testing.assert_allclose(ours, ref, atol=1e-4)
            whole, gid = _mj_scan(env, s0)
            # geom ids of the gap-free export: 0 ground, then its valid stalks in row-major order
            gap_geom = np.concatenate([[False], (v0 & ~vg)[v0]])
            through = (gid > 0) & gap_geom[np.clip(gid, 0, None)] & (whole < L.RANGE_MAX)
            assert np.all(ours[through] > whole[through] + 1e-3)
            n_through += through.sum()
        # contact: the robot centred on a gap stalk whose footprint holds no stalk of the gapped field
        xs, ys = (np.asarray(a).reshape(-1) for a in (f0.x, f0.y))
        n_free = 0
        for k in np.flatnonzero(v0 & ~vg)[:40]:
            rb = _state(fg, xs[k], ys[k], 0.0).robot
            if _stalks_in_footprint(rb, fg) == 0:
                n_free += 1
                assert not _contact(env, rb, fg)
                assert _contact(env, rb, f0) and _stalks_in_footprint(rb, f0) > 0
        assert n_free > 0
    assert n_through > 10  # beams that crossed a gap's stalks


def _state(f, x, y, yaw):
    """A planar env state on field `f` with the robot at rest at (x, y) heading `yaw`."""
    rb = R.init_state(jnp.float32(x), jnp.float32(y), jnp.float32(yaw), True)
    z, n = jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32)
    return CropRowState(rb, f, jnp.float32(x), n, z, z, n)


def _stalks_in_footprint(rb, f):
    """Valid stalks of `f` inside the robot's footprint at `rb` (yaw 0), brute force."""
    x, y, r, v = (np.asarray(a).reshape(-1) for a in (f.x, f.y, f.r, f.valid))
    inside = (np.abs(x - float(rb.x)) <= M.FOOTPRINT[0] / 2 + r) & (np.abs(y - float(rb.y)) <= M.FOOTPRINT[1] / 2 + r)
    return int((inside & v).sum())


def test_weeds_in_the_lane_seen_by_lidar_not_contact():
    """weed_density 2/m: about 2 weeds per m of lane, sorted, inside the lane; the LiDAR sees them (our scan
    equals mj_ray on the export, which holds them, and some beams end on a weed) and the window holds every
    weed within reach; a robot on a weed is not in contact (weeds do not block)."""
    p = F.FieldParams(weed_density=2.0)
    fs = _fields(p, 8)
    wx, wy, wv = (np.asarray(a) for a in (fs.weed_x, fs.weed_y, fs.weed_valid))
    chex.assert_shape(fs.weed_x, (8, F.weed_slots(ROW)))
    assert np.all(np.diff(wx, axis=-1) > 0)
    np.testing.assert_allclose(wv.sum() / (8 * ROW), 2.0, rtol=0.1)  # 480 expected: 3.2 % std
    half = np.asarray(fs.spacing)[:, None] / 2 - F.WEED_ROW_CLEARANCE
    assert np.all(np.abs(wy)[wv] <= np.broadcast_to(half, wy.shape)[wv] + 1e-6) and np.all(wx[wv] <= ROW)
    for reach in (L.TIER_NEAR_REACH, L.RANGE_MAX + 0.1):  # the window holds every weed within reach
        for q in np.linspace(-1.0, ROW + 1.0, 23):
            cx, _, _, _, cv = (np.asarray(a) for a in _weed_window(_one(fs, 0), jnp.float32(q), reach))
            inside = wv[0] & (np.abs(wx[0] - q) <= reach)
            assert inside.sum() == (cv & (np.abs(cx - q) <= reach)).sum()

    env = LIDAR_ENV
    rng = np.random.default_rng(1)
    n_weed_hits = 0
    for i in range(2):
        f = _one(fs, i)
        n_stalks = int(np.asarray(f.valid).sum())
        for x, y, yaw in zip(rng.uniform(1.0, 25.0, 2), rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.3, 0.3, 2),
                             strict=True):
            s = _state(f, x, y, yaw)
            ours = _scan(env, s, env.default_params)
            ref, gid = _mj_scan(env, s)
            np.testing.assert_array_equal(ours < L.RANGE_MAX, ref < L.RANGE_MAX)
            np.testing.assert_allclose(ours, ref, atol=1e-4)
            n_weed_hits += ((gid > n_stalks) & (ref < L.RANGE_MAX)).sum()  # weed geoms follow the stalks'
        # a robot on a weed near the lane's centre (no stalk in its footprint) is not in contact
        k = int(np.argmax(wv[i] & (np.abs(wy[i]) < 0.05)))
        rb = _state(f, wx[i, k], wy[i, k], 0.0).robot
        assert wv[i, k] and _stalks_in_footprint(rb, f) == 0 and not _contact(env, rb, f)
    assert n_weed_hits > 20


def test_crop_presets():
    """`crop="sorghum"` is today's defaults; `crop="corn"` (via make, as a registry override) draws 0.762 m rows
    of 5.65-6.78 plants/m and 2.0-3.0 cm stalks (`CROPS`, from 30,000-36,000 plants/acre on 30 in rows)."""
    assert CropRowParams.for_crop("sorghum") == CropRowParams()
    np.testing.assert_allclose(30_000 / 4046.856 * 0.762, CROPS["corn"]["density_min"], atol=0.01)
    np.testing.assert_allclose(36_000 / 4046.856 * 0.762, CROPS["corn"]["density_max"], atol=0.01)
    env, p = make("croprow", crop="corn", planar=True, row_length=ROW)
    for k, v in CROPS["corn"].items():
        assert getattr(p, k) == v
    fs = _fields(p.field, 16)
    assert np.all(np.asarray(fs.spacing) == np.float32(0.762))
    dens, r = np.asarray(fs.density), np.asarray(fs.r)[np.asarray(fs.valid)]
    assert dens.min() >= 5.65 and dens.max() <= 6.78 and r.min() >= 0.010 and r.max() <= 0.015
    assert "corn" in repr(env.unwrapped)
    with pytest.raises(ValueError, match="crop"):
        make("croprow", crop="rice")
    with pytest.raises(ValueError, match="crop"):
        CropRowParams.for_crop("rice")


def test_episode_means_in_info():
    """info's mean_abs_lateral_error and mean_speed are the running means over the episode's steps."""
    env = GT_ENV
    p = env.default_params.replace(y0_max=0.1, yaw0_max=0.2)
    _, s = env.reset(jax.random.key(2), p)
    acts = jnp.stack([jnp.full(15, 0.5), 0.3 * jnp.sin(jnp.arange(15.0))], -1)

    def body(s, a):
        ts = env.step(jax.random.key(0), s, a, p)
        return ts.state, (ts.info["lateral_error"], ts.state.robot.v, ts.info["mean_abs_lateral_error"],
                          ts.info["mean_speed"])

    _, (lat, v, mlat, mv) = jax.lax.scan(body, s, acts)
    np.testing.assert_allclose(np.asarray(mlat), np.cumsum(np.abs(lat)) / np.arange(1, 16), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(mv), np.cumsum(np.asarray(v)) / np.arange(1, 16), rtol=1e-5)


@pytest.mark.parametrize("bad", [
    {"curvature_amp_max": 0.5, "curvature_wavelength_min": 20.0},  # slope 0.31 > 0.2
    {"curvature_amp_max": -0.1},
    {"curvature_wavelength_min": 50.0, "curvature_wavelength_max": 40.0},
    {"gap_fraction": 0.6},
    {"gap_fraction": -0.1},
    {"gap_fraction": 0.2, "gap_length_min": 0.1},
    {"gap_length_min": 1.0, "gap_length_max": 0.5},
    {"weed_density": 5.0},
    {"weed_radius_max": 0.02},
    {"weed_height_min": 0.0},
    {"heading_offset_max_deg": 40.0},
    {"heading_offset_max_deg": -1.0},
])
def test_harder_field_params_validated(bad):
    with pytest.raises(ValueError, match="croprow"):
        make("croprow", planar=True, **bad)



@pytest.mark.slow  # ~40 s cold on 2 loaded cores (Pallas interpret mode); the GPU runs this kernel for real
def test_atomic_kernel_with_gaps_weeds_and_curvature():
    """The Pallas "atomic" LiDAR (Pallas interpret mode off a GPU) gives the tiered kernel's ranges on a curved
    field with gaps and weeds (the weeds join both tiers' candidates)."""
    fs = _fields(F.FieldParams(gap_fraction=0.2, weed_density=3.0, curvature_amp_max=0.2), 8)
    f = _one(fs, 0)
    s = _state(f, 5.0, 0.02 + float(F.centre_y(f, jnp.float32(5.0))), 0.1)
    tiered = LIDAR_ENV
    atomic = CropRow(planar=True, row_length=ROW, lidar_mode="atomic")
    a, t = _scan(atomic, s, atomic.default_params), _scan(tiered, s, tiered.default_params)
    assert (t < L.RANGE_MAX).sum() > 300
    np.testing.assert_array_equal(a < L.RANGE_MAX, t < L.RANGE_MAX)
    np.testing.assert_allclose(a, t, atol=1e-5)
