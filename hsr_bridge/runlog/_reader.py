"""Reading a run log back: :func:`read_run`, its records, and the metrics of a logged run."""

from __future__ import annotations

import errno
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from tracker.config import TrackerConfig
from tracker.metrics import MIN_LOSS_S, RELOCATION_DISTANCE_M, CycleRecord, Metrics, compute_metrics
from tracker.snapshot import TargetSnapshot
from tracker.types import Command, Detection

from ._format import (
    RELOCATION_SHAPE, TOPICS, array_from_json, matrix_from_json, command_from_json, depth_from_msg, detection_from_json, legacy_image_from_json,
    legacy_point_cloud_from_json, occluder_from_json, point_cloud_from_msg, rgb_from_msg, target_from_json,
)

__all__ = [
    "RunRecord", "SnapshotRecord", "FrameRecord", "OperatorRecord", "GroundTruthRecord", "ParticleRecord", "ImageRecord",
    "read_run", "records_for_metrics", "metrics_of_run", "target_names",
]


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
    relocation: np.ndarray = field(default_factory=lambda: np.full(RELOCATION_SHAPE, np.nan))
    """(3, 2) ``Snapshot.relocation``; all NaN in a log written before it was recorded."""
    targets: tuple[TargetSnapshot, ...] = ()
    """``Snapshot.targets`` without particles (several targets); empty with one."""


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
    """An operator input as logged (see :meth:`hsr_bridge.runlog.RunLogWriter.write_operator_event`)."""

    t: float | None
    wall_time: float | None
    kind: str
    detail: str


@dataclass(frozen=True)
class GroundTruthRecord:
    """A cycle's ground truth as logged; a :class:`tracker.metrics.GroundTruth`."""

    cycle: int
    t: float
    target_position: np.ndarray | None
    target_visible: bool | None
    data: dict
    """The truth's other fields (people, boxes, status...) as JSON values."""

    @property
    def target_position_odom(self) -> np.ndarray | None:
        """(3,) true target centre in the tracker's odometry frame, as logged in ``data``.

        A log without it (an older one, or one whose truth had no such field, like the fake HSR's)
        gives :attr:`target_position`: odometry taken as exact.
        """
        if "target_position_odom" not in self.data:
            return self.target_position
        return array_from_json(self.data["target_position_odom"], 3)

    def of_target(self, name: str) -> "GroundTruthRecord | None":
        """This truth with the target fields of the target ``name`` (a simulated world of several:
        ``data["targets"]``), or None when it has none of that name."""
        for part in self.data.get("targets") or ():
            if isinstance(part, Mapping) and part.get("name") == name:
                pos = part.get("position")
                return GroundTruthRecord(cycle=self.cycle, t=self.t, target_position=None if pos is None else array_from_json(pos, 3),
                                         target_visible=None if part.get("visible") is None else bool(part["visible"]),
                                         data={**self.data, "target_position_odom": part.get("position_odom", pos)})
        return None


@dataclass(frozen=True)
class ParticleRecord:
    """A cycle's (decimated) particle cloud."""

    cycle: int
    t: float
    positions: np.ndarray
    """(K, 3) float32."""
    weights: np.ndarray
    """(K,) float32."""


@dataclass(frozen=True)
class ImageRecord:
    """A cycle's logged camera image (full images only in logs written with ``include_images``; the
    camera preview, smaller and JPEG, in the others unless it was turned off)."""

    cycle: int
    t: float
    pixels: np.ndarray
    """(H, W, 3) uint8 RGB, or (H, W) float32 depth in metres."""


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
    rgb: list[ImageRecord] = field(default_factory=list)
    depth: list[ImageRecord] = field(default_factory=list)
    preview: list[ImageRecord] = field(default_factory=list)
    """The camera preview: small JPEG frames, a few per second (empty with full images or when turned off)."""
    truncated: bool = False
    """The file did not end properly (the writer was killed); everything before the tear is here."""
    error: str | None = None
    """What stopped reading early, when ``truncated``."""
    parts: list[Path] = field(default_factory=list)
    """The files read, in order: the log's parts (one for a log that was not rotated)."""
    notes: list[str] = field(default_factory=list)
    """What the reader skipped or could not find among the parts (removed by ``keep_parts``, another run's)."""

    @property
    def images_logged(self) -> bool:
        """The writer was asked to log the camera images (``include_images``)."""
        return self.metadata.get("include_images") == "True"

    @property
    def config(self) -> TrackerConfig | None:
        """The logged configuration, if the writer was given one (keys of earlier versions migrated)."""
        text = self.metadata.get("config")
        if not text:
            return None
        return TrackerConfig.from_dict(TrackerConfig.migrate(json.loads(text)))


def _snapshot_from(d: Mapping) -> SnapshotRecord:
    return SnapshotRecord(
        cycle=int(d["cycle"]), t=math.nan if d.get("t") is None else float(d["t"]),
        wall_time=float(d.get("wall_time") or math.nan),
        q=array_from_json(d["q"], 5), estimate=array_from_json(d["estimate"], 3), context_belief=array_from_json(d["context_belief"], 4),
        theta=array_from_json(d["theta"], 4), believed_context=int(d["believed_context"]),
        target_detected=bool(d["target_detected"]), action=None if d.get("action") is None else int(d["action"]),
        action_status=str(d["action_status"]), override=str(d["override"]),
        q_star=None if d.get("q_star") is None else array_from_json(d["q_star"]),
        command=command_from_json(d["command"]),
        detections=tuple(detection_from_json(x) for x in d.get("detections", [])),
        occluders=tuple(occluder_from_json(x) for x in d.get("occluders", [])),
        num_particles=int(d.get("num_particles", 0)), num_candidates=int(d.get("num_candidates", 0)),
        best_utility=None if d.get("best_utility") is None else float(d["best_utility"]),
        cycle_latency_s=float(d.get("cycle_latency_s") or 0.0),
        stopped=bool(d.get("stopped", False)), failed=bool(d.get("failed", False)),
        events=tuple(str(e) for e in d.get("events", [])),
        relocation=matrix_from_json(d.get("relocation"), RELOCATION_SHAPE),
        targets=tuple(target_from_json(x, float(d["t"])) for x in d.get("targets", []) if d.get("t") is not None),
    )


def _frame_from(d: Mapping) -> FrameRecord:
    scan = d.get("scan")
    if isinstance(scan, Mapping) and "angles" in scan:
        scan_t = (array_from_json(scan["angles"]), array_from_json(scan["ranges"]))
    else:
        scan_t = None
    shape = d.get("depth_shape")
    return FrameRecord(cycle=int(d["cycle"]), t=math.nan if d.get("t") is None else float(d["t"]), q=array_from_json(d["q"], 5),
                       intrinsics=dict(d.get("intrinsics") or {}),
                       detections=tuple(detection_from_json(x) for x in d.get("detections", [])),
                       scan=scan_t, depth_shape=None if shape is None else tuple(int(s) for s in shape),
                       has_rgb=bool(d.get("has_rgb", False)))


def _operator_from(d: Mapping) -> OperatorRecord:
    return OperatorRecord(t=None if d.get("t") is None else float(d["t"]),
                          wall_time=None if d.get("wall_time") is None else float(d["wall_time"]),
                          kind=str(d.get("kind", "")), detail=str(d.get("detail", "")))


def _ground_truth_from(d: Mapping) -> GroundTruthRecord:
    pos = d.get("target_position")
    return GroundTruthRecord(cycle=int(d["cycle"]), t=float(d["t"]) if d.get("t") is not None else math.nan,
                             target_position=None if pos is None else array_from_json(pos, 3),
                             target_visible=None if d.get("target_visible") is None else bool(d["target_visible"]),
                             data=dict(d.get("data") or {}))


class _Decoder:
    """Decodes a message of either format: JSON (every channel of format 1, the tracker's own records of
    format 2) or CDR (format 2's standard channels), by its channel's message encoding."""

    def __init__(self) -> None:
        from mcap_ros2.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._cdr: dict[int, Any] = {}

    def __call__(self, channel: Any, schema: Any, data: bytes) -> Any:
        if channel.message_encoding != "cdr":
            return json.loads(data)
        if channel.schema_id not in self._cdr:
            self._cdr[channel.schema_id] = self._factory.decoder_for("cdr", schema)
        return self._cdr[channel.schema_id](data)


def _add_message(run: RunRecord, key: str, msg: Any, cdr: bool, cycle: int, t: float) -> None:
    """File one decoded message of channel ``key`` into ``run``."""
    if key == "snapshot":
        run.snapshots.append(_snapshot_from(msg))
    elif key == "frame":
        run.frames.append(_frame_from(msg))
    elif key == "operator":
        run.operator_events.append(_operator_from(msg))
    elif key == "ground_truth":
        run.ground_truth.append(_ground_truth_from(msg))
    elif key == "particles":
        positions, weights = point_cloud_from_msg(msg) if cdr else legacy_point_cloud_from_json(msg)
        run.particles.append(ParticleRecord(cycle=cycle, t=t, positions=positions, weights=weights))
    elif key == "rgb":
        run.rgb.append(ImageRecord(cycle, t, rgb_from_msg(msg) if cdr else legacy_image_from_json(msg)))
    elif key == "preview":
        run.preview.append(ImageRecord(cycle, t, rgb_from_msg(msg)))
    elif key == "depth":
        run.depth.append(ImageRecord(cycle, t, depth_from_msg(msg) if cdr else legacy_image_from_json(msg)))


def read_run(path: str | Path, *, with_particles: bool = False, with_images: bool = False,
             all_parts: bool = True) -> RunRecord:
    """Read a run log of either format, also one whose writer was killed (then ``truncated`` is True).

    A rotated log is read whole: ``path`` (``run.mcap``) and its parts ``run.001.mcap``, ``run.002.mcap``...
    (:func:`hsr_bridge.runlog.run_parts`) in order, as one run; the cycle numbers go on across parts.
    Only parts of the same run (the ``run_id`` of their metadata) are joined; when the first parts were
    deleted (``RunLogOptions.keep_parts``) the rest is read and :attr:`RunRecord.notes` says so. A torn
    part (the writer was killed or failed while writing it) sets ``truncated``; the parts after it
    are still read.

    Args:
        path: the ``.mcap`` file (the first part of a rotated log, or its base path).
        with_particles: also decode the particle clouds (larger; the metrics do not need them).
        with_images: also decode the camera images and the camera preview, when they were logged.
        all_parts: False: read ``path`` alone, not the parts beside it.

    Raises:
        FileNotFoundError: no such file (and no parts of it).
        ValueError: the file is not an MCAP file, or not a run log.
    """
    from ._writer import run_parts

    path = Path(path)
    parts = run_parts(path) if all_parts else [path] if path.exists() else []
    if not parts:
        raise FileNotFoundError(errno.ENOENT, "no such file", str(path))
    run = RunRecord(path=path)
    wanted = {"snapshot", "frame", "operator", "ground_truth"}
    wanted |= {"particles"} if with_particles else set()
    wanted |= {"rgb", "depth", "preview"} if with_images else set()
    run_id: str | None = None
    for i, part in enumerate(parts):
        try:
            got, torn = _read_part(part, wanted)
        except ValueError as err:
            if i == 0:
                raise
            run.truncated, run.error = True, str(err)
            break
        if i == 0:
            run_id = got.metadata.get("run_id")
            run.metadata.update(got.metadata)
            if got.metadata.get("part", "0") != "0":
                run.notes.append(f"the first {got.metadata['part']} part(s) of this run were deleted (keep_parts): "
                                 f"it is read from {part.name} on")
        elif got.metadata.get("run_id") != run_id:
            run.notes.append(f"{part.name} belongs to another run: not read")
            continue
        for name in _LISTS:
            getattr(run, name).extend(getattr(got, name))
        run.parts.append(part)
        if torn is not None:
            run.truncated = True
            run.error = torn if len(parts) == 1 else f"{part.name}: {torn}"
    if not run.truncated and "format" not in run.metadata and not run.snapshots:
        raise ValueError(f"{path}: not an activetrack run log (no activetrack metadata or snapshots)")
    return run


_LISTS = ("snapshots", "frames", "operator_events", "ground_truth", "particles", "rgb", "depth", "preview")
"""The record lists of a :class:`RunRecord`, joined part after part."""


def _read_part(path: Path, wanted: set[str]) -> tuple[RunRecord, str | None]:
    """One file's records and metadata, and why it ended early (a tear), or None.

    Raises:
        ValueError: the file is not an MCAP file.
    """
    from mcap.exceptions import InvalidMagic, McapError
    from mcap.records import Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    run = RunRecord(path=path)
    key_of = {v: k for k, v in TOPICS.items()}
    channels: dict[int, Any] = {}
    schemas: dict[int, Any] = {}
    decode = _Decoder()
    with open(path, "rb") as f:
        it = iter(StreamReader(f).records)
        while True:
            try:
                rec = next(it)
            except StopIteration:
                return run, None
            except InvalidMagic as err:
                if run.snapshots or channels:
                    return run, str(err)  # the trailing magic is missing
                raise ValueError(f"{path}: not an MCAP run log ({err})") from None
            except Exception as err:  # noqa: BLE001 - a torn record can fail anywhere inside the decoder
                return run, f"{type(err).__name__}: {err}".rstrip(": ")
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Metadata) and rec.name == "activetrack":
                run.metadata.update(rec.metadata)
            elif isinstance(rec, Message) and rec.channel_id in channels:
                channel = channels[rec.channel_id]
                key = key_of.get(channel.topic)
                if key not in wanted:
                    continue
                try:
                    msg = decode(channel, schemas.get(channel.schema_id), rec.data)
                    _add_message(run, key, msg, channel.message_encoding == "cdr", rec.sequence, rec.log_time * 1e-9)
                except (McapError, ValueError, KeyError, TypeError) as err:
                    return run, f"undecodable {key} message: {err}"


def records_for_metrics(run: RunRecord, *, target: str | None = None) -> list[CycleRecord]:
    """One :class:`tracker.metrics.CycleRecord` per logged cycle, joined with that cycle's ground truth:
    of the served target, or of the target ``target`` of several (cycles without it are left out)."""
    truth = {g.cycle: g for g in run.ground_truth}
    records = []
    for s in sorted(run.snapshots, key=lambda s: s.cycle):
        g = truth.get(s.cycle)
        if target is None:
            records.append(CycleRecord.from_snapshot(s, g))
            continue
        part = next((p for p in s.targets if p.name == target), None)
        if part is not None:
            records.append(CycleRecord.from_snapshot(part, None if g is None else g.of_target(target)))
    return records


def target_names(run: RunRecord) -> list[str]:
    """The targets a run of several tracked, in their order of first appearance (empty with one)."""
    return list(dict.fromkeys(p.name for s in run.snapshots for p in s.targets))


def metrics_of_run(run: RunRecord, *, relocation_distance: float | None = None, min_loss_s: float | None = None,
                   target: str | None = None) -> Metrics:
    """SR/TR/ART/FT of a logged run (of the served target, or of the target ``target`` of several), by
    the constants of :mod:`tracker.metrics` where not overridden."""
    distance = RELOCATION_DISTANCE_M if relocation_distance is None else relocation_distance
    return compute_metrics(records_for_metrics(run, target=target), relocation_distance=distance,
                           min_loss_s=MIN_LOSS_S if min_loss_s is None else min_loss_s)
