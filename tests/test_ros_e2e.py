"""The ROS 2 bridge over real rclpy/DDS.

In-process: malformed messages are dropped with a rate-limited warning and never crash the
node; synchronised messages become a Frame; commands go out clamped, at >= 10 Hz while moving,
and stop. Two processes: ``activetrack fake-hsr`` runs the occlusion scenario and
``activetrack run --ros --no-dashboard --log`` tracks through it; the test reads the agent's run
log and the fake HSR's report.

Every test runs on a test-unique ROS_DOMAIN_ID with discovery limited to this machine.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

pytestmark = pytest.mark.ros

DOMAIN_ID = str(1 + os.getpid() % 100)
ROS_ENV = {"ROS_DOMAIN_ID": DOMAIN_ID, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOCALHOST_ONLY": "1"}
os.environ.update({k: v for k, v in ROS_ENV.items() if k != "ROS_LOCALHOST_ONLY"})  # Jazzy warns on LOCALHOST_ONLY

import rclpy  # noqa: E402  (after the environment is set)
from geometry_msgs.msg import Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from hsr_bridge.detectors import ColorConfig, DetectorConfig  # noqa: E402
from hsr_bridge.ros.decoding import encode_depth_16uc1, encode_image, quaternion_from_yaw  # noqa: E402
from hsr_bridge.ros.params import params_from_dict  # noqa: E402
from hsr_bridge.ros.ros_robot import RosRobot  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.types import Command  # noqa: E402
from processes import activetrack  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def stamp(msg, t: float, frame: str = "") -> None:
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))
    msg.header.frame_id = frame


def odom_msg(t, x, y, yaw):
    m = Odometry()
    stamp(m, t, "odom")
    m.pose.pose.position.x, m.pose.pose.position.y = float(x), float(y)
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z, m.pose.pose.orientation.w = qx, qy, qz, qw
    return m


def joints_msg(t, names, positions):
    m = JointState()
    stamp(m, t)
    m.name, m.position = list(names), [float(p) for p in positions]
    return m


def info_msg(t, w, h, fx, cx, cy):
    m = CameraInfo()
    stamp(m, t, "head_rgbd_sensor_rgb_frame")
    m.width, m.height = w, h
    m.k = [fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0]
    return m


def rgb_msg(t, rgb):
    m = Image()
    stamp(m, t, "head_rgbd_sensor_rgb_frame")
    return encode_image(m, rgb, "rgb8")


def depth_msg(t, depth):
    m = Image()
    stamp(m, t, "head_rgbd_sensor_rgb_frame")
    return encode_depth_16uc1(m, depth)


def make_robot(**kw) -> RosRobot:
    params = params_from_dict({"node_name": f"activetrack_test_{os.getpid()}", "liveness": {"warn_period_s": 30.0},
                               "resize_to_config": False, "topics": {"scan": ""}, **kw})
    det = DetectorConfig(kind="color", color=ColorConfig(target_hsv=((95, 150, 40), (110, 255, 255)), person_hsv=(), object_hsv=()))
    params = dataclasses.replace(params, detector=det)
    return RosRobot(params, TrackerConfig(), spin=False)


# -- bad input: dropped, rate-limited warning, no crash -------------------------------------------

def test_malformed_messages_are_dropped_with_rate_limited_warnings(ros):
    robot = make_robot()
    try:
        warned = []
        robot._warnings._emit = warned.append
        bad_rgb = []
        m = rgb_msg(1.0, np.zeros((4, 4, 3), np.uint8))
        m.step = 5  # wrong step (< 4 * 3)
        bad_rgb.append(m)
        m = rgb_msg(1.0, np.zeros((4, 4, 3), np.uint8))
        m.encoding = "yuv422"  # unknown encoding
        bad_rgb.append(m)
        m = rgb_msg(1.0, np.zeros((4, 4, 3), np.uint8))
        m.data = bytes(20)  # truncated
        bad_rgb.append(m)
        for msg in bad_rgb:
            robot._guarded("rgb", robot._on_rgb, msg)
        robot._guarded("odometry", robot._on_odometry, odom_msg(1.0, float("nan"), 0.0, 0.0))
        robot._guarded("odometry", robot._on_odometry, odom_msg(1.0, 0.0, float("inf"), 0.0))
        for _ in range(5):
            robot._guarded("joint_states", robot._on_joint_state, joints_msg(1.0, ["arm_lift_joint"], [0.1]))
        assert robot.drops == {"rgb": 3, "odometry": 2, "joint_states": 5}
        # one warning per kind within the period, however many messages were dropped
        assert sorted(robot._warnings.emitted.items()) == [("joint_states", 1), ("odometry", 1), ("rgb", 1)]
        assert any("step" in w for w in warned) and any("head_pan_joint" in w for w in warned)
        assert any("non-finite" in w for w in warned)
        assert robot.observe() is None  # nothing valid arrived: no frame, and no NaN anywhere
        st = robot.topic_status()
        assert st["rgb"].messages == 0 and st["rgb"].dropped == 3
    finally:
        robot.close()


def test_valid_messages_are_synchronised_into_a_frame(ros):
    robot = make_robot()
    try:
        w, h = 160, 120
        rgb = np.full((h, w, 3), 128, np.uint8)
        rgb[50:70, 100:110] = (30, 140, 220)
        depth = np.full((h, w), 3.0, np.float32)
        depth[50:70, 100:110] = 2.0
        t = 100.0
        robot._guarded("odometry", robot._on_odometry, odom_msg(t - 0.05, 1.0, 2.0, 0.5))
        robot._guarded("odometry", robot._on_odometry, odom_msg(t + 0.05, 1.2, 2.0, 0.7))
        robot._guarded("joint_states", robot._on_joint_state, joints_msg(t, ["head_tilt_joint", "head_pan_joint"], [-0.2, 0.3]))
        robot._guarded("rgb_info", robot._on_rgb_info, info_msg(t, w, h, 150.0, 0.0, 0.0))  # Gazebo's cx = cy = 0
        robot._guarded("rgb", robot._on_rgb, rgb_msg(t, rgb))
        robot._guarded("depth", robot._on_depth, depth_msg(t + 0.01, depth))  # within the 0.05 s slop
        frame = robot.observe()
        assert frame is not None and robot.drops == {}
        assert robot.time_origin == math.floor(t - 0.05)  # the first stamp's whole second
        assert frame.t == pytest.approx(t - robot.time_origin)
        # odometry interpolated half-way, head joints by name
        np.testing.assert_allclose(frame.q.as_array(), [1.1, 2.0, 0.6, 0.3, -0.2], atol=1e-9)
        assert (frame.intrinsics.cx, frame.intrinsics.cy) == (80.0, 60.0)
        assert frame.depth[60, 105] == pytest.approx(2.0) and frame.depth[0, 0] == pytest.approx(3.0)
        (det,) = frame.detections
        assert det.label == "target" and det.bbox == (100.0, 50.0, 110.0, 70.0)
        assert robot.observe() is None  # the same image is not returned twice
        # a depth image outside the slop gives no frame
        robot._guarded("rgb", robot._on_rgb, rgb_msg(t + 1.0, rgb))
        robot._guarded("depth", robot._on_depth, depth_msg(t + 1.2, depth))
        assert robot.observe() is None
    finally:
        robot.close()


# -- commands over DDS ---------------------------------------------------------------------------

def test_commands_are_clamped_republished_at_rate_and_stopped(ros):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    robot = RosRobot(params_from_dict({"node_name": f"activetrack_cmd_{os.getpid()}", "detector": {"kind": "none"},
                                       "command": {"rate_hz": 20.0, "hold_s": 0.4}}), TrackerConfig())
    listener = rclpy.create_node(f"listener_{os.getpid()}")
    twists: list[tuple[float, float, float, float]] = []
    heads: list[JointTrajectory] = []
    # subscribe the way the HSR's base does (SensorDataQoS) and its trajectory controller (reliable)
    listener.create_subscription(Twist, "/omni_base_controller/cmd_vel", lambda m: twists.append((time.monotonic(), m.linear.x, m.linear.y, m.angular.z)), qos_profile_sensor_data)
    listener.create_subscription(JointTrajectory, "/head_trajectory_controller/joint_trajectory", heads.append, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(listener)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and (listener.count_publishers("/omni_base_controller/cmd_vel") == 0
                                                or robot.node.count_subscribers("/head_trajectory_controller/joint_trajectory") == 0):
            ex.spin_once(timeout_sec=0.05)
        # odometry must be fresh or the base is held stopped
        robot._guarded("odometry", robot._on_odometry, odom_msg(5.0, 0.0, 0.0, 0.0))
        time.sleep(0.5)  # discovery settles
        robot._guarded("odometry", robot._on_odometry, odom_msg(5.5, 0.0, 0.0, 0.0))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            robot.command(Command(vx=1.0, vy=0.0, wz=-2.0, pan=3.0, tilt=-0.3))
            robot._guarded("odometry", robot._on_odometry, odom_msg(6.0 + time.monotonic() - t0, 0.0, 0.0, 0.0))
            ex.spin_once(timeout_sec=0.05)
        moving_end = time.monotonic()
        while time.monotonic() - moving_end < 1.5:  # no more commands: hold_s runs out, zeros, then silence
            robot._guarded("odometry", robot._on_odometry, odom_msg(7.0 + time.monotonic() - moving_end, 0.0, 0.0, 0.0))
            ex.spin_once(timeout_sec=0.05)
        moving = [tw for tw in twists if tw[0] < moving_end and (tw[1] or tw[3])]
        assert len(moving) >= 8, f"only {len(moving)} moving twists in ~1 s"
        lim = TrackerConfig().limits
        assert max(abs(tw[1]) for tw in moving) == pytest.approx(lim.base_linear_velocity)
        assert min(tw[3] for tw in moving) == pytest.approx(-lim.base_angular_velocity)
        gaps = np.diff([tw[0] for tw in moving[2:]])
        assert np.median(gaps) <= 0.1  # >= 10 Hz while moving
        after = [tw for tw in twists if tw[0] > moving_end + 0.6]
        assert after == [] or all(tw[1:] == (0.0, 0.0, 0.0) for tw in after)
        assert twists[-1][1:] == (0.0, 0.0, 0.0)  # the last word is a stop
        assert heads, "no head trajectory received"
        assert list(heads[-1].joint_names) == ["head_pan_joint", "head_tilt_joint"]
        assert list(heads[-1].points[-1].positions) == pytest.approx([lim.pan_max, -0.3])
        assert len(heads) <= 3  # an unchanged goal is not resent every cycle
    finally:
        robot.close()
        listener.destroy_node()


def test_the_robot_path_clamps_with_the_safety_layers_one_clamp(ros):
    """Out-of-limit commands leave RosRobot exactly as the agent's SafetyLayer would send them."""
    from tracker.safety import SafetyLayer

    robot = make_robot()
    rate = robot.params.command.rate_hz
    # A safety layer whose nominal cycle is the publisher's period: the same dt on both paths.
    layer = SafetyLayer(TrackerConfig().replace(camera__perception_rate=rate))
    twists, heads = [], []
    robot._cmd_pub = NS(publish=lambda m: twists.append((m.linear.x, m.linear.y, m.angular.z)))
    robot._head_pub = NS(publish=lambda m: heads.append(list(m.points[-1].positions)))
    lim = robot.config.limits
    try:
        robot._guarded("odometry", robot._on_odometry, odom_msg(5.0, 0.0, 0.0, 0.0))
        wanted = Command(vx=1.0, vy=-0.5, wz=-2.0, pan=3.0, tilt=-2.0)
        robot.command(wanted)
        for _ in range(12):
            robot._publish_twist()
        expected = [layer.filter(Command(vx=wanted.vx, vy=wanted.vy, wz=wanted.wz), t=k / rate, q=np.zeros(5))[0]
                    for k in range(12)]
        assert twists == [pytest.approx((c.vx, c.vy, c.wz), rel=1e-12, abs=1e-15) for c in expected]
        assert math.hypot(*twists[-1][:2]) == pytest.approx(lim.base_linear_velocity) and twists[-1][2] == -lim.base_angular_velocity
        assert heads == [[lim.pan_max, lim.tilt_min]]  # clipped, not wrapped (3.0 - 2 pi would be inside)
        # Stopping is never delayed: a zero linear part goes out at once, as from the safety layer.
        robot.command(Command(wz=-0.5))
        robot._publish_twist()
        assert twists[-1] == (0.0, 0.0, -0.5)
    finally:
        robot.close()


# -- two processes over DDS ------------------------------------------------------------------------

def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_ENV)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _relocated(log: Path) -> list:
    from hsr_bridge.runlog import read_run, records_for_metrics
    from tracker.metrics import compute_metrics

    run = read_run(log)  # also reads a log that is still being written
    m = compute_metrics(records_for_metrics(run))
    return [e for e in m.loss_events if e.relocated]


def test_agent_tracks_through_occlusion_against_fake_hsr_over_dds(tmp_path):
    """The occlusion scenario (seed 4) over DDS: the box hides the target after ~5 s of tracking; the agent
    (colour detector on the rendered RGB) must find it again. The agent runs for up to the scenario's
    60 s and is stopped (Ctrl+C) as soon as its log shows the re-location."""
    from hsr_bridge.runlog import read_run, records_for_metrics
    from tracker.metrics import compute_metrics

    log = tmp_path / "run.mcap"
    report = tmp_path / "fake.json"
    env = _env()
    fake = subprocess.Popen(activetrack("fake-hsr", "--world", "lab", "--scenario", "occlusion", "--seed", "4", "--report", str(report),
                                 "--wait-for-subscriber"),
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    agent = subprocess.Popen(activetrack("run", "--ros", "--params", str(REPO / "assets" / "fake_hsr_params.yaml"), "--world", "lab",
                                  "--no-dashboard", "--log", str(log), "--duration", "60", "--seed", "4", "--autostart"),
                             cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 85.0
        while agent.poll() is None and time.monotonic() < deadline:
            time.sleep(2.0)
            if log.exists() and log.stat().st_size > 0 and _relocated(log):
                time.sleep(1.0)  # a few more cycles after the re-location
                agent.send_signal(signal.SIGINT)
                break
        try:
            agent_out, agent_err = agent.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            agent.kill()
            agent_out, agent_err = agent.communicate()
    finally:
        if agent.poll() is None:
            agent.kill()
        fake.send_signal(signal.SIGINT)
        try:
            fake.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            fake.kill()
            fake.communicate()
    assert agent.returncode == 0, agent_out + agent_err
    assert "live topics:" in agent_out and "/head_rgbd_sensor/rgb/image_rect_color" in agent_out, agent_out
    run = read_run(log)
    assert not run.truncated, run.error  # Ctrl+C closed the log properly
    assert len(run.snapshots) >= 100, f"only {len(run.snapshots)} cycles logged"
    assert len(run.ground_truth) == len(run.snapshots)  # the truth came over the debug topic, every cycle
    records = records_for_metrics(run)
    m = compute_metrics(records)
    # the occlusion happened (the target was truly hidden for a while) ...
    hidden = [r for r in records if r.truth_visible is False]
    assert len(hidden) >= 10, "the box never hid the target"
    # ... and afterwards the agent re-located it: a loss event ended with the estimate near the truth
    relocated = [e for e in m.loss_events if e.relocated]
    assert relocated, f"never re-located: {m.loss_events}\n{agent_out[-2000:]}"
    # commands arrived at the fake HSR (its own count), and the base actually moved
    fr = json.loads(report.read_text())
    assert fr["counts"]["cmd_vel_nonzero"] >= 10 and fr["counts"]["head_goals"] >= 10, fr["counts"]
    assert fr["path_length_m"] > 0.1, fr
    assert any(not s.command.is_base_zero for s in run.snapshots)
    assert "dropped messages: none" in agent_out, agent_out[-1000:]


def test_run_without_a_robot_lists_no_live_topics_and_warns_about_silent_ones(tmp_path):
    env = _env()
    env["ROS_DOMAIN_ID"] = str(1 + (os.getpid() + 50) % 100)  # a domain nobody else in this test session uses
    params = tmp_path / "p.yaml"
    params.write_text("activetrack:\n  ros__parameters:\n    liveness: {startup_wait_s: 1.0}\n    detector: {kind: none}\n")
    out = subprocess.run(activetrack("run", "--ros", "--params", str(params), "--no-dashboard", "--duration", "2"),
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "live topics: none" in out.stdout
    warning = [line for line in out.stderr.splitlines() if "WARNING: no messages after 1 s on:" in line]
    assert warning and "/omni_base_controller/wheel_odom" in warning[0] and "/head_rgbd_sensor/rgb/image_rect_color" in warning[0]
    assert "0 cycles, 0 twists and 0 head goals sent" in out.stdout
