"""The realistic detector: bursty misses, recall against size, occlusion and truncation, look-alikes,
label confusion, box noise, clutter, and latency in the simulator."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hsr_bridge.sim import (REALISTIC, Lookalike, MovableBox, RealisticDetector, SimulatedHSR, TargetSpec, TwoStateChannel, World,
                            load_scenario)
from hsr_bridge.sim.camera import DepthCamera
from hsr_bridge.sim.geometry import Cylinder
from hsr_bridge.sim.realistic_detector import ramp
from hsr_bridge.sim.sensing import stream
from tracker.config import TrackerConfig
from tracker.types import CameraIntrinsics, RobotConfiguration

from test_sim_geometry import pose_looking

INTR = CameraIntrinsics.from_fov(320, 240, 58.0, 45.0)
EYE = (0.0, 0.0, 1.0)
POSE = pose_looking(EYE, (1.0, 0.0, 0.0))
# A detector that always finds a large, fully visible object and does nothing else, to switch
# on one effect at a time.
PLAIN = replace(REALISTIC.detector, recall_max=1.0, channel_p_good_to_bad=0.0, size_half_recall_px=1.0, size_recall_width_px=0.01,
                target_as_object=0.0, lookalike_confusion=0.0, clutter_rate=0.0, bbox_center_jitter=0.0, bbox_scale_std=0.0,
                score_noise_std=0.0)


def world_with(target=(3.0, 0.0, 1.0), box=None, lookalikes=()) -> World:
    movables = () if box is None else (MovableBox("blocker", box[0], box[1], (200, 150, 60)),)
    return World(name="t", bounds=(-9.0, 9.0, -9.0, 9.0), statics=(), movables=movables, targets=(TargetSpec(position=target),),
                 people=(), robot_start=RobotConfiguration(), lookalikes=tuple(lookalikes))


def render(world: World, pose=POSE):
    return DepthCamera(INTR, d_min=0.3, d_max=10.0).render(pose, world.primitives(), world.num_ids)


def detector(world: World, params, seed: int = 0) -> RealisticDetector:
    return RealisticDetector(world, INTR, params, detect_rng=stream(seed, "detector"), channel_rng=stream(seed, "detector_channel"),
                             box_rng=stream(seed, "detector_boxes"), clutter_rng=stream(seed, "detector_clutter"))


def target_hits(world, params, frames: int, pose=POSE, seed: int = 0) -> np.ndarray:
    """(frames,) bool: a detection labelled "target" near the true target in each frame."""
    r = render(world, pose)
    det = detector(world, params, seed)
    truth = np.asarray(world.target.position)
    return np.array([any(d.label == "target" and np.linalg.norm(np.asarray(d.point) - truth) < 0.2
                         for d in det.detect(r, r.depth, pose)) for _ in range(frames)])


def run_lengths(flags: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in a 1-D bool array, without runs touching either end."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(padded) == 1)
    ends = np.flatnonzero(np.diff(padded) == -1)
    keep = (starts > 0) & (ends < len(flags))
    return (ends - starts)[keep]


def within(observed: float, expected: float, se: float, k: float = 4.0) -> bool:
    return abs(observed - expected) <= k * se


def test_two_state_channel_spells_and_shares_match_the_chain():
    p_on, p_off = np.array([0.05, 0.2]), np.array([0.5, 0.1])
    ch = TwoStateChannel(2, p_on, p_off, np.random.default_rng(3))
    states = np.array([ch.step() for _ in range(40000)])
    for i in range(2):
        share = p_on[i] / (p_on[i] + p_off[i])
        rho = 1.0 - p_on[i] - p_off[i]  # lag-one autocorrelation of the chain
        se = math.sqrt(share * (1 - share) / len(states) * (1 + rho) / (1 - rho))
        assert within(states[:, i].mean(), share, se)
        spells = run_lengths(states[:, i])
        assert within(spells.mean(), 1.0 / p_off[i], math.sqrt((1 - p_off[i]) / p_off[i] ** 2 / len(spells)))


def test_misses_come_in_bursts_of_the_gilbert_elliott_mean_length():
    p_gb, p_bg = 0.1, 0.25
    params = replace(PLAIN, channel_p_good_to_bad=p_gb, channel_p_bad_to_good=p_bg, recall_bad=0.0)
    world = world_with()
    hits = target_hits(world, params, 12000)
    misses = ~hits
    runs = run_lengths(misses)
    # a miss run is a bad spell: geometric with mean 1 / p_bg; its standard error from the sample size
    se = math.sqrt((1 - p_bg) / p_bg ** 2 / len(runs))
    assert len(runs) > 500
    assert within(runs.mean(), 1.0 / p_bg, se)
    # the share of misses is the stationary bad share, and misses follow misses (not independent)
    share = p_gb / (p_gb + p_bg)
    assert within(misses.mean(), share, math.sqrt(share * (1 - share) / len(misses) * (1 + 0.65) / (1 - 0.65)))
    after_miss = misses[1:][misses[:-1]].mean()
    assert within(after_miss, 1.0 - p_bg, math.sqrt(p_bg * (1 - p_bg) / misses[:-1].sum()))


def apparent_height_px(world: World, r) -> float:
    """The documented apparent height: H fy_det / z, fy_det in the 480-row detector image."""
    z = float(np.median(r.hit_t[r.labels == world.target_id]))
    return world.target.height * INTR.fy * REALISTIC.detector.detector_image_height_px / INTR.height / z


def test_recall_falls_with_distance_through_apparent_size():
    params = replace(PLAIN, recall_max=0.9, size_half_recall_px=24.0, size_recall_width_px=6.0)
    rates = {}
    for dist in (2.0, 7.0):
        world = world_with(target=(dist, 0.0, 1.0))
        h = apparent_height_px(world, render(world))
        expected = 0.9 / (1.0 + math.exp(-(h - 24.0) / 6.0))
        n = 2500
        rates[dist] = target_hits(world, params, n).mean()
        assert within(rates[dist], expected, math.sqrt(expected * (1 - expected) / n)), (dist, h)
    assert rates[7.0] < rates[2.0] - 0.3


def test_recall_falls_with_partial_visibility():
    # a box edge on the line of sight hides part of the bottle (as in test_sim_detector)
    half = world_with(box=((2.0, 0.15, 1.0), (0.2, 0.3, 0.6)))
    r = render(half)
    f = (r.labels == half.target_id).sum() / r.projected[half.target_id]
    assert 0.3 < f < 0.6
    expected = float(ramp(f, PLAIN.min_visible_fraction, PLAIN.full_visible_fraction))
    n = 2500
    assert within(target_hits(half, PLAIN, n).mean(), expected, math.sqrt(expected * (1 - expected) / n))
    sliver = world_with(box=((2.0, 0.137, 1.0), (0.2, 0.3, 0.6)))  # less than 20 % visible: never
    assert not target_hits(sliver, PLAIN, 300).any()


@pytest.mark.parametrize("yaw_deg, lo, hi", [(28.7, 0.6, 0.8), (29.2, 0.0, 0.5), (20.0, 0.99, 1.01)])
def test_recall_falls_with_truncation_at_the_image_border(yaw_deg, lo, hi):
    world = world_with()
    yaw = math.radians(yaw_deg)  # look left of the target: it slides to the right border
    pose = pose_looking(EYE, (math.cos(yaw), math.sin(yaw), 0.0))
    r = render(world, pose)
    u_lo, u_hi, v_lo, v_hi = r.extents[world.target_id]
    inside = (min(u_hi, INTR.width) - max(u_lo, 0.0)) / (u_hi - u_lo)
    assert lo <= inside <= hi
    expected = float(ramp(inside, PLAIN.min_in_image_fraction, PLAIN.full_in_image_fraction))
    n = 1500
    rate = target_hits(world, PLAIN, n, pose=pose).mean()
    assert within(rate, expected, max(math.sqrt(expected * (1 - expected) / n), 1e-9))


def test_lookalikes_are_taken_for_the_target_for_their_share_of_the_time():
    conf, mean_frames = 0.3, 4.0
    params = replace(PLAIN, lookalike_confusion=conf, confusion_mean_frames=mean_frames)
    twin = Lookalike("twin", Cylinder((3.0, -0.3, 1.0), 0.035, 0.25), (40, 130, 205), similarity=1.0)
    cousin = Lookalike("cousin", Cylinder((3.0, 0.4, 1.0), 0.035, 0.25), (60, 120, 200), similarity=0.5)
    world = world_with(target=(-3.0, 0.0, 1.0), lookalikes=(twin, cousin))  # the target is behind the camera
    r = render(world)
    det = detector(world, params, seed=5)
    labels = {"twin": [], "cousin": []}
    n = 6000
    for _ in range(n):
        dets = det.detect(r, r.depth, POSE)
        for name, y in (("twin", -0.3), ("cousin", 0.4)):
            (d,) = [d for d in dets if abs(d.point[1] - y) < 0.1]  # always detected: recall 1
            labels[name].append(d.label)
    for name, share in (("twin", conf), ("cousin", 0.5 * conf)):
        as_target = np.array(labels[name]) == "target"
        assert set(labels[name]) <= {"target", "object"}
        p_off = 1.0 / mean_frames
        rho = 1.0 - p_off / (1.0 - share)  # 1 - p_on - p_off
        assert within(as_target.mean(), share, math.sqrt(share * (1 - share) / n * (1 + rho) / (1 - rho))), name
        spells = run_lengths(as_target)
        assert within(spells.mean(), mean_frames, math.sqrt((1 - p_off) / p_off ** 2 / len(spells))), name


def test_a_detected_target_is_sometimes_labelled_object():
    params = replace(PLAIN, target_as_object=0.2)
    world = world_with()
    r = render(world)
    det = detector(world, params, seed=2)
    n = 2000
    labels = [next(d.label for d in det.detect(r, r.depth, POSE) if abs(d.point[1]) < 0.1) for _ in range(n)]
    share = np.mean(np.array(labels) == "object")
    assert within(share, 0.2, math.sqrt(0.16 / n))


def test_boxes_jitter_and_scale_by_their_parameters():
    params = replace(PLAIN, bbox_center_jitter=0.1, bbox_scale_std=0.1)
    world = world_with(target=(1.5, 0.0, 1.0))
    r = render(world)
    ys, xs = np.nonzero(r.labels == world.target_id)
    u0, u1, v0, v1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    det = detector(world, params, seed=3)
    boxes = np.array([det.detect(r, r.depth, POSE)[0].bbox for _ in range(1500)])
    assert np.all(boxes[:, 1] > 0) and np.all(boxes[:, 3] < INTR.height)  # never clipped here
    w, h = u1 - u0, v1 - v0
    cu = (0.5 * (boxes[:, 0] + boxes[:, 2]) - 0.5 * (u0 + u1)) / w
    scale_h = np.log((boxes[:, 3] - boxes[:, 1]) / h)
    assert np.std(cu) == pytest.approx(0.1, rel=0.12)
    assert np.std(scale_h) == pytest.approx(0.1, rel=0.12)
    assert abs(np.mean(cu)) < 0.02


def test_points_are_measured_depth_in_the_believed_camera_pose():
    world = world_with(target=(2.0, 0.0, 1.0))
    r = render(world)
    det = detector(world, PLAIN)
    (true_pt,) = [d.point for d in det.detect(r, r.depth, POSE) if d.label == "target"]
    believed = POSE.copy()
    believed[:3, 3] += (0.0, 1.0, 0.0)  # the robot thinks it is 1 m to the left
    (pt,) = [d.point for d in det.detect(r, r.depth, believed) if d.label == "target"]
    assert np.allclose(np.asarray(pt) - np.asarray(true_pt), (0.0, 1.0, 0.0))
    farther = r.depth + np.float32(0.5)  # a depth image measured 0.5 m farther: the point moves along the ray
    (far,) = [d.point for d in det.detect(r, farther, POSE) if d.label == "target"]
    assert far[0] - true_pt[0] == pytest.approx(0.5, abs=1e-3)


def test_clutter_appears_at_its_rate_with_target_sized_boxes():
    params = replace(PLAIN, clutter_rate=0.2)
    world = world_with(target=(-3.0, 0.0, 1.0), box=((2.0, 0.0, 1.0), (0.2, 20.0, 20.0)))  # a wall fills the view
    r = render(world)
    det = detector(world, params, seed=4)
    n = 1500
    fps = [d for _ in range(n) for d in det.detect(r, r.depth, POSE) if d.label == "target"]
    assert within(len(fps) / n, 0.2, math.sqrt(0.16 / n))
    assert all(abs(d.point[0] - 1.9) < 1e-5 for d in fps)  # on the wall
    widths = np.array([d.bbox[2] - d.bbox[0] for d in fps if 0 < d.bbox[0] and d.bbox[2] < INTR.width])
    assert np.median(widths) == pytest.approx(2 * world.target.radius * INTR.fx / 1.9, rel=0.2)


LATENCY_SCENARIO = """
name = "slide_target"
world = "lab"
duration_s = 20.0
[[events]]
name = "slide"
when = { at_s = 0.5 }
do = "move_target"
to = [1.7, 0.7, 0.845]
speed_mps = 0.5
[sensing]
profile = "realistic"
[sensing.detector]
latency_frames = 3
recall_max = 1.0
channel_p_good_to_bad = 0.0
size_half_recall_px = 1.0
size_recall_width_px = 0.01
target_as_object = 0.0
clutter_rate = 0.0
bbox_center_jitter = 0.0
bbox_scale_std = 0.0
[sensing.depth]
noise_k = 0.0
edge_dropout = 0.0
[sensing.encoders]
offset_std_rad = 0.0
noise_std_rad = 0.0
resolution_rad = 0.0
"""


def test_a_detection_reports_the_target_where_it_was_latency_frames_ago(tmp_path):
    path = tmp_path / "slide_target.toml"
    path.write_text(LATENCY_SCENARIO)
    sim = SimulatedHSR(None, load_scenario(path), TrackerConfig(), seed=0)
    assert sim.sensing.detector.latency_frames == 3
    truth, points = [], []
    for _ in range(25):  # a static robot, the target slides sideways at 0.5 m/s across the view
        frame = sim.observe()
        truth.append(sim.ground_truth().target_position_odom.copy())
        t = frame.detections_of("target")
        points.append(np.asarray(t[0].point) if t else None)
    assert points[:3] == [None, None, None]  # nothing has come out of the detector yet
    # frames after three frames of sliding (0.15 m at 0.5 m/s, across the line of sight: along y)
    moving = [k for k in range(3, 25) if points[k] is not None and truth[k][1] - truth[k - 3][1] > 0.12]
    assert len(moving) >= 8
    for k in moving:
        assert abs(points[k][1] - truth[k - 3][1]) < 0.02
        assert abs(points[k][1] - truth[k][1]) > 0.12
        assert np.linalg.norm(points[k] - truth[k - 3]) < 0.06  # the front surface, a radius from the centre
