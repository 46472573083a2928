"""The HSR over ROS 2: an rclpy node implementing :class:`tracker.robot.Robot`.

Inputs (all best-effort subscriptions, which match reliable and best-effort publishers):
odometry, joint states, RGB + camera_info, registered depth + camera_info, optionally the laser
scan, and (fake HSR only) a ground-truth debug topic. Each message is decoded in its callback
(:mod:`.decoding`); a malformed one is dropped with a rate-limited warning and counted in
:attr:`RosRobot.drops`, never raising into the executor.

:meth:`RosRobot.observe` pairs the newest unused RGB image with the depth image nearest in
time (``sync.image_slop_s``), takes odometry and head joints nearest the image stamp
(``sync.state_slop_s``; odometry is interpolated between its neighbours), runs the detector on
the full-resolution image, then (optionally) resizes everything to the tracker's camera size.
``Frame.t`` is seconds since :attr:`RosRobot.time_origin` (the stamp of the first message,
floored to a whole second), so times stay small; ground truth uses the same origin.

Outputs: the base twist is republished by a timer at ``command.rate_hz`` while non-zero (the
HSR zeroes velocity after 0.5 s without a command), replaced by zero when the agent's last
command is older than ``command.hold_s`` or the odometry older than ``safety.input_stale_s``.
A stop never waits for that timer: a zero base command while the base is moving (the operator's
Stop, the watchdog, the end of an action) is published at once, from the :meth:`RosRobot.command`
call itself, and while :attr:`RosRobot.base_hold` says so (``activetrack run`` wires it to the
safety layer's latched stop) every twist is zero, so a cycle that was already computing when Stop
came cannot drive the base again. Head goals go out as a one-point JointTrajectory whose duration
follows the head speed limit.

Operator Stop and Resume without a browser: std_msgs/Bool on ``topics.stop`` (default
``/activetrack/stop``; True stops, False resumes) calls :attr:`RosRobot.on_stop_request`. The
subscription is volatile: a restarted run never acts on a message published before it started.
Both pass :func:`tracker.safety.clamp_command`, the safety layer's one clamp, as the last line
before the robot: the head goals when they are sent (joint range), every published twist against
the one published before it (speed, yaw rate, acceleration at the publisher's rate).
"""

from __future__ import annotations

import bisect
import json
import logging
import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, wrap_angle
from tracker.safety import clamp_command
from tracker.types import CameraIntrinsics, Command, Detection, Frame, InvalidInputError, RobotConfiguration

from hsr_bridge.detectors import Detector, make_detector

from .decoding import (
    DecodeError,
    HeadJoints,
    Odometry2D,
    decode_camera_info,
    decode_depth,
    decode_joint_state,
    decode_odometry,
    decode_rgb,
    decode_scan,
    seconds_to_stamp,
    stamp_to_seconds,
)
from .params import RosParams

__all__ = ["RosRobot", "TopicStatus", "RosGroundTruth", "resize_frame_inputs"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TopicStatus:
    """Liveness of one input topic."""

    topic: str
    messages: int
    dropped: int
    last_wall: float | None
    """Wall time (time.monotonic) of the last message, None if none yet."""

    def age(self, now: float | None = None) -> float | None:
        return None if self.last_wall is None else (now or time.monotonic()) - self.last_wall


@dataclass(frozen=True)
class RosGroundTruth:
    """The fake HSR's ground truth (debug topic), in the tracker's time base; a :class:`tracker.metrics.GroundTruth`."""

    t: float
    target_position: tuple[float, float, float] | None
    target_visible: bool | None
    target_status: str | None
    q: tuple[float, ...] | None
    data: dict

    @property
    def target_position_odom(self) -> tuple[float, float, float] | None:
        """(3,) true target centre in the tracker's odometry frame: ``target_position`` (exact odometry).

        The debug topic gives only the position in ``map``.
        """
        return self.target_position


def resize_frame_inputs(rgb: np.ndarray, depth: np.ndarray | None, intrinsics: CameraIntrinsics,
                        detections: tuple[Detection, ...], width: int, height: int
                        ) -> tuple[np.ndarray, np.ndarray | None, CameraIntrinsics, tuple[Detection, ...]]:
    """Scale an image, its depth, intrinsics and detection boxes to ``width`` x ``height``.

    RGB is area-averaged; depth is sampled at the source pixel under each target pixel's centre
    (averaging depth would invent surfaces at edges). In the tracker's convention (pixel ``u``
    spans ``[u, u + 1)``) intrinsics and boxes scale by ``s`` directly.
    """
    import cv2

    h0, w0 = rgb.shape[:2]
    if (w0, h0) == (width, height):
        return rgb, depth, intrinsics, detections
    sx, sy = width / w0, height / h0
    rgb_s = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    depth_s = None
    if depth is not None:
        ui = np.minimum(((np.arange(width) + 0.5) / sx).astype(np.int64), depth.shape[1] - 1)
        vi = np.minimum(((np.arange(height) + 0.5) / sy).astype(np.int64), depth.shape[0] - 1)
        depth_s = np.ascontiguousarray(depth[vi[:, None], ui[None, :]])
    intr = CameraIntrinsics(fx=intrinsics.fx * sx, fy=intrinsics.fy * sy, cx=intrinsics.cx * sx,
                            cy=intrinsics.cy * sy, width=width, height=height)
    dets = tuple(Detection(label=d.label, bbox=(d.bbox[0] * sx, d.bbox[1] * sy, d.bbox[2] * sx, d.bbox[3] * sy),
                           score=d.score, point=d.point, target=d.target) for d in detections)
    return rgb_s, depth_s, intr, dets


class _RateLimitedWarnings:
    """One warning per key per period; repeats are counted and reported with the next one."""

    def __init__(self, emit: Callable[[str], None], period_s: float) -> None:
        self._emit = emit
        self._period = period_s
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self.emitted: Counter[str] = Counter()

    def warn(self, key: str, message: str) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self._period:
            self._suppressed[key] += 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        self.emitted[key] += 1
        self._emit(message + (f" ({n} more since the last warning)" if n else ""))


class RosRobot:
    """The HSR (real, Gazebo or fake) behind the tracker's Robot protocol, over rclpy.

    Args:
        params: topic names, QoS, slop and rates (:class:`.params.RosParams`).
        config: the tracker config (limits, head chain, camera size, input staleness).
        detector: the front end; by default built from ``params.detector``.
        spin: spin the node in a background thread (False: the caller spins ``self.node``).

    Attributes:
        node: the rclpy node.
        drops: count of dropped messages per reason (``"rgb"``, ``"odometry"``, ...).
        twists_sent: number of Twist messages published.
        head_goals_sent: number of JointTrajectory messages published.
    """

    def __init__(self, params: RosParams, config: TrackerConfig, *, detector: Detector | None = None, spin: bool = True) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        self.params = params
        self.config = config
        self.detector = detector if detector is not None else make_detector(params.detector)
        self._owns_context = not rclpy.ok()
        if self._owns_context:
            from rclpy.signals import SignalHandlerOptions

            # No rclpy signal handlers: Ctrl+C must reach the caller (which stops the base through
            # this still-valid context) instead of invalidating the context underneath it.
            rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(params.node_name)
        self._logger = self.node.get_logger()
        self._warnings = _RateLimitedWarnings(self._logger.warning, params.liveness.warn_period_s)
        self._lock = threading.Lock()
        self.drops: Counter[str] = Counter()
        self._counts: Counter[str] = Counter()
        self._last_wall: dict[str, float] = {}
        self.time_origin: float | None = None
        self.started_wall = time.monotonic()

        q = params.sync.queue_size
        self._rgb: deque[tuple[float, np.ndarray]] = deque(maxlen=q)
        self._depth: deque[tuple[float, np.ndarray]] = deque(maxlen=q)
        self._odom: deque[Odometry2D] = deque(maxlen=max(q * 5, 50))
        self._odom_wall: float | None = None
        self._joints: deque[HeadJoints] = deque(maxlen=max(q * 5, 50))
        self._rgb_info: Any = None
        self._depth_info: Any = None
        self._scan: tuple[float, np.ndarray, np.ndarray] | None = None
        self._truth: deque[RosGroundTruth] = deque(maxlen=50)
        self._last_frame_t: float | None = None

        def rel(r: str) -> ReliabilityPolicy:
            return ReliabilityPolicy.BEST_EFFORT if r == "best_effort" else ReliabilityPolicy.RELIABLE

        sensor_qos = QoSProfile(depth=params.qos.sensor_depth, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
        cmd_qos = QoSProfile(depth=params.qos.cmd_vel_depth, reliability=rel(params.qos.cmd_vel_reliability), history=HistoryPolicy.KEEP_LAST)
        head_qos = QoSProfile(depth=params.qos.head_depth, reliability=rel(params.qos.head_reliability), history=HistoryPolicy.KEEP_LAST)
        t = params.topics
        self._inputs: dict[str, str] = {}

        def sub(kind: str, msg_type: Any, topic: str, fn: Callable[[Any], None]) -> None:
            if not topic:
                return
            self._inputs[kind] = topic
            self.node.create_subscription(msg_type, topic, lambda m, k=kind, f=fn: self._guarded(k, f, m), sensor_qos)

        sub("odometry", Odometry, t.odometry, self._on_odometry)
        sub("joint_states", JointState, t.joint_states, self._on_joint_state)
        sub("rgb", Image, t.rgb, self._on_rgb)
        sub("rgb_info", CameraInfo, t.rgb_info, self._on_rgb_info)
        sub("depth", Image, t.depth, self._on_depth)
        sub("depth_info", CameraInfo, t.depth_info, self._on_depth_info)
        sub("scan", LaserScan, t.scan, self._on_scan)
        if t.ground_truth:
            self.node.create_subscription(String, t.ground_truth, lambda m: self._guarded("ground_truth", self._on_truth, m), 10)
        self.on_stop_request: Callable[[bool], None] | None = None
        """Called with True (stop) or False (resume) for each message on ``topics.stop``."""
        self.stop_requests: Counter[str] = Counter()
        """Messages received on ``topics.stop``: ``"stop"`` and ``"resume"``."""
        if t.stop:
            from rclpy.qos import DurabilityPolicy
            from std_msgs.msg import Bool

            # Reliable (an operator's stop must not be dropped) and volatile (never a message from
            # before this node started, e.g. a latched Resume from before a crash).
            stop_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                                  durability=DurabilityPolicy.VOLATILE)
            self.node.create_subscription(Bool, t.stop, self._on_stop_topic, stop_qos)

        self._Twist = Twist
        self._JointTrajectory = JointTrajectory
        self._cmd_pub = self.node.create_publisher(Twist, t.cmd_vel, cmd_qos)
        self._head_pub = self.node.create_publisher(JointTrajectory, t.head_trajectory, head_qos)
        self.twists_sent = 0
        self.head_goals_sent = 0
        self.base_hold: Callable[[], bool] | None = None
        """While this returns True, every twist published is zero (``activetrack run``: the latched stop)."""
        self._cmd_lock = threading.Lock()  # the twist state; never held by the sensor callbacks
        self._base_cmd = Command()
        self._base_cmd_wall = -math.inf
        self._sent_cmd = Command()
        self._zeros_left = 0
        self._last_head: tuple[float, float] | None = None
        self._last_head_wall = -math.inf
        self._timer = self.node.create_timer(1.0 / params.command.rate_hz, self._publish_twist)
        self._liveness_timer = self.node.create_timer(params.liveness.startup_wait_s, self._report_silent_once)
        self._closed = False
        self._executor = None
        self._thread: threading.Thread | None = None
        if spin:
            self._executor = SingleThreadedExecutor()
            self._executor.add_node(self.node)
            self._thread = threading.Thread(target=self._spin, name="ros-robot-spin", daemon=True)
            self._thread.start()

    # -- executor --------------------------------------------------------------------------------
    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception as err:  # pragma: no cover - shutdown races
            if not self._closed:
                log.warning("ROS executor stopped: %s", err)

    def _guarded(self, kind: str, fn: Callable[[Any], None], msg: Any) -> None:
        """Run a callback; a malformed message is dropped with a rate-limited warning."""
        try:
            fn(msg)
        except DecodeError as err:
            self.drops[kind] += 1
            self._warnings.warn(kind, f"dropped {kind} message on {self._inputs.get(kind, kind)}: {err}")
            return
        except Exception as err:  # never let one message take the node down
            self.drops[kind] += 1
            self._warnings.warn(kind + ":error", f"dropped {kind} message after an unexpected error: {type(err).__name__}: {err}")
            return
        with self._lock:
            self._counts[kind] += 1
            self._last_wall[kind] = time.monotonic()

    def _stamp(self, t: float) -> float:
        if self.time_origin is None:
            self.time_origin = math.floor(t)
        return t - self.time_origin

    # -- callbacks (also called directly by tests) --------------------------------------------------
    def _on_odometry(self, msg: Any) -> None:
        o = decode_odometry(msg)
        with self._lock:
            o = Odometry2D(t=self._stamp(o.t), x=o.x, y=o.y, theta=o.theta, vx=o.vx, vy=o.vy, wz=o.wz, frame_id=o.frame_id)
            if self._odom and o.t < self._odom[-1].t - 1.0:
                self._odom.clear()  # clock jumped back (simulator restart): start over
            self._odom.append(o)
            self._odom_wall = time.monotonic()

    def _on_joint_state(self, msg: Any) -> None:
        j = decode_joint_state(msg, pan_joint=self.params.joints.pan, tilt_joint=self.params.joints.tilt)
        with self._lock:
            j = HeadJoints(t=self._stamp(j.t), pan=j.pan, tilt=j.tilt)
            if self._joints and j.t < self._joints[-1].t - 1.0:
                self._joints.clear()
            self._joints.append(j)

    def _on_rgb(self, msg: Any) -> None:
        t = stamp_to_seconds(msg.header.stamp)
        rgb = decode_rgb(msg)
        with self._lock:
            self._rgb.append((self._stamp(t), rgb))

    def _on_depth(self, msg: Any) -> None:
        t = stamp_to_seconds(msg.header.stamp)
        depth = decode_depth(msg)
        with self._lock:
            self._depth.append((self._stamp(t), depth))

    def _on_rgb_info(self, msg: Any) -> None:
        intr = decode_camera_info(msg)
        with self._lock:
            self._rgb_info = intr

    def _on_depth_info(self, msg: Any) -> None:
        intr = decode_camera_info(msg)
        with self._lock:
            self._depth_info = intr

    def _on_scan(self, msg: Any) -> None:
        t, angles, ranges = decode_scan(msg)
        with self._lock:
            self._scan = (self._stamp(t), angles, ranges)

    def _on_truth(self, msg: Any) -> None:
        try:
            data = json.loads(msg.data)
        except (TypeError, ValueError) as err:
            raise DecodeError(f"ground_truth: not JSON: {err}") from None
        if not isinstance(data, dict) or "stamp" not in data:
            raise DecodeError("ground_truth: expected a JSON object with a 'stamp'")
        target = data.get("target")
        q = data.get("q")
        with self._lock:
            self._truth.append(RosGroundTruth(
                t=self._stamp(float(data["stamp"])),
                target_position=None if target is None else tuple(float(v) for v in target),
                target_visible=data.get("visible"),
                target_status=data.get("target_status"),
                q=None if q is None else tuple(float(v) for v in q),
                data={k: v for k, v in data.items() if k not in ("target", "visible", "q", "target_status")},
            ))

    def _on_stop_topic(self, msg: Any) -> None:
        stop = bool(msg.data)
        self.stop_requests["stop" if stop else "resume"] += 1
        self._logger.info(f"{'stop' if stop else 'resume'} requested on {self.params.topics.stop}")
        handler = self.on_stop_request
        if handler is None:
            if stop:  # nobody to latch it: at least stop the base now
                self.command(Command.stop())
            return
        try:
            handler(stop)
        except Exception as err:  # never take the executor down; a failed Stop still stops the base
            self._warnings.warn("stop_topic", f"{self.params.topics.stop} handler failed: {type(err).__name__}: {err}")
            if stop:
                self.command(Command.stop())

    # -- Robot protocol ---------------------------------------------------------------------------
    def observe(self) -> Frame | None:
        """The newest synchronised frame not returned before, or None (see the module docstring)."""
        with self._lock:
            picked = self._pick_locked()
            if picked is None:
                return None
            t, rgb, depth, odom, joints, intr = picked
            scan = self._scan
            self._last_frame_t = t
        q = self._configuration(odom, joints)
        pose = camera_pose(q, self.config.head)
        if depth is not None and depth.shape != rgb.shape[:2]:
            _, depth, _, _ = resize_frame_inputs(np.zeros(depth.shape + (3,), np.uint8), depth,
                                                 CameraIntrinsics.from_fov(depth.shape[1], depth.shape[0]), (),
                                                 rgb.shape[1], rgb.shape[0])
        try:
            detections = tuple(self.detector.detect(rgb, depth=depth, intrinsics=intr, camera_pose=pose))
        except Exception as err:
            self._warnings.warn("detector", f"detector failed on the frame at t={t:.3f}: {type(err).__name__}: {err}")
            detections = ()
        if self.params.resize_to_config:
            rgb, depth, intr, detections = resize_frame_inputs(rgb, depth, intr, detections,
                                                               self.config.camera.width, self.config.camera.height)
        valid = []
        for d in detections:
            try:
                valid.append(d.validated(intr))
            except InvalidInputError as err:
                self._warnings.warn("detection", f"dropped a detection: {err}")
        frame_scan = None
        if scan is not None and abs(scan[0] - t) <= 0.5:
            frame_scan = (scan[1], scan[2])
        return Frame(t=t, q=q, intrinsics=intr, detections=tuple(valid), depth=depth, rgb=rgb, scan=frame_scan)

    def _pick_locked(self):
        if not self._rgb or self._rgb_info is None or not self._odom or not self._joints:
            return None
        slop = self.params.sync.image_slop_s
        need_depth = "depth" in self._inputs
        for t, rgb in reversed(self._rgb):
            if self._last_frame_t is not None and t <= self._last_frame_t:
                return None
            depth = None
            if need_depth:
                best = min(self._depth, key=lambda d: abs(d[0] - t), default=None)
                if best is None or abs(best[0] - t) > slop:
                    continue
                depth = best[1]
            odom = self._odometry_at(t)
            joints = self._joints_at(t)
            if odom is None or joints is None:
                continue
            intr = self._rgb_info
            if (intr.width, intr.height) != (rgb.shape[1], rgb.shape[0]):
                sx, sy = rgb.shape[1] / intr.width, rgb.shape[0] / intr.height
                intr = CameraIntrinsics(fx=intr.fx * sx, fy=intr.fy * sy, cx=intr.cx * sx, cy=intr.cy * sy,
                                        width=rgb.shape[1], height=rgb.shape[0])
            return t, rgb, depth, odom, joints, intr
        return None

    def _odometry_at(self, t: float) -> Odometry2D | None:
        odom = list(self._odom)
        times = [o.t for o in odom]
        i = bisect.bisect_left(times, t)
        slop = self.params.sync.state_slop_s
        if 0 < i < len(odom):
            a, b = odom[i - 1], odom[i]
            if b.t - a.t > 1e-9 and min(t - a.t, b.t - t) <= slop:
                w = (t - a.t) / (b.t - a.t)
                th = a.theta + w * float(wrap_angle(b.theta - a.theta))
                return Odometry2D(t=t, x=a.x + w * (b.x - a.x), y=a.y + w * (b.y - a.y), theta=float(wrap_angle(th)),
                                  vx=b.vx, vy=b.vy, wz=b.wz, frame_id=b.frame_id)
        near = min(odom, key=lambda o: abs(o.t - t))
        return near if abs(near.t - t) <= slop else None

    def _joints_at(self, t: float) -> HeadJoints | None:
        near = min(self._joints, key=lambda j: abs(j.t - t))
        return near if abs(near.t - t) <= self.params.sync.state_slop_s else None

    def _configuration(self, odom: Odometry2D, joints: HeadJoints) -> RobotConfiguration:
        mx, my, myaw = self.params.map_from_odom
        c, s = math.cos(myaw), math.sin(myaw)
        x = mx + c * odom.x - s * odom.y
        y = my + s * odom.x + c * odom.y
        return RobotConfiguration(x=x, y=y, theta=float(wrap_angle(myaw + odom.theta)), pan=joints.pan, tilt=joints.tilt)

    def command(self, command: Command) -> None:
        """Send one command: the base twist is held and republished, head goals go out now.

        The twist is clamped where it is published (:meth:`_publish_twist`); the head goals are
        clipped to the joint range here, by the same clamp. A zero base command (or any command
        while :attr:`base_hold` holds) stops a moving base at once: the zero twist is published
        before this call returns, not at the next tick of the timer.
        """
        if self._closed:
            return
        # The head goals alone: with no twist, the acceleration limit (and so dt) plays no part.
        head = clamp_command(Command(pan=command.pan, tilt=command.tilt), Command(), 0.0, self.config.limits)
        now = time.monotonic()
        base = Command(vx=command.vx, vy=command.vy, wz=command.wz)
        if self._held():
            base = Command()
        with self._cmd_lock:
            self._base_cmd = base
            self._base_cmd_wall = now
            if base.is_base_zero and not self._sent_cmd.is_base_zero:
                self._send_twist_locked(Command())  # the stop goes out now
                self._zeros_left = max(self.params.command.zero_repeats - 1, 0)
        if head.pan is not None or head.tilt is not None:
            self._send_head(head.pan, head.tilt, now)

    def _held(self) -> bool:
        hold = self.base_hold
        if hold is None:
            return False
        try:
            return bool(hold())
        except Exception:  # a broken hold keeps the base stopped
            return True

    def _send_twist_locked(self, cmd: Command) -> None:
        """Publish ``cmd``'s twist and remember it as the last one sent (``_cmd_lock`` held)."""
        msg = self._Twist()
        msg.linear.x, msg.linear.y, msg.angular.z = float(cmd.vx), float(cmd.vy), float(cmd.wz)
        self._cmd_pub.publish(msg)
        self._sent_cmd = cmd
        self.twists_sent += 1

    def _send_head(self, pan: float | None, tilt: float | None, now: float) -> None:
        with self._lock:
            current = self._joints[-1] if self._joints else None
        if pan is None:
            pan = current.pan if current else None
        if tilt is None:
            tilt = current.tilt if current else None
        if pan is None or tilt is None:
            self._warnings.warn("head", "head goal not sent: no joint state yet to fill the missing joint")
            return
        pc = self.params.command
        if (self._last_head is not None and abs(pan - self._last_head[0]) < pc.head_epsilon
                and abs(tilt - self._last_head[1]) < pc.head_epsilon and now - self._last_head_wall < pc.head_republish_s):
            return
        dist = max(abs(pan - current.pan), abs(tilt - current.tilt)) if current else math.pi
        duration = max(pc.head_min_duration_s, dist / max(self.config.limits.head_velocity, 1e-6))
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectoryPoint

        msg = self._JointTrajectory()
        msg.joint_names = [self.params.joints.pan, self.params.joints.tilt]
        pt = JointTrajectoryPoint()
        pt.positions = [float(pan), float(tilt)]
        sec, nsec = seconds_to_stamp(duration)
        pt.time_from_start = Duration(sec=int(sec), nanosec=int(nsec))
        msg.points = [pt]
        self._head_pub.publish(msg)
        self.head_goals_sent += 1
        self._last_head = (float(pan), float(tilt))
        self._last_head_wall = now

    def _publish_twist(self) -> None:
        if self._closed:
            return
        now = time.monotonic()
        pc = self.params.command
        odom_wall = self._odom_wall
        odom_fresh = odom_wall is not None and now - odom_wall <= self.config.safety.input_stale_s
        held = self._held()
        with self._cmd_lock:
            if held or now - self._base_cmd_wall > pc.hold_s:
                cmd = Command()
            else:
                cmd = clamp_command(self._base_cmd, self._sent_cmd, 1.0 / pc.rate_hz, self.config.limits)
            if not odom_fresh and not cmd.is_base_zero:
                self._warnings.warn("stale", f"odometry on {self.params.topics.odometry} is stale or missing: base stopped")
                cmd = Command()
            if cmd.is_base_zero:
                if not self._sent_cmd.is_base_zero:
                    self._zeros_left = pc.zero_repeats
                if self._zeros_left <= 0:
                    self._sent_cmd = cmd
                    return
                self._zeros_left -= 1
            self._send_twist_locked(cmd)

    # -- status -----------------------------------------------------------------------------------
    def topic_status(self) -> dict[str, TopicStatus]:
        """Per input kind: its topic, messages received, dropped, last arrival."""
        with self._lock:
            return {k: TopicStatus(topic=topic, messages=self._counts[k], dropped=self.drops[k], last_wall=self._last_wall.get(k))
                    for k, topic in self._inputs.items()}

    def live_topics(self) -> list[str]:
        return [s.topic for s in self.topic_status().values() if s.messages > 0]

    def silent_topics(self) -> list[str]:
        return [s.topic for s in self.topic_status().values() if s.messages == 0]

    def wait_for_topics(self, timeout_s: float, *, kinds: tuple[str, ...] = ("odometry", "joint_states", "rgb", "rgb_info", "depth")) -> bool:
        """Block until every input of ``kinds`` (that is configured) has delivered, or the timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.topic_status()
            if all(st[k].messages > 0 for k in kinds if k in st):
                return True
            time.sleep(0.05)
        return False

    def _report_silent_once(self) -> None:
        self._liveness_timer.cancel()
        silent = self.silent_topics()
        if silent:
            self._logger.warning(f"no messages after {self.params.liveness.startup_wait_s:.0f} s on: {', '.join(silent)}")

    def ground_truth(self) -> RosGroundTruth | None:
        """Ground truth from the fake HSR's debug topic nearest the last observed frame (None on a real robot).

        None when the nearest is further than ``sync.state_slop_s`` from that frame: after the fake HSR
        was restarted, its first frames can be observed before their truth arrives, and the truth left
        over from the dead simulator (seconds older, another scenario clock) must not be paired with them.
        """
        with self._lock:
            if not self._truth:
                return None
            if self._last_frame_t is None:
                return self._truth[-1]
            near = min(self._truth, key=lambda g: abs(g.t - self._last_frame_t))
            return near if abs(near.t - self._last_frame_t) <= self.params.sync.state_slop_s else None

    def close(self) -> None:
        """Stop the base (zero twists), destroy the node, shut rclpy down if this robot started it."""
        if self._closed:
            return
        try:
            with self._cmd_lock:
                msg = self._Twist()
                for _ in range(max(1, self.params.command.zero_repeats)):
                    self._cmd_pub.publish(msg)
                self._sent_cmd = Command()
        except Exception:  # pragma: no cover
            pass
        self._closed = True
        import rclpy

        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.node.destroy_node()
        if self._owns_context and rclpy.ok():
            rclpy.shutdown()

    def __enter__(self) -> "RosRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
