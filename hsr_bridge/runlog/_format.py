"""The run log's wire format: topics, frames, JSON schemas and ROS 2 message definitions, and the
encoders and decoders of each record.

Each type's encoder and decoder sit side by side (``command_to_json`` / ``command_from_json``,
``point_cloud_msg`` / ``point_cloud_from_msg``...), so that the writer and the reader cannot drift apart.
JSON has no NaN or infinity: :func:`to_json` writes such values as ``null`` and :func:`array_from_json`
reads them back as NaN. ROS 2 messages are built as mappings that ``mcap_ros2`` serialises to CDR
against the ``ros2msg`` text of :func:`ros2msg_definition`.

The ``.msg`` files under ``msg/`` are the ROS 2 Jazzy definitions (common_interfaces 5.3.6,
rcl_interfaces 2.0.3; Apache-2.0) with their comments removed and every field type written with its
package, so that each file stands alone.
"""

from __future__ import annotations

import base64
import dataclasses
import math
import re
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tracker.snapshot import TargetSnapshot
from tracker.types import Action, BoxOccluder, CameraIntrinsics, Command, Detection, RobotConfiguration, SphereOccluder

__all__ = [
    "FORMAT", "TOPICS", "FRAMES", "SCHEMAS", "ROS_TYPES", "PREVIEW_ROS_TYPE",
    "to_json", "array_from_json", "matrix_from_json", "RELOCATION_SHAPE", "command_to_json", "command_from_json", "detection_to_json", "detection_from_json",
    "target_to_json", "target_from_json",
    "occluder_to_json", "occluder_from_json",
    "ros2msg_definition", "log_time_ns", "stamp", "twist_msg", "odometry_msg", "joint_state_msg", "camera_info_msg",
    "estimate_msg", "point_cloud_msg", "point_cloud_from_msg", "rgb_msg", "rgb_from_msg", "preview_msg", "depth_msg",
    "depth_from_msg",
    "markers_msg", "legacy_point_cloud_from_json", "legacy_image_from_json",
]

FORMAT = "activetrack run log 2"
"""The ``format`` value of the ``activetrack`` metadata record: 2 writes the standard channels as ROS 2 CDR;
1 (before) wrote every channel as JSON."""

TOPICS = {
    "snapshot": "/activetrack/snapshot",
    "frame": "/activetrack/frame",
    "operator": "/activetrack/operator",
    "ground_truth": "/activetrack/ground_truth",
    "command": "/activetrack/command",
    "odometry": "/activetrack/odom",
    "joint_states": "/activetrack/joint_states",
    "camera_info": "/activetrack/camera_info",
    "estimate": "/activetrack/estimate",
    "particles": "/activetrack/particles",
    "markers": "/activetrack/markers",
    "depth": "/activetrack/depth",
    "rgb": "/activetrack/rgb",
    "preview": "/activetrack/camera_preview",
}
"""Channel key -> topic (the table of the package docstring)."""

FRAMES = {
    "odom": "odom",
    "base": "base_footprint",
    "camera": "head_rgbd_sensor_rgb_frame",
}
"""The frame ids the channels are stamped in: the tracker works in ``odom`` (its base pose ``q`` is the
odometry's), the base twist is in ``base_footprint``, the images in the HSR's head camera frame."""

HEAD_JOINTS = ("head_pan_joint", "head_tilt_joint")
"""Joint names of ``q``'s pan and tilt, as the HSR publishes them."""

ROS_TYPES = {
    "command": "geometry_msgs/msg/Twist",
    "odometry": "nav_msgs/msg/Odometry",
    "joint_states": "sensor_msgs/msg/JointState",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "estimate": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "particles": "sensor_msgs/msg/PointCloud2",
    "markers": "visualization_msgs/msg/MarkerArray",
    "depth": "sensor_msgs/msg/Image",
    "rgb": "sensor_msgs/msg/CompressedImage",
}
"""Channel key -> ROS 2 type of the standard channels written as CDR; the other channels are JSON
(:data:`SCHEMAS`), but for the camera preview (:data:`PREVIEW_ROS_TYPE`)."""

PREVIEW_ROS_TYPE = "sensor_msgs/msg/CompressedImage"
"""ROS 2 type (CDR) of the ``preview`` channel: the small JPEG camera preview a log keeps when it has no full
images (so never beside ``rgb`` and ``depth``, which is why it is not one of :data:`ROS_TYPES`)."""

MSG_DIR = Path(__file__).with_name("msg")
_PRIMITIVES = frozenset(("bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
                         "uint32", "int64", "uint64", "string", "wstring"))
_SEPARATOR = "=" * 80


def _field_package_types(text: str) -> list[str]:
    """The ``pkg/Type`` of each non-primitive field of a ``.msg`` text, in order."""
    out = []
    for line in text.splitlines():
        if not line.strip():
            continue
        base = re.sub(r"(\[.*\]|<=\d+)$", "", line.split()[0])
        if base not in _PRIMITIVES:
            out.append(base)
    return out


@lru_cache(maxsize=None)
def ros2msg_definition(datatype: str) -> str:
    """The complete ``ros2msg`` text of ``datatype`` (``"pkg/msg/Type"``), from the shipped ``.msg`` files.

    As rosbag2 stores it: the type's own definition, then each type it uses (recursively, once),
    under a line of 80 ``=`` and a ``MSG: pkg/Type`` line.

    Raises:
        FileNotFoundError: a type whose ``.msg`` file is not shipped.
    """
    pkg, _, name = datatype.split("/")

    def text_of(pkg_type: str) -> str:
        p, t = pkg_type.split("/")
        return (MSG_DIR / p / f"{t}.msg").read_text()

    top = text_of(f"{pkg}/{name}")
    parts, seen, todo = [top], set(), _field_package_types(top)
    while todo:
        dep = todo.pop(0)
        if dep in seen:
            continue
        seen.add(dep)
        text = text_of(dep)
        parts.append(f"{_SEPARATOR}\nMSG: {dep}\n{text}")
        todo.extend(_field_package_types(text))
    return "".join(parts)


_NUM_OR_NULL = {"type": ["number", "null"]}
_ARRAY = {"type": "array", "items": _NUM_OR_NULL}

SCHEMAS: dict[str, tuple[str, dict]] = {
    "snapshot": ("activetrack.Snapshot", {
        "title": "activetrack.Snapshot",
        "description": "One agent cycle (tracker.snapshot.Snapshot without particles and candidates).",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"}, "t": {"type": "number"}, "wall_time": {"type": "number"},
            "q": _ARRAY, "estimate": _ARRAY, "context_belief": _ARRAY, "theta": _ARRAY,
            "believed_context": {"type": "integer"}, "target_detected": {"type": "boolean"},
            "action": {"type": ["integer", "null"]}, "action_status": {"type": "string"},
            "override": {"type": "string"}, "q_star": {"type": ["array", "null"], "items": _NUM_OR_NULL},
            "command": {"type": "object"}, "detections": {"type": "array"}, "occluders": {"type": "array"},
            "num_particles": {"type": "integer"}, "num_candidates": {"type": "integer"},
            "best_utility": _NUM_OR_NULL, "cycle_latency_s": {"type": "number"},
            "stopped": {"type": "boolean"}, "failed": {"type": "boolean"},
            "events": {"type": "array", "items": {"type": "string"}},
            "relocation": {"type": "array", "items": _ARRAY,
                           "description": "per action (Track, Search, ActiveMove): [probability that it re-locates "
                                          "the target, expected duration (s)]; null where none was computed"},
        },
    }),
    "frame": ("activetrack.Frame", {
        "title": "activetrack.Frame",
        "description": "The cycle's input frame without raw images (tracker.types.Frame).",
        "type": "object",
        "properties": {
            "cycle": {"type": "integer"}, "t": {"type": "number"}, "q": _ARRAY,
            "intrinsics": {"type": "object"}, "detections": {"type": "array"},
            "scan": {"type": ["object", "null"]}, "depth_shape": {"type": ["array", "null"]},
            "has_rgb": {"type": "boolean"},
        },
    }),
        "operator": ("activetrack.OperatorEvent", {
        "title": "activetrack.OperatorEvent",
        "type": "object",
        "properties": {"t": {"type": "number"}, "wall_time": {"type": "number"}, "kind": {"type": "string"},
                       "detail": {"type": "string"}},
    }),
    "ground_truth": ("activetrack.GroundTruth", {
        "title": "activetrack.GroundTruth",
        "description": "What the simulator knows and the tracker does not.",
        "type": "object",
        "properties": {"cycle": {"type": "integer"}, "t": {"type": "number"}, "target_position": _ARRAY,
                       "target_visible": {"type": ["boolean", "null"]}, "data": {"type": "object"}},
    }),
}
"""Channel key -> (schema name, JSON schema) of the channels written as JSON."""


def to_json(x: Any) -> Any:
    """Make ``x`` JSON-safe: arrays to lists, non-finite floats to None, tuples to lists, dataclasses to objects."""
    if x is None or isinstance(x, (bool, str)):
        return x
    if isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.ndarray):
        if x.dtype.kind in "fc":
            a = np.asarray(x, dtype=np.float64)
            out = a.astype(object)
            out[~np.isfinite(a)] = None
            return out.tolist()
        return x.tolist()
    if isinstance(x, Mapping):
        return {str(k): to_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_json(v) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: to_json(getattr(x, f.name)) for f in dataclasses.fields(x)}
    return str(x)


def array_from_json(x: Any, n: int | None = None) -> np.ndarray:
    """Read back a list written by :func:`to_json` (None -> NaN)."""
    if x is None:
        return np.full(n or 0, np.nan)
    a = np.array([np.nan if v is None else v for v in x], dtype=np.float64)
    return a


RELOCATION_SHAPE = (3, 2)
"""Shape of ``Snapshot.relocation``: a row per action (Track, Search, ActiveMove), (probability, duration s)."""


def matrix_from_json(x: Any, shape: tuple[int, int]) -> np.ndarray:
    """Read back a nested list written by :func:`to_json` (None -> NaN); missing or malformed: all NaN."""
    try:
        a = np.array([[np.nan if v is None else float(v) for v in row] for row in x], dtype=np.float64)
    except (TypeError, ValueError):
        return np.full(shape, np.nan)
    return a if a.shape == shape else np.full(shape, np.nan)


def command_to_json(c: Command) -> dict:
    """A :class:`~tracker.types.Command` as JSON (a goal left as None stays None)."""
    return to_json({"vx": c.vx, "vy": c.vy, "wz": c.wz, "pan": c.pan, "tilt": c.tilt})


def command_from_json(d: Mapping) -> Command:
    """The inverse of :func:`command_to_json`."""

    def f(k):
        v = d.get(k)
        return math.nan if v is None else float(v)

    return Command(vx=f("vx"), vy=f("vy"), wz=f("wz"),
                   pan=None if d.get("pan") is None else float(d["pan"]),
                   tilt=None if d.get("tilt") is None else float(d["tilt"]))


def detection_to_json(d: Detection) -> dict:
    """A :class:`~tracker.types.Detection` as JSON."""
    return to_json({"label": d.label, "bbox": list(d.bbox), "score": d.score,
                    "point": None if d.point is None else list(d.point),
                    **({} if d.target is None else {"target": d.target})})  # a target's name: only with several


def target_to_json(part: TargetSnapshot) -> dict:
    """One target's part of a cycle (:class:`~tracker.snapshot.TargetSnapshot`) as JSON, without its particles."""
    return to_json({"name": part.name, "estimate": np.asarray(part.estimate, dtype=np.float64),
                    "context_belief": np.asarray(part.context_belief, dtype=np.float64),
                    "theta": np.asarray(part.theta, dtype=np.float64), "action": None if part.action is None else int(part.action),
                    "failed": bool(part.failed), "served": bool(part.served), "unseen_s": float(part.unseen_s)})


def target_from_json(d: Mapping, t: float) -> TargetSnapshot:
    """The inverse of :func:`target_to_json` (no particles), at the cycle's time ``t``."""
    return TargetSnapshot(name=str(d["name"]), t=t, estimate=array_from_json(d["estimate"], 3),
                          context_belief=array_from_json(d["context_belief"], 4), theta=array_from_json(d["theta"], 4),
                          action=None if d.get("action") is None else Action(int(d["action"])), failed=bool(d.get("failed")),
                          served=bool(d.get("served")), unseen_s=float(d.get("unseen_s") or 0.0))


def detection_from_json(d: Mapping) -> Detection:
    """The inverse of :func:`detection_to_json`."""
    point = d.get("point")
    return Detection(label=str(d["label"]), bbox=tuple(array_from_json(d["bbox"]).tolist()),
                     score=math.nan if d.get("score") is None else float(d["score"]),
                     point=None if point is None else tuple(array_from_json(point).tolist()),
                     target=None if d.get("target") is None else str(d["target"]))


def occluder_to_json(o: Any) -> dict:
    """A box or sphere occluder as JSON; any other kind is stored by its type name and repr."""
    if isinstance(o, BoxOccluder):
        return to_json({"type": "box", "name": o.name, "center": list(o.center), "size": list(o.size)})
    if isinstance(o, SphereOccluder):
        return to_json({"type": "sphere", "name": o.name, "center": list(o.center), "radius": o.radius})
    return {"type": type(o).__name__, "repr": repr(o)}


def occluder_from_json(d: Mapping) -> Any:
    """The inverse of :func:`occluder_to_json` (an unknown kind comes back as its mapping)."""
    if d.get("type") == "box":
        return BoxOccluder(center=tuple(array_from_json(d["center"]).tolist()), size=tuple(array_from_json(d["size"]).tolist()), name=d["name"])
    if d.get("type") == "sphere":
        return SphereOccluder(center=tuple(array_from_json(d["center"]).tolist()), radius=float(d["radius"]), name=d["name"])
    return dict(d)


# ---------------------------------------------------------------------------------- ROS 2 messages
_POINT_FIELDS = ("x", "y", "z", "weight")
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
_DEPTH_ENCODING = "16UC1"


def log_time_ns(t: float) -> int:
    """Log time in ns from seconds; negative or non-finite times become 0."""
    try:
        f = float(t)
    except (TypeError, ValueError):
        return 0
    if not math.isfinite(f) or f <= 0:
        return 0
    return int(round(f * 1e9))


def stamp(t: float) -> dict:
    """``builtin_interfaces/Time`` of a time in seconds (:func:`log_time_ns`)."""
    ns = log_time_ns(t)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(t: float, frame: str) -> dict:
    return {"stamp": stamp(t), "frame_id": FRAMES[frame]}


def _quaternion_z(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * yaw), "w": math.cos(0.5 * yaw)}


def twist_msg(c: Command) -> dict:
    """``geometry_msgs/Twist`` of a command's base velocity (in ``base_footprint``; the head goals are in the snapshot)."""
    return {"linear": {"x": float(c.vx), "y": float(c.vy), "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(c.wz)}}


def odometry_msg(t: float, q: RobotConfiguration) -> dict:
    """``nav_msgs/Odometry``: the base pose of ``q`` in ``odom``, child ``base_footprint`` (no twist: zeros)."""
    return {"header": _header(t, "odom"), "child_frame_id": FRAMES["base"],
            "pose": {"pose": {"position": {"x": float(q.x), "y": float(q.y), "z": 0.0},
                              "orientation": _quaternion_z(q.theta)}}}


def joint_state_msg(t: float, q: RobotConfiguration) -> dict:
    """``sensor_msgs/JointState``: the head pan and tilt of ``q`` (rad)."""
    return {"header": {"stamp": stamp(t), "frame_id": ""}, "name": list(HEAD_JOINTS),
            "position": [float(q.pan), float(q.tilt)]}


def camera_info_msg(t: float, intr: CameraIntrinsics) -> dict:
    """``sensor_msgs/CameraInfo`` of pinhole intrinsics (no distortion) in the head camera frame."""
    k = [intr.fx, 0.0, intr.cx, 0.0, intr.fy, intr.cy, 0.0, 0.0, 1.0]
    return {"header": _header(t, "camera"), "height": int(intr.height), "width": int(intr.width),
            "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": [float(v) for v in k],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [float(intr.fx), 0.0, float(intr.cx), 0.0, 0.0, float(intr.fy), float(intr.cy), 0.0, 0.0, 0.0, 1.0, 0.0]}


def estimate_msg(t: float, estimate: np.ndarray, particles: np.ndarray, weights: np.ndarray) -> dict:
    """``geometry_msgs/PoseWithCovarianceStamped`` in ``odom``: the target estimate and the weighted covariance
    of the (whole) particle set about it; the target is a point, so the orientation is identity and its
    rows of the covariance are zero."""
    pts = np.asarray(particles, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    cov = np.zeros((6, 6))
    if len(pts) and w.shape[0] == pts.shape[0] and w.sum() > 0:
        d = pts - np.asarray(estimate, dtype=np.float64).reshape(1, 3)
        cov[:3, :3] = (w[:, None] * d).T @ d / w.sum()
    e = np.asarray(estimate, dtype=np.float64).reshape(3)
    return {"header": _header(t, "odom"), "pose": {
        "pose": {"position": {"x": float(e[0]), "y": float(e[1]), "z": float(e[2])}, "orientation": _quaternion_z(0.0)},
        "covariance": cov.reshape(-1).tolist()}}


def point_cloud_msg(t: float, positions: np.ndarray, weights: np.ndarray) -> dict:
    """``sensor_msgs/PointCloud2`` in ``odom``: one float32 (x, y, z, weight) point per particle."""
    cloud = np.concatenate([np.asarray(positions, dtype=np.float64).reshape(-1, 3),
                            np.asarray(weights, dtype=np.float64).reshape(-1, 1)], axis=1).astype("<f4")
    step = 4 * len(_POINT_FIELDS)
    return {"header": _header(t, "odom"), "height": 1, "width": int(cloud.shape[0]),
            "fields": [{"name": n, "offset": 4 * i, "datatype": _FLOAT32, "count": 1} for i, n in enumerate(_POINT_FIELDS)],
            "is_bigendian": False, "point_step": step, "row_step": step * int(cloud.shape[0]),
            "data": np.ascontiguousarray(cloud).tobytes(), "is_dense": True}


def point_cloud_from_msg(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(positions (K, 3), weights (K,)) as float32 from a decoded :func:`point_cloud_msg`, found by field name."""
    offsets = {f.name: f.offset for f in msg.fields}
    dtype = np.dtype({"names": list(_POINT_FIELDS), "formats": ["<f4"] * 4,
                      "offsets": [offsets[n] for n in _POINT_FIELDS], "itemsize": msg.point_step})
    rec = np.frombuffer(bytes(msg.data), dtype=dtype, count=msg.width * msg.height)
    return np.stack([rec["x"], rec["y"], rec["z"]], axis=1), rec["weight"].copy()


def rgb_msg(t: float, rgb: np.ndarray) -> dict:
    """``sensor_msgs/CompressedImage`` (lossless PNG) of an (H, W, 3) uint8 RGB image, in the head camera frame."""
    import cv2

    ok, png = cv2.imencode(".png", np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[:, :, ::-1]))
    if not ok:
        raise ValueError("run log: the RGB image does not encode as PNG")
    return {"header": _header(t, "camera"), "format": "png", "data": png.tobytes()}


def preview_msg(t: float, rgb: np.ndarray, *, max_width: int, jpeg_quality: int) -> dict:
    """``sensor_msgs/CompressedImage`` (JPEG) of an (H, W, 3) uint8 RGB image shrunk to at most ``max_width``
    pixels wide (aspect kept; a narrower image is kept as it is): the run log's small camera preview."""
    import cv2

    img = np.ascontiguousarray(np.asarray(rgb, dtype=np.uint8)[:, :, :3])
    h, w = img.shape[:2]
    if w > max_width:
        img = cv2.resize(img, (int(max_width), max(1, round(h * max_width / w))), interpolation=cv2.INTER_AREA)
    ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(img[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:
        raise ValueError("run log: the camera preview does not encode as JPEG")
    return {"header": _header(t, "camera"), "format": "jpeg", "data": jpg.tobytes()}


def rgb_from_msg(msg: Any) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image of a decoded :func:`rgb_msg` or :func:`preview_msg`."""
    import cv2

    bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"run log: undecodable {msg.format!r} image")
    return np.ascontiguousarray(bgr[:, :, ::-1])


def depth_msg(t: float, depth: np.ndarray) -> dict:
    """``sensor_msgs/Image`` ``16UC1`` of an (H, W) depth image in metres, in the head camera frame.

    REP 118's integer form: millimetres, 0 where unknown (NaN, non-positive or beyond 65.535 m); a third of
    the size of ``32FC1`` once compressed, at 1 mm resolution.
    """
    d = np.asarray(depth, dtype=np.float64)
    mm = np.round(np.where(np.isfinite(d), d, 0.0) * 1000.0)
    mm = np.where((mm > 0) & (mm <= 65535), mm, 0).astype("<u2")
    return {"header": _header(t, "camera"), "height": int(mm.shape[0]), "width": int(mm.shape[1]),
            "encoding": _DEPTH_ENCODING, "is_bigendian": 0, "step": int(mm.shape[1] * 2), "data": mm.tobytes()}


def depth_from_msg(msg: Any) -> np.ndarray:
    """The (H, W) float32 depth in metres (NaN where unknown) of a decoded :func:`depth_msg`."""
    if msg.encoding != _DEPTH_ENCODING:
        raise ValueError(f"run log: depth encoding {msg.encoding!r}, expected {_DEPTH_ENCODING}")
    mm = np.frombuffer(bytes(msg.data), "<u2").reshape(msg.height, msg.width)
    return np.where(mm > 0, mm.astype(np.float32) / np.float32(1000.0), np.float32(np.nan))


_MARKER = {"CUBE": 1, "SPHERE": 2, "ARROW": 0, "DELETEALL": 3}
_COLORS = {"occluders": (0.55, 0.55, 0.6, 0.5), "q_star": (0.1, 0.8, 0.2, 0.9)}


def _marker(t: float, ns: str, mid: int, kind: str, position: Any, scale: Any, yaw: float = 0.0) -> dict:
    r, g, b, a = _COLORS[ns]
    return {"header": _header(t, "odom"), "ns": ns, "id": mid, "type": _MARKER[kind], "action": 0,
            "pose": {"position": dict(zip("xyz", map(float, position))), "orientation": _quaternion_z(yaw)},
            "scale": dict(zip("xyz", map(float, scale))), "color": {"r": r, "g": g, "b": b, "a": a}}


def markers_msg(t: float, occluders: Any, q_star: np.ndarray | None) -> dict:
    """``visualization_msgs/MarkerArray`` in ``odom``: a DELETEALL, then the occluders the tracker used (boxes as
    CUBE, spheres as SPHERE, namespace ``occluders``) and the chosen next base pose q* (an ARROW, ``q_star``)."""
    markers = [{"header": _header(t, "odom"), "action": _MARKER["DELETEALL"]}]
    for i, o in enumerate(occluders):
        if isinstance(o, BoxOccluder):
            markers.append(_marker(t, "occluders", i, "CUBE", o.center, o.size))
        elif isinstance(o, SphereOccluder):
            markers.append(_marker(t, "occluders", i, "SPHERE", o.center, [2.0 * o.radius] * 3))
    if q_star is not None:
        q = np.asarray(q_star, dtype=np.float64).reshape(-1)
        markers.append(_marker(t, "q_star", 0, "ARROW", (q[0], q[1], 0.0), (0.4, 0.05, 0.05), yaw=float(q[2])))
    return {"markers": markers}


# ------------------------------------------------------------- the all-JSON format ("run log 1")
def legacy_point_cloud_from_json(d: Mapping) -> tuple[np.ndarray, np.ndarray]:
    """(positions, weights) of a particle cloud in the first format's JSON ``foxglove.PointCloud``."""
    raw = np.frombuffer(base64.b64decode(d["data"]), dtype="<f4")
    cloud = raw.reshape(-1, int(d.get("point_stride", 16)) // 4)
    return cloud[:, :3].copy(), cloud[:, 3].copy()


def legacy_image_from_json(d: Mapping) -> np.ndarray:
    """The pixels of an image in the first format's JSON ``foxglove.RawImage`` (``rgb8`` or ``32FC1``)."""
    raw = base64.b64decode(d["data"])
    h, w = int(d["height"]), int(d["width"])
    if d.get("encoding") == "rgb8":
        return np.frombuffer(raw, np.uint8).reshape(h, w, 3).copy()
    return np.frombuffer(raw, "<f4").reshape(h, w).copy()
