"""Entropy (eq. 15) and information gain of candidate views (eq. 16-17)."""

import math

import numpy as np
import pytest

from tracker.config import SensorConfig
from tracker.information import entropy, information_gain, visible_mass
from tracker.kinematics import camera_poses, look_at_angles, project, world_to_camera
from tracker.particles import ParticleBelief
from tracker.sensor import occluded
from tracker.types import BoxOccluder, CameraIntrinsics, SphereOccluder

K = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
CFG = SensorConfig()


def axis_pose(yaw=0.0, origin=(0.0, 0.0, 1.0)):
    """Optical frame looking horizontally along heading ``yaw`` from ``origin``."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, left = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2] = -left, [0.0, 0.0, -1.0], fwd
    t[:3, 3] = origin
    return t


def test_entropy_analytic():
    assert entropy(np.full(1000, 1e-3)) == pytest.approx(math.log(1000), rel=1e-12)
    w = np.array([0.5, 0.25, 0.25, 0.0])
    assert entropy(w) == pytest.approx(1.5 * math.log(2), rel=1e-12)
    assert entropy(np.array([1.0, 0.0])) == 0.0


def test_ig_is_the_entropy_of_the_seen_cluster():
    rng = np.random.default_rng(0)
    na, nb = 300, 700
    a = rng.normal([3.0, 0.0, 1.0], 0.1, (na, 3))  # ahead (+x)
    b = rng.normal([0.0, 3.0, 1.0], 0.1, (nb, 3))  # to the left (+y)
    w = np.concatenate([np.full(na, 0.7 / na), np.full(nb, 0.3 / nb)])
    belief = ParticleBelief(np.concatenate([a, b]), np.log(w))
    poses = np.stack([axis_pose(0.0), axis_pose(math.pi / 2), axis_pose(math.pi)])
    ig = information_gain(belief, poses, K, CFG)
    # View 0 sees cluster A only: -sum_A w log w = -0.7 log(0.7 / na); view 1 sees B; view 2 nothing.
    np.testing.assert_allclose(ig, [-0.7 * math.log(0.7 / na), -0.3 * math.log(0.3 / nb), 0.0], rtol=1e-12)
    assert ig[0] > ig[1]  # more belief mass in view, more information
    np.testing.assert_allclose(visible_mass(belief, poses, K, CFG), [0.7, 0.3, 0.0], rtol=1e-12)
    # An occluder in front of cluster A removes its gain from view 0.
    wall = BoxOccluder(center=(2.0, 0.0, 1.0), size=(0.1, 2.0, 2.0))
    assert information_gain(belief, poses[:1], K, CFG, [wall])[0] == pytest.approx(0.0, abs=1e-15)


def test_ig_for_256_candidates_equals_a_per_pose_loop():
    rng = np.random.default_rng(1)
    target = np.array([2.0, 0.5, 0.7])
    pts = rng.normal(target, [0.6, 0.6, 0.3], (2000, 3))
    logw = rng.normal(0.0, 1.0, 2000)
    belief = ParticleBelief(pts, logw)
    w = np.exp(logw - logw.max())
    w /= w.sum()
    m = 256
    q = np.column_stack([rng.uniform(-2, 2, m), rng.uniform(-2, 2, m), rng.uniform(-math.pi, math.pi, m), np.zeros((m, 2))])
    q[:, 3:5] = look_at_angles(q, target) + rng.normal(0.0, 0.3, (m, 2))
    poses = camera_poses(q)
    occ = [BoxOccluder(center=(1.0, 0.5, 0.5), size=(0.4, 0.8, 1.0)), SphereOccluder(center=(2.0, -0.5, 1.0), radius=0.3)]
    got = information_gain(belief, poses, K, CFG, occ)
    got_xi = information_gain(belief, poses, K, CFG, occ, weighting="depth")
    expect = np.empty(m)
    expect_xi = np.empty(m)
    for i in range(m):
        u, v, z = project(world_to_camera(pts, poses[i]), K)
        with np.errstate(invalid="ignore"):
            seen = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height) & (z >= CFG.d_min) & (z <= CFG.d_max)
        seen &= ~occluded(pts, poses[i, :3, 3], occ)[0]
        expect[i] = -np.sum(w[seen] * np.log(w[seen]))
        d = np.linalg.norm(pts[seen] - poses[i, :3, 3], axis=1)
        xi = 1.0 / (1.0 + np.exp(CFG.depth_slope * (d - CFG.d_max)))
        expect_xi[i] = -np.sum(xi * w[seen] * np.log(w[seen]))
    np.testing.assert_allclose(got, expect, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got_xi, expect_xi, rtol=1e-10, atol=1e-12)
    assert np.count_nonzero(expect > 0) > 50 and np.count_nonzero(expect == 0) >= 5  # both outcomes occur


def test_chunked_scoring_equals_one_pass(monkeypatch):
    import tracker.information as info

    rng = np.random.default_rng(2)
    target = np.array([2.0, 0.0, 0.7])
    belief = ParticleBelief(rng.normal(target, 0.5, (1500, 3)), rng.normal(0.0, 1.0, 1500))
    q = np.column_stack([rng.uniform(-1, 1, 37), rng.uniform(-1, 1, 37), np.zeros((37, 3))])
    q[:, 3:5] = look_at_angles(q, target)
    poses = camera_poses(q)
    occ = [SphereOccluder(center=(1.0, 0.0, 0.8), radius=0.3)]
    one_pass = information_gain(belief, poses, K, CFG, occ)
    mass = visible_mass(belief, poses, K, CFG, occ)
    monkeypatch.setattr(info, "_PAIRS_PER_CHUNK", 3000)  # 2 poses per chunk, 19 chunks
    np.testing.assert_allclose(information_gain(belief, poses, K, CFG, occ), one_pass, rtol=1e-12)  # BLAS order
    np.testing.assert_allclose(visible_mass(belief, poses, K, CFG, occ), mass, rtol=1e-12)
    assert 0.05 < mass.mean() < 0.95
