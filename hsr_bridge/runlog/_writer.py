"""Writing a run log: :class:`RunLogWriter` and the runner listener :func:`make_listener`."""

from __future__ import annotations

import atexit
import json
import math
import threading
import time
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

import numpy as np

from tracker.config import TrackerConfig
from tracker.metrics import CycleRecord, GroundTruth
from tracker.snapshot import Snapshot
from tracker.types import Frame

from ._format import (
    FORMAT, PREVIEW_ROS_TYPE, RELOCATION_SHAPE, ROS_TYPES, SCHEMAS, TOPICS, camera_info_msg, command_to_json, depth_msg,
    detection_to_json, estimate_msg, joint_state_msg, log_time_ns, markers_msg, occluder_to_json, odometry_msg,
    point_cloud_msg, preview_msg, rgb_msg, ros2msg_definition, to_json, twist_msg,
)

__all__ = ["RunLogOptions", "RunLogWriter", "make_listener"]


@dataclass(frozen=True)
class RunLogOptions:
    """Parameters of the run log (not in :mod:`tracker.config`)."""

    flush_interval_s: float = 0.5
    """The background thread writes buffered records out this often (s); bounds the loss on a kill."""
    particles_every: int = 1
    """Write the particle cloud every this many cycles (0: never)."""
    max_particles: int = 500
    """At most this many particles per cloud (an even stride through the set)."""
    compression: Literal["zstd", "lz4", "none"] = "zstd"
    """Chunk compression."""
    preview_hz: float = 3.0
    """The camera preview keeps at most this many frames per second of frame time (> 0)."""
    preview_max_width: int = 160
    """A preview frame is shrunk to at most this many pixels wide (aspect kept)."""
    preview_jpeg_quality: int = 70
    """JPEG quality (1-100) of a preview frame."""

    def preview_description(self) -> str:
        """How the preview is kept, in words (the log's ``camera_preview`` metadata)."""
        return (f"{self.preview_hz:g} frames/s at most, at most {self.preview_max_width} px wide, "
                f"JPEG quality {self.preview_jpeg_quality}")


def _truth_fields(truth: GroundTruth | Mapping[str, Any]) -> tuple[Any, Any, dict]:
    """(target_position, target_visible, everything else) of a ground truth, or of a mapping with those keys."""
    if isinstance(truth, Mapping):
        data = dict(truth)
        return data.pop("target_position", None), data.pop("target_visible", None), data
    if is_dataclass(truth):
        data = {f.name: getattr(truth, f.name) for f in fields(truth)}
    else:
        data = {k: v for k, v in vars(truth).items() if not k.startswith("_")} if hasattr(truth, "__dict__") else {}
    data.pop("target_position", None)
    data.pop("target_visible", None)
    return truth.target_position, truth.target_visible, data


class RunLogWriter:
    """Writes one run to an MCAP file; thread-safe (the agent loop and the dashboard both write).

    Args:
        path: the ``.mcap`` file to create (overwritten).
        include_images: also write the frames' depth (``sensor_msgs/Image`` ``16UC1``, mm) and RGB
            (``sensor_msgs/CompressedImage``, lossless PNG) images.
        camera_preview: keep a small camera preview of the frames' RGB (``/activetrack/camera_preview``,
            ``sensor_msgs/CompressedImage`` JPEG, rate and size in ``options``) so that a replay shows
            what the robot saw; it may show people. Not written with ``include_images`` (the full
            images are there).
        config: the run's configuration, stored in the ``activetrack`` metadata record.
        metadata: further string key/values for that record (scenario, seed, method...).
        options: flush interval, particle decimation, compression.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        include_images: bool = False,
        camera_preview: bool = True,
        config: TrackerConfig | None = None,
        metadata: Mapping[str, str] | None = None,
        options: RunLogOptions | None = None,
    ) -> None:
        from mcap.writer import CompressionType, Writer
        from mcap_ros2._dynamic import serialize_dynamic

        self.path = Path(path)
        self.include_images = include_images
        self.options = options or RunLogOptions()
        self.camera_preview = bool(camera_preview) and not include_images
        if self.camera_preview and not (self.options.preview_hz > 0 and self.options.preview_max_width > 0
                                        and 1 <= self.options.preview_jpeg_quality <= 100):
            raise ValueError(f"run log: the camera preview needs preview_hz > 0, preview_max_width > 0 and a JPEG "
                             f"quality in 1-100, got {self.options.preview_description()}")
        self._last_preview_t = -math.inf
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if self.options.compression not in comp:
            raise ValueError(f"run log: compression must be zstd, lz4 or none, got {self.options.compression!r}")
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=comp[self.options.compression])
        self._writer.start(profile="ros2", library="activetrack")
        self._lock = threading.Lock()
        self._channels: dict[str, int] = {}
        self._encoders: dict[str, Callable[[Any], bytes]] = {}
        for key, topic in TOPICS.items():
            if key in ("depth", "rgb") and not include_images:
                continue
            if key == "preview" and not self.camera_preview:
                continue
            datatype = PREVIEW_ROS_TYPE if key == "preview" else ROS_TYPES.get(key)
            if datatype is not None:
                text = ros2msg_definition(datatype)
                schema_id = self._writer.register_schema(name=datatype, encoding="ros2msg", data=text.encode())
                self._encoders[key] = serialize_dynamic(datatype, text)[datatype]
                self._channels[key] = self._writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema_id)
            else:
                name, schema = SCHEMAS[key]
                schema_id = self._writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                self._channels[key] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
        meta = {"format": FORMAT, "started_wall_time": repr(time.time()),
                "include_images": str(bool(include_images)),
                "camera_preview": self.options.preview_description() if self.camera_preview else "off"}
        if config is not None:
            meta["config"] = json.dumps(to_json(config.to_dict()))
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
        """Write one message on channel ``key``: CDR for a ROS 2 channel, else JSON; log time ``t``."""
        encode = self._encoders.get(key)
        data = encode(payload) if encode else json.dumps(payload, allow_nan=False, separators=(",", ":")).encode()
        ns = log_time_ns(t)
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
    def write_cycle(self, snapshot: Snapshot, frame: Frame | None,
                    ground_truth: GroundTruth | Mapping[str, Any] | None = None) -> None:
        """Record one cycle: its snapshot, frame (without images unless asked), command, particles, truth.

        Args:
            snapshot: what the agent produced.
            frame: the frame it consumed (None when not at hand).
            ground_truth: the truth at this cycle (:class:`tracker.metrics.GroundTruth`), or a mapping
                with the keys ``target_position`` (3,) and ``target_visible``; its other dataclass
                fields / keys are stored as they are.
        """
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            k = self.cycles
            t = float(snapshot.t)
            belief = np.asarray(snapshot.context_belief, dtype=np.float64)
            theta = np.asarray(snapshot.theta, dtype=np.float64)
            record = CycleRecord.from_snapshot(snapshot)
            util = np.asarray(snapshot.candidate_utility, dtype=np.float64).reshape(-1)
            fin = util[np.isfinite(util)]
            self._add("snapshot", t, {
                "cycle": k, "t": to_json(t), "wall_time": time.time(),
                "q": to_json(snapshot.q.as_array()), "estimate": to_json(np.asarray(snapshot.estimate, dtype=np.float64)),
                "context_belief": to_json(belief), "theta": to_json(theta),
                "believed_context": record.believed_context, "target_detected": record.target_detected,
                "action": None if snapshot.action is None else int(snapshot.action),
                "action_status": str(snapshot.action_status), "override": str(snapshot.override),
                "q_star": None if snapshot.q_star is None else to_json(np.asarray(snapshot.q_star, dtype=np.float64)),
                "command": command_to_json(snapshot.command),
                "detections": [detection_to_json(d) for d in snapshot.detections],
                "occluders": [occluder_to_json(o) for o in snapshot.occluders],
                "num_particles": int(len(snapshot.particles)),
                "num_candidates": int(len(snapshot.candidates)),
                "best_utility": to_json(float(fin.max())) if fin.size else None,
                "cycle_latency_s": to_json(float(snapshot.cycle_latency_s)),
                "stopped": bool(snapshot.stopped), "failed": bool(snapshot.failed),
                "events": [str(e) for e in snapshot.events],
                "relocation": _relocation_json(snapshot),
            }, sequence=k)
            self._add("command", t, twist_msg(snapshot.command), sequence=k)
            self._add("odometry", t, odometry_msg(t, snapshot.q), sequence=k)
            self._add("joint_states", t, joint_state_msg(t, snapshot.q), sequence=k)
            self._add("estimate", t, estimate_msg(t, snapshot.estimate, snapshot.particles, snapshot.weights), sequence=k)
            self._add("markers", t, markers_msg(t, snapshot.occluders, snapshot.q_star), sequence=k)
            if frame is not None:
                self._write_frame(k, frame)
            every = self.options.particles_every
            if every > 0 and k % every == 0 and len(snapshot.particles):
                self._write_particles(k, t, snapshot)
            if ground_truth is not None:
                pos, vis, data = _truth_fields(ground_truth)
                self._add("ground_truth", t, {
                    "cycle": k, "t": to_json(t),
                    "target_position": None if pos is None else to_json(np.asarray(pos, dtype=np.float64).reshape(-1)),
                    "target_visible": None if vis is None else bool(vis),
                    "data": to_json(data),
                }, sequence=k)
            self.cycles += 1

    def _write_frame(self, k: int, frame: Frame) -> None:
        intr = frame.intrinsics
        scan = None
        if frame.scan is not None:
            try:
                angles, ranges = frame.scan
                scan = {"angles": to_json(np.asarray(angles, dtype=np.float64).reshape(-1)),
                        "ranges": to_json(np.asarray(ranges, dtype=np.float64).reshape(-1))}
            except (TypeError, ValueError):
                scan = {"error": "malformed scan"}
        depth_shape = None if frame.depth is None else list(np.shape(frame.depth))
        self._add("frame", frame.t, {
            "cycle": k, "t": to_json(frame.t), "q": to_json(frame.q.as_array()),
            "intrinsics": to_json({"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy,
                                   "width": intr.width, "height": intr.height}),
            "detections": [detection_to_json(d) for d in frame.detections],
            "scan": scan, "depth_shape": depth_shape, "has_rgb": frame.rgb is not None,
        }, sequence=k)
        self._add("camera_info", frame.t, camera_info_msg(frame.t, intr), sequence=k)
        if self.include_images:
            if frame.depth is not None and np.ndim(frame.depth) == 2:
                self._add("depth", frame.t, depth_msg(frame.t, frame.depth), sequence=k)
            if frame.rgb is not None and np.ndim(frame.rgb) == 3 and np.shape(frame.rgb)[2] == 3:
                self._add("rgb", frame.t, rgb_msg(frame.t, frame.rgb), sequence=k)
        elif self.camera_preview and frame.rgb is not None and np.ndim(frame.rgb) == 3 and np.shape(frame.rgb)[2] >= 3:
            t = float(frame.t)
            # At most preview_hz frames per second of frame time; a clock that went back starts over.
            if t - self._last_preview_t >= 1.0 / self.options.preview_hz or t < self._last_preview_t:
                self._last_preview_t = t
                self._add("preview", t, preview_msg(t, frame.rgb, max_width=self.options.preview_max_width,
                                                    jpeg_quality=self.options.preview_jpeg_quality), sequence=k)

    def _write_particles(self, k: int, t: float, snapshot: Snapshot) -> None:
        pts = np.asarray(snapshot.particles, dtype=np.float64).reshape(-1, 3)
        w = np.asarray(snapshot.weights, dtype=np.float64).reshape(-1)
        if w.shape[0] != pts.shape[0]:
            w = np.full(pts.shape[0], 1.0 / max(pts.shape[0], 1))
        stride = max(1, math.ceil(pts.shape[0] / max(self.options.max_particles, 1)))
        self._add("particles", t, point_cloud_msg(t, pts[::stride], w[::stride]), sequence=k)

    def write_operator_event(self, t: float, kind: str, detail: str, *, wall_time: float | None = None) -> None:
        """Record one operator input (marker, override, teleop, stop, resume...)."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            self._add("operator", t, {"t": to_json(float(t)) if isinstance(t, (int, float)) else None,
                                      "wall_time": time.time() if wall_time is None else to_json(float(wall_time)),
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


def _relocation_json(snapshot: Snapshot) -> list | None:
    """``Snapshot.relocation`` as nested JSON lists (null for NaN), or None when it has another shape."""
    rel = np.asarray(snapshot.relocation, dtype=np.float64)
    return to_json(rel) if rel.shape == RELOCATION_SHAPE else None


def make_listener(writer: RunLogWriter, *, agent: Any = None,
                  ground_truth: Callable[[], GroundTruth | None] | None = None) -> Callable[[Snapshot, Frame], None]:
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
