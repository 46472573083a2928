"""The ideal detector (the filter's own model, eq. 13 and 32) on the label image: occlusion, partial
visibility, rates, 3D points. Its parameters are the simulator's, not the tracker's SensorConfig."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hsr_bridge.sim import IdealDetectorParams, Lookalike, MovableBox, TargetSpec, World, ideal_recall_falloff, detect, visibility
from hsr_bridge.sim.camera import DepthCamera
from hsr_bridge.sim.geometry import Cylinder
from tracker.config import SensorConfig
from tracker.sensor import depth_coefficient as tracker_depth_coefficient
from tracker.types import CameraIntrinsics, RobotConfiguration

from test_sim_geometry import pose_looking

INTR = CameraIntrinsics.from_fov(320, 240, 58.0, 45.0)  # the bottle is ~7 px wide at 3 m
POSE = pose_looking((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
EXACT = IdealDetectorParams(p_d=1.0, p_e=0.0, point_noise_std_m=0.0)


def make_world(box_center, box_size=(0.2, 0.3, 0.6), target=(3.0, 0.0, 1.0)) -> World:
    return World(name="t", bounds=(-5.0, 5.0, -5.0, 5.0), statics=(),
                 movables=(MovableBox("blocker", box_center, box_size, (200, 150, 60)),),
                 targets=(TargetSpec(position=target),), people=(), robot_start=RobotConfiguration())


def render(world: World, d_max: float = 10.0):
    cam = DepthCamera(INTR, d_min=0.3, d_max=d_max)
    return cam.render(POSE, world.primitives(), world.num_ids)


def run_detect(world, r, params=EXACT, seed=0):
    return detect(r, world.instances, POSE, INTR, params, np.random.default_rng(seed))


def test_unoccluded_target_detection_bbox_and_point():
    world = make_world(box_center=(2.0, 2.0, 1.0))  # box far to the side, out of view
    r = render(world)
    dets = run_detect(world, r)
    (tgt,) = [d for d in dets if d.label == "target"]
    # bbox spans exactly the target pixels
    ys, xs = np.nonzero(r.labels == world.target_id)
    assert tgt.bbox == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    # bottle: 0.25 m tall at 3 m -> fy * 0.25 / ~2.97 rows
    assert abs((tgt.bbox[3] - tgt.bbox[1]) - INTR.fy * 0.25 / 2.965) <= 2
    # point: median depth (front surface, ~D - r) at the bbox centre -> within a radius of the centre
    assert np.linalg.norm(np.array(tgt.point) - np.array([3.0, 0.0, 1.0])) < 0.05
    assert not [d for d in dets if d.label == "object"]


def test_object_behind_another_is_not_detected():
    world = make_world(box_center=(2.0, 0.0, 1.0))  # box 1 m in front of the bottle, covering it
    r = render(world)
    assert visibility(r, world.target_id).visible_pixels == 0
    assert visibility(r, world.target_id).projected_pixels > 100  # it is in the FOV, just hidden
    dets = run_detect(world, r)
    assert [d.label for d in dets] == ["object"]


def test_partially_hidden_target_has_a_smaller_bbox():
    free = make_world(box_center=(2.0, 3.0, 1.0))
    full = [d for d in run_detect(free, render(free)) if d.label == "target"][0]
    # a box whose edge lies on the line of sight to the bottle's axis hides its left half (+y side)
    half = make_world(box_center=(2.0, 0.15, 1.0), box_size=(0.2, 0.3, 0.6))
    r = render(half)
    vis = visibility(r, half.target_id)
    assert 0.3 < vis.fraction < 0.7
    part = [d for d in run_detect(half, r) if d.label == "target"][0]
    w_full, w_part = full.bbox[2] - full.bbox[0], part.bbox[2] - part.bbox[0]
    assert w_part < w_full
    assert part.bbox[2] == full.bbox[2] and part.bbox[0] > full.bbox[0]  # the right edge is still visible
    assert part.bbox[1] == full.bbox[1] and part.bbox[3] == full.bbox[3]


def test_mostly_hidden_target_falls_below_the_visibility_threshold():
    world = make_world(box_center=(2.0, 0.137, 1.0), box_size=(0.2, 0.3, 0.6))  # leaves one sliver column
    r = render(world)
    vis = visibility(r, world.target_id)
    assert 0 < vis.fraction < 0.2
    assert not [d for d in run_detect(world, r, params=replace(EXACT, min_visible_fraction=0.2)) if d.label == "target"]
    # with the threshold lowered it is reported again
    assert [d for d in run_detect(world, r, params=replace(EXACT, min_visible_fraction=0.0, min_visible_pixels=1)) if d.label == "target"]


def test_detection_rate_is_p_d_times_the_depth_coefficient():
    world = make_world(box_center=(2.0, 3.0, 1.0), target=(3.0, 0.0, 1.0))
    params = replace(EXACT, p_d=0.9, recognition_range_m=3.5, depth_slope=2.0)
    r = render(world, d_max=3.5)
    patch_depth = np.nanmedian(r.depth[r.labels == world.target_id])
    expected = 0.9 * float(ideal_recall_falloff(patch_depth, 3.5, 2.0))
    # the same xi(d) as the filter's eq. 32, evaluated with the simulator's own numbers
    assert expected == pytest.approx(0.9 * float(tracker_depth_coefficient(patch_depth, SensorConfig(d_max=3.5, depth_slope=2.0))))
    assert 0.5 < expected < 0.8  # the coefficient matters at 3 m with d_max = 3.5 m
    rng = np.random.default_rng(1)
    n = 3000
    hits = sum(any(d.label == "target" for d in detect(r, world.instances, POSE, INTR, params, rng)) for _ in range(n))
    assert abs(hits / n - expected) < 4 * np.sqrt(expected * (1 - expected) / n)


def test_false_positives_appear_at_rate_p_e_when_the_target_is_not_seen():
    world = make_world(box_center=(2.0, 0.0, 1.0), box_size=(0.2, 20.0, 20.0))  # a wall of box fills the view
    r = render(world)
    assert np.isfinite(r.depth).all()
    rng = np.random.default_rng(2)
    n = 1500
    fp = [d for _ in range(n) for d in detect(r, world.instances, POSE, INTR, replace(EXACT, p_e=0.2), rng) if d.label == "target"]
    assert abs(len(fp) / n - 0.2) < 4 * np.sqrt(0.16 / n)  # +/- 0.041
    # each false positive sits on the wall at x = 1.9
    assert all(abs(d.point[0] - 1.9) < 1e-6 for d in fp)


def test_point_noise_has_the_configured_spread():
    world = make_world(box_center=(2.0, 3.0, 1.0))
    r = render(world)
    rng = np.random.default_rng(3)
    pts = np.array([d.point for _ in range(800) for d in detect(r, world.instances, POSE, INTR,
                                                                    replace(EXACT, point_noise_std_m=0.05), rng) if d.label == "target"])
    assert len(pts) == 800
    assert np.std(pts, axis=0) == pytest.approx([0.05, 0.05, 0.05], rel=0.15)


def test_the_ideal_detector_never_reports_a_lookalike():
    # a look-alike bottle beside the target, both in full view: only the target is reported
    world = replace(make_world(box_center=(2.0, 3.0, 1.0)),
                    lookalikes=(Lookalike("bottle_2", Cylinder((3.0, 0.4, 1.0), 0.035, 0.25), (40, 130, 205)),))
    r = render(world)
    assert visibility(r, world.first_lookalike_id).visible_pixels > 20
    dets = run_detect(world, r)
    assert [d.label for d in dets] == ["target"]
    assert abs(dets[0].point[1]) < 0.05
