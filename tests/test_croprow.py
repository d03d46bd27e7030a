"""Crop-row field, LiDAR (vs MuJoCo's C ray caster), robot physics, env and references."""

import functools
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_ag.core import AutoReset, EpisodeStats
from jaxrl_ag.envs.croprow import field as F
from jaxrl_ag.envs.croprow import lidar as L
from jaxrl_ag.envs.croprow import mjcf as M

mujoco = pytest.importorskip("mujoco")

ROW = 120.0
NMAX = F.max_per_row(ROW, 9.0)


FIELD_BATCH = 64


@jax.jit
def _sample_fields(keys, p):
    """One field of FieldParams `p` per key (FIELD_BATCH keys): one compiled program for the module's fields."""
    return jax.vmap(lambda k: F.sample_field(k, p, ROW, NMAX))(keys)


def _field(seed, p=None):
    """A field of FieldParams `p` (default: the defaults): the first of the batch drawn from key(seed)."""
    p = F.FieldParams() if p is None else p
    return jax.tree.map(lambda a: a[0], _sample_fields(jax.random.split(jax.random.key(seed), FIELD_BATCH), p))


_soil_height = jax.jit(F.soil_height)


def test_field_ranges_sorted_and_soil_slope():
    fs = _sample_fields(jax.random.split(jax.random.key(1), FIELD_BATCH), F.FieldParams())
    sp, dens, ph = np.asarray(fs.spacing), np.asarray(fs.density), np.asarray(fs.plant_height)
    assert sp.min() >= 0.7 and sp.max() <= 1.0 and dens.min() >= 4 and dens.max() <= 9
    assert ph.min() >= 0.4 and ph.max() <= 1.6
    x, v = np.asarray(fs.x), np.asarray(fs.valid)
    assert np.all(np.diff(x, axis=-1) >= 0), "rows must be sorted by x (searchsorted window)"
    assert np.all(np.diff(x, axis=-1)[v[..., 1:]] > 0)
    counts = v.sum(-1)  # stalks per row ~ density * 120 m
    np.testing.assert_allclose(counts / ROW, np.repeat(dens[:, None], 4, 1), atol=2 / ROW)
    assert np.all(x[v] <= ROW) and np.all(x[~v] == F.PAD_X)
    r = np.asarray(fs.r)[v]
    assert r.min() >= 0.008 and r.max() <= 0.018
    # RMS slope of the soil, measured on a fine grid (float64 finite differences) vs the drawn value <= 5 deg
    gx, gy = np.meshgrid(np.linspace(0, 120, 2401), np.linspace(-2, 2, 81), indexing="ij")
    for i in range(4):
        f = jax.tree.map(lambda a, i=i: a[i], fs)
        kx, ky, ph_, a = (np.asarray(t, np.float64) for t in (f.wave_kx, f.wave_ky, f.wave_phase, f.wave_amp))
        hgt = np.sum(a * np.sin(kx * gx[..., None] + ky * gy[..., None] + ph_), -1)
        dzx = np.diff(hgt, axis=0) / (gx[1, 0] - gx[0, 0])
        dzy = np.diff(hgt, axis=1) / (gy[0, 1] - gy[0, 0])
        rms = math.sqrt(np.mean(dzx**2) + np.mean(dzy**2))
        assert math.degrees(math.atan(rms)) <= 5.0 * 1.05
        np.testing.assert_allclose(rms, math.tan(float(f.rms_slope)), rtol=0.1)  # finite grid: ~ a few %
        np.testing.assert_allclose(np.asarray(_soil_height(f, jnp.asarray(gx[:50, 3]), jnp.asarray(gy[:50, 3]))),
                                   hgt[:50, 3], atol=1e-5)
    a = _field(3)
    b = _field(3)
    for u, w in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
    assert not np.array_equal(np.asarray(_field(4).x), np.asarray(a.x))


@pytest.mark.parametrize("along_jitter", [0.0, 0.6, 0.999])
def test_first_stalk_is_searchsorted(along_jitter):
    """`lidar.first_stalk` (the windows' O(1) search, from the field's layout) == jnp.searchsorted for queries all
    along and beyond the rows, on and just past stalks, at jitters up to the limit."""
    p = F.FieldParams(along_jitter=along_jitter)
    fs = _sample_fields(jax.random.split(jax.random.key(5), FIELD_BATCH), p)
    np.testing.assert_array_equal(np.asarray(fs.count), np.asarray(fs.valid).sum(-1))
    q = jnp.asarray(np.random.default_rng(1).uniform(-10.0, ROW + 20.0, (64, 48)), jnp.float32)
    q = q.at[:, :8].set(fs.x[:, 0, 100:108]).at[:, 8:16].set(jnp.nextafter(fs.x[:, 3, 400:408], jnp.inf))
    q = q.at[:, 16].set(jnp.max(jnp.where(fs.valid[:, 2], fs.x[:, 2], -1.0), -1))  # the last stalk of a row

    def per_field(f, qs):
        def per_row(row_x, count):
            return (jax.vmap(lambda t: L.first_stalk(row_x, t, f.density, count))(qs),
                    jnp.searchsorted(row_x, qs).astype(jnp.int32))
        return jax.vmap(per_row)(f.x, f.count)

    fast, ref = jax.jit(jax.vmap(per_field))(fs, q)
    chex.assert_shape(fast, (64, F.N_ROWS, 48))
    np.testing.assert_array_equal(np.asarray(fast), np.asarray(ref))


def _rays_and_candidates(f, pose, window=128):
    """For one pose (x, y, z, yaw, pitch, roll): rotation, beam origin and directions, far and near stalks."""
    rot = L.rotation(pose[3], pose[4], pose[5])
    o, dirs = L.beam_rays(pose[:3], rot, jnp.asarray(M.LIDAR_MOUNT, jnp.float32), jnp.asarray(L.beam_angles()))
    return (rot, o, dirs, L.window(f, o[0], window, L.RANGE_MAX + 0.1),
            L.window(f, o[0], L.TIER_NEAR_WINDOW, L.TIER_NEAR_REACH))


@pytest.fixture(scope="module")
def scan_fn():
    ang = jnp.asarray(L.beam_angles())

    def one(f, pose):
        rot, o, dirs, cand, near = _rays_and_candidates(f, pose)
        return (o, dirs, L.cast(o, dirs, cand, mode="dense"),
                L.cast(o, dirs, cand, mode="sparse", angles=ang, rot=rot),
                L.cast(o, dirs, cand, mode="tiered", angles=ang, rot=rot, near=near))

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _poses(rng, f, n):
    """Random robot poses in the lane: x anywhere along the row, tilted up to ~0.1 rad."""
    half = float(f.spacing) / 2 - 0.15
    return np.stack([rng.uniform(0.0, ROW, n), rng.uniform(-half, half, n), rng.uniform(0.06, 0.13, n),
                     rng.uniform(-0.7, 0.7, n), np.clip(rng.normal(0, 0.05, n), -0.12, 0.12),
                     np.clip(rng.normal(0, 0.05, n), -0.12, 0.12)], 1).astype(np.float32)


@pytest.mark.optimized
def test_lidar_matches_mujoco_mj_ray_1000_poses(scan_fn):
    """Headline: exact ray-vs-stalk LiDAR == MuJoCo's C ray caster on the exported MJCF scene (stalks as
    cylinders, soil as the plane z = 0): 5 fields x 200 poses x 1081 beams (poses with the
    sensor inside a stalk skipped and counted)."""
    rng = np.random.default_rng(0)
    group = np.array([1, 0, 1, 0, 0, 0], np.uint8)  # stalks (0) and ground (2); not the robot (1)
    n_hits = n_ground = n_sparse = n_poses = 0
    max_err = 0.0
    for seed in range(5):
        f = _field(100 + seed)
        m = M.scene_model(M.to_mjcf(f, row_length=ROW))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        poses = _poses(rng, f, 200)
        xs, ys = np.asarray(f.x)[np.asarray(f.valid)], np.asarray(f.y)[np.asarray(f.valid)]
        origins, dirs, dense, sparse, tiered = (np.asarray(a) for a in scan_fn(f, jnp.asarray(poses)))
        gid = np.zeros(L.N_BEAMS, np.int32)
        dist = np.zeros(L.N_BEAMS)
        rs = np.asarray(f.r)[np.asarray(f.valid)]
        for i in range(len(poses)):
            o64, d64 = origins[i].astype(np.float64), dirs[i].astype(np.float64)
            clear = (np.hypot(xs - o64[0], ys - o64[1]) - rs).min()
            if clear < 0.005:  # the sensor sits inside a stalk (the chassis would have hit it): not a scan
                continue
            n_poses += 1
            mujoco.mj_multiRay(m, d, o64, d64.reshape(-1), group, 1, -1, gid, dist, None, L.N_BEAMS, L.RANGE_MAX)
            ref_hit = (dist >= 0) & (dist < L.RANGE_MAX)
            hit = dense[i] < L.RANGE_MAX
            np.testing.assert_array_equal(hit, ref_hit, err_msg=f"hit/miss differs, field {seed} pose {i}")
            if hit.any():
                err = np.abs(dense[i][hit] - dist[hit]).max()
                max_err = max(max_err, float(err))
            # the sparse kernel is exact while no stalk is within 0.14 m of the untilted sensor (lidar.py)
            if clear > 0.14:
                np.testing.assert_array_equal(sparse[i] < L.RANGE_MAX, ref_hit)
                np.testing.assert_allclose(sparse[i][hit], dense[i][hit], atol=1e-5)
                np.testing.assert_array_equal(tiered[i], sparse[i])  # same tests, fewer of them: same bits
                n_sparse += 1
            n_hits += hit.sum()
            n_ground += (gid == 0).sum()  # geom 0 is the ground plane
            if i == 0:  # mj_multiRay is mj_ray's batched form: check it against single mj_ray calls
                for k in range(0, L.N_BEAMS, 27):
                    dk = mujoco.mj_ray(m, d, o64, d64[k], group, 1, -1, np.zeros(1, np.int32))
                    if 0 <= min(dk, dist[k]) < L.RANGE_MAX or 0 <= max(dk, dist[k]) < L.RANGE_MAX:
                        assert dk == dist[k]  # within the 6 m cutoff both casters agree exactly
    assert max_err < 1e-4, max_err
    assert n_poses > 990 and n_sparse > 800
    assert n_hits > 100_000 and n_ground > 1000  # the test exercised stalks and tilted beams hitting soil


@pytest.mark.optimized
def test_windowed_kernels_exact_at_large_tilt(scan_fn):
    """Tilted by up to tilt_max on both axes (0.35 rad from the vertical), the beam plane crosses a stalk several
    beams off the stalk's projected bearing. The windowed kernels centre each stalk's beams on the crossing point
    (`lidar.crossing_bearing`), so "sparse", "tiered" and "atomic" keep "dense"'s hits and ranges (dense is
    checked against mj_ray above) on 32 such poses, where projected bearings would miss hits."""

    rng = np.random.default_rng(11)
    f = _field(300)
    n = 32
    poses = _poses(rng, f, n)
    poses[:, 4:6] = rng.choice([-1.0, 1.0], (n, 2)) * rng.uniform(0.15, 0.25, (n, 2))

    def pallas(pose, mode):
        rot, o, dirs, cand, near = _rays_and_candidates(f, pose, window=112)
        return L.cast(o, dirs, cand, mode=mode, rot=rot, near=near)

    origins, _, dense, sparse, tiered = (np.asarray(a) for a in scan_fn(f, jnp.asarray(poses)))
    outs = {"sparse": sparse, "tiered": tiered}
    outs["atomic"] = np.asarray(jax.jit(jax.vmap(functools.partial(pallas, mode="atomic")))(jnp.asarray(poses)))
    xs, ys = np.asarray(f.x)[np.asarray(f.valid)], np.asarray(f.y)[np.asarray(f.valid)]
    n_checked, shift_beams = 0, 0.0
    for i in range(n):
        dist = np.hypot(xs - origins[i, 0], ys - origins[i, 1])
        if dist.min() <= L.min_distance(64) + 0.005:  # the tilted near tier's exact domain (0.15 m)
            continue
        hit = dense[i] < L.RANGE_MAX
        for mode, out in outs.items():
            np.testing.assert_array_equal(out[i] < L.RANGE_MAX, hit, err_msg=f"{mode} hit/miss, pose {i}")
            np.testing.assert_allclose(out[i][hit], dense[i][hit], atol=2e-6, err_msg=f"{mode} ranges, pose {i}")
        # how far the crossing bearing lies from the projected one, for the stalks in reach (float64)
        rot = np.asarray(L.rotation(*(jnp.asarray(poses[i, k]) for k in (3, 4, 5))), np.float64)
        near = dist < L.RANGE_MAX
        p = np.stack([xs[near] - origins[i, 0], ys[near] - origins[i, 1], np.zeros(near.sum())])
        b = rot.T @ p
        c = b - b[2] / rot[2, 2] * rot[2][:, None]
        diff = np.angle(np.exp(1j * (np.arctan2(c[1], c[0]) - np.arctan2(b[1], b[0]))))
        shift_beams = max(shift_beams, float(np.abs(diff).max()) / L.ANGLE_STEP)
        n_checked += 1
    assert n_checked >= 16
    assert shift_beams > 4  # beyond the far tier's slack around a projected bearing (6.5 - 4.1 beams at 1 m)


@pytest.mark.optimized
def test_atomic_lidar_kernel_matches_mj_ray_and_dense():
    """The Pallas mode "atomic" (the tiered tests in Pallas kernels, lidar_blocks.py; interpret mode off the
    GPU) against MuJoCo's mj_ray on the exported scene: identical hit/miss and ranges within 1e-4 m on 2 fields
    x 12 poses (x 200 on a GPU, where the kernel is compiled by Triton; those with no stalk within 0.14 m of the
    sensor, the tiers' exact domain), and the hits of "dense"."""
    per_field = 200 if jax.default_backend() == "gpu" else 12

    def one(f, pose):
        rot, o, dirs, cand, near = _rays_and_candidates(f, pose, window=112)
        return o, dirs, L.cast(o, dirs, cand, mode="dense"), L.cast(o, dirs, cand, mode="atomic", rot=rot, near=near)

    scan = jax.jit(jax.vmap(one, in_axes=(None, 0)))
    rng = np.random.default_rng(7)
    group = np.array([1, 0, 1, 0, 0, 0], np.uint8)
    n_checked = n_hits = 0
    for seed in range(2):
        f = _field(200 + seed)
        m = M.scene_model(M.to_mjcf(f, row_length=ROW))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        poses = _poses(rng, f, per_field)
        origins, dirs, dense, pallas = (np.asarray(a) for a in scan(f, jnp.asarray(poses)))
        chex.assert_shape(pallas, (per_field, L.N_BEAMS))
        xs, ys = np.asarray(f.x)[np.asarray(f.valid)], np.asarray(f.y)[np.asarray(f.valid)]
        rs = np.asarray(f.r)[np.asarray(f.valid)]
        gid, dist = np.zeros(L.N_BEAMS, np.int32), np.zeros(L.N_BEAMS)
        for i in range(len(poses)):
            o64, d64 = origins[i].astype(np.float64), dirs[i].astype(np.float64)
            if (np.hypot(xs - o64[0], ys - o64[1]) - rs).min() <= 0.14:
                continue
            mujoco.mj_multiRay(m, d, o64, d64.reshape(-1), group, 1, -1, gid, dist, None, L.N_BEAMS, L.RANGE_MAX)
            ref_hit = (dist >= 0) & (dist < L.RANGE_MAX)
            hit = pallas[i] < L.RANGE_MAX
            np.testing.assert_array_equal(hit, ref_hit, err_msg=f"hit/miss differs from mj_ray, field {seed} pose {i}")
            np.testing.assert_array_equal(hit, dense[i] < L.RANGE_MAX)
            if hit.any():
                assert np.abs(pallas[i][hit] - dist[hit]).max() < 1e-4
                np.testing.assert_allclose(pallas[i][hit], dense[i][hit], atol=1e-6)
            n_checked += 1
            n_hits += int(hit.sum())
    assert n_checked >= 0.8 * 2 * per_field and n_hits > 80 * n_checked


def test_atomic_lidar_kernel_lowers_for_cuda_to_triton():
    """The "atomic" mode's CUDA lowering (the Pallas -> Triton step, which needs no GPU) builds, batched the way
    the env batches it (vmap adds the grid axis), into three Triton kernel calls (the soil plane and one for each
    of its two tiers, with the masked atomics, inline PTX and early exits that exist only compiled). jax >= 0.11
    asks the device for its GPU model while lowering, so the lowering targets an abstract H100 (jax's AOT
    mechanism)."""
    from jax._src import mesh as mesh_lib

    from jaxrl_ag.envs.croprow import lidar_blocks

    def zeros(shape, dtype=jnp.float32):
        return jnp.zeros((4,) + shape, dtype)

    def tier(c):  # candidates (cx, cy, r, h, valid)
        return tuple(zeros((c,)) for _ in range(4)) + (zeros((c,), bool),)

    def scan_one(origin, far, near, rot):
        angles = jnp.asarray(L.beam_angles())
        return lidar_blocks.scan_atomic(origin, rot, angles, far, near, (16, 64), L.RANGE_MAX, interpret=False)

    scan = jax.vmap(scan_one)
    args = (zeros((3,)), tier(448), tier(80), zeros((3, 3)))
    h100 = mesh_lib.AbstractDevice(device_kind="NVIDIA H100 80GB HBM3", num_cores=None, platform="cuda")
    with jax.sharding.use_abstract_mesh(jax.sharding.AbstractMesh((1,), ("x",), abstract_device=h100)):
        text = jax.jit(scan).trace(*args).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("__gpu$xla.gpu.triton") == 3


def test_lidar_widths_follow_the_coverage_rule():
    """`lidar.min_distance` (the beams a window needs to cover a stalk, tilt included) against the tiers' widths:
    the far tier's 16 beams are exact from 1 m, and "atomic" refuses a far width that is not."""
    from jaxrl_ag.envs.croprow import lidar_blocks

    assert L.min_distance(L.TIER_FAR_WIDTH) < L.TIER_NEAR_REACH - 0.01 < L.min_distance(8)
    assert 0.15 < L.min_distance(64) < 0.16  # the near tier's exact domain at TILT_EXACT (lidar.py docstring)
    # a stalk of radius r at min_distance spans exactly W/2 - 1.5 beams when the plane is tilted by TILT_EXACT
    d = L.min_distance(32)
    np.testing.assert_allclose(math.asin(L.TIER_RADIUS_MAX / (d * math.cos(L.TILT_EXACT))) / L.ANGLE_STEP, 14.5)
    tier = tuple(jnp.zeros(8) for _ in range(4)) + (jnp.ones(8, bool),)
    with pytest.raises(ValueError, match="far tier"):
        lidar_blocks.scan_atomic(jnp.zeros(3), jnp.eye(3), jnp.asarray(L.beam_angles()), tier, tier, (8, 64),
                                 L.RANGE_MAX)


def test_lidar_noise_and_dropout():
    r = jnp.full((L.N_BEAMS,), 2.0).at[:100].set(L.RANGE_MAX)
    out = L.add_noise(jax.random.key(0), r, 0.05, 0.2)
    hits = np.asarray(out[100:])
    dropped = hits == L.RANGE_MAX
    assert 0.15 < dropped.mean() < 0.25
    np.testing.assert_allclose(hits[~dropped].std(), 0.05, rtol=0.15)
    assert np.all(np.asarray(out[:100]) == L.RANGE_MAX)
    chex.assert_tree_all_finite(out)


# --- robot physics ------------------------------------------------------------------------------------------

from jaxrl_ag.envs.croprow import robot as R  # noqa: E402
from jaxrl_ag.envs.croprow import telemetry  # noqa: E402
from jaxrl_ag.envs.croprow.env import CAUSES, CropRow, CropRowParams  # noqa: E402

COMMANDS = np.array([[1.0, 0.0], [0.55, 0.0], [0.5, 0.5], [0.5, -0.9], [1.0, 0.9], [0.3, -0.3]], np.float32)


@pytest.fixture(scope="module")
def wheeled():
    """The MJX wheeled env (GT obs), one compiled batched rollout: run(params, actions (B, T, 2), key)."""
    env = CropRow(gt=True, planar=False)
    return env, jax.jit(functools.partial(telemetry.rollout, env))


@pytest.fixture(scope="module")
def wheeled_runs(wheeled):
    """40 control steps (4 s) on flat ground from rest, heading along the row, under each constant command; the
    drive alone: stalks end the episode on contact (which the rollout ignores) instead of stopping the robot."""
    env, run = wheeled
    p = env.default_params.replace(soil_rms_slope_max_deg=0.0, y0_max=0.0, yaw0_max=0.0, contact_ends_episode=True)
    a = np.stack([2 * (COMMANDS[:, 0] - 0.1) / 0.9 - 1, COMMANDS[:, 1] / 0.9], 1)  # inverse of env.command
    return np.asarray(run(p, jnp.asarray(np.repeat(a[:, None], 40, 1), jnp.float32), jax.random.key(0)))


@pytest.mark.slow  # the wheeled MJX robot compiles for minutes on 2 cores; `croprow` fuzz covers it in make test
def test_wheeled_no_nan_on_rough_ground(wheeled):
    """Random, out-of-range, NaN and inf actions on the roughest soil (5 deg RMS slope): finite obs/reward."""
    env, run = wheeled
    p = env.default_params.replace(soil_rms_slope_max_deg=5.0)
    acts = jax.random.uniform(jax.random.key(1), (len(COMMANDS), 40, 2), minval=-3, maxval=3)
    acts = acts.at[:, 3].set(jnp.nan).at[:, 5, 0].set(jnp.inf).at[:, 7, 1].set(-1e30)
    out = np.asarray(run(p, acts, jax.random.key(2)))
    assert out[6].min() == 1.0
    assert np.isfinite(out).all()


@pytest.mark.slow  # the wheeled MJX robot compiles for minutes on 2 cores; `croprow` fuzz covers it in make test
def test_straight_drive_reaches_commanded_speed_through_lag(wheeled_runs):
    v, w, v_cmd = wheeled_runs[0], wheeled_runs[1], wheeled_runs[2]
    for i in (0, 1):
        target = COMMANDS[i, 0]
        # the lagged command follows the exact first-order response: c(t) = target (1 - exp(-t / 50 ms))
        np.testing.assert_allclose(v_cmd[i, 0], target * (1 - math.exp(-0.1 / 0.05)), rtol=1e-5)
        assert v[i, 0] < 0.9 * target  # the first 0.1 s is visibly slower (lag + inertia)
        np.testing.assert_allclose(v[i, 10:].mean(), target, rtol=0.03)  # reaches the speed within 1 s
        assert np.abs(w[i, 10:]).max() < 0.1  # and keeps straight
    assert np.abs(wheeled_runs[3:5, :2, 10:]).max() < 0.01  # flat ground, cruising: no pitch/roll (squat < 0.05 rad)
    assert np.abs(wheeled_runs[3:5, :2]).max() < 0.05
    np.testing.assert_allclose(wheeled_runs[5, :2, 10:], M.WHEEL_RADIUS, atol=2e-3)  # on its wheels


@pytest.mark.slow  # the wheeled MJX robot compiles for minutes on 2 cores; `croprow` fuzz covers it in make test
def test_commanded_turn_yields_commanded_yaw_rate(wheeled_runs):
    """Tolerance: mean yaw rate over 1-4 s within 10 % + 0.02 rad/s of the command (skid-steer slip)."""
    v, w = wheeled_runs[0], wheeled_runs[1]
    for i in range(2, len(COMMANDS)):
        vc, wc = COMMANDS[i]
        assert abs(w[i, 10:].mean() - wc) <= 0.1 * abs(wc) + 0.02, (COMMANDS[i], w[i, 10:].mean())
        np.testing.assert_allclose(v[i, 10:].mean(), vc, rtol=0.05)


@pytest.mark.parametrize("n_sub", [5, 10])
def test_planar_base_is_the_lagged_unicycle(n_sub):
    s = R.init_state(jnp.float32(1.0), jnp.float32(0.2), jnp.float32(0.3), True)
    step = jax.jit(lambda s: R.step(s, jnp.float32(0.8), jnp.float32(0.4), jnp.float32(0.05), True, n_sub))
    for _ in range(30):
        s = step(s)
    # float64 reference: the same exact-exponential lag per substep of 0.1 / n_sub s, exact arcs
    x, y, yaw, vc, wc = 1.0, 0.2, 0.3, 0.0, 0.0
    dt = 0.1 / n_sub
    a = 1 - math.exp(-dt / 0.05)
    for _ in range(30 * n_sub):
        vc += a * (0.8 - vc)
        wc += a * (0.4 - wc)
        y1 = yaw + wc * dt
        x += vc / wc * (math.sin(y1) - math.sin(yaw))
        y += vc / wc * (math.cos(yaw) - math.cos(y1))
        yaw = y1
    np.testing.assert_allclose([float(s.x), float(s.y), float(s.yaw)], [x, y, yaw], atol=2e-5)


# --- env ----------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def planar_gt():
    env = CropRow(gt=True, planar=True)
    return env, env.default_params


GT_RESETS = 500  # the batch of the GT env's compiled reset, shared by the tests that draw start states


@functools.cache
def _gt_programs(env):
    """The GT env's reset of GT_RESETS keys and its single step, each compiled once for the module."""
    return jax.jit(jax.vmap(env.reset, in_axes=(0, None))), jax.jit(env.step)


def _drive(env, params, key, steps, const, gains):
    """Roll out a = clip(const + gains . (heading error rad, distance error m, + = left)) on the GT obs; stops
    updating once terminated. Returns (reward, terminated, info) per step and the start x0, batched."""

    def run(params, key, const, gains):
        obs, s = env.reset(key, params)

        def body(c, k):
            s, obs, done = c
            head, left = obs[2] * math.pi, -obs[3]  # the obs's normalised heading, distance + = right
            a = jnp.clip(const + jnp.stack([0.0, gains[0] * head + gains[1] * left]), -1, 1)
            ts = env.step(k, s, a, params)
            keep = lambda new, old: jax.tree.map(lambda u, w: jnp.where(done, w, u), new, old)  # noqa: E731
            return (keep(ts.state, s), ts.obs, done | ts.terminated), (ts.reward, ts.terminated, ts.info)

        return jax.lax.scan(body, (s, obs, jnp.zeros((), bool)), jax.random.split(key, steps))[1] + (s.x0,)

    return jax.jit(jax.vmap(run, in_axes=(0, None, 0, 0)))(params, key, const, gains)


# Each cause provoked alone on the 120 m rows, (params replacements, constant action), and a PD drive
# (gains on the heading and distance errors) down the whole row: one compiled rollout for both tests below.
DRIVE_CASES = {
    "contact": ({"contact_ends_episode": True}, [1.0, 1.0], [0.0, 0.0]),
    "stall": ({}, [1.0, 1.0], [0.0, 0.0]),  # the same turn into the row, stalks rigid: blocked, then stalled
    "lateral": ({"d_max": 0.05}, [1.0, 1.0], [0.0, 0.0]),
    "tilt": ({"tilt_max": 1e-4, "soil_rms_slope_max_deg": 4.0}, [0.0, 0.0], [0.0, 0.0]),
    "complete": ({}, [1.0, 0.0], [-1.5, -3.0]),
}
DRIVE_STEPS = 1300  # 120 m at 1 m/s from x0 >= 0, 0.1-s steps, plus the speed lag


@pytest.fixture(scope="module")
def gt_drives(planar_gt):
    env, p = planar_gt
    ps = [p.replace(**c[0]) for c in DRIVE_CASES.values()]
    stacked = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *ps)
    const = jnp.asarray([c[1] for c in DRIVE_CASES.values()], jnp.float32)
    gains = jnp.asarray([c[2] for c in DRIVE_CASES.values()], jnp.float32)
    r, term, info, x0 = _drive(env, stacked, jax.random.key(5), DRIVE_STEPS, const, gains)
    return np.asarray(r), np.asarray(term), jax.tree.map(np.asarray, info), np.asarray(x0)


def test_reward_is_eq_3_10_and_collision_causes(planar_gt, gt_drives):
    env, p = planar_gt
    resets, step = _gt_programs(env)
    # one step ahead: no collision, reward = exp(-(1 - v)^2 / 0.1) / (1 + exp(2 w^2)) on the measured v, w
    obs, s = jax.tree.map(lambda a: a[0], resets(jax.random.split(jax.random.key(3), GT_RESETS), p))
    ts = step(jax.random.key(4), s, jnp.array([1.0, 0.3]), p)
    v, w = float(ts.obs[0]), float(ts.obs[1])
    ref = math.exp(-((1.0 - v) ** 2) / 0.1) / (1 + math.exp(2.0 * w * w))
    np.testing.assert_allclose(float(ts.reward), ref, rtol=1e-5)
    assert not bool(ts.info["collision"])
    # the terms in info, by name: the numerator and the two penalties
    info = {k: float(ts.info[k]) for k in ("reward_speed", "penalty_turn", "penalty_collision")}
    np.testing.assert_allclose(info["reward_speed"], math.exp(-((1.0 - v) ** 2) / 0.1), rtol=1e-6)
    np.testing.assert_allclose(info["penalty_turn"], 2.0 * w * w, rtol=1e-6)
    assert info["penalty_collision"] == 0.0
    np.testing.assert_allclose(float(ts.reward), info["reward_speed"] / (1 + math.exp(info["penalty_turn"])),
                               rtol=1e-6)
    # each cause provoked alone
    r, term, info, _ = gt_drives
    cases = [c for c in DRIVE_CASES if c != "complete"]
    codes = info["collision_cause"]
    for i, cause in enumerate(cases):
        assert term[i].any(), cause
        k = int(np.argmax(term[i]))
        assert CAUSES[codes[i, k]] == cause, (cause, CAUSES[codes[i, k]])
        assert r[i, k] < 1e-20  # collision step: eq. 3.10 with lambda_c = 50 -> below exp(-50)
        np.testing.assert_allclose(info["penalty_collision"][i, k], 50.0)
    contact, stall = cases.index("contact"), cases.index("stall")
    first = int(np.argmax(info["stalk_contact"][stall]))  # the first step into a stalk
    assert int(np.argmax(term[contact])) == first  # the contact rule ends the episode there
    assert int(np.argmax(term[stall])) == first + int(p.stall_steps) - 1  # the rigid stalk: stall steps later


def test_episode_start_and_completion_info(planar_gt, gt_drives):
    """Start positions x0 ~ U(0, 4 m); the PD drive down the 120 m row ends by completion (not a collision),
    with distance = row length - x0 and row_distance = the full row, never decreasing."""
    env, p = planar_gt
    x0 = np.asarray(_gt_programs(env)[0](jax.random.split(jax.random.key(0), GT_RESETS), p)[1].x0)
    assert x0.min() >= 0 and x0.max() <= 4.0 and x0.std() > 1.0
    _, term, info, x0 = gt_drives
    i = list(DRIVE_CASES).index("complete")
    term = term[i]
    k = int(np.argmax(term))
    assert term.any() and bool(info["completion"][i, k]) and not bool(info["collision"][i, k])
    np.testing.assert_allclose(float(info["distance"][i, k]), ROW - float(x0[i]), atol=0.15)
    assert float(info["row_distance"][i, k]) == ROW  # as the thesis's Table 1: a completed row counts in full
    assert np.all(np.diff(info["row_distance"][i, : k + 1]) >= 0)


def _lane_field(y_row=0.35, radius=0.01, density=1.0):
    """A regular field: rows at y = +-y_row, +-3 y_row, stalks every 1/density m, all of one radius."""
    p = F.FieldParams(spacing_min=2 * y_row, spacing_max=2 * y_row, density_min=density, density_max=density,
                      radius_min=radius, radius_max=radius, along_jitter=0.0, lateral_jitter=0.0)
    return _field(0, p)


def test_contact_footprint_is_the_terrasentia_outline():
    """The stalk-contact footprint is the robot's 0.52 x 0.33 m body (USST 024), which holds its wheels (0.259 m
    track, 0.05 m wide: the Gazebo description): a stalk of radius r touches it from 0.165 m + r sideways and
    0.26 m + r ahead, not before (the wheels' outer faces, 0.155 m, lie inside)."""
    env = CropRow(gt=True, planar=True)
    f = _lane_field()  # one stalk a metre along each row: the robot meets one at a time
    assert M.FOOTPRINT == (0.52, 0.33) and M.TRACK / 2 + M.WHEEL_WIDTH / 2 < 0.33 / 2
    x_stalk = float(f.x[2, 10])  # a stalk of the row at y = +0.35
    np.testing.assert_allclose([x_stalk, float(f.y[2, 10])], [10.5, 0.35])
    contact = jax.jit(env.contact)

    def touches(x, y, yaw=0.0):
        return bool(contact(R.init_state(jnp.float32(x), jnp.float32(y), jnp.float32(yaw), True), f))

    side = 0.35 - (0.165 + 0.01)  # robot centre y at which its left side meets the stalk
    assert not touches(x_stalk, side - 1e-3) and touches(x_stalk, side + 1e-3)
    old = 0.35 - (0.245 + 0.01)  # where the footprint's old half-width (to the wheels' spheres, 0.245 m) met it
    assert not touches(x_stalk, old + 0.01)
    nose = x_stalk - (0.26 + 0.01)  # robot centre x at which its nose meets the stalk
    assert not touches(nose - 1e-3, 0.35) and touches(nose + 1e-3, 0.35)
    # turned by 0.3 rad to the left, the front-left corner reaches the stalk first
    cx, cy = 0.26 * math.cos(0.3) - 0.165 * math.sin(0.3), 0.26 * math.sin(0.3) + 0.165 * math.cos(0.3)
    assert not touches(x_stalk - cx, 0.35 - cy - 0.012, 0.3) and touches(x_stalk - cx, 0.35 - cy - 0.008, 0.3)


def test_rigid_stalk_blocks_the_robot_until_the_stall_rule():
    """Stalks are rigid (the thesis's Gazebo world): a step that would bring a stalk inside the footprint is
    refused, so the robot never overlaps a stalk; it is held where it was, stopped (v = w = 0), and the stall
    rule ends the episode after `stall_steps` blocked steps. With `contact_ends_episode` the first contact ends
    it instead, at the pose that touched (the contact rule)."""
    env = CropRow(gt=True, planar=True)
    p = env.default_params.replace(y0_max=0.0, yaw0_max=0.0)
    f_key = jax.random.key(12)

    def run(params):
        obs, s0 = env.reset(f_key, params)

        def body(c, k):
            s, done = c
            ts = env.step(k, s, jnp.array([1.0, 0.8]), params)  # full speed, turning left into the row
            rb = ts.state.robot
            out = (ts.terminated, ts.info["stalk_contact"], ts.info["collision_cause"], env.contact(rb, s.field),
                   rb.x, rb.y, rb.yaw, rb.v, rb.w)
            return (ts.state, done | ts.terminated), out

        return jax.lax.scan(body, (s0, jnp.zeros((), bool)), jax.random.split(f_key, 40))[1]

    rigid, ends = (jax.tree.map(np.asarray, jax.jit(run)(q)) for q in (p, p.replace(contact_ends_episode=True)))
    term, touched, cause, overlap, x, y, yaw, v, w = rigid
    first = int(np.argmax(touched))
    assert touched.any() and first > 0
    assert not overlap.any()  # no state of the rigid run overlaps a stalk
    for k in range(first, first + int(p.stall_steps)):  # held at the last free pose, stopped
        assert touched[k] and (x[k], y[k], yaw[k]) == (x[first - 1], y[first - 1], yaw[first - 1])
        assert v[k] == 0.0 and w[k] == 0.0
    k_end = int(np.argmax(term))
    assert k_end == first + int(p.stall_steps) - 1 and CAUSES[cause[k_end]] == "stall"
    term_c, touched_c, cause_c, overlap_c = ends[:4]
    assert int(np.argmax(term_c)) == first and CAUSES[cause_c[first]] == "contact" and overlap_c[first]
    np.testing.assert_array_equal(ends[4][:first], x[:first])  # the same run until the contact


def test_thesis_test_preset_57_5m():
    """`croprow-57.5m` / `croprow-gt-57.5m`: the thesis's straight-row test (Table 1: 57.5 m rows), everything else
    as the training rows; the GT PID completes 8 such rows on the planar base and each counts the full 57.5 m
    (`row_distance`, the table's "Dist.")."""
    import jaxrl_ag
    from jaxrl_ag.algos.baselines import reference_names
    from jaxrl_ag.algos.common.evaluate import evaluate
    from jaxrl_ag.algos.croprow_pid import PIDGains, gt_pid
    from jaxrl_ag.envs.croprow.env import step_limit

    assert reference_names("croprow-57.5m") == reference_names("croprow-gt-57.5m") == ["pid"]
    env, p = jaxrl_ag.make("croprow-gt-57.5m", planar=True)
    assert env.unwrapped.row_length == 57.5 and env.unwrapped.gt
    assert p == CropRowParams(max_steps=step_limit(57.5, 0.1)) and p.max_steps == 6038
    assert jaxrl_ag.make("croprow-57.5m", planar=True)[0].unwrapped.row_length == 57.5
    res = jax.jit(lambda k: evaluate(env, p, gt_pid, PIDGains(), k, 8, final_info=("completion", "row_distance",
                                                                                       "distance")))(jax.random.key(0))
    chex.assert_shape(res.returns, (8,))
    np.testing.assert_array_equal(np.asarray(res.final_info["completion"]), 1.0)
    np.testing.assert_array_equal(np.asarray(res.final_info["row_distance"]), 57.5)
    assert np.all(np.asarray(res.final_info["distance"]) > 57.5 - 4.0)  # started within the first 4 m


def test_step_limit_lets_the_slowest_policy_finish():
    """The default `max_steps` is the time the slowest admissible policy (v_min, straight down the lane from the
    row's entrance) needs for the row, plus 5 %: at v_min it completes the row before the time limit, at 10 %
    below v_min it does not."""
    import jaxrl_ag
    from jaxrl_ag.envs.croprow.env import step_limit

    assert CropRow().default_params.max_steps == step_limit(120.0, 0.1) == 12600 == CropRowParams().max_steps
    env, p = jaxrl_ag.make("croprow-gt", planar=True, row_length=6.0, x0_max=0.0, y0_max=0.0, yaw0_max=0.0)
    assert p.max_steps == step_limit(6.0, 0.1) == 630

    def run(params):
        obs, s = env.reset(jax.random.key(0), params)

        def body(c, k):
            s, done = c
            ts = env.step(k, s, jnp.array([-1.0, 0.0]), params)  # v_min straight ahead
            return (ts.state, done | ts.done), (ts.terminated & ~done, ts.truncated & ~done, ts.info["completion"])

        return jax.lax.scan(body, (s, jnp.zeros((), bool)), jax.random.split(jax.random.key(1), 700))[1]

    for params, finishes in ((p, True), (p.replace(v_min=0.09), False)):
        term, trunc, comp = (np.asarray(a) for a in jax.jit(run)(params))
        assert term.sum() + trunc.sum() == 1  # one episode end
        if finishes:
            k = int(np.argmax(term))
            assert comp[k] and 590 < k < p.max_steps and not trunc.any()
        else:
            assert int(np.argmax(trunc)) == p.max_steps - 1 and not term.any()


def test_gt_observation_follows_the_thesis_conventions(planar_gt):
    """The GT features as the thesis gives them (sec. 4.3): heading error normalised to [-1, 1] (yaw / pi),
    distance error + = right of the centreline; speed and yaw rate as measured."""
    env, p = planar_gt
    resets, step = _gt_programs(env)
    p = p.replace(y0_max=0.2, yaw0_max=0.5)
    obs, s = resets(jax.random.split(jax.random.key(4), GT_RESETS), p)
    chex.assert_shape(obs, (GT_RESETS, 4))
    y, yaw = np.asarray(s.robot.y), np.asarray(s.robot.yaw)
    np.testing.assert_array_equal(np.asarray(obs[:, 3]), -y)
    np.testing.assert_allclose(np.asarray(obs[:, 2]), yaw / np.pi, rtol=1e-6)
    assert np.all(np.abs(np.asarray(obs[:, 2])) <= 1) and (y < 0).any() and (y > 0).any()
    assert np.all(np.asarray(obs[:, 3])[y < 0] > 0)  # right of the centre: positive
    # a robot turned by pi - 0.1 (left) reads 1 - 0.1 / pi; by -(pi - 0.1), the negative
    for sign in (1.0, -1.0):
        one = jax.tree.map(lambda a: a[0], s)
        one = one.replace(robot=one.robot.replace(yaw=jnp.float32(sign * (math.pi - 0.1))))
        ts = step(jax.random.key(0), one, jnp.zeros(2), p)
        np.testing.assert_allclose(float(ts.obs[2]), sign * (1 - 0.1 / math.pi), atol=1e-3)


SPARSE_RESETS = 64


@pytest.fixture(scope="module")
def sparse_lidar():
    """The planar LiDAR env ("sparse" kernel) and its reset of SPARSE_RESETS keys, compiled once: (obs, state,
    beam origin (B, 3), beam directions (B, 1081, 3)) of each start pose."""
    env = CropRow(gt=False, planar=True, lidar_mode="sparse")

    def rays(s):
        x, y, z, yaw, pitch, roll = env.pose(s)
        return L.beam_rays(jnp.stack([x, y, z]), L.rotation(yaw, pitch, roll),
                           jnp.asarray(M.LIDAR_MOUNT, jnp.float32), jnp.asarray(L.beam_angles()))

    @jax.jit
    def resets(keys, p):
        obs, s = jax.vmap(env.reset, in_axes=(0, None))(keys, p)
        return (obs, s, *jax.vmap(rays)(s))

    return env, resets


def test_to_mjcf_state_rebuilds_the_scan(sparse_lidar):
    """to_mjcf(state) on a rough field: MuJoCo's ray caster on it reproduces the env's own scan (3 starts of a
    batch)."""
    env, resets = sparse_lidar
    p = env.default_params.replace(soil_rms_slope_max_deg=5.0, yaw0_max=0.3)
    obs_b, s_b, o_b, dirs_b = resets(jax.random.split(jax.random.key(0), SPARSE_RESETS), p)
    for i in np.argsort(-np.asarray(s_b.x0))[:3]:  # those farthest into the row: stalks in view behind too
        obs, one, o, dirs = jax.tree.map(lambda a, i=i: a[int(i)], (obs_b, s_b, o_b, dirs_b))
        m = M.scene_model(env.to_mjcf(one))
        assert m.ngeom == int(np.asarray(one.field.valid).sum()) + 1 + 5  # stalks + ground + chassis + wheels
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        gid = np.zeros(L.N_BEAMS, np.int32)
        dist = np.zeros(L.N_BEAMS)
        mujoco.mj_multiRay(m, d, np.asarray(o, np.float64), np.asarray(dirs, np.float64).reshape(-1),
                           np.array([1, 0, 1, 0, 0, 0], np.uint8), 1, -1, gid, dist, None, L.N_BEAMS, L.RANGE_MAX)
        ref = np.where((dist >= 0) & (dist < L.RANGE_MAX), dist, L.RANGE_MAX)
        np.testing.assert_allclose(np.asarray(obs) * L.RANGE_MAX, ref, atol=1e-4)
        assert (ref < L.RANGE_MAX).mean() > 0.3  # the rows are in view
        np.testing.assert_allclose(d.site("lidar").xpos, np.asarray(o), atol=1e-5)  # exported sensor = origin


def test_params_validated():
    import jaxrl_ag

    with pytest.raises(ValueError, match="density_max"):
        jaxrl_ag.make("croprow-gt", density_max=12.0)
    with pytest.raises(ValueError, match="spacing"):
        jaxrl_ag.make("croprow-gt", spacing_min=1.2)
    with pytest.raises(ValueError, match="lidar_mode"):
        CropRow(lidar_mode="fast")
    # the default picks the backend's fast kernel: Pallas ("atomic") on an NVIDIA GPU, "tiered" elsewhere
    on_cuda = jax.devices()[0].platform == "gpu" and "nvidia" in jax.devices()[0].device_kind.lower()
    assert CropRow(planar=True).lidar_mode == ("atomic" if on_cuda else "tiered")
    assert jaxrl_ag.make("croprow", planar=True)[0].unwrapped.lidar_mode == CropRow(planar=True).lidar_mode
    # the tiered LiDAR's far tier is exact only up to its stalk radius: thicker stalks are refused
    with pytest.raises(ValueError, match="tiered.*radius_max"):
        jaxrl_ag.make("croprow", planar=True, lidar_mode="tiered", radius_max=0.03)
    jaxrl_ag.make("croprow", planar=True, lidar_mode="sparse", radius_max=0.03)
    with pytest.raises(ValueError, match="window"):  # 0.17 m stalks reach farther: 112 per row are too few
        jaxrl_ag.make("croprow", planar=True, lidar_mode="sparse", radius_max=0.17)


def test_start_beyond_row_end_rejected():
    """x0_max (a param) is checked against row_length (a static setting) by make and by reset."""
    import jaxrl_ag

    with pytest.raises(ValueError, match="x0_max .* row_length"):
        jaxrl_ag.make("croprow-gt", planar=True, row_length=3.0)  # the default x0_max = 4 m
    with pytest.raises(ValueError, match="x0_max .* row_length"):
        jaxrl_ag.make("croprow", planar=True, lidar_mode="sparse", row_length=30.0, x0_max=30.0)
    env, p = jaxrl_ag.make("croprow-gt", planar=True, row_length=10.0, x0_max=9.5)  # just inside: accepted
    assert float(p.x0_max) < env.unwrapped.row_length
    short = CropRow(gt=True, planar=True, row_length=3.0)
    with pytest.raises(ValueError, match="x0_max .* row_length"):  # the reset boundary, default params
        short.reset(jax.random.key(0))
    with pytest.raises(ValueError, match="x0_max .* row_length"):  # given params
        env.unwrapped.reset(jax.random.key(0), p.replace(x0_max=12.0))
    with pytest.raises(ValueError, match="x0_max .* row_length"):  # through wrappers: they delegate the check
        EpisodeStats(AutoReset(env)).check_params(p.replace(x0_max=12.0))
    with pytest.raises(ValueError, match="must be"):  # and the base check still runs params.validate()
        env.check_params(p.replace(x0_max=-1.0))


# --- references ---------------------------------------------------------------------------------------------


def test_lidar_row_lines_estimate_the_true_errors(sparse_lidar):
    """The LiDAR PID's row-line fit recovers the true distance/heading error of random lane poses."""
    from jaxrl_ag.algos.croprow_pid import PIDGains, row_lines

    env, resets = sparse_lidar
    p = env.default_params.replace(y0_max=0.12, yaw0_max=0.2)
    obs, s, _, _ = resets(jax.random.split(jax.random.key(7), SPARSE_RESETS), p)
    d, th = jax.jit(jax.vmap(lambda o: row_lines(PIDGains(), o)))(obs)
    err_d = np.abs(np.asarray(d) - np.asarray(s.robot.y))
    err_th = np.abs(np.asarray(th) - np.asarray(s.robot.yaw))
    assert np.median(err_d) < 0.02 and err_d.max() < 0.08, (np.median(err_d), err_d.max())
    # heading: a few poses near the row's start (x0 < 1 m: no stalks behind) fit worse
    assert np.median(err_th) < 0.02 and np.quantile(err_th, 0.9) < 0.05, (np.median(err_th), err_th.max())


def test_gt_pid_completes_short_rows(planar_gt):
    from jaxrl_ag.algos.croprow_pid import PIDGains, gt_pid

    env = CropRow(gt=True, planar=True, row_length=15.0)
    p = env.default_params
    g = PIDGains()

    @jax.jit
    def run(key):
        obs, s = env.reset(key, p)

        def body(c, k):
            s, obs, done, comp = c
            ts = env.step(k, s, gt_pid(g, obs, k), p)
            return (ts.state, ts.obs, done | ts.terminated, comp | (ts.info["completion"] & ~done)), None

        return jax.lax.scan(body, (s, obs, False, False), jax.random.split(key, 200))[0][3]

    comp = np.asarray(jax.vmap(run)(jax.random.split(jax.random.key(99), 32)))
    assert comp.all()


@pytest.mark.slow  # 30 s of LiDAR driving; benchmarks/croprow/pid_table.py runs 100 fields
def test_lidar_pid_keeps_the_lane_for_30_s():
    """Closed loop from the LiDAR alone: the row-line PD keeps 4 robots (4 fields, rough soil, starts 0.05 m off
    the centre line and turned 0.1 rad, alternating sides) in the lane for 300 steps (30 s) at ~v_ref; open-loop
    straight driving (which drifts 3 m sideways in 30 m), a constant turn and standing still (v_min) on the same
    starts each fail (collision, or far too little distance)."""
    from jaxrl_ag.algos.croprow_pid import PIDGains, lidar_pid

    env = CropRow(gt=False, planar=True, lidar_mode="sparse")
    p = env.default_params
    g = PIDGains()
    steps = 300
    # policy 0: LiDAR PID; 1: full speed straight ahead (open loop); 2: full speed, constant 0.18 rad/s turn;
    # 3: the slowest speed straight ahead (do nothing)
    const = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.2], [-1.0, 0.0]], jnp.float32)

    def one(key, pol, side):
        _, s = env.reset(key, p)
        s = s.replace(robot=R.init_state(s.x0, -0.05 * side, 0.1 * side, True))
        obs = env._obs(s, p, key)

        def body(c, k):
            s, obs, done = c
            a = jnp.where(pol == 0, lidar_pid(g, obs, k), const[pol])
            ts = env.step(k, s, a, p)
            keep = lambda new, old: jax.tree.map(lambda u, w: jnp.where(done, w, u), new, old)  # noqa: E731
            return (keep(ts.state, s), ts.obs, done | ts.terminated), (jnp.abs(ts.state.robot.y), ts.info["collision"])

        (s, _, done), (ay, coll) = jax.lax.scan(body, (s, obs, jnp.zeros((), bool)), jax.random.split(key, steps))
        return done, coll.any(), s.robot.x - s.x0, ay.max()

    keys = jnp.repeat(jax.random.split(jax.random.key(21), 4), 4, axis=0)  # 4 fields x 4 policies
    pols = jnp.tile(jnp.arange(4), 4)
    sides = jnp.repeat(jnp.array([1.0, -1.0, 1.0, -1.0]), 4)
    done, coll, dist, ymax = (np.asarray(a).reshape(4, 4) for a in jax.jit(jax.vmap(one))(keys, pols, sides))
    chex.assert_tree_all_finite(dist)
    need = 0.8 * g.v_ref * steps * 0.1  # m: 80 % of v_ref * 30 s (the command lag and steering cost ~0.2 %)
    pid = (slice(None), 0)
    assert not done[pid].any() and not coll[pid].any(), (done, coll)
    assert np.all(dist[pid] > need), dist[pid]
    assert np.all(ymax[pid] < 0.15), ymax[pid]  # it centres: |y| stays well inside the d_max = 0.5 m lane
    failed = done[:, 1:] | (dist[:, 1:] < need)
    assert failed.all(), (done, dist)


def test_solver_caps_validated_and_threaded_to_mjx(monkeypatch):
    """CropRow(solver_iterations, ls_iterations) reach MuJoCo's compiled options through robot.step; bad
    values (not ints >= 1) raise ValueError at the constructor, at robot.step and at robot_mjcf."""
    for bad in (0, -1, 2.5, True, "4", None):
        with pytest.raises(ValueError, match="solver_iterations|iterations"):
            CropRow(gt=True, solver_iterations=bad)
        with pytest.raises(ValueError, match="ls_iterations"):
            CropRow(gt=True, ls_iterations=bad)
        with pytest.raises(ValueError, match="iterations"):
            M.robot_mjcf(0.01, bad, 4)
    s0 = R.init_state(jnp.float32(0.0), jnp.float32(0.0), jnp.float32(0.0), True)
    with pytest.raises(ValueError, match="ls_iterations"):
        R.step(s0, jnp.float32(0.5), jnp.float32(0.0), jnp.float32(0.05), True, ls_iterations=0)
    with pytest.raises(ValueError, match="integrator"):
        R.step(s0, jnp.float32(0.5), jnp.float32(0.0), jnp.float32(0.05), True, integrator="RK5")
    m, mx = R.mj_models(0.02, 2, 3)  # MuJoCo's own parser reads the caps back
    assert (m.opt.iterations, m.opt.ls_iterations, mx.opt.iterations, mx.opt.ls_iterations) == (2, 3, 2, 3)
    assert abs(m.opt.timestep - 0.02) < 1e-12
    m4, _ = R.mj_models()
    assert (m4.opt.iterations, m4.opt.ls_iterations) == (M.SOLVER_ITERATIONS, M.LS_ITERATIONS)
    # the env's step passes its static settings on to robot.step (spy; traced abstractly, nothing compiled)
    seen = []
    real = R.step

    def spy(*a, **kw):
        seen.append((a[5], kw.get("iterations"), kw.get("ls_iterations")))
        return real(*a, **kw)

    monkeypatch.setattr(R, "step", spy)
    env = CropRow(gt=True, planar=True, n_sub=5, solver_iterations=2, ls_iterations=3)
    p = env.default_params
    s = jax.eval_shape(lambda k: env.reset(k, p)[1], jax.random.key(0))
    jax.eval_shape(lambda s: env.step(jax.random.key(1), s, jnp.zeros(2), p).obs, s)
    assert seen == [(5, 2, 3)]
