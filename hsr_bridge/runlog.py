"""The run log: every cycle's inputs and outputs in an MCAP file, and ``activetrack metrics RUN.mcap``.

Channels (all ``message_encoding="json"`` with JSON-schema schemas, which Foxglove opens; the
``mcap-ros2-support`` package that would write ROS 2 CDR is not installed, so schema names follow
the ROS 2 or Foxglove type whose fields the JSON mirrors):

==============================  ===========================  ==========================================
topic                           schema                       one message per
==============================  ===========================  ==========================================
``/activetrack/snapshot``       ``activetrack.Snapshot``     cycle: belief, estimate, action, command...
``/activetrack/frame``          ``activetrack.Frame``        cycle: the frame's t, q, intrinsics,
                                                             detections, laser scan (no images)
``/activetrack/command``        ``geometry_msgs/msg/Twist``  cycle: base twist sent (after safety)
``/activetrack/particles``      ``foxglove.PointCloud``      cycle (optionally decimated): particles
                                                             x, y, z, weight as float32, frame ``map``
``/activetrack/operator``       ``activetrack.OperatorEvent`` operator input
``/activetrack/ground_truth``   ``activetrack.GroundTruth``  cycle, when the simulator knows the truth
``/activetrack/depth``, ``/rgb`` ``foxglove.RawImage``        cycle, only with ``include_images=True``
==============================  ===========================  ==========================================

Message log times are the frame time ``t`` in nanoseconds. JSON has no NaN or infinity: such
values are written as ``null`` and read back as NaN. A metadata record ``activetrack`` holds the
configuration when the writer was given one.

Data-loss bound: records are kept in an in-memory chunk which a background thread writes out
(``Writer.flush``) every ``flush_interval_s`` (0.5 s), so a killed process loses at most the last
second of cycles; :func:`read_run` reads a file that has no summary (the writer never finished) or
ends in a torn record, and flags it as ``truncated``.
"""

from __future__ import annotations

import argparse
import atexit
import base64
import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from tracker.config import TrackerConfig
from tracker.metrics import CycleRecord, Metrics, compute_metrics
from tracker.snapshot import Snapshot
from tracker.types import BoxOccluder, Command, Detection, Frame, SphereOccluder

__all__ = [
    "RunLogOptions",
    "RunLogWriter",
    "RunRecord",
    "SnapshotRecord",
    "FrameRecord",
    "OperatorRecord",
    "GroundTruthRecord",
    "ParticleRecord",
    "read_run",
    "records_for_metrics",
    "metrics_of_run",
    "make_listener",
    "main",
    "TOPICS",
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

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in ("x", "y", "z")}}
_NUM_OR_NULL = {"type": ["number", "null"]}
_ARRAY = {"type": "array", "items": _NUM_OR_NULL}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}

_SCHEMAS: dict[str, tuple[str, dict]] = {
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

_FLOAT32 = 7  # foxglove.NumericType.FLOAT32


@dataclass(frozen=True)
class RunLogOptions:
    """Parameters of the run log (not in :mod:`tracker.config`)."""

    flush_interval_s: float = 0.5
    """The background thread writes buffered records out this often (s); bounds the loss on a kill."""
    particles_every: int = 1
    """Write the particle cloud every this many cycles (0: never)."""
    max_particles: int = 500
    """At most this many particles per cloud (an even stride through the set)."""
    compression: str = "zstd"
    """Chunk compression: "zstd", "lz4" or "none"."""


# ----------------------------------------------------------------------------- JSON helpers
def _clean(x: Any) -> Any:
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
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return str(x)


def _arr(x: Any, n: int | None = None) -> np.ndarray:
    """Read back a list written by :func:`_clean` (None -> NaN)."""
    if x is None:
        return np.full(n or 0, np.nan)
    a = np.array([np.nan if v is None else v for v in x], dtype=np.float64)
    return a


def _command_dict(c: Command) -> dict:
    return _clean({"vx": c.vx, "vy": c.vy, "wz": c.wz, "pan": c.pan, "tilt": c.tilt})


def _command_from(d: Mapping) -> Command:
    def f(k):
        v = d.get(k)
        return math.nan if v is None else float(v)

    return Command(vx=f("vx"), vy=f("vy"), wz=f("wz"),
                   pan=None if d.get("pan") is None else float(d["pan"]),
                   tilt=None if d.get("tilt") is None else float(d["tilt"]))


def _detection_dict(d: Detection) -> dict:
    return _clean({"label": d.label, "bbox": list(d.bbox), "score": d.score,
                   "point": None if d.point is None else list(d.point)})


def _detection_from(d: Mapping) -> Detection:
    point = d.get("point")
    return Detection(label=str(d["label"]), bbox=tuple(_arr(d["bbox"]).tolist()),
                     score=math.nan if d.get("score") is None else float(d["score"]),
                     point=None if point is None else tuple(_arr(point).tolist()))


def _occluder_dict(o: Any) -> dict:
    if isinstance(o, BoxOccluder):
        return _clean({"type": "box", "name": o.name, "center": list(o.center), "size": list(o.size)})
    if isinstance(o, SphereOccluder):
        return _clean({"type": "sphere", "name": o.name, "center": list(o.center), "radius": o.radius})
    return {"type": type(o).__name__, "repr": repr(o)}


def _occluder_from(d: Mapping) -> Any:
    if d.get("type") == "box":
        return BoxOccluder(center=tuple(_arr(d["center"]).tolist()), size=tuple(_arr(d["size"]).tolist()), name=d["name"])
    if d.get("type") == "sphere":
        return SphereOccluder(center=tuple(_arr(d["center"]).tolist()), radius=float(d["radius"]), name=d["name"])
    return dict(d)


def _stamp(t: float) -> dict:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _ns(t: float) -> int:
    """Log time in ns from seconds; negative or non-finite times become 0."""
    try:
        f = float(t)
    except (TypeError, ValueError):
        return 0
    if not math.isfinite(f) or f <= 0:
        return 0
    return int(round(f * 1e9))


def _truth_fields(truth: Any) -> tuple[Any, Any, dict]:
    """(target_position, target_visible, everything else) of a ground-truth object or mapping."""
    if truth is None:
        return None, None, {}
    if isinstance(truth, Mapping):
        data = dict(truth)
    elif is_dataclass(truth):
        data = {f.name: getattr(truth, f.name) for f in fields(truth)}
    else:
        data = {k: v for k, v in vars(truth).items() if not k.startswith("_")} if hasattr(truth, "__dict__") else {}
    pos = data.pop("target_position", getattr(truth, "target_position", None))
    vis = data.pop("target_visible", getattr(truth, "target_visible", None))
    return pos, vis, data


# ------------------------------------------------------------------------------- writer
class RunLogWriter:
    """Writes one run to an MCAP file; thread-safe (the agent loop and the dashboard both write).

    Args:
        path: the ``.mcap`` file to create (overwritten).
        include_images: also write the frames' depth (``32FC1``) and RGB (``rgb8``) images.
        config: the run's configuration, stored in the ``activetrack`` metadata record (the
            metrics command reads ``agent.relocation_distance`` from it).
        metadata: further string key/values for that record (scenario, seed, method...).
        options: flush interval, particle decimation, compression.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        include_images: bool = False,
        config: TrackerConfig | None = None,
        metadata: Mapping[str, str] | None = None,
        options: RunLogOptions | None = None,
    ) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.include_images = include_images
        self.options = options or RunLogOptions()
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if self.options.compression not in comp:
            raise ValueError(f"run log: compression must be zstd, lz4 or none, got {self.options.compression!r}")
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=comp[self.options.compression])
        self._writer.start(profile="", library="activetrack")
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for key, topic in TOPICS.items():
            if key in ("depth", "rgb") and not include_images:
                continue
            skey = "image" if key in ("depth", "rgb") else key
            if skey not in schema_ids:
                name, schema = _SCHEMAS[skey]
                schema_ids[skey] = self._writer.register_schema(name=name, encoding="jsonschema",
                                                                data=json.dumps(schema).encode())
            self._channels[key] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                                schema_id=schema_ids[skey])
        meta = {"format": "activetrack run log 1", "started_wall_time": repr(time.time()),
                "include_images": str(bool(include_images))}
        if config is not None:
            meta["config"] = json.dumps(_clean(config.to_dict()))
        if metadata:
            meta.update({str(k): str(v) for k, v in metadata.items()})
        self._writer.add_metadata("activetrack", meta)
        self._file.flush()
        self.cycles = 0
        self._dirty = False
        self._closed = False
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="activetrack-runlog-flush", daemon=True)
        self._flusher.start()
        atexit.register(self.close)  # a normal interpreter exit still finishes the file

    # -- plumbing
    def _add(self, key: str, t: float, payload: dict, sequence: int = 0) -> None:
        data = json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        ns = _ns(t)
        self._writer.add_message(channel_id=self._channels[key], log_time=ns, publish_time=ns, data=data,
                                 sequence=sequence)
        self._dirty = True

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.options.flush_interval_s):
            self.flush()

    def flush(self) -> None:
        """Write everything buffered to the file now (the background thread does this twice a second)."""
        with self._lock:
            if self._closed or not self._dirty:
                return
            self._writer.flush()
            self._dirty = False

    # -- records
    def write_cycle(self, snapshot: Snapshot, frame: Frame | None, ground_truth: Any = None) -> None:
        """Record one cycle: its snapshot, frame (without images unless asked), command, particles, truth.

        Args:
            snapshot: what the agent produced.
            frame: the frame it consumed (None when not at hand).
            ground_truth: simulator truth: an object or mapping with ``target_position`` (3,) and
                ``target_visible``; other dataclass fields / keys are stored as they are.
        """
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            k = self.cycles
            t = float(snapshot.t)
            belief = np.asarray(snapshot.context_belief, dtype=np.float64)
            theta = np.asarray(snapshot.theta, dtype=np.float64)
            util = np.asarray(snapshot.candidate_utility, dtype=np.float64).reshape(-1)
            fin = util[np.isfinite(util)]
            self._add("snapshot", t, {
                "cycle": k, "t": _clean(t), "wall_time": time.time(),
                "q": _clean(snapshot.q.as_array()), "estimate": _clean(np.asarray(snapshot.estimate, dtype=np.float64)),
                "context_belief": _clean(belief), "theta": _clean(theta),
                "believed_context": int(np.argmax(belief)) if belief.size and np.all(np.isfinite(belief)) else -1,
                "target_detected": bool(theta.size > 0 and theta[0] > 0.5),
                "action": None if snapshot.action is None else int(snapshot.action),
                "action_status": str(snapshot.action_status), "override": str(snapshot.override),
                "q_star": None if snapshot.q_star is None else _clean(np.asarray(snapshot.q_star, dtype=np.float64)),
                "command": _command_dict(snapshot.command),
                "detections": [_detection_dict(d) for d in snapshot.detections],
                "occluders": [_occluder_dict(o) for o in snapshot.occluders],
                "num_particles": int(len(snapshot.particles)),
                "num_candidates": int(len(snapshot.candidates)),
                "best_utility": _clean(float(fin.max())) if fin.size else None,
                "cycle_latency_s": _clean(float(snapshot.cycle_latency_s)),
                "stopped": bool(snapshot.stopped), "failed": bool(snapshot.failed),
                "events": [str(e) for e in snapshot.events],
            }, sequence=k)
            c = snapshot.command
            self._add("command", t, _clean({"linear": {"x": c.vx, "y": c.vy, "z": 0.0},
                                            "angular": {"x": 0.0, "y": 0.0, "z": c.wz}}), sequence=k)
            if frame is not None:
                self._write_frame(k, frame)
            every = self.options.particles_every
            if every > 0 and k % every == 0 and len(snapshot.particles):
                self._write_particles(k, t, snapshot)
            if ground_truth is not None:
                pos, vis, data = _truth_fields(ground_truth)
                self._add("ground_truth", t, {
                    "cycle": k, "t": _clean(t),
                    "target_position": None if pos is None else _clean(np.asarray(pos, dtype=np.float64).reshape(-1)),
                    "target_visible": None if vis is None else bool(vis),
                    "data": _clean(data),
                }, sequence=k)
            self.cycles += 1

    def _write_frame(self, k: int, frame: Frame) -> None:
        intr = frame.intrinsics
        scan = None
        if frame.scan is not None:
            try:
                angles, ranges = frame.scan
                scan = {"angles": _clean(np.asarray(angles, dtype=np.float64).reshape(-1)),
                        "ranges": _clean(np.asarray(ranges, dtype=np.float64).reshape(-1))}
            except (TypeError, ValueError):
                scan = {"error": "malformed scan"}
        depth_shape = None if frame.depth is None else list(np.shape(frame.depth))
        self._add("frame", frame.t, {
            "cycle": k, "t": _clean(frame.t), "q": _clean(frame.q.as_array()),
            "intrinsics": _clean({"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                                  "width": intr.width, "height": intr.height}),
            "detections": [_detection_dict(d) for d in frame.detections],
            "scan": scan, "depth_shape": depth_shape, "has_rgb": frame.rgb is not None,
        }, sequence=k)
        if self.include_images:
            if frame.depth is not None:
                d = np.ascontiguousarray(np.asarray(frame.depth, dtype="<f4"))
                if d.ndim == 2:
                    self._add("depth", frame.t, {"timestamp": _stamp(frame.t), "frame_id": "head_rgbd_sensor_rgb_frame",
                                                 "width": int(d.shape[1]), "height": int(d.shape[0]), "encoding": "32FC1",
                                                 "step": int(d.shape[1] * 4), "data": base64.b64encode(d.tobytes()).decode()},
                              sequence=k)
            if frame.rgb is not None:
                im = np.ascontiguousarray(np.asarray(frame.rgb, dtype=np.uint8))
                if im.ndim == 3 and im.shape[2] == 3:
                    self._add("rgb", frame.t, {"timestamp": _stamp(frame.t), "frame_id": "head_rgbd_sensor_rgb_frame",
                                               "width": int(im.shape[1]), "height": int(im.shape[0]), "encoding": "rgb8",
                                               "step": int(im.shape[1] * 3), "data": base64.b64encode(im.tobytes()).decode()},
                              sequence=k)

    def _write_particles(self, k: int, t: float, snapshot: Snapshot) -> None:
        pts = np.asarray(snapshot.particles, dtype=np.float64).reshape(-1, 3)
        w = np.asarray(snapshot.weights, dtype=np.float64).reshape(-1)
        if w.shape[0] != pts.shape[0]:
            w = np.full(pts.shape[0], 1.0 / max(pts.shape[0], 1))
        stride = max(1, math.ceil(pts.shape[0] / max(self.options.max_particles, 1)))
        cloud = np.concatenate([pts[::stride], w[::stride, None]], axis=1).astype("<f4")
        self._add("particles", t, {
            "timestamp": _stamp(t), "frame_id": "map",
            "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "point_stride": 16,
            "fields": [{"name": n, "offset": 4 * i, "type": _FLOAT32} for i, n in enumerate(("x", "y", "z", "weight"))],
            "data": base64.b64encode(np.ascontiguousarray(cloud).tobytes()).decode(),
        }, sequence=k)

    def write_operator_event(self, t: float, kind: str, detail: str, *, wall_time: float | None = None) -> None:
        """Record one operator input (marker, override, teleop, stop, resume...)."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            self._add("operator", t, {"t": _clean(float(t)) if isinstance(t, (int, float)) else None,
                                      "wall_time": time.time() if wall_time is None else _clean(float(wall_time)),
                                      "kind": str(kind), "detail": str(detail)})

    def close(self) -> None:
        """Finish the file (summary and index) and close it; idempotent."""
        atexit.unregister(self.close)
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.finish()
            self._file.close()

    def __enter__(self) -> "RunLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def make_listener(writer: RunLogWriter, *, agent: Any = None,
                  ground_truth: Callable[[], Any] | None = None) -> Callable[[Snapshot, Frame], None]:
    """A runner listener (``AgentRunner.add_listener``) that logs every cycle.

    Args:
        writer: the run log.
        agent: if given, new entries of ``agent.operator_log`` are logged after each cycle.
        ground_truth: if given, called after each cycle for the simulator's truth.
    """
    seen = [0]

    def listener(snapshot: Snapshot, frame: Frame) -> None:
        writer.write_cycle(snapshot, frame, None if ground_truth is None else ground_truth())
        if agent is not None:
            log = list(getattr(agent, "operator_log", ()))
            for ev in log[seen[0]:]:
                writer.write_operator_event(ev.t, ev.kind, ev.detail, wall_time=getattr(ev, "wall_time", None))
            seen[0] = len(log)

    return listener


# ------------------------------------------------------------------------------- reader
@dataclass(frozen=True)
class SnapshotRecord:
    """A snapshot as logged (no particles or candidates)."""

    cycle: int
    t: float
    wall_time: float
    q: np.ndarray
    estimate: np.ndarray
    context_belief: np.ndarray
    theta: np.ndarray
    believed_context: int
    target_detected: bool
    action: int | None
    action_status: str
    override: str
    q_star: np.ndarray | None
    command: Command
    detections: tuple[Detection, ...]
    occluders: tuple[Any, ...]
    num_particles: int
    num_candidates: int
    best_utility: float | None
    cycle_latency_s: float
    stopped: bool
    failed: bool
    events: tuple[str, ...]


@dataclass(frozen=True)
class FrameRecord:
    """A frame as logged: time, configuration, intrinsics, detections, laser scan (no images)."""

    cycle: int
    t: float
    q: np.ndarray
    intrinsics: dict
    detections: tuple[Detection, ...]
    scan: tuple[np.ndarray, np.ndarray] | None
    depth_shape: tuple[int, ...] | None
    has_rgb: bool


@dataclass(frozen=True)
class OperatorRecord:
    t: float | None
    wall_time: float | None
    kind: str
    detail: str


@dataclass(frozen=True)
class GroundTruthRecord:
    cycle: int
    t: float
    target_position: np.ndarray | None
    target_visible: bool | None
    data: dict


@dataclass(frozen=True)
class ParticleRecord:
    cycle: int
    t: float
    positions: np.ndarray
    """(K, 3) float32."""
    weights: np.ndarray
    """(K,) float32."""


@dataclass
class RunRecord:
    """Everything :func:`read_run` recovered from one log."""

    path: Path
    metadata: dict[str, str] = field(default_factory=dict)
    snapshots: list[SnapshotRecord] = field(default_factory=list)
    frames: list[FrameRecord] = field(default_factory=list)
    operator_events: list[OperatorRecord] = field(default_factory=list)
    ground_truth: list[GroundTruthRecord] = field(default_factory=list)
    particles: list[ParticleRecord] = field(default_factory=list)
    truncated: bool = False
    """The file did not end properly (the writer was killed); everything before the tear is here."""
    error: str | None = None
    """What stopped reading early, when ``truncated``."""

    @property
    def config(self) -> TrackerConfig | None:
        """The logged configuration, if the writer was given one."""
        text = self.metadata.get("config")
        if not text:
            return None
        return TrackerConfig.from_dict(json.loads(text))


def _snapshot_from(d: Mapping) -> SnapshotRecord:
    return SnapshotRecord(
        cycle=int(d["cycle"]), t=math.nan if d.get("t") is None else float(d["t"]),
        wall_time=float(d.get("wall_time") or math.nan),
        q=_arr(d["q"], 5), estimate=_arr(d["estimate"], 3), context_belief=_arr(d["context_belief"], 4),
        theta=_arr(d["theta"], 4), believed_context=int(d["believed_context"]),
        target_detected=bool(d["target_detected"]), action=None if d.get("action") is None else int(d["action"]),
        action_status=str(d["action_status"]), override=str(d["override"]),
        q_star=None if d.get("q_star") is None else _arr(d["q_star"]),
        command=_command_from(d["command"]),
        detections=tuple(_detection_from(x) for x in d.get("detections", [])),
        occluders=tuple(_occluder_from(x) for x in d.get("occluders", [])),
        num_particles=int(d.get("num_particles", 0)), num_candidates=int(d.get("num_candidates", 0)),
        best_utility=None if d.get("best_utility") is None else float(d["best_utility"]),
        cycle_latency_s=float(d.get("cycle_latency_s") or 0.0),
        stopped=bool(d.get("stopped", False)), failed=bool(d.get("failed", False)),
        events=tuple(str(e) for e in d.get("events", [])),
    )


def _frame_from(d: Mapping) -> FrameRecord:
    scan = d.get("scan")
    if isinstance(scan, Mapping) and "angles" in scan:
        scan_t = (_arr(scan["angles"]), _arr(scan["ranges"]))
    else:
        scan_t = None
    shape = d.get("depth_shape")
    return FrameRecord(cycle=int(d["cycle"]), t=math.nan if d.get("t") is None else float(d["t"]), q=_arr(d["q"], 5),
                       intrinsics=dict(d.get("intrinsics") or {}),
                       detections=tuple(_detection_from(x) for x in d.get("detections", [])),
                       scan=scan_t, depth_shape=None if shape is None else tuple(int(s) for s in shape),
                       has_rgb=bool(d.get("has_rgb", False)))


def _particles_from(d: Mapping, cycle: int, t: float) -> ParticleRecord:
    raw = np.frombuffer(base64.b64decode(d["data"]), dtype="<f4")
    stride = int(d.get("point_stride", 16)) // 4
    cloud = raw.reshape(-1, stride)
    return ParticleRecord(cycle=cycle, t=t, positions=cloud[:, :3].copy(), weights=cloud[:, 3].copy())


def read_run(path: str | Path, *, with_particles: bool = False) -> RunRecord:
    """Read a run log, also one whose writer was killed (then ``truncated`` is True).

    Args:
        path: the ``.mcap`` file.
        with_particles: also decode the particle clouds (larger; the metrics do not need them).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not an MCAP file.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    path = Path(path)
    run = RunRecord(path=path)
    topic_of: dict[int, str] = {}
    key_of = {v: k for k, v in TOPICS.items()}
    with open(path, "rb") as f:
        reader = StreamReader(f)
        it = iter(reader.records)
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except InvalidMagic as err:
                if run.snapshots or topic_of:
                    run.truncated, run.error = True, str(err)  # the trailing magic is missing
                    break
                raise ValueError(f"{path}: not an MCAP run log ({err})") from None
            except (McapError, EOFError, ValueError, OSError, RuntimeError, KeyError, IndexError) as err:
                run.truncated, run.error = True, f"{type(err).__name__}: {err}"
                break
            except Exception as err:  # a torn record can fail anywhere inside the decoder
                run.truncated, run.error = True, f"{type(err).__name__}: {err}"
                break
            if isinstance(rec, Channel):
                topic_of[rec.id] = rec.topic
            elif isinstance(rec, Metadata) and rec.name == "activetrack":
                run.metadata.update(rec.metadata)
            elif isinstance(rec, Message):
                key = key_of.get(topic_of.get(rec.channel_id, ""))
                if key is None:
                    continue
                try:
                    d = json.loads(rec.data)
                except ValueError as err:
                    run.truncated, run.error = True, f"undecodable {key} message: {err}"
                    break
                if key == "snapshot":
                    run.snapshots.append(_snapshot_from(d))
                elif key == "frame":
                    run.frames.append(_frame_from(d))
                elif key == "operator":
                    run.operator_events.append(OperatorRecord(
                        t=None if d.get("t") is None else float(d["t"]),
                        wall_time=None if d.get("wall_time") is None else float(d["wall_time"]),
                        kind=str(d.get("kind", "")), detail=str(d.get("detail", ""))))
                elif key == "ground_truth":
                    pos = d.get("target_position")
                    run.ground_truth.append(GroundTruthRecord(
                        cycle=int(d["cycle"]), t=float(d["t"]) if d.get("t") is not None else math.nan,
                        target_position=None if pos is None else _arr(pos, 3),
                        target_visible=None if d.get("target_visible") is None else bool(d["target_visible"]),
                        data=dict(d.get("data") or {})))
                elif key == "particles" and with_particles:
                    run.particles.append(_particles_from(d, rec.sequence, rec.log_time * 1e-9))
            elif isinstance(rec, (DataEnd, Footer)):
                continue
    if not run.truncated and "format" not in run.metadata and not run.snapshots:
        raise ValueError(f"{path}: not an activetrack run log (no activetrack metadata or snapshots)")
    return run


def records_for_metrics(run: RunRecord) -> list[CycleRecord]:
    """One :class:`tracker.metrics.CycleRecord` per logged cycle, joined with that cycle's ground truth."""
    truth = {g.cycle: g for g in run.ground_truth}
    out: list[CycleRecord] = []
    for s in sorted(run.snapshots, key=lambda s: s.cycle):
        g = truth.get(s.cycle)
        pos = None
        if g is not None and g.target_position is not None and g.target_position.shape == (3,) and np.all(np.isfinite(g.target_position)):
            pos = tuple(map(float, g.target_position))
        out.append(CycleRecord(
            t=s.t,
            believed_context=s.believed_context,
            action=s.action,
            target_detected=s.target_detected,
            estimate=tuple(map(float, s.estimate)),
            failed=s.failed,
            truth_position=pos,
            truth_visible=None if g is None else g.target_visible,
        ))
    return out


def metrics_of_run(run: RunRecord, *, relocation_distance: float | None = None, min_loss_s: float | None = None) -> Metrics:
    """SR/TR/ART/FT of a logged run; the relocation distance defaults to the logged configuration's."""
    if relocation_distance is None:
        cfg = run.config or TrackerConfig()
        relocation_distance = cfg.agent.relocation_distance
    kwargs = {} if min_loss_s is None else {"min_loss_s": min_loss_s}
    return compute_metrics(records_for_metrics(run), relocation_distance=relocation_distance, **kwargs)


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}{unit}"


def main(argv: Sequence[str] | None = None) -> int:
    """``activetrack metrics RUN.mcap``: recompute SR/TR/ART/FT from a run log alone."""
    parser = argparse.ArgumentParser(prog="activetrack metrics", description=main.__doc__)
    parser.add_argument("run", type=Path, help="run log (.mcap) written by the agent")
    parser.add_argument("--relocation-distance", type=float, default=None,
                        help="metres; default: the logged config's agent.relocation_distance")
    parser.add_argument("--min-loss-s", type=float, default=None, help="shorter detection gaps are not losses")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        run = read_run(args.run)
    except FileNotFoundError:
        print(f"activetrack metrics: {args.run}: no such file", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"activetrack metrics: {err}", file=sys.stderr)
        return 2
    m = metrics_of_run(run, relocation_distance=args.relocation_distance, min_loss_s=args.min_loss_s)
    if args.json:
        print(json.dumps(_clean(m.as_dict()), indent=2, sort_keys=True))
        return 0
    relocated = sum(e.relocated for e in m.loss_events)
    print(f"run: {args.run} ({len(run.snapshots)} cycles, {m.duration_s:.1f} s"
          f"{', truncated: ' + str(run.error) if run.truncated else ''})")
    print(f"SR  success ratio     {_fmt(m.success_ratio)}  ({relocated}/{len(m.loss_events)} losses re-located)")
    for k, v in m.success_by_action.items():
        print(f"      {k:<12} {v:.3f}")
    tv = "" if m.true_visible_ratio is None else f"  (target truly visible {m.true_visible_ratio:.3f})"
    print(f"TR  tracking ratio    {m.tracking_ratio:.3f}{tv}")
    print(f"ART restoring time    {_fmt(m.art_s, ' s', 2)}")
    for k, v in m.art_by_action.items():
        print(f"      {k:<12} {v:.2f} s")
    print(f"FT  failure time      {_fmt(m.failure_time_s, ' s', 1)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
