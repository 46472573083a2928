"""What the robot believes about itself: odometry drift, head encoder readings, and the ground truth
expressed in the frame it believes it is in."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsr_bridge.sim import REALISTIC, SimulatedHSR, WheelOdometry, load_world, odom_from_map
from hsr_bridge.sim.sensing import EncoderNoiseParams, OdometryNoiseParams
from tracker.config import TrackerConfig
from tracker.kinematics import look_at_angles
from tracker.types import Command, RobotConfiguration

CFG = TrackerConfig()


def drive_straight(params: OdometryNoiseParams, distance: float, runs: int, step: float = 0.01) -> np.ndarray:
    """(runs, 3) believed - true pose after driving ``distance`` along x in steps of ``step``."""
    out = np.empty((runs, 3))
    for i in range(runs):
        odo = WheelOdometry(params, np.zeros(3), np.random.default_rng(1000 + i))
        x = 0.0
        for _ in range(int(round(distance / step))):
            odo.step(np.array([x, 0.0, 0.0]), np.array([x + step, 0.0, 0.0]))
            x += step
        out[i] = odo.pose - (x, 0.0, 0.0)
    return out


def test_odometry_position_error_variance_grows_linearly_with_distance():
    a = 0.02
    params = OdometryNoiseParams(translation_noise=a)
    runs = 300
    msd = {}
    for d in (1.0, 4.0):
        e = drive_straight(params, d, runs)
        sq = (e[:, :2] ** 2).sum(axis=1)
        msd[d] = sq.mean()
        # E|e|^2 = 2 a^2 d; |e|^2 is 2 a^2 d times a chi-square with 2 degrees of freedom / 2 (relative std 1)
        assert msd[d] == pytest.approx(2 * a * a * d, rel=4.0 / math.sqrt(runs))
    assert msd[4.0] / msd[1.0] == pytest.approx(4.0, rel=4.0 * math.sqrt(2.0 / runs))


def test_a_scale_error_makes_the_robot_believe_it_went_farther():
    odo = WheelOdometry(OdometryNoiseParams(scale_error_std=0.05), np.zeros(3), np.random.default_rng(0))
    odo.step(np.zeros(3), np.array([2.0, 0.0, 0.0]))
    assert odo.pose[0] == pytest.approx(2.0 * (1.0 + odo.scale_error)) and odo.scale_error != 0.0
    assert odo.pose[1] == pytest.approx(0.0) and odo.distance == pytest.approx(2.0)


def test_exact_odometry_is_the_true_pose_and_the_odom_frame_the_map():
    odo = WheelOdometry(OdometryNoiseParams(), np.array([1.0, 2.0, 0.3]), np.random.default_rng(0))
    after = np.array([1.2, 2.1, 0.35])
    odo.step(np.array([1.0, 2.0, 0.3]), after)
    assert np.array_equal(odo.pose, after)
    assert np.array_equal(odom_from_map(after, odo.pose), np.eye(4))


def drifting_lab(**odometry) -> SimulatedHSR:
    """The static lab with large heading drift and exact everything else but odometry."""
    sensing = REALISTIC.with_overrides({
        "odometry": {"translation_noise": 0.02, "heading_noise_per_translation": 0.15, "heading_noise_per_rotation": 0.05, **odometry},
        "depth": {"noise_k": 0.0, "edge_dropout": 0.0},
        "encoders": {"offset_std_rad": 0.0, "noise_std_rad": 0.0, "resolution_rad": 0.0},
        "detector": {"recall_max": 1.0, "channel_p_good_to_bad": 0.0, "bbox_center_jitter": 0.0, "bbox_scale_std": 0.0,
                     "latency_frames": 0, "clutter_rate": 0.0, "target_as_object": 0.0, "lookalike_confusion": 0.0},
    })
    world = load_world("lab").with_robot_start(RobotConfiguration(-0.5, 0.6, 0.0, 0.0, 0.0))
    return SimulatedHSR(world, None, CFG, seed=3, sensing=sensing)


def test_truth_in_the_believed_frame_is_the_world_position_through_the_drifted_pose():
    sim = drifting_lab()
    errors = []
    for k in range(120):  # a sideways zig-zag in front of the table, head on the true target
        pan, tilt = look_at_angles(sim.robot.q, sim.state.target_center, CFG.head)
        sim.command(Command(vx=0.05, vy=0.25 * math.copysign(1.0, math.sin(0.08 * k)), pan=float(pan), tilt=float(tilt)))
        frame = sim.observe()
        gt = sim.ground_truth()
        qt, qb = gt.q_true.as_array(), frame.q.as_array()
        assert gt.q == gt.q_true and np.array_equal(qt, sim.robot.q)
        # the believed frame: a point fixed to the true base sits at the believed base
        rel = gt.target_position[:2] - qt[:2]
        c, s = math.cos(qb[2] - qt[2]), math.sin(qb[2] - qt[2])
        expected = np.array([qb[0] + c * rel[0] - s * rel[1], qb[1] + s * rel[0] + c * rel[1], gt.target_position[2]])
        assert np.allclose(gt.target_position_odom, expected, atol=1e-9)
        errors.append(float(np.hypot(*(qb[:2] - qt[:2]))))
        targets = frame.detections_of("target")
        if k > 60 and targets:
            # a noise-free detection is where the robot believes the target is, not where it is in the world
            pt = np.asarray(targets[0].point)
            assert np.linalg.norm(pt - gt.target_position_odom) < 0.08
    assert sim.sensors.odometry.distance > 2.0
    assert np.linalg.norm(gt.target_position_odom - gt.target_position) > 0.2  # the drift is large here
    assert np.linalg.norm(pt - gt.target_position) > 0.15
    assert max(errors[60:]) > max(errors[:20])


def test_drift_grows_with_distance_travelled_in_the_simulator():
    sq_short, sq_long = [], []
    for seed in range(12):
        sim = SimulatedHSR(load_world("open_space").with_robot_start(RobotConfiguration(-5.0, -4.0, 0.0, 0.0, 0.0)), None, CFG,
                           seed=seed)
        for k in range(240):  # 24 s of driving round a 2.4 m square-ish loop
            sim.command(Command(vx=0.3, wz=0.25))
            for _ in range(sim.steps_per_observe):
                sim.step_physics()
            if k == 30:
                sq_short.append(np.sum((sim.sensors.believed_base[:2] - sim.robot.q[:2]) ** 2))
        sq_long.append(np.sum((sim.sensors.believed_base[:2] - sim.robot.q[:2]) ** 2))
    assert np.mean(sq_long) > 4.0 * np.mean(sq_short)


def test_head_readings_settle_on_the_goal_while_the_joint_is_off_by_the_offset():
    sim = SimulatedHSR("lab", None, CFG, seed=6)  # realistic encoders
    enc = sim.sensors.encoders
    p = REALISTIC.encoders
    assert np.all(enc.offset != 0.0)
    readings = []
    for _ in range(40):
        sim.command(Command(pan=0.5, tilt=-0.2))
        readings.append(sim.observe().q.as_array()[3:5])
    settled = np.array(readings[-20:])
    tol = 4 * p.noise_std_rad + p.resolution_rad
    assert np.all(np.abs(settled - (0.5, -0.2)) <= tol)
    assert np.allclose(sim.robot.q[3:5], np.array([0.5, -0.2]) - enc.offset, atol=1e-9)
    # quantised readings: whole multiples of the encoder step
    steps = settled / p.resolution_rad
    assert np.allclose(steps, np.round(steps), atol=1e-6)


def test_exact_encoders_read_the_true_angles():
    sim = SimulatedHSR("lab", None, CFG, seed=6, sensing=REALISTIC.with_overrides({"encoders": EncoderNoiseParams().to_dict()}))
    sim.command(Command(pan=0.5, tilt=-0.2))
    for _ in range(20):
        frame = sim.observe()
    assert frame.q.pan == sim.robot.q[3] == pytest.approx(0.5) and frame.q.tilt == sim.robot.q[4]


def test_target_velocity_is_the_scripted_speed(tmp_path):
    from hsr_bridge.sim import load_scenario

    path = tmp_path / "slide.toml"
    path.write_text('name = "slide"\nworld = "lab"\nduration_s = 10.0\n[[events]]\nname = "m"\nwhen = { at_s = 0.5 }\n'
                    'do = "move_target"\nto = [1.7, 1.2, 0.845]\nspeed_mps = 0.4\n')
    sim = SimulatedHSR(None, load_scenario(path), CFG, seed=0)
    assert np.array_equal(sim.ground_truth().target_velocity, np.zeros(3))
    for _ in range(15):
        sim.observe()
    v = sim.ground_truth().target_velocity
    assert np.linalg.norm(v) == pytest.approx(0.4, rel=1e-6)
    assert v[1] > 0.39 and abs(v[2]) < 1e-9
