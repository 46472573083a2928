"""Context features Theta (eq. 28-31): overlap ratio, depth drop, occluder point, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.config import ContextConfig, HeadChain
from tracker.features import FeatureExtractor, Features, overlap_ratio
from tracker.types import CameraIntrinsics, Detection, Frame, RobotConfiguration

INTR = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
Q = RobotConfiguration(1.0, 2.0, math.pi / 2, 0.0, 0.0)


def frame(t, detections=(), depth=None, q=Q):
    return Frame(t=t, q=q, intrinsics=INTR, detections=tuple(detections), depth=depth)


def test_overlap_ratio_is_the_analytic_area_ratio():
    target = (10.0, 10.0, 30.0, 50.0)  # 20 x 40 = 800 px^2
    # intersection u 20..30 (10) x v 10..30 (20) = 200 px^2 -> 0.25
    assert overlap_ratio((20.0, 0.0, 60.0, 30.0), target) == pytest.approx(0.25)
    assert overlap_ratio((0.0, 0.0, 100.0, 100.0), target) == pytest.approx(1.0)
    assert overlap_ratio((40.0, 0.0, 60.0, 30.0), target) == 0.0
    # ratio is relative to the target's area, not symmetric: 200 / (40*30)
    assert overlap_ratio(target, (20.0, 0.0, 60.0, 30.0)) == pytest.approx(200.0 / 1200.0)


def test_extractor_reports_overlap_against_the_previous_target_box():
    ex = FeatureExtractor(ContextConfig())
    ex.extract(frame(0.0, [Detection("target", (10, 10, 30, 50))]))
    f = ex.extract(frame(0.1, [Detection("object", (20, 0, 60, 30))]))
    assert f.overlap_ratio == pytest.approx(0.25)
    assert f.overlap  # 0.25 > lambda_or = 0.2 and no target
    assert not f.target and not f.human


def test_growing_box_then_vanishing_target_sets_theta_or():
    cfg = ContextConfig()
    ex = FeatureExtractor(cfg)
    target_box = (60.0, 40.0, 80.0, 80.0)  # 20 px wide
    occ_point = (1.2, 3.5, 0.8)
    ratios = []
    for k in range(5):  # object slides in from the left while the target is still detected
        obj = Detection("object", (0.0, 40.0, 62.0 + 2.0 * k, 80.0), point=occ_point)
        f = ex.extract(frame(0.1 * k, [Detection("target", target_box, point=(1.0, 4.0, 0.8)), obj]))
        assert f.target and not f.overlap  # a detected target is never "occluded"
        ratios.append(f.overlap_ratio)
    # eq. 28 compares with BB^i_{k-1}: nothing to compare with on the first frame
    assert ratios == pytest.approx([0.0, 4 / 20, 6 / 20, 8 / 20, 10 / 20])
    f = ex.extract(frame(0.5, [Detection("object", (0.0, 40.0, 75.0, 80.0), point=occ_point)]))
    assert not f.target
    assert f.overlap_ratio == pytest.approx(15 / 20)
    assert f.overlap and not f.depth_drop
    np.testing.assert_allclose(f.occluder_point, occ_point)
    np.testing.assert_allclose(f.as_array(), [0.0, 1.0, 0.0, 0.0])


def test_small_overlap_and_expired_memory_do_not_set_theta_or():
    cfg = ContextConfig(lambda_or=0.2, feature_memory_s=3.0)
    ex = FeatureExtractor(cfg)
    ex.extract(frame(0.0, [Detection("target", (60.0, 40.0, 80.0, 80.0))]))
    f = ex.extract(frame(0.1, [Detection("object", (0.0, 40.0, 63.0, 80.0))]))
    assert f.overlap_ratio == pytest.approx(0.15) and not f.overlap
    f = ex.extract(frame(3.2, [Detection("object", (0.0, 40.0, 80.0, 80.0))]))  # 3.2 s after the last sighting
    assert f.overlap_ratio == 0.0 and not f.overlap


def _depth(background, box=None, value=None):
    d = np.full((INTR.height, INTR.width), background, dtype=np.float32)
    if box is not None:
        u0, v0, u1, v1 = box
        d[v0:v1, u0:u1] = value
    return d


def test_depth_drop_of_one_metre_sets_theta_depth_and_back_projects_the_occluder():
    cfg = ContextConfig(lambda_depth=0.3, depth_window_s=1.0)
    ex = FeatureExtractor(cfg)
    box = (100, 20, 120, 40)
    for k in range(6):
        f = ex.extract(frame(0.1 * k, [Detection("target", box)], depth=_depth(4.0, box, 2.5)))
        assert f.target and not f.depth_drop
    # target gone; something 1 m nearer now fills its box (no detection of the occluder)
    f = ex.extract(frame(0.6, [], depth=_depth(4.0, box, 1.5)))
    assert not f.target and not f.overlap
    assert f.depth_drop_m == pytest.approx(1.0)
    assert f.depth_drop
    # hand computation: q = (1, 2, pi/2, 0, 0); base faces map +y, so optical z = +y, x = +x, y = -z.
    head = HeadChain()
    off = np.array(head.pan_joint_xyz) + np.array(head.tilt_joint_xyz) + np.array(head.camera_xyz)  # base frame
    cam = np.array([1.0 - off[1], 2.0 + off[0], off[2]])  # rotate by +90 deg about z
    z = 1.5
    xc = (110.0 - INTR.cx) / INTR.fx * z
    yc = (30.0 - INTR.cy) / INTR.fy * z
    expected = cam + z * np.array([0.0, 1.0, 0.0]) + xc * np.array([1.0, 0.0, 0.0]) + yc * np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(f.occluder_point, expected, atol=1e-9)


def test_depth_reference_is_the_window_median_of_target_depths():
    cfg = ContextConfig(lambda_depth=0.3, depth_window_s=0.35)
    ex = FeatureExtractor(cfg)
    box = (70, 50, 90, 70)
    for k, z in enumerate([9.0, 3.0, 3.2, 3.4, 3.6]):  # t = 0..0.4; window keeps t >= 0.05 -> median 3.3
        ex.extract(frame(0.1 * k, [Detection("target", box)], depth=_depth(5.0, box, z)))
    f = ex.extract(frame(0.5, [], depth=_depth(5.0, box, 3.1)))
    assert f.depth_drop_m == pytest.approx(3.3 - 3.1)
    assert not f.depth_drop  # 0.2 < lambda_depth


def test_a_fast_target_whose_box_filled_with_background_is_not_an_occluder_when_it_leaves():
    # While the target whisks away its box lags it and shows the wall behind for a few frames;
    # then the target is gone and the box shows what it stood in front of (1.40 m). A window mean
    # (1.43 x 7 and 3.68 x 3 -> 2.1 m) would call that a 0.7 m depth drop; the median does not.
    ex = FeatureExtractor(ContextConfig(lambda_depth=0.3, depth_window_s=1.0))
    box = (70, 50, 90, 70)
    for k, z in enumerate([1.43] * 7 + [3.68] * 3):
        ex.extract(frame(0.1 * k, [Detection("target", box)], depth=_depth(5.0, box, z)))
    f = ex.extract(frame(1.0, [], depth=_depth(5.0, box, 1.40)))
    assert f.depth_drop_m == pytest.approx(0.03) and not f.depth_drop
    # a real occluder 0.5 m in front of the target still is one
    f = ex.extract(frame(1.1, [], depth=_depth(5.0, box, 0.9)))
    assert f.depth_drop


def test_the_last_target_box_follows_the_camera_after_a_loss():
    # The target was seen at (1.0, 4.0, 0.8) from Q; the head then pans 0.3 rad left. The box is
    # carried to where that point projects now (computed here with the camera model), so an object
    # at the old pixels is not over the target's place, and one at the new pixels is.
    from tracker.kinematics import camera_pose, project, world_to_camera

    ex = FeatureExtractor(ContextConfig())
    point = np.array([1.0, 4.0, 0.8])
    u0, v0, z0 = (float(a[0]) for a in project(world_to_camera(point[None], camera_pose(Q)), INTR))
    box = (u0 - 10, v0 - 20, u0 + 10, v0 + 20)
    ex.extract(frame(0.0, [Detection("target", box, point=tuple(point))]))
    q2 = RobotConfiguration(Q.x, Q.y, Q.theta, 0.3, 0.0)
    u1, v1, z1 = (float(a[0]) for a in project(world_to_camera(point[None], camera_pose(q2)), INTR))
    assert abs(u1 - u0) > 25  # the pan moved the point well off its old box
    f = ex.extract(frame(0.1, [Detection("object", box)], q=q2))
    assert f.overlap_ratio == 0.0 and not f.overlap
    s = z0 / z1
    f = ex.extract(frame(0.2, [Detection("object", (u1 - 10 * s, v1 - 20 * s, u1 + 10 * s, v1 + 20 * s))], q=q2))
    assert f.overlap_ratio == pytest.approx(1.0) and f.overlap
    # turned away so far that the point is behind the camera: no evidence either way
    f = ex.extract(frame(0.3, [Detection("object", (0, 0, 160, 120))], q=RobotConfiguration(Q.x, Q.y, Q.theta + math.pi, 0.0, 0.0)))
    assert f.overlap_ratio == 0.0 and not f.overlap


def test_people_best_target_and_bad_input_are_handled_without_raising():
    ex = FeatureExtractor(ContextConfig())
    dets = [
        Detection("target", (10, 10, 20, 20), score=0.4, point=(1.0, 0.0, 0.5)),
        Detection("target", (30, 30, 40, 40), score=0.9, point=(2.0, 0.0, 0.5)),
        Detection("object", (500, 500, 600, 600)),  # outside the 160x120 image
        Detection("person", (100, 0, 140, 110), point=(3.0, 1.0, 0.9)),
        Detection("person", (0, 0, 30, 110)),  # no point: counted as human, no position
    ]
    depth = np.full((INTR.height, INTR.width), 2.0, dtype=np.float32)
    depth[0, :4] = [np.inf, -1.0, 0.0, np.nan]
    f = ex.extract(frame(0.0, dets, depth=depth))
    assert f.target and f.human
    np.testing.assert_allclose(f.target_point, (2.0, 0.0, 0.5))
    assert f.target_bbox == (30.0, 30.0, 40.0, 40.0)
    np.testing.assert_allclose(f.people, [[3.0, 1.0, 0.9]])
    dropped = [r for r in f.rejected if r.startswith("detection")]
    assert len(dropped) == 1 and "outside the 160x120 image" in dropped[0]
    assert any("3 infinite, zero or negative pixels" in r for r in f.rejected)


def test_reset_forgets_the_last_target_box():
    ex = FeatureExtractor(ContextConfig())
    ex.extract(frame(0.0, [Detection("target", (60.0, 40.0, 80.0, 80.0))]))
    f = ex.extract(frame(0.2, [Detection("object", (0.0, 40.0, 80.0, 80.0))]))
    assert f.overlap_ratio == pytest.approx(1.0) and f.overlap
    ex.reset()
    f = ex.extract(frame(0.3, [Detection("object", (0.0, 40.0, 80.0, 80.0))]))
    assert f.overlap_ratio == 0.0 and not f.overlap


def test_features_as_array_order():
    f = Features(target=True, overlap=False, depth_drop=True, human=True)
    np.testing.assert_array_equal(f.as_array(), [1.0, 0.0, 1.0, 1.0])
