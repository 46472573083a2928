"""Every ROS-side name and number of the HSR bridge, with the HSR's defaults.

Topic names, frames, joint names, QoS, time-sync slop, command rates and the detector front end
live in :class:`RosParams`; the robot's kinematic limits and safety thresholds are the tracker's
(``TrackerConfig.limits``, ``TrackerConfig.safety``). Load from a ROS-style YAML parameter file::

    activetrack:
      ros__parameters:
        topics:
          odometry: /omni_base_controller/wheel_odom
        detector:
          kind: aruco

(any top-level node name, ``/**`` included; nested tables or dotted keys such as
``topics.odometry``). Unknown or moved keys and values of the wrong type, shape or range raise
:class:`ParamsError` naming the dotted key (the loader is :func:`tracker.schema.from_mapping`, shared
with the tracker configuration). Defaults are from Toyota's published HSR ROS 2 interfaces. No
rclpy here.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

from hsr_bridge.detectors import DetectorConfig
from tracker.schema import Validated, bounds, from_mapping

__all__ = [
    "ParamsError",
    "TopicNames",
    "FrameNames",
    "JointNames",
    "QosParams",
    "SyncParams",
    "CommandParams",
    "LivenessParams",
    "StateTopicParams",
    "RosParams",
    "load_params",
    "params_from_dict",
    "flatten_params",
]


class ParamsError(ValueError):
    """A parameter file or value is wrong; the message starts with the dotted key."""


class _Params(Validated):
    """A table of parameters, checked at construction."""

    error_type = ParamsError


@dataclass(frozen=True)
class TopicNames(_Params):
    """Topic names (ROS 2 HSR; ROS 1's ``/hsrb/`` prefix is gone). ``""`` disables an optional topic."""

    cmd_vel: str = "/omni_base_controller/cmd_vel"
    """geometry_msgs/Twist base velocity (older Foxy robots: /omni_base_controller/command_velocity)."""
    odometry: str = "/omni_base_controller/wheel_odom"
    """nav_msgs/Odometry (Gazebo: /odom; newer bringups also /switched_odom)."""
    joint_states: str = "/joint_states"
    """sensor_msgs/JointState with head_pan_joint and head_tilt_joint."""
    head_trajectory: str = "/head_trajectory_controller/joint_trajectory"
    """trajectory_msgs/JointTrajectory head goals."""
    rgb: str = "/head_rgbd_sensor/rgb/image_rect_color"
    rgb_info: str = "/head_rgbd_sensor/rgb/camera_info"
    depth: str = "/head_rgbd_sensor/depth_registered/image_rect_raw"
    """Depth registered to the RGB image: 16UC1 mm (real robot) or 32FC1 m (Gazebo)."""
    depth_info: str = "/head_rgbd_sensor/depth_registered/camera_info"
    scan: str = "/scan"
    """sensor_msgs/LaserScan (optional; "" to ignore)."""
    ground_truth: str = ""
    """std_msgs/String JSON from the fake HSR (debug only; "" on the real robot)."""
    stop: str = "/activetrack/stop"
    """std_msgs/Bool operator Stop (True) and Resume (False) without a browser ("" to disable)."""

    def _check(self, key: str) -> None:
        if self.stop and not _ABSOLUTE_NAME.fullmatch(self.stop):
            raise ParamsError(f"{key}.stop: {self.stop!r} is not an absolute ROS name such as /activetrack/stop (or \"\" to disable)")


@dataclass(frozen=True)
class FrameNames(_Params):
    """TF frame names (REP-103)."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_footprint"
    camera: str = "head_rgbd_sensor_rgb_frame"
    """Optical frame of the RGB image (z forward)."""


@dataclass(frozen=True)
class JointNames(_Params):
    """Head joint names in JointState and JointTrajectory."""

    pan: str = "head_pan_joint"
    tilt: str = "head_tilt_joint"


@dataclass(frozen=True)
class QosParams(_Params):
    """Quality of service. Subscriptions are best effort, which matches any publisher."""

    sensor_depth: int = field(default=5, metadata=bounds(1))
    """History depth of sensor subscriptions."""
    cmd_vel_reliability: Literal["best_effort", "reliable"] = "best_effort"
    """The HSR's cmd_vel subscriber is SensorDataQoS (best effort); "reliable" also matches it."""
    cmd_vel_depth: int = field(default=1, metadata=bounds(1))
    head_reliability: Literal["best_effort", "reliable"] = "reliable"
    head_depth: int = field(default=1, metadata=bounds(1))


@dataclass(frozen=True)
class SyncParams(_Params):
    """Approximate time synchronisation of the inputs into Frames."""

    image_slop_s: float = field(default=0.05, metadata=bounds(0.0))
    """RGB and depth stamps may differ by at most this (s)."""
    state_slop_s: float = field(default=0.15, metadata=bounds(0.0))
    """Odometry and joint states are taken nearest the image stamp, within this (s)."""
    queue_size: int = field(default=10, metadata=bounds(1))
    """Messages kept per input while waiting for partners."""


@dataclass(frozen=True)
class CommandParams(_Params):
    """How commands go out."""

    rate_hz: float = field(default=20.0, metadata=bounds(0.0, lo_open=True))
    """Twist republish rate while moving (the HSR zeroes velocity after 0.5 s without one)."""
    hold_s: float = field(default=0.4, metadata=bounds(0.0, lo_open=True))
    """A base command older than this (no newer ``command()``) is replaced by zero. (Stale
    odometry stops the base after ``TrackerConfig.safety.input_stale_s``.)"""
    zero_repeats: int = field(default=3, metadata=bounds(0))
    """Zero twists sent after motion ends, so the stop is not lost on a best-effort link."""
    head_min_duration_s: float = field(default=0.2, metadata=bounds(0.0))
    """Shortest ``time_from_start`` of a head goal; longer goals follow the head velocity limit."""
    head_epsilon: float = field(default=0.005, metadata=bounds(0.0))
    """A head goal closer than this (rad) to the last one sent is not resent..."""
    head_republish_s: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """...unless this long has passed."""


@dataclass(frozen=True)
class LivenessParams(_Params):
    """Which topics are alive."""

    startup_wait_s: float = field(default=3.0, metadata=bounds(0.0, lo_open=True))
    """After this long, topics that have not delivered a message are reported silent."""
    warn_period_s: float = field(default=5.0, metadata=bounds(0.0))
    """A warning of one kind is logged at most once per this period (with a count of repeats)."""


_ABSOLUTE_NAME = re.compile(r"(/[A-Za-z_][A-Za-z0-9_]*)+")
"""An absolute ROS 2 name without a trailing slash, e.g. ``/activetrack`` or ``/robot1/tracker``."""


@dataclass(frozen=True)
class StateTopicParams(_Params):
    """The tracker's state on ROS 2 topics for rviz2 and Foxglove (:mod:`.state_topics`)."""

    enabled: bool = True
    """Publish the state topics."""
    namespace: str = "/activetrack"
    """Topics are ``<namespace>/estimate``, ``/particles``, ``/markers``, ``/context_belief`` and ``/action``."""
    frame_id: str = ""
    """Frame id of every message: the frame the tracker works in. "" = ``frames.odom``; give ``frames.map``'s
    name when ``map_from_odom`` places the tracker in ``map``. No TF is published."""
    rate_hz: float = field(default=10.0, metadata=bounds(0.0, lo_open=True))
    """At most this many updates per second, each from the newest cycle (cycles in between are skipped)."""
    fov_depth_m: float = field(default=1.0, metadata=bounds(0.0, lo_open=True))
    """Drawn depth (m) of the FOV cones (display only: the sensor model sees to ``sensor.d_max``)."""

    def _check(self, key: str) -> None:
        if not _ABSOLUTE_NAME.fullmatch(self.namespace):
            raise ParamsError(f"{key}.namespace: {self.namespace!r} is not an absolute ROS name such as /activetrack")


@dataclass(frozen=True)
class RosParams(_Params):
    """All ROS-side parameters of activetrack on the HSR."""

    node_name: str = "activetrack"
    topics: TopicNames = field(default_factory=TopicNames)
    frames: FrameNames = field(default_factory=FrameNames)
    joints: JointNames = field(default_factory=JointNames)
    qos: QosParams = field(default_factory=QosParams)
    sync: SyncParams = field(default_factory=SyncParams)
    command: CommandParams = field(default_factory=CommandParams)
    liveness: LivenessParams = field(default_factory=LivenessParams)
    state_topics: StateTopicParams = field(default_factory=StateTopicParams)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    map_from_odom: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Fixed (x, y, yaw) of ``odom`` in ``map`` (no TF here: the tracker works in the odometry frame)."""
    world: str = ""
    """World the agent knows (bare name such as "lab" or a file); "" = an empty floor of ``world_bounds``."""
    world_bounds: tuple[float, float, float, float] = (-10.0, 10.0, -10.0, 10.0)
    """(x_min, x_max, y_min, y_max) of the empty world used when ``world`` is ""."""
    resize_to_config: bool = True
    """Frames are resized to ``TrackerConfig.camera`` width x height after detection."""


_MOVED_KEYS: dict[str, str] = {
    "command.odom_stale_s": "the tracker configuration's safety.input_stale_s",
}
"""Parameters of earlier versions (dotted) and where they live now; a file that still uses one is
refused with a message naming the new place."""


def _unflatten(data: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        parts = str(key).split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ParamsError(f"{key}: conflicts with a scalar parameter {p!r}")
        if isinstance(value, Mapping):
            node.setdefault(parts[-1], {}).update(_unflatten(value))
        else:
            node[parts[-1]] = value
    return out


def params_from_dict(data: Mapping[str, Any]) -> RosParams:
    """RosParams from a nested (or dotted-key) mapping; missing keys keep the HSR defaults.

    Raises:
        ParamsError: naming the dotted key of an unknown or moved parameter or a bad value.
    """
    return from_mapping(RosParams, _unflatten(data), key="", error=ParamsError, moved=_MOVED_KEYS)


def load_params(path: str | Path | None = None, *, overrides: Mapping[str, Any] | None = None) -> RosParams:
    """Load a ROS-style YAML parameter file (``<node>: ros__parameters: {...}``) or a plain mapping.

    Args:
        path: the YAML file; None gives the HSR defaults.
        overrides: dotted keys applied on top (e.g. ``{"topics.odometry": "/odom"}``).
    """
    import yaml

    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except FileNotFoundError:
            raise ParamsError(f"{path}: no such parameter file") from None
        except yaml.YAMLError as err:
            raise ParamsError(f"{path}: not valid YAML: {err}") from None
        doc = doc or {}
        if not isinstance(doc, Mapping):
            raise ParamsError(f"{path}: expected a mapping at the top level")
        sections = [v["ros__parameters"] for v in doc.values() if isinstance(v, Mapping) and "ros__parameters" in v]
        if sections:
            for s in sections:
                data.update(_unflatten(s or {}))
        else:
            data = _unflatten(doc)
    merged = _merge(data, _unflatten(overrides or {}))
    try:
        return params_from_dict(merged)
    except ParamsError as err:
        raise ParamsError(f"{path}: {err}" if path is not None else str(err)) from None


def _merge(a: dict[str, Any], b: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def flatten_params(params: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted-key view of a params dataclass, e.g. ``{"topics.cmd_vel": "/omni_base_controller/cmd_vel", ...}``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out.update(flatten_params(value, key + "."))
        else:
            out[key] = value
    return out
