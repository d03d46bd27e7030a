"""Crop-row field, LiDAR (vs MuJoCo's C ray caster), robot physics, env and references."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_ag.envs.croprow import field as F
from jaxrl_ag.envs.croprow import lidar as L
from jaxrl_ag.envs.croprow import mjcf as M

mujoco = pytest.importorskip("mujoco")

ROW = 120.0
NMAX = F.max_per_row(ROW, 9.0)


def _field(seed):
    return F.sample_field(jax.random.key(seed), F.FieldParams(), ROW, NMAX)


def test_field_ranges_sorted_and_soil_slope():
    fs = jax.vmap(lambda k: F.sample_field(k, F.FieldParams(), ROW, NMAX))(jax.random.split(jax.random.key(1), 64))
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
        np.testing.assert_allclose(np.asarray(F.soil_height(f, jnp.asarray(gx[:50, 3]), jnp.asarray(gy[:50, 3]))),
                                   hgt[:50, 3], atol=1e-5)
    a = _field(3)
    b = _field(3)
    for u, w in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(w))
    assert not np.array_equal(np.asarray(_field(4).x), np.asarray(a.x))


@pytest.fixture(scope="module")
def scan_fn():
    ang = jnp.asarray(L.beam_angles())
    mount = jnp.asarray(M.LIDAR_MOUNT, jnp.float32)

    def one(f, pose):
        rot = L.rotation(pose[3], pose[4], pose[5])
        o, dirs = L.beam_rays(pose[:3], rot, mount, ang)
        cand = L.window(f, o[0], 128, L.RANGE_MAX + 0.1)
        return (o, dirs, L.cast(o, dirs, cand, mode="dense"),
                L.cast(o, dirs, cand, mode="sparse", angles=ang, rot=rot))

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


def _poses(rng, f, n):
    """Random robot poses in the lane: x anywhere along the row, tilted up to ~0.1 rad."""
    half = float(f.spacing) / 2 - 0.15
    return np.stack([rng.uniform(0.0, ROW, n), rng.uniform(-half, half, n), rng.uniform(0.06, 0.13, n),
                     rng.uniform(-0.7, 0.7, n), np.clip(rng.normal(0, 0.05, n), -0.12, 0.12),
                     np.clip(rng.normal(0, 0.05, n), -0.12, 0.12)], 1).astype(np.float32)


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
        origins, dirs, dense, sparse = (np.asarray(a) for a in scan_fn(f, jnp.asarray(poses)))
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
            # the sparse kernel is exact while no stalk is within 0.13 m of the sensor (lidar.py docstring)
            if clear > 0.14:
                np.testing.assert_array_equal(sparse[i] < L.RANGE_MAX, ref_hit)
                np.testing.assert_allclose(sparse[i][hit], dense[i][hit], atol=1e-5)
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


def test_lidar_noise_and_dropout():
    r = jnp.full((L.N_BEAMS,), 2.0).at[:100].set(L.RANGE_MAX)
    out = L.add_noise(jax.random.key(0), r, 0.05, 0.2)
    hits = np.asarray(out[100:])
    dropped = hits == L.RANGE_MAX
    assert 0.15 < dropped.mean() < 0.25
    np.testing.assert_allclose(hits[~dropped].std(), 0.05, rtol=0.15)
    assert np.all(np.asarray(out[:100]) == L.RANGE_MAX)
    chex.assert_tree_all_finite(out)
