"""``activetrack fake-hsr``: the built-in simulator behind exactly the HSR's ROS 2 interfaces.

Publishes odometry (``odom`` -> ``base_footprint``), joint states (head pan/tilt), the rendered
RGB image (rgb8, flat colours), registered depth (16UC1 millimetres, or 32FC1 metres with
``--depth-encoding 32FC1`` as Gazebo does), both camera_infos and the laser scan, once per
simulator perception period (``camera.perception_rate``, paced to wall-clock time); obeys
``cmd_vel`` (Twist, SensorDataQoS like the real base, zeroed 0.5 s after the last message, as the
HSR's base does: a driver that dies mid-motion leaves the base stopped, never driving on) and
the head ``JointTrajectory`` topic (last point's positions become the head goal). Ground truth
(target position and visibility, robot configuration, scenario time, how many commands arrived,
the twist the base applied this step and the age of the last cmd_vel) goes out as JSON on a
separate debug topic, never on an HSR topic, and with ``--report FILE`` into a JSON file
rewritten every second and at exit.

Usage::

    activetrack fake-hsr --world lab --scenario occlusion [--seed 1] [--params FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from tracker.config import TrackerConfig

from .decoding import camera_info_k, encode_depth_16uc1, encode_image, quaternion_from_yaw, seconds_to_stamp
from .params import RosParams, load_params
from .spinning import spin_quietly

__all__ = ["FakeHSR", "main", "build_parser"]

CMD_VEL_TIMEOUT_S = 0.5
"""The HSR's omni base zeroes its velocity this long after the last cmd_vel."""


class FakeHSR:
    """An rclpy node that wraps a :class:`hsr_bridge.sim.SimulatedHSR`.

    Args:
        sim: the simulator (``observe() -> Frame``, ``command(Command)``, ``ground_truth()``).
        params: topic names and joint names (the same :class:`RosParams` the robot side uses).
        depth_encoding: "16UC1" (real HSR) or "32FC1" (Gazebo).
        report_path: JSON file for the run summary, or None.
    """

    def __init__(self, sim: Any, params: RosParams, *, depth_encoding: str = "16UC1",
                 report_path: str | os.PathLike | None = None, node_name: str = "fake_hsr") -> None:
        import rclpy
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        if depth_encoding not in ("16UC1", "32FC1"):
            raise ValueError(f"fake-hsr: depth encoding must be 16UC1 or 32FC1, got {depth_encoding!r}")
        self.sim = sim
        self.params = params
        self.depth_encoding = depth_encoding
        self.report_path = Path(report_path) if report_path else None
        self._msgs = {"Odometry": Odometry, "JointState": JointState, "Image": Image, "CameraInfo": CameraInfo, "String": String}
        self.node = rclpy.create_node(node_name)
        sensor_qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        state_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        t = params.topics
        self._pub_odom = self.node.create_publisher(Odometry, t.odometry, state_qos)
        self._pub_joints = self.node.create_publisher(JointState, t.joint_states, state_qos)
        self._pub_rgb = self.node.create_publisher(Image, t.rgb, sensor_qos)
        self._pub_rgb_info = self.node.create_publisher(CameraInfo, t.rgb_info, sensor_qos)
        self._pub_depth = self.node.create_publisher(Image, t.depth, sensor_qos)
        self._pub_depth_info = self.node.create_publisher(CameraInfo, t.depth_info, sensor_qos)
        truth_topic = t.ground_truth or "/activetrack/fake_hsr/ground_truth"
        self._pub_truth = self.node.create_publisher(String, truth_topic, state_qos)
        # The real base subscribes with SensorDataQoS; the trajectory controller with the default (reliable).
        self.node.create_subscription(Twist, t.cmd_vel, self._on_cmd_vel, sensor_qos)
        self.node.create_subscription(JointTrajectory, t.head_trajectory, self._on_head, state_qos)

        self._lock = threading.Lock()
        self._twist = (0.0, 0.0, 0.0)
        self._twist_wall = -math.inf
        self._head_goal: tuple[float | None, float | None] = (None, None)
        self.counts = {"cmd_vel": 0, "cmd_vel_nonzero": 0, "head_goals": 0, "head_goals_bad": 0, "frames": 0,
                       "cmd_vel_timeouts": 0}
        self._applied: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._cmd_age: float | None = None
        self._start_q: list[float] | None = None
        self._q: list[float] | None = None
        self._path_length = 0.0
        self._relocations = 0
        self._truth: dict[str, Any] = {}
        self._last_report = 0.0
        from sensor_msgs.msg import LaserScan

        self._msgs["LaserScan"] = LaserScan
        self._pub_scan = self.node.create_publisher(LaserScan, t.scan, sensor_qos) if t.scan else None

    # -- inputs -----------------------------------------------------------------------------------
    def _on_cmd_vel(self, msg: Any) -> None:
        v = (float(msg.linear.x), float(msg.linear.y), float(msg.angular.z))
        if not all(math.isfinite(x) for x in v):
            self.node.get_logger().warning(f"cmd_vel with non-finite values ignored: {v}")
            return
        with self._lock:
            self._twist = v
            self._twist_wall = time.monotonic()
            self.counts["cmd_vel"] += 1
            if any(abs(x) > 1e-9 for x in v):
                self.counts["cmd_vel_nonzero"] += 1

    def _on_head(self, msg: Any) -> None:
        names = list(msg.joint_names)
        if not msg.points:
            with self._lock:
                self.counts["head_goals_bad"] += 1
            return
        positions = list(msg.points[-1].positions)
        if len(positions) != len(names):
            with self._lock:
                self.counts["head_goals_bad"] += 1
            return
        goal = dict(zip(names, positions))
        pan = goal.get(self.params.joints.pan)
        tilt = goal.get(self.params.joints.tilt)
        if (pan is None and tilt is None) or not all(math.isfinite(v) for v in (pan or 0.0, tilt or 0.0)):
            with self._lock:
                self.counts["head_goals_bad"] += 1
            return
        with self._lock:
            old_pan, old_tilt = self._head_goal
            self._head_goal = (float(pan) if pan is not None else old_pan, float(tilt) if tilt is not None else old_tilt)
            self.counts["head_goals"] += 1

    # -- one step ---------------------------------------------------------------------------------
    def step(self) -> bool:
        """Apply the latest commands, advance the simulator one perception period (it paces itself
        to wall-clock time), publish everything. Returns False when the simulator gave no frame."""
        from tracker.types import Command

        now = time.monotonic()
        with self._lock:
            age = now - self._twist_wall
            twist = self._twist if age <= CMD_VEL_TIMEOUT_S else (0.0, 0.0, 0.0)
            if age > CMD_VEL_TIMEOUT_S and any(self._applied):
                self.counts["cmd_vel_timeouts"] += 1  # the base timed out on a moving command
            self._applied = twist
            self._cmd_age = age if math.isfinite(age) else None
            pan, tilt = self._head_goal
        self.sim.command(Command(vx=twist[0], vy=twist[1], wz=twist[2], pan=pan, tilt=tilt))
        frame = self.sim.observe()
        if frame is None:
            return False
        stamp_s = self.node.get_clock().now().nanoseconds * 1e-9
        self._publish(frame, stamp_s, twist)
        with self._lock:
            self.counts["frames"] += 1
        if now - self._last_report >= 1.0:
            self._last_report = now
            self.write_report()
        return True

    def _header(self, msg: Any, stamp_s: float, frame_id: str) -> None:
        sec, nsec = seconds_to_stamp(stamp_s)
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), int(nsec)
        msg.header.frame_id = frame_id

    def _publish(self, frame: Any, stamp_s: float, twist: tuple[float, float, float]) -> None:
        p = self.params
        m = self._msgs
        q = frame.q
        odom = m["Odometry"]()
        self._header(odom, stamp_s, p.frames.odom)
        odom.child_frame_id = p.frames.base
        odom.pose.pose.position.x, odom.pose.pose.position.y = float(q.x), float(q.y)
        qx, qy, qz, qw = quaternion_from_yaw(q.theta)
        o = odom.pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        odom.twist.twist.linear.x, odom.twist.twist.linear.y, odom.twist.twist.angular.z = twist
        joints = m["JointState"]()
        self._header(joints, stamp_s, "")
        joints.name = [p.joints.pan, p.joints.tilt]
        joints.position = [float(q.pan), float(q.tilt)]
        intr = frame.intrinsics
        infos = []
        for _ in range(2):
            info = m["CameraInfo"]()
            self._header(info, stamp_s, p.frames.camera)
            info.width, info.height = int(intr.width), int(intr.height)
            info.distortion_model = "plumb_bob"
            info.d = [0.0] * 5
            k = camera_info_k(intr)
            info.k = k
            info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
            info.p = [k[0], 0.0, k[2], 0.0, 0.0, k[4], k[5], 0.0, 0.0, 0.0, 1.0, 0.0]
            infos.append(info)
        self._pub_odom.publish(odom)
        self._pub_joints.publish(joints)
        if frame.rgb is not None:
            img = m["Image"]()
            self._header(img, stamp_s, p.frames.camera)
            encode_image(img, frame.rgb, "rgb8")
            self._pub_rgb.publish(img)
            self._pub_rgb_info.publish(infos[0])
        if frame.depth is not None:
            img = m["Image"]()
            self._header(img, stamp_s, p.frames.camera)
            if self.depth_encoding == "16UC1":
                encode_depth_16uc1(img, frame.depth)
            else:
                encode_image(img, np.nan_to_num(frame.depth, nan=0.0).astype(np.float32), "32FC1")
            self._pub_depth.publish(img)
            self._pub_depth_info.publish(infos[1])
        if self._pub_scan is not None and frame.scan is not None:
            angles, ranges = frame.scan
            scan = m["LaserScan"]()
            self._header(scan, stamp_s, "base_range_sensor_link")
            scan.angle_min, scan.angle_max = float(angles[0]), float(angles[-1])
            scan.angle_increment = float((angles[-1] - angles[0]) / max(len(angles) - 1, 1))
            scan.range_min, scan.range_max = 0.05, 10.0
            scan.ranges = [float(r) for r in ranges]
            self._pub_scan.publish(scan)
        qa = [float(v) for v in q.as_array()]
        if self._start_q is None:
            self._start_q = qa
        if self._q is not None:
            self._path_length += math.hypot(qa[0] - self._q[0], qa[1] - self._q[1])
        self._q = qa
        truth = self._truth_dict(frame, stamp_s)
        self._truth = truth
        msg = m["String"]()
        msg.data = json.dumps(truth)
        self._pub_truth.publish(msg)

    def _truth_dict(self, frame: Any, stamp_s: float) -> dict[str, Any]:
        gt = self.sim.ground_truth() if hasattr(self.sim, "ground_truth") else None
        out: dict[str, Any] = {"stamp": stamp_s, "sim_t": float(frame.t), "q": self._q,
                               "base_twist": list(self._applied), "cmd_age_s": self._cmd_age}
        target = visible = None
        if gt is not None:
            get = gt.get if isinstance(gt, dict) else (lambda k, d=None: getattr(gt, k, d))
            target = get("target_position", None)
            if target is None:
                target = get("target", None)
            visible = get("target_visible", None)
            if visible is None:
                visible = get("visible", None)
            status = get("target_status", None)
            if status is not None:
                out["target_status"] = str(status)
            people = get("people_positions", None)
            if people is not None:
                out["people"] = np.asarray(people, dtype=np.float64).reshape(-1, 3).round(4).tolist()
        out["target"] = None if target is None else [float(v) for v in np.asarray(target, dtype=np.float64).reshape(-1)[:3]]
        out["visible"] = None if visible is None else bool(visible)
        with self._lock:
            out["counts"] = dict(self.counts)
        return out

    def write_report(self) -> None:
        """Write the summary JSON (atomically) if ``--report`` was given."""
        if self.report_path is None:
            return
        with self._lock:
            data = {"counts": dict(self.counts), "start_q": self._start_q, "final_q": self._q,
                    "path_length_m": self._path_length, "last_truth": self._truth}
        tmp = self.report_path.with_suffix(self.report_path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        os.replace(tmp, self.report_path)


def build_parser() -> argparse.ArgumentParser:
    from hsr_bridge.sim import PROFILE_NAMES
    from tracker._cli import CommandParser, seconds, seed

    p = CommandParser(prog="activetrack fake-hsr", description="A ROS 2 node that wraps the simulator behind the HSR's topics.")
    p.add_argument("--world", default=None, help="world name (assets/worlds) or file; default: the scenario's world")
    p.add_argument("--scenario", default=None, help="scenario name (assets/scenarios) or file; default: a static world")
    p.add_argument("--seed", type=seed, default=0, help="seeds the simulator")
    p.add_argument("--config", default=None, help="tracker config TOML (limits, camera size); default: paper defaults")
    p.add_argument("--params", default=None, help="ROS parameter YAML (topic and joint names); default: HSR names")
    p.add_argument("--sensing", choices=PROFILE_NAMES, default=None,
                   help="the simulator's sensing profile; default: the scenario's, else realistic")
    p.add_argument("--depth-encoding", choices=("16UC1", "32FC1"), default="16UC1", help="encoding of the depth image")
    p.add_argument("--report", default=None, help="write a JSON summary here (every second and at exit)")
    p.add_argument("--duration", type=seconds, default=None, help="exit after this many seconds (default: run until Ctrl+C)")
    p.add_argument("--wait-for-subscriber", action="store_true",
                   help="hold the simulation clock until something subscribes to the RGB topic (tests: the scenario "
                        "then starts when the agent does)")
    return p


def _make_sim(args: argparse.Namespace, config: TrackerConfig):
    from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world

    scenario = load_scenario(args.scenario) if args.scenario else None
    world_name = args.world or (scenario.world if scenario is not None else "lab")
    world = load_world(world_name)
    if scenario is None:
        from hsr_bridge.sim.scenario import Scenario

        scenario = Scenario.empty(world=world_name)
    return SimulatedHSR(world, scenario, config, seed=args.seed, realtime=True, render_rgb=True, sensing=args.sensing)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import signal

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    params = load_params(args.params) if args.params else RosParams()
    try:
        sim = _make_sim(args, config)
    except (ValueError, FileNotFoundError, KeyError) as err:
        print(f"activetrack fake-hsr: {err}", file=sys.stderr)
        return 2
    # Our own SIGINT/SIGTERM handling: finish the step, write the report, then shut ROS down.
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    fake = FakeHSR(sim, params, depth_encoding=args.depth_encoding, report_path=args.report)
    log = fake.node.get_logger()
    log.info(f"fake HSR up: world {args.world or 'from scenario'}, scenario {args.scenario or 'static'}, seed {args.seed}; "
             f"cmd_vel on {params.topics.cmd_vel}, ground truth on {params.topics.ground_truth or '/activetrack/fake_hsr/ground_truth'}")
    executor = SingleThreadedExecutor()
    executor.add_node(fake.node)
    spinner = threading.Thread(target=spin_quietly, args=(executor,), name="fake-hsr-spin", daemon=True)
    spinner.start()
    deadline = None if args.duration is None else time.monotonic() + args.duration

    def running() -> bool:
        return not stop.is_set() and (deadline is None or time.monotonic() < deadline)

    try:
        if args.wait_for_subscriber:
            log.info(f"waiting for a subscriber on {params.topics.rgb}")
            while running() and fake.node.count_subscribers(params.topics.rgb) == 0:
                time.sleep(0.05)
            sim.paused = False  # re-anchors the realtime clock: simulated time starts now
        while running():
            if not fake.step():
                time.sleep(0.01)
    finally:
        fake.write_report()
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)
        fake.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print(f"activetrack fake-hsr: done: {fake.counts}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
