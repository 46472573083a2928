"""The run log's wire format: topics, JSON schemas, and the JSON form of the tracker's types.

Each type's encoder and decoder sit side by side (``command_to_json`` / ``command_from_json``...),
so that the writer and the reader cannot drift apart. JSON has no NaN or infinity:
:func:`to_json` writes such values as ``null`` and :func:`array_from_json` reads them back as NaN.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from tracker.types import BoxOccluder, Command, Detection, SphereOccluder

__all__ = [
    "TOPICS", "SCHEMAS", "FLOAT32", "to_json", "array_from_json", "command_to_json", "command_from_json",
    "detection_to_json", "detection_from_json", "occluder_to_json", "occluder_from_json",
]

TOPICS = {
    "snapshot": "/activetrack/snapshot",
    "frame": "/activetrack/frame",
    "command": "/activetrack/command",
    "particles": "/activetrack/particles",
    "operator": "/activetrack/operator",
    "ground_truth": "/activetrack/ground_truth",
    "depth": "/activetrack/depth",
    "rgb": "/activetrack/rgb",
}
"""Channel key -> topic (the table of the package docstring)."""

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
_NUM_OR_NULL = {"type": ["number", "null"]}
_ARRAY = {"type": "array", "items": _NUM_OR_NULL}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}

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
    "command": ("geometry_msgs/msg/Twist", {
        "title": "geometry_msgs/msg/Twist",
        "description": "Base velocity in the base frame, as sent to the robot.",
        "type": "object",
        "properties": {"linear": _VEC3, "angular": _VEC3},
    }),
    "particles": ("foxglove.PointCloud", {
        "title": "foxglove.PointCloud",
        "description": "Particles of the target belief: float32 x, y, z, weight per point.",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": {"type": "object", "properties": {
                "position": _VEC3,
                "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")}},
            }},
            "point_stride": {"type": "integer"},
            "fields": {"type": "array", "items": {"type": "object", "properties": {
                "name": {"type": "string"}, "offset": {"type": "integer"}, "type": {"type": "integer"}}}},
            "data": {"type": "string", "contentEncoding": "base64"},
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
    "image": ("foxglove.RawImage", {
        "title": "foxglove.RawImage",
        "type": "object",
        "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer"},
            "height": {"type": "integer"}, "encoding": {"type": "string"}, "step": {"type": "integer"},
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    }),
}
"""Schema key -> (schema name, JSON schema); the ``depth`` and ``rgb`` channels share ``image``."""

FLOAT32 = 7  # foxglove.NumericType.FLOAT32


def to_json(x: Any) -> Any:
    """Make ``x`` JSON-safe: arrays to lists, non-finite floats to None, tuples to lists."""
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
    return str(x)


def array_from_json(x: Any, n: int | None = None) -> np.ndarray:
    """Read back a list written by :func:`to_json` (None -> NaN)."""
    if x is None:
        return np.full(n or 0, np.nan)
    a = np.array([np.nan if v is None else v for v in x], dtype=np.float64)
    return a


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
                    "point": None if d.point is None else list(d.point)})


def detection_from_json(d: Mapping) -> Detection:
    """The inverse of :func:`detection_to_json`."""
    point = d.get("point")
    return Detection(label=str(d["label"]), bbox=tuple(array_from_json(d["bbox"]).tolist()),
                     score=math.nan if d.get("score") is None else float(d["score"]),
                     point=None if point is None else tuple(array_from_json(point).tolist()))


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
