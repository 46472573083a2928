"""Next view q* = argmax IG - travel - perception (eq. 18-21)."""

import math

import numpy as np

from tracker.config import TrackerConfig
from tracker.information import visible_mass
from tracker.kinematics import camera_poses, look_at_angles
from tracker.particles import ParticleBelief
from tracker.types import BoxOccluder, CameraIntrinsics, WorldMap
from tracker.view_selection import score_candidates, select_view

K = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
CFG = TrackerConfig()


def cloud(center, sd, n, seed):
    pts = np.random.default_rng(seed).normal(center, sd, (n, 3))
    return ParticleBelief(pts, np.full(n, -math.log(n)))


def dist_to_footprint(xy, box):
    lo, hi = box.lower, box.upper
    dx = max(lo[0] - xy[0], 0.0, xy[0] - hi[0])
    dy = max(lo[1] - xy[1], 0.0, xy[1] - hi[1])
    return math.hypot(dx, dy)


def assert_feasible(qs, world, cfg):
    lim, r = cfg.limits, cfg.view_selection.robot_radius
    x0, x1, y0, y1 = world.bounds
    for q in np.atleast_2d(qs):
        assert lim.pan_min <= q[3] <= lim.pan_max and lim.tilt_min <= q[4] <= lim.tilt_max
        assert x0 + r <= q[0] <= x1 - r and y0 + r <= q[1] <= y1 - r
        for box in world.obstacles:
            assert dist_to_footprint(q[:2], box) > r


def test_target_behind_a_box_moves_to_a_view_that_sees_it():
    target = np.array([2.2, 0.0, 0.5])
    box = BoxOccluder(center=(1.5, 0.0, 0.5), size=(0.4, 1.0, 1.0), name="table")
    world = WorldMap(bounds=(-5.0, 5.0, -5.0, 5.0), obstacles=(box,))
    belief = cloud(target, 0.1, 2000, 0)
    q_now = np.zeros(5)
    q_now[3:5] = look_at_angles(q_now, target, CFG.head)  # looking straight at the hidden target
    now_mass = visible_mass(belief, camera_poses(q_now, CFG.head), K, CFG.sensor, [box])
    q_star, cands = select_view(belief, q_now, target, world, (), CFG, K, np.random.default_rng(1))
    star_mass = visible_mass(belief, camera_poses(q_star, CFG.head), K, CFG.sensor, [box])
    assert now_mass < 0.05
    assert star_mass > 0.8
    assert_feasible(cands.q, world, CFG)
    assert_feasible(q_star, world, CFG)
    assert np.array_equal(q_star, cands.q[np.argmax(cands.utility)])
    vs = CFG.view_selection
    assert len(cands) >= vs.num_candidates // 2  # most of the samples are free
    assert len(cands) <= vs.num_candidates + 2 + vs.refine_iterations * vs.refine_samples


def test_candidate_scores_follow_eq18_to_20():
    target = np.array([2.0, 1.0, 0.8])
    belief = cloud(target, 0.3, 1000, 2)
    q_now = np.array([0.0, 0.0, 3.1, 0.2, -0.1])
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(-2, 2, 40), rng.uniform(-2, 2, 40), rng.uniform(-math.pi, math.pi, 40), rng.uniform(-1, 1, 40), rng.uniform(-0.5, 0.3, 40)])
    q[0, 2] = -3.1  # 0.083 rad from q_now's heading once wrapped, not 6.2
    c = score_candidates(q, belief, q_now, target, (), CFG, K)
    vs = CFG.view_selection
    for i in range(len(q)):
        dq = q[i] - q_now
        for j in (2, 3, 4):
            dq[j] = math.atan2(math.sin(dq[j]), math.cos(dq[j]))
        travel = vs.travel_weight * sum(vs.travel_q[j] * dq[j] ** 2 for j in range(5))
        cam = camera_poses(q[i], CFG.head)[:3, 3]
        perception = vs.perception_weight * (np.linalg.norm(target - cam) - vs.working_distance) ** 2
        assert math.isclose(c.travel[i], travel, rel_tol=1e-12, abs_tol=1e-15)
        assert math.isclose(c.perception[i], perception, rel_tol=1e-12, abs_tol=1e-15)
        assert math.isclose(c.utility[i], c.ig[i] - travel - perception, rel_tol=1e-12, abs_tol=1e-12)
    dth = 2 * math.pi - 6.2
    assert math.isclose(c.travel[0], vs.travel_weight * (q[0, 0] ** 2 + q[0, 1] ** 2 + 0.3 * dth**2 + 0.05 * (q[0, 3] - 0.2) ** 2 + 0.05 * (q[0, 4] + 0.1) ** 2), rel_tol=1e-9)


def test_cluttered_room_never_yields_a_base_in_furniture():
    target = np.array([0.0, 0.0, 0.8])
    boxes = tuple(
        BoxOccluder(center=(1.2 * math.cos(a), 1.2 * math.sin(a), 0.4), size=(0.6, 0.6, 0.8), name=f"b{i}")
        for i, a in enumerate(np.linspace(0, 2 * math.pi, 8, endpoint=False))
    )
    world = WorldMap(bounds=(-2.0, 2.5, -2.0, 2.0), obstacles=boxes)
    belief = cloud(target, 0.2, 1500, 4)
    q_now = np.array([-1.6, 1.5, -0.7, 0.0, 0.0])
    for seed in range(3):
        q_star, cands = select_view(belief, q_now, target, world, (), CFG, K, np.random.default_rng(seed))
        assert len(cands) > 20
        assert_feasible(cands.q, world, CFG)
        assert_feasible(q_star, world, CFG)


def test_no_free_base_returns_current_configuration_clamped():
    target = np.array([1.0, 0.0, 0.8])
    world = WorldMap(bounds=(-0.1, 0.1, -0.1, 0.1))  # smaller than the robot
    q_now = np.array([0.0, 0.0, 0.0, 2.5, 0.9])  # head beyond its limits
    q_star, cands = select_view(cloud(target, 0.2, 500, 5), q_now, target, world, (), CFG, K, np.random.default_rng(0))
    assert len(cands) == 0
    np.testing.assert_allclose(q_star, [0.0, 0.0, 0.0, CFG.limits.pan_max, CFG.limits.tilt_max])


def test_path_is_free_matches_dense_sampling_along_the_segment():
    from tracker.types import BoxOccluder, WorldMap
    from tracker.view_selection import path_is_free

    world = WorldMap(bounds=(-5, 5, -5, 5), obstacles=(BoxOccluder((1.5, 0.0, 0.4), (1.0, 1.6, 0.8)),
                                                       BoxOccluder((-2.0, 2.0, 0.4), (0.6, 0.6, 0.8))))
    r = 0.25
    rng = np.random.default_rng(3)
    start = np.array([0.0, 0.0])
    goals = rng.uniform(-4, 4, size=(400, 2))
    got = path_is_free(start, goals, world, r)
    # Independent check: points every 1 mm along the segment against the inflated rectangles.
    s = np.linspace(0, 1, 4001)[None, :, None]
    pts = start + s * (goals[:, None, :] - start)
    hit = np.zeros(len(goals), dtype=bool)
    for b in world.obstacles:
        lo, hi = b.lower[:2] - r, b.upper[:2] + r
        hit |= np.any(np.all((pts >= lo) & (pts <= hi), axis=2), axis=1)
    # Only segments grazing a corner within the 1 mm sampling step may disagree.
    assert np.mean(got == ~hit) > 0.995
    assert got.sum() > 50 and (~got).sum() > 50
    # A goal straight behind the table is blocked, one beside it is free.
    assert not path_is_free(start, np.array([[3.0, 0.0]]), world, r)[0]
    assert path_is_free(start, np.array([[0.5, -1.5]]), world, r)[0]
