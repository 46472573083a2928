"""Particle filter (eq. 7-13): Kalman agreement, eq. 13 weight ratios, resampling, guards."""

import math

import numpy as np
import pytest

from tracker.config import TrackerConfig
from tracker.motion import MotionContext
from tracker.particles import ParticleBelief, ParticleFilter, residual_resample, systematic_resample
from tracker.types import BoxOccluder, CameraIntrinsics, InvalidInputError

K = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)


def axis_pose(origin=(0.0, 0.0, 1.0)):
    """Optical frame looking along map +x from ``origin``."""
    t = np.eye(4)
    t[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t[:3, 3] = origin
    return t


def set_particles(pf, positions):
    pf.belief = ParticleBelief(np.asarray(positions, dtype=float), np.full(len(positions), -math.log(len(positions))))


def test_visible_only_filter_matches_kalman_filter():
    n = 50_000
    cfg = TrackerConfig().replace(particles__num_particles=n, particles__ess_threshold=n / 2, particles__injection_fraction=0.0)
    rng = np.random.default_rng(11)
    x0 = np.array([3.0, 0.0, 1.0])
    p0 = 0.04
    pf = ParticleFilter(cfg, rng, initial_mean=x0, initial_cov=p0)
    pose = axis_pose()
    dt, q, r = 0.1, cfg.motion.sigma_x2 * 0.1, cfg.sensor.detection_variance
    mctx = MotionContext()  # zero velocity
    truth = x0.copy()
    m, p = x0.copy(), p0  # the Kalman filter, per axis (isotropic, independent axes)
    obs_rng = np.random.default_rng(12)
    worst_mean, worst_var, worst_cross = 0.0, 0.0, 0.0
    for _ in range(30):
        truth = truth + obs_rng.normal(0.0, math.sqrt(q), 3)
        z = truth + obs_rng.normal(0.0, math.sqrt(r), 3)
        pf.predict(np.array([1.0, 0.0, 0.0, 0.0]), dt, mctx)
        pf.update(pose, K, target_point=z)
        assert pf.last_warning is None
        p = p + q
        gain = p / (p + r)
        m = m + gain * (z - m)
        p = (1.0 - gain) * p
        cov = pf.belief.covariance()
        # Sampling error. Particles share ancestors after resampling, so take n_eff ~ n / 10 (a
        # seed sweep at n = 2e4 and 2e5 shows the error shrinking as 1 / sqrt(n), no bias). The
        # mean then has sd sqrt(p / n_eff), the variance a relative sd sqrt(2 / n_eff) = 2 %, a
        # covariance term p / sqrt(n_eff) = 1.4 % of p; the bounds are 4-6 sd, for the worst of
        # 30 steps x 3 axes.
        worst_mean = max(worst_mean, np.max(np.abs(pf.estimate() - m)) / math.sqrt(p / (n / 10)))
        worst_var = max(worst_var, np.max(np.abs(np.diag(cov) / p - 1.0)))
        worst_cross = max(worst_cross, np.max(np.abs(cov[~np.eye(3, dtype=bool)])) / p)
    assert worst_mean < 5.0
    assert worst_var < 0.10
    assert worst_cross < 0.06


def test_miss_changes_weight_ratio_by_exactly_eq13():
    cfg = TrackerConfig().replace(particles__num_particles=2, particles__ess_threshold=0.0, sensor__d_max=4.0, sensor__depth_slope=2.0)
    pf = ParticleFilter(cfg, np.random.default_rng(0), initial_mean=[0, 0, 1], initial_cov=0.1)
    d = 3.5
    set_particles(pf, [[d, 0.0, 1.0], [-2.0, 0.0, 1.0]])  # in view at distance d, behind the camera
    before = pf.belief.log_weights[0] - pf.belief.log_weights[1]
    pf.update(axis_pose(), K)
    after = pf.belief.log_weights[0] - pf.belief.log_weights[1]
    xi = 1.0 / (1.0 + math.exp(2.0 * (d - 4.0)))
    expect = (1.0 - cfg.sensor.p_d * xi) / (1.0 - cfg.sensor.p_e)
    assert math.exp(after - before) == pytest.approx(expect, rel=1e-9)


def test_hidden_particles_keep_relative_weight_after_a_miss():
    cfg = TrackerConfig().replace(particles__num_particles=5, particles__ess_threshold=0.0)
    pf = ParticleFilter(cfg, np.random.default_rng(0), initial_mean=[0, 0, 1], initial_cov=0.1)
    box = BoxOccluder(center=(2.0, 1.0, 1.0), size=(0.2, 0.6, 0.6))
    pts = np.array([
        [4.0, 2.0, 1.0],  # behind the box
        [4.0, -1.0, 1.0],  # behind a nearer depth reading
        [-3.0, 0.0, 1.0],  # out of view
        [4.0, 0.0, 1.0],  # in view
        [4.0, -0.5, 0.6],  # in view, depth reading farther than it
    ])
    set_particles(pf, pts)
    depth = np.full((K.height, K.width), np.nan, dtype=np.float32)
    for i, val in [(1, 2.0), (4, 6.0)]:
        rel = pts[i] - [0.0, 0.0, 1.0]
        u = K.fx * (-rel[1]) / rel[0] + K.cx
        v = K.fy * (-rel[2]) / rel[0] + K.cy
        depth[int(v), int(u)] = val
    pf.update(axis_pose(), K, occluders=[box], depth=depth)
    w = pf.belief.weights()
    assert w[0] / w[2] == pytest.approx(1.0, rel=1e-12)
    assert w[1] / w[2] == pytest.approx(1.0, rel=1e-12)
    xi = 1.0 / (1.0 + math.exp(cfg.sensor.depth_slope * (4.0 - cfg.sensor.d_max)))
    assert w[3] / w[2] == pytest.approx((1 - cfg.sensor.p_d * xi) / (1 - cfg.sensor.p_e), rel=1e-9)
    d4 = np.linalg.norm(pts[4] - [0, 0, 1])
    xi4 = 1.0 / (1.0 + math.exp(cfg.sensor.depth_slope * (d4 - cfg.sensor.d_max)))
    assert w[4] / w[2] == pytest.approx((1 - cfg.sensor.p_d * xi4) / (1 - cfg.sensor.p_e), rel=1e-9)


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 1.0], [np.inf, 0.0, 1.0], [1.0, 2.0]])
def test_bad_target_point_raises_before_touching_state(bad):
    cfg = TrackerConfig().replace(particles__num_particles=500)
    pf = ParticleFilter(cfg, np.random.default_rng(1), initial_mean=[3, 0, 1], initial_cov=0.1)
    before = pf.belief.copy()
    with pytest.raises(InvalidInputError, match="target_point"):
        pf.update(axis_pose(), K, target_point=bad)
    assert np.array_equal(pf.belief.positions, before.positions)
    assert np.array_equal(pf.belief.log_weights, before.log_weights)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_bad_pose_raises_before_touching_state(value):
    cfg = TrackerConfig().replace(particles__num_particles=500)
    pf = ParticleFilter(cfg, np.random.default_rng(1), initial_mean=[3, 0, 1], initial_cov=0.1)
    before = pf.belief.copy()
    pose = axis_pose()
    pose[1, 2] = value
    with pytest.raises(InvalidInputError, match="pose"):
        pf.update(pose, K, target_point=[3.0, 0.0, 1.0])
    assert np.array_equal(pf.belief.log_weights, before.log_weights)
    with pytest.raises(InvalidInputError):
        ParticleFilter(cfg, np.random.default_rng(1), initial_mean=[np.nan, 0, 1], initial_cov=0.1)


def test_miss_that_would_zero_every_weight_is_rejected_without_nan():
    # p_d = 1 and xi(d) = 1 to double precision (d_max far away): a miss has likelihood 0 for
    # every particle in view; with all particles in view the update is rejected.
    cfg = TrackerConfig().replace(particles__num_particles=300, sensor__p_d=1.0, sensor__d_max=1000.0)
    pf = ParticleFilter(cfg, np.random.default_rng(2), initial_mean=[3, 0, 1], initial_cov=0.01)
    before = pf.belief.log_weights.copy()
    ev = pf.update(axis_pose(), K)
    assert ev == -math.inf
    assert "rejected" in pf.last_warning
    assert np.array_equal(pf.belief.log_weights, before)
    assert not np.any(np.isnan(pf.belief.weights()))


def test_far_hit_reseeds_around_detection_and_relocks():
    cfg = TrackerConfig()
    pf = ParticleFilter(cfg, np.random.default_rng(3), initial_mean=[3, 2.5, 1], initial_cov=0.05)
    z = np.array([4.0, -1.0, 0.8])  # 3.6 m from the cloud (which is out of view), in view
    pf.update(axis_pose(), K, target_point=z)
    assert pf.last_warning is not None and "re-seeded" in pf.last_warning
    # relock_fraction 0.95 re-seeded around z, 5 % kept from the old cloud 3.6 m away: 0.18 m pull.
    assert np.linalg.norm(pf.estimate() - z) < 0.3
    assert not np.any(np.isnan(pf.belief.log_weights))
    for _ in range(5):  # consistent detections: no further re-seeding, the estimate stays on z
        pf.predict(np.array([1.0, 0, 0, 0]), 0.1, MotionContext())
        pf.update(axis_pose(), K, target_point=z)
        assert pf.last_warning is None
    assert np.linalg.norm(pf.estimate() - z) < 0.15


def test_ess_values():
    b = ParticleBelief(np.zeros((4, 3)), np.array([math.log(0.5), math.log(0.25), math.log(0.25), -math.inf]))
    assert b.ess() == pytest.approx(1.0 / (0.25 + 0.0625 + 0.0625), rel=1e-12)
    b = ParticleBelief(np.zeros((100, 3)), np.full(100, -3.0))
    assert b.ess() == pytest.approx(100.0, rel=1e-12)


def test_systematic_counts_are_floor_or_ceil():
    rng = np.random.default_rng(4)
    for _ in range(50):
        w = rng.dirichlet(np.full(200, 0.3))
        counts = np.bincount(systematic_resample(w, rng), minlength=200)
        assert counts.sum() == 200
        assert np.all(counts >= np.floor(200 * w)) and np.all(counts <= np.ceil(200 * w))


def test_residual_guarantees_floor_copies_and_expected_counts():
    rng = np.random.default_rng(5)
    n = 50
    w = rng.dirichlet(np.ones(n))
    total = np.zeros(n)
    trials = 4000
    for _ in range(trials):
        counts = np.bincount(residual_resample(w, rng), minlength=n)
        assert counts.sum() == n
        assert np.all(counts >= np.floor(n * w))
        total += counts
    # E[count] = n w; the multinomial remainder of R draws gives var <= R p (1 - p) per trial.
    frac = n * w - np.floor(n * w)
    rest = n - np.floor(n * w).sum()
    p = frac / frac.sum()
    sd = np.sqrt(rest * p * (1 - p) / trials)
    assert np.all(np.abs(total / trials - n * w) < 5 * sd + 1e-12)


def test_resampling_with_low_ess_keeps_distribution_and_injects():
    n = 4000
    cfg = TrackerConfig().replace(particles__num_particles=n, particles__ess_threshold=n * 0.99, particles__injection_fraction=0.05)
    pf = ParticleFilter(cfg, np.random.default_rng(6), initial_mean=[3, 0, 1], initial_cov=0.04)
    pf.update(axis_pose(), K, target_point=[3.2, 0.1, 1.0])
    assert pf.resampled
    assert np.allclose(pf.belief.weights(), 1.0 / n)
    assert len(np.unique(pf.belief.positions[:, 0])) < 0.9 * n  # copies exist after resampling


def test_random_update_sequences_never_produce_nan():
    rng = np.random.default_rng(7)
    cfg = TrackerConfig().replace(particles__num_particles=400, sensor__p_d=1.0)
    pf = ParticleFilter(cfg, np.random.default_rng(8), initial_mean=[2, 0, 1], initial_cov=0.2)
    depth = rng.uniform(0.0, 6.0, (K.height, K.width)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = np.nan
    depth[rng.random(depth.shape) < 0.05] = np.inf
    box = BoxOccluder(center=(1.0, 0.0, 1.0), size=(0.3, 0.3, 0.3))
    kinds = {"hit": 0, "miss": 0, "reseed": 0}
    for _ in range(150):
        pose = axis_pose(origin=rng.uniform(-1, 1, 3))
        ctx = rng.dirichlet(np.ones(4))
        pf.predict(ctx, float(rng.uniform(0, 0.5)), MotionContext(people=rng.uniform(-3, 3, (2, 3)), last_estimate=pf.estimate()))
        if rng.random() < 0.5:
            near = rng.random() < 0.7
            zpt = pf.estimate() + rng.normal(0, 0.3, 3) if near else rng.uniform(-20, 20, 3)
            pf.update(pose, K, target_point=zpt, occluders=[box], depth=depth)
            kinds["reseed" if pf.last_warning else "hit"] += 1
        else:
            pf.update(pose, K, occluders=[box], depth=depth if rng.random() < 0.5 else None)
            kinds["miss"] += 1
        w = pf.belief.weights()
        assert np.all(np.isfinite(pf.belief.positions)) and not np.any(np.isnan(pf.belief.log_weights))
        assert w.sum() == pytest.approx(1.0, abs=1e-9)
    assert min(kinds.values()) > 5


def test_keep_in_world_equals_the_obstacle_by_obstacle_rule():
    """The compiled pass over the particles must give the sequential rule's result
    (a particle lifted onto one obstacle may land inside the next one)."""
    from tracker.motion import keep_in_world
    from tracker.types import WorldMap

    cfg = TrackerConfig().motion
    lift = cfg.surface_clearance
    obstacles = (BoxOccluder(center=(0.0, 0.0, 0.3), size=(1.0, 1.0, 0.6)),
                 BoxOccluder(center=(0.0, 0.0, 0.6 + lift + 0.05), size=(0.5, 0.5, 0.2), name="on top"),
                 BoxOccluder(center=(2.0, 1.0, 1.5), size=(0.2, 2.0, 3.0), name="wall"))
    world = WorldMap(bounds=(-3.0, 3.0, -2.0, 2.0), obstacles=obstacles)
    rng = np.random.default_rng(8)
    x = rng.uniform([-4, -3, 0.0], [4, 3, 1.2], (5000, 3))
    x[:50, :2] = 0.0
    ref = x.copy()
    np.clip(ref[:, 0], -3.0, 3.0, out=ref[:, 0])
    np.clip(ref[:, 1], -2.0, 2.0, out=ref[:, 1])
    for box in obstacles:
        if box.upper[2] + lift > cfg.target_height_range[1]:
            continue
        for i in range(ref.shape[0]):
            if np.all(ref[i] >= box.lower) and np.all(ref[i] <= box.upper):
                ref[i, 2] = box.upper[2] + lift
    keep_in_world(x, world, cfg)
    assert np.array_equal(x, ref)
    assert np.sum(x[:, 2] == obstacles[1].upper[2] + lift) > 0  # lifted twice: onto the box, then onto the one on top
