"""Action models: travel and crossing times, person velocities, the taken-target spread, the belief mix."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.action_models import ActionModels, TakenTargetBelief, crossing_time, travel_time
from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose
from tracker.people import PersonTracks
from tracker.sensor import visible
from tracker.types import Action, CameraIntrinsics

CFG = TrackerConfig()
INTR = CameraIntrinsics.from_fov(CFG.camera.width, CFG.camera.height)


def test_travel_time_is_the_slowest_joint_at_its_speed_limit():
    lim = CFG.limits
    q = np.zeros(5)
    goals = np.array([[2.2, 0.0, 0.0, 0.0, 0.0],            # drive 2.2 m
                      [0.0, 0.0, math.pi / 2, 0.0, 0.0],    # turn 90 deg
                      [0.0, 0.0, 0.0, 1.0, -0.5],           # head only
                      [0.3, 0.4, 2 * math.pi - 0.1, 0.0, 0.0]])  # 0.5 m and a 0.1 rad turn (wrapped)
    expected = [2.2 / lim.base_linear_velocity, (math.pi / 2) / lim.base_angular_velocity, 1.0 / lim.head_velocity,
                max(0.5 / lim.base_linear_velocity, 0.1 / lim.base_angular_velocity)]
    np.testing.assert_allclose(travel_time(q, goals, CFG), expected)


def test_crossing_time_is_twice_the_radius_over_the_speed_across_the_ray():
    people = np.array([[2.0, 0.0, 0.8, 0.0, 1.2, 0.0],    # across the ray at 1.2 m/s
                       [2.0, 0.0, 0.8, 1.2, 0.0, 0.0],    # along the ray: never clears it
                       [0.0, 3.0, 0.8, 0.6, 0.0, 0.0],    # across, 0.6 m/s
                       [2.0, 0.0, 0.8, 0.0, 0.1, 0.0]])   # slower than moving_person_speed: furniture
    t = crossing_time(np.zeros(2), people, radius=0.2, min_speed=0.2)
    assert t[0] == pytest.approx(0.4 / 1.2) and t[2] == pytest.approx(0.4 / 0.6)
    assert math.isinf(t[1]) and math.isinf(t[3])


def test_person_tracks_give_each_person_seen_a_smoothed_velocity():
    tracks = PersonTracks(CFG.agent)
    a = CFG.agent.velocity_smoothing
    out = tracks.update(np.array([[1.0, 0.0, 0.8], [4.0, 4.0, 0.8]]), 0.0)
    np.testing.assert_array_equal(out[:, 3:], 0.0)  # nothing to compare with yet
    out = tracks.update(np.array([[4.0, 4.0, 0.8], [1.0, 0.12, 0.8]]), 0.1)  # order changed; first person walks +y
    np.testing.assert_allclose(out[1, 3:], [0.0, a * 1.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(out[0, 3:], 0.0, atol=1e-12)
    out = tracks.update(np.array([[1.0, 0.24, 0.8], [-3.0, -3.0, 0.8]]), 0.2)  # a newcomer far from everyone: zero
    np.testing.assert_allclose(out[0, 3:], [0.0, (1 - a) * a * 1.2 + a * 1.2, 0.0], atol=1e-12)
    np.testing.assert_array_equal(out[1, 3:], 0.0)


def test_the_taken_target_spread_loses_weight_where_the_camera_looked_and_saw_nothing():
    belief = TakenTargetBelief(CFG)
    anchor = np.array([2.0, 0.0, 0.7])
    pose = camera_pose(np.zeros(5), CFG.head)
    belief.update(seen=False, anchor=anchor, pose=pose, intrinsics=INTR, occluders=())
    points, w1 = belief.points.copy(), belief.weights.copy()
    # independently: the lattice's Gaussian weights, then the looked-at points times 1 - p(theta_T | V)
    r = np.hypot(points[:, 0] - anchor[0], points[:, 1] - anchor[1])
    sigma2 = CFG.motion.irrecoverable_sigma2
    prior = r * np.exp(-0.5 * r**2 / sigma2)
    looked = visible(points, pose, INTR, CFG.sensor, ())
    assert 0 < looked.sum() < len(points)
    post = prior * np.where(looked, 1 - CFG.context.observation_table[0][0], 1.0)
    np.testing.assert_allclose(w1, post / post.sum())
    belief.update(seen=True, anchor=anchor, pose=pose, intrinsics=INTR, occluders=())
    assert belief.points is None  # a sighting clears it


def test_the_summary_mixes_in_the_taken_target_with_the_disappearance_share():
    n = 4
    sight = np.array([[1, 1, 0, 0], [0, 0, 0, 0], [1, 1, 1, 1]], float)
    hit = np.array([[0.5] * 4, [0.0] * 4, [8.0] * 4])
    m = ActionModels(sight=sight, hit_time=hit, fail_time=np.array([2.0, 20.0, 10.0]), weights=np.full(n, 0.25),
                     carried_sight=1.0, carried_time=6.0, spread_sight=np.array([0.1, 0.0, 0.3]),
                     spread_time=np.array([1.9, 20.0, 9.5]))
    np.testing.assert_allclose(m.relocate, [0.5, 0.0, 1.0])
    np.testing.assert_allclose(m.duration, [0.5 * 0.5 + 0.5 * 2.0, 20.0, 8.0])
    b = np.array([0.5, 0.1, 0.4, 0.0])
    out = m.summary(b)
    np.testing.assert_allclose(out[Action.TRACK], 0.6 * np.array([0.5, 1.25]) + 0.4 * np.array([0.1, 1.9]))
    np.testing.assert_allclose(out[Action.SEARCH], 0.6 * np.array([0.0, 20.0]) + 0.4 * np.array([1.0, 6.0]))
    np.testing.assert_allclose(out[Action.ACTIVE_MOVE], 0.6 * np.array([1.0, 8.0]) + 0.4 * np.array([0.3, 9.5]))
