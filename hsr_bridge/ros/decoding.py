"""Decode (and encode) ROS 2 sensor messages to numpy without cv_bridge and without rclpy.

Every function works on any object that has the message's attributes (a real
``sensor_msgs/Image``, a ``types.SimpleNamespace`` in a test, a ROS 1 message with
capitalised ``K``), so decoding is testable without a ROS installation. Malformed input
raises :class:`DecodeError` with a message that names the field that is wrong; nothing
returned ever carries NaN where a number is promised (depth images use NaN for "unknown"
by the convention of :class:`tracker.types.Frame`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from tracker.types import CameraIntrinsics, InvalidInputError

__all__ = [
    "DecodeError",
    "ENCODINGS",
    "Odometry2D",
    "HeadJoints",
    "stamp_to_seconds",
    "seconds_to_stamp",
    "decode_image",
    "decode_rgb",
    "decode_depth",
    "decode_camera_info",
    "decode_odometry",
    "decode_joint_state",
    "decode_scan",
    "encode_image",
    "encode_depth_16uc1",
    "yaw_from_quaternion",
    "quaternion_from_yaw",
    "camera_info_k",
]


class DecodeError(InvalidInputError):
    """A ROS message cannot be turned into data; the message names the field at fault."""


# encoding -> (channels, numpy dtype of one channel)
ENCODINGS: dict[str, tuple[int, str]] = {
    "rgb8": (3, "u1"),
    "bgr8": (3, "u1"),
    "rgba8": (4, "u1"),
    "bgra8": (4, "u1"),
    "mono8": (1, "u1"),
    "8UC1": (1, "u1"),
    "8UC3": (3, "u1"),
    "16UC1": (1, "u2"),
    "mono16": (1, "u2"),
    "32FC1": (1, "f4"),
}
"""Supported ``sensor_msgs/Image`` encodings (``8UC3`` is taken as BGR, OpenCV's order)."""

_COLOR_ORDER = {"rgb8": "rgb", "bgr8": "bgr", "rgba8": "rgba", "bgra8": "bgra", "8UC3": "bgr", "mono8": "mono", "8UC1": "mono"}


def _get(msg: Any, *names: str) -> Any:
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    raise DecodeError(f"{type(msg).__name__}: missing field {names[0]!r}")


def stamp_to_seconds(stamp: Any) -> float:
    """``builtin_interfaces/Time`` (sec, nanosec) -> float seconds; ROS 1 (secs, nsecs) too."""
    if stamp is None:
        raise DecodeError("header.stamp: missing")
    sec = _get(stamp, "sec", "secs")
    nsec = _get(stamp, "nanosec", "nsecs")
    try:
        t = float(sec) + 1e-9 * float(nsec)
    except (TypeError, ValueError):
        raise DecodeError(f"header.stamp: not numeric ({sec!r}, {nsec!r})") from None
    if not math.isfinite(t):
        raise DecodeError(f"header.stamp: not finite ({sec!r}, {nsec!r})")
    return t


def seconds_to_stamp(t: float) -> tuple[int, int]:
    """Float seconds -> (sec, nanosec) with 0 <= nanosec < 1e9."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def _header_time(msg: Any) -> float:
    header = getattr(msg, "header", None)
    if header is None:
        raise DecodeError(f"{type(msg).__name__}: missing header")
    return stamp_to_seconds(getattr(header, "stamp", None))


def _positive_int(msg: Any, name: str) -> int:
    value = getattr(msg, name, None)
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise DecodeError(f"image.{name}: must be a positive integer, got {value!r}")
    return int(value)


def _buffer(data: Any) -> np.ndarray:
    """The message's ``data`` as a flat uint8 array without copying where possible."""
    if data is None:
        raise DecodeError("image.data: missing")
    if isinstance(data, np.ndarray):
        return np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)
    try:
        return np.frombuffer(memoryview(data).cast("B"), dtype=np.uint8)
    except TypeError:
        pass
    try:
        return np.asarray(data, dtype=np.uint8).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise DecodeError(f"image.data: not a byte buffer ({type(data).__name__})") from None


def decode_image(msg: Any) -> tuple[np.ndarray, str]:
    """Pixels of a ``sensor_msgs/Image`` as a native-endian (H, W) or (H, W, C) array.

    Honours ``encoding`` (see :data:`ENCODINGS`), ``step`` (row stride in bytes, which may
    include padding) and ``is_bigendian``.

    Returns:
        (array, encoding): the array owns its memory (safe to keep after the message is gone).

    Raises:
        DecodeError: unknown encoding, a step smaller than a row, or fewer bytes than
            ``step * height``.
    """
    height = _positive_int(msg, "height")
    width = _positive_int(msg, "width")
    encoding = getattr(msg, "encoding", None)
    if encoding not in ENCODINGS:
        raise DecodeError(f"image.encoding: unsupported {encoding!r} (supported: {', '.join(ENCODINGS)})")
    channels, kind = ENCODINGS[encoding]
    itemsize = np.dtype(kind).itemsize
    row_bytes = width * channels * itemsize
    step = getattr(msg, "step", None)
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
        raise DecodeError(f"image.step: must be an integer, got {step!r}")
    if step < row_bytes:
        raise DecodeError(f"image.step: {step} bytes is less than one row of {width} x {encoding} ({row_bytes} bytes)")
    big = getattr(msg, "is_bigendian", 0)
    if big not in (0, 1, True, False):
        raise DecodeError(f"image.is_bigendian: must be 0 or 1, got {big!r}")
    buf = _buffer(getattr(msg, "data", None))
    # The last row need not carry its padding.
    needed = step * (height - 1) + row_bytes
    if buf.size < needed:
        raise DecodeError(f"image.data: {buf.size} bytes, need {needed} for {height} rows of step {step} (truncated)")
    if buf.size >= step * height:
        rows = buf[: step * height].reshape(height, step)
    else:
        rows = np.zeros((height, step), dtype=np.uint8)
        rows.reshape(-1)[:needed] = buf[:needed]
    pixels = np.ascontiguousarray(rows[:, :row_bytes])
    dtype = np.dtype(kind).newbyteorder(">" if big else "<") if itemsize > 1 else np.dtype(kind)
    arr = pixels.view(dtype).reshape(height, width, channels) if channels > 1 else pixels.view(dtype).reshape(height, width)
    return arr.astype(np.dtype(kind).newbyteorder("="), copy=True), encoding


def decode_rgb(msg: Any) -> np.ndarray:
    """A colour (or mono) image as (H, W, 3) uint8 in RGB order."""
    arr, encoding = decode_image(msg)
    order = _COLOR_ORDER.get(encoding)
    if order is None:
        raise DecodeError(f"image.encoding: {encoding!r} is not a colour encoding (expected rgb8, bgr8, rgba8, bgra8 or mono8)")
    if order == "mono":
        return np.repeat(arr[:, :, None], 3, axis=2)
    if order in ("bgr", "bgra"):
        return np.ascontiguousarray(arr[:, :, 2::-1])
    return np.ascontiguousarray(arr[:, :, :3])


def decode_depth(msg: Any) -> np.ndarray:
    """A depth image as (H, W) float32 metres, NaN where unknown.

    ``16UC1``/``mono16`` are millimetres with 0 = no return (the real HSR's Xtion);
    ``32FC1`` are metres with 0, negative or non-finite = no return (Gazebo).
    """
    arr, encoding = decode_image(msg)
    if encoding in ("16UC1", "mono16"):
        out = arr.astype(np.float32) * np.float32(1e-3)
        out[arr == 0] = np.nan
        return out
    if encoding == "32FC1":
        out = arr.astype(np.float32)
        out[~(np.isfinite(out) & (out > 0))] = np.nan
        return out
    raise DecodeError(f"image.encoding: {encoding!r} is not a depth encoding (expected 16UC1 or 32FC1)")


def decode_camera_info(msg: Any, *, width: int | None = None, height: int | None = None) -> CameraIntrinsics:
    """Pinhole intrinsics from a ``sensor_msgs/CameraInfo`` (``k``, or ROS 1 ``K``).

    ROS (like OpenCV) puts pixel centres at integer coordinates; the tracker puts pixel ``u``'s
    centre at ``u + 0.5`` (so that a box ``(u0, u1)`` is inclusive-exclusive and the image centre
    is ``width / 2``), hence ``cx = K[2] + 0.5`` and ``cy = K[5] + 0.5``. Where the principal point
    is missing (``K[2] == 0`` or ``K[5] == 0``, as the HSR's Gazebo model publishes), it falls back
    to the image centre. ``width``/``height`` override the message's (0 in some drivers).
    """
    k = _get(msg, "k", "K")
    try:
        k = np.asarray(k, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DecodeError("camera_info.k: not numeric") from None
    if k.size != 9:
        raise DecodeError(f"camera_info.k: expected 9 values, got {k.size}")
    if not np.all(np.isfinite(k)):
        raise DecodeError(f"camera_info.k: non-finite value in {k.tolist()}")
    try:
        w = int(width) if width else int(getattr(msg, "width", 0) or 0)
        h = int(height) if height else int(getattr(msg, "height", 0) or 0)
    except (TypeError, ValueError, OverflowError):
        raise DecodeError(f"camera_info.width/height: must be whole numbers, got {getattr(msg, 'width', None)!r} x "
                          f"{getattr(msg, 'height', None)!r}") from None
    if w <= 0 or h <= 0:
        raise DecodeError(f"camera_info.width/height: must be positive, got {w} x {h}")
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if fx <= 0 or fy <= 0:
        raise DecodeError(f"camera_info.k: focal lengths must be positive, got fx={fx}, fy={fy}")
    cx = w / 2.0 if cx == 0.0 else cx + 0.5
    cy = h / 2.0 if cy == 0.0 else cy + 0.5
    return CameraIntrinsics(fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy), width=w, height=h)


def camera_info_k(intrinsics: CameraIntrinsics) -> list[float]:
    """The ``CameraInfo.k`` (ROS pixel-centre convention) of tracker intrinsics; inverse of :func:`decode_camera_info`."""
    i = intrinsics
    return [i.fx, 0.0, i.cx - 0.5, 0.0, i.fy, i.cy - 0.5, 0.0, 0.0, 1.0]


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z, rad) of a unit quaternion."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


@dataclass(frozen=True)
class Odometry2D:
    """Planar odometry: pose in the odometry frame and twist in the base frame."""

    t: float
    x: float
    y: float
    theta: float
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    frame_id: str = ""


def decode_odometry(msg: Any) -> Odometry2D:
    """``nav_msgs/Odometry`` -> :class:`Odometry2D`; NaN anywhere in the pose raises DecodeError."""
    t = _header_time(msg)
    try:
        pose = msg.pose.pose
        p, o = pose.position, pose.orientation
        values = [float(p.x), float(p.y), float(o.x), float(o.y), float(o.z), float(o.w)]
    except (AttributeError, TypeError, ValueError):
        raise DecodeError("odometry.pose.pose: missing or non-numeric position/orientation") from None
    if not all(math.isfinite(v) for v in values):
        raise DecodeError(f"odometry.pose.pose: non-finite value in {values}")
    qx, qy, qz, qw = values[2:]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if norm < 1e-6:
        raise DecodeError("odometry.pose.pose.orientation: zero quaternion")
    yaw = yaw_from_quaternion(qx / norm, qy / norm, qz / norm, qw / norm)
    vx = vy = wz = 0.0
    try:
        tw = msg.twist.twist
        vel = [float(tw.linear.x), float(tw.linear.y), float(tw.angular.z)]
        if all(math.isfinite(v) for v in vel):
            vx, vy, wz = vel
    except (AttributeError, TypeError, ValueError):
        pass
    frame = str(getattr(getattr(msg, "header", None), "frame_id", "") or "")
    return Odometry2D(t=t, x=values[0], y=values[1], theta=yaw, vx=vx, vy=vy, wz=wz, frame_id=frame)


@dataclass(frozen=True)
class HeadJoints:
    """Head joint positions (rad) at time ``t``; positive tilt looks up."""

    t: float
    pan: float
    tilt: float


def decode_joint_state(msg: Any, *, pan_joint: str = "head_pan_joint", tilt_joint: str = "head_tilt_joint") -> HeadJoints:
    """Head pan/tilt from a ``sensor_msgs/JointState``.

    Raises:
        DecodeError: the message lacks either head joint (e.g. an arm-only joint state),
            ``name`` and ``position`` differ in length, or a head position is not finite.
    """
    t = _header_time(msg)
    try:
        names = [str(n) for n in _get(msg, "name")]
        positions = [float(p) for p in _get(msg, "position")]
    except (TypeError, ValueError):
        raise DecodeError("joint_state.name/position: expected a list of names and a list of numbers") from None
    if len(names) != len(positions):
        raise DecodeError(f"joint_state: {len(names)} names but {len(positions)} positions")
    missing = [j for j in (pan_joint, tilt_joint) if j not in names]
    if missing:
        raise DecodeError(f"joint_state: no head joint {', '.join(missing)} (has {', '.join(names) or 'none'})")
    pan = float(positions[names.index(pan_joint)])
    tilt = float(positions[names.index(tilt_joint)])
    if not (math.isfinite(pan) and math.isfinite(tilt)):
        raise DecodeError(f"joint_state: non-finite head position pan={pan}, tilt={tilt}")
    return HeadJoints(t=t, pan=pan, tilt=tilt)


def decode_scan(msg: Any) -> tuple[float, np.ndarray, np.ndarray]:
    """``sensor_msgs/LaserScan`` -> (t, angles, ranges) with out-of-range returns set to inf."""
    t = _header_time(msg)
    try:
        a0 = float(msg.angle_min)
        da = float(msg.angle_increment)
        rmin, rmax = float(msg.range_min), float(msg.range_max)
        ranges = np.asarray(msg.ranges, dtype=np.float64).reshape(-1)
    except (AttributeError, TypeError, ValueError):
        raise DecodeError("scan: missing or non-numeric angle/range fields") from None
    if not all(math.isfinite(v) for v in (a0, da)):
        raise DecodeError(f"scan: non-finite angle_min/angle_increment ({a0}, {da})")
    angles = a0 + da * np.arange(ranges.size)
    bad = ~np.isfinite(ranges) | (ranges < rmin) | (ranges > rmax)
    ranges = np.where(bad, np.inf, ranges)
    return t, angles, ranges


def encode_image(msg: Any, array: np.ndarray, encoding: Literal["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "16UC1", "32FC1"]) -> Any:
    """Fill ``msg`` (an Image or anything with its attributes) from an array; returns ``msg``.

    Little-endian, no row padding. ``array`` must match the encoding's channels and dtype.
    """
    channels, kind = ENCODINGS[encoding]
    arr = np.asarray(array)
    shape_ok = arr.ndim == 2 if channels == 1 else (arr.ndim == 3 and arr.shape[2] == channels)
    if not shape_ok:
        raise DecodeError(f"encode_image: array of shape {arr.shape} does not fit {encoding}")
    arr = np.ascontiguousarray(arr, dtype=np.dtype(kind).newbyteorder("<"))
    msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(arr.shape[1] * channels * arr.dtype.itemsize)
    msg.data = arr.tobytes()
    return msg


def encode_depth_16uc1(msg: Any, depth_m: np.ndarray) -> Any:
    """Fill ``msg`` with metres as 16UC1 millimetres (NaN, non-positive or > 65.535 m -> 0)."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d * 1000.0), 0.0)
    mm = np.where(mm > 65535, 0, mm).astype(np.uint16)
    return encode_image(msg, mm, "16UC1")
