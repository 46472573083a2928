"""Writing a run log: :class:`RunLogWriter` and the runner listener :func:`make_listener`.

Rotation: the run is written in parts, each a complete MCAP file (header, the channels, the
``activetrack`` metadata, its summary), named :func:`part_path` (``run.mcap``, ``run.001.mcap``,
``run.002.mcap``...); a new part starts between two cycles once the current one holds
``RunLogOptions.part_max_bytes`` or spans ``RunLogOptions.part_max_s`` of log time.

Write failures (disk full, the file or its folder removed, permission lost on a new part) never
reach the caller: the writer logs one error line (path and OS reason), sets :attr:`RunLogWriter.failed`,
calls its ``on_failure`` callbacks, and drops every later record; what it wrote before stays readable.
"""

from __future__ import annotations

import atexit
import errno
import json
import logging
import math
import os
import re
import threading
import time
import uuid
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
    point_cloud_msg, preview_msg, rgb_msg, ros2msg_definition, target_to_json, to_json, twist_msg,
)

__all__ = ["RunLogError", "RunLogOptions", "RunLogWriter", "make_listener", "part_path", "run_parts"]

log = logging.getLogger(__name__)

PART_DIGITS = 3
"""A part's number in its file name has at least this many digits (``run.001.mcap``)."""
MIB = 2 ** 20


def part_path(base: str | Path, index: int) -> Path:
    """The file of part ``index`` of the run log ``base``: ``base`` itself for part 0, then
    ``run.001.mcap``, ``run.002.mcap``... beside it (``base`` = ``run.mcap``)."""
    base = Path(base)
    if index == 0:
        return base
    return base.with_name(f"{base.stem}.{index:0{PART_DIGITS}d}{base.suffix}")


def run_parts(base: str | Path) -> list[Path]:
    """The existing parts of the run log ``base`` in order: ``base`` (when it exists) and the
    ``{stem}.NNN{suffix}`` files beside it, by number. A part's own path (``run.002.mcap``) has no parts
    of its own: it is read alone."""
    base = Path(base)
    pattern = re.compile(rf"^{re.escape(base.stem)}\.(\d{{{PART_DIGITS},}}){re.escape(base.suffix)}$")
    found: list[tuple[int, Path]] = []
    try:
        for p in base.parent.iterdir():
            m = pattern.match(p.name)
            if m and int(m.group(1)) > 0:
                found.append((int(m.group(1)), p))
    except OSError:  # no such folder: no parts
        pass
    return ([base] if base.exists() else []) + [p for _, p in sorted(found)]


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
    part_max_bytes: int = 256 * MIB
    """Rotation: a new part starts once the current one holds this many bytes on disk (0: no size limit).
    A part may exceed it by what one flush interval buffers; 256 MiB is about an hour of a demo run
    with the camera preview."""
    part_max_s: float = 3600.0
    """Rotation: a new part starts once the current one spans this many seconds of log time (the cycles'
    frame time; a clock that restarts, as at a simulator reset, adds nothing) (0: no duration limit)."""
    keep_parts: int = 0
    """At most this many parts are kept: starting a new part deletes the oldest beyond it (0: keep all)."""
    stop_on_failure: bool = False
    """When the log cannot be written, the run stops (the robot gets a stop command) instead of going
    on unlogged; the writer only reports the failure, the run's owner (``activetrack demo`` and
    ``run``, ``--stop-on-log-failure``) stops."""

    def preview_description(self) -> str:
        """How the preview is kept, in words (the log's ``camera_preview`` metadata)."""
        return (f"{self.preview_hz:g} frames/s at most, at most {self.preview_max_width} px wide, "
                f"JPEG quality {self.preview_jpeg_quality}")

    def check(self) -> None:
        """Raise ValueError, one line naming the field, for an option out of its range."""
        if not self.flush_interval_s > 0:
            raise ValueError(f"run log: flush_interval_s must be > 0, got {self.flush_interval_s}")
        if self.part_max_bytes < 0 or not self.part_max_s >= 0 or self.keep_parts < 0:
            raise ValueError(f"run log: part_max_bytes, part_max_s and keep_parts must be >= 0, got "
                             f"{self.part_max_bytes}, {self.part_max_s} and {self.keep_parts}")


class _Pending:
    """The stream the MCAP writer of one part writes to: the bytes stay in memory until :meth:`take` hands them to
    the flush thread; :meth:`tell` is the part's size so far."""

    def __init__(self) -> None:
        self._chunks: list[bytes] = []
        self._pos = 0

    def write(self, data: bytes) -> int:
        self._chunks.append(bytes(data))
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        data = b"".join(self._chunks)
        self._chunks.clear()
        return data


class _PartFile:
    """The file of one part (written by the flush thread only): unbuffered writes straight to the descriptor,
    each retried until all of it is written.

    A failing ``write`` raises OSError; the file can then be cut back to :attr:`good` (the end of the last
    complete flush), so that a torn chunk does not end it.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0
        self.good = 0
        """Bytes up to the end of the last complete flush."""

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            if n <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self.good = self._pos

    def removed(self) -> bool:
        """The file has been deleted (or its folder): the descriptor writes to an unlinked file."""
        try:
            return os.fstat(self._fd).st_nlink == 0
        except OSError:
            return True

    def cut_back(self) -> None:
        """Drop whatever follows the last complete flush (a torn chunk); best effort."""
        try:
            os.ftruncate(self._fd, self.good)
        except OSError:
            pass

    def close(self) -> None:
        if self._fd >= 0:
            fd, self._fd = self._fd, -1
            os.close(fd)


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


class RunLogError(OSError):
    """The run log cannot be created (at start-up; later failures are reported, never raised)."""


def _reason(err: BaseException) -> str:
    """An OS error in words with its code (``No space left on device (ENOSPC)``); other errors by type and text."""
    if isinstance(err, OSError) and err.errno:
        text = err.strerror or os.strerror(err.errno)
        return f"{text} ({errno.errorcode.get(err.errno, err.errno)})"
    return f"{type(err).__name__}: {err}".rstrip(": ")


class RunLogWriter:
    """Writes one run to an MCAP file, in parts (rotation); thread-safe (the agent loop and the dashboard
    both write).

    Rotation: between two cycles, once the current part holds ``options.part_max_bytes`` on disk or spans
    ``options.part_max_s`` of log time, the part is finished (summary and index: a complete MCAP file) and
    the next one starts at :func:`part_path` (``run.mcap``, ``run.001.mcap``...), with the same channels and
    the same ``activetrack`` metadata plus ``part`` (its number) and ``run_id`` (the same in every part);
    the cycle numbers go on. :func:`hsr_bridge.runlog.read_run` given ``path`` reads every part in order.
    Parts of an earlier run at the same ``path`` are deleted at start (``path`` itself is overwritten).

    Disk: only the background flush thread (every ``options.flush_interval_s``) and :meth:`close` write to
    disk; :meth:`write_cycle` encodes into memory and never waits for the disk, so that a slow, full or
    vanished disk cannot hold up the agent loop.

    Failures: a write that fails (disk full, the file or its folder removed, permission lost when a new
    part is created) never raises into the caller. The writer logs one error line with the path and
    the OS reason, sets :attr:`failed`, calls the ``on_failure`` callbacks once, and drops every later
    record (:attr:`dropped_cycles` counts the cycles); the file is cut back to the end of its last
    complete flush, so that it reads (as truncated) up to there.

    Args:
        path: the ``.mcap`` file to create (overwritten): the first part, and the base of the others' names.
        include_images: also write the frames' depth (``sensor_msgs/Image`` ``16UC1``, mm) and RGB
            (``sensor_msgs/CompressedImage``, lossless PNG) images.
        camera_preview: keep a small camera preview of the frames' RGB (``/activetrack/camera_preview``,
            ``sensor_msgs/CompressedImage`` JPEG, rate and size in ``options``) so that a replay shows
            what the robot saw; it may show people. Not written with ``include_images`` (the full
            images are there).
        config: the run's configuration, stored in the ``activetrack`` metadata record.
        metadata: further string key/values for that record (scenario, seed, method...).
        options: flush interval, particle decimation, compression, rotation, failure policy.
        on_failure: called once, with the error line, when the log can no longer be written (from the
            thread that hit the failure: keep it short; see also :meth:`add_failure_callback`).

    Raises:
        RunLogError: the first part cannot be created or its header cannot be written.
        ValueError: an option out of its range.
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
        on_failure: Callable[[str], None] | None = None,
    ) -> None:
        from mcap.writer import CompressionType
        from mcap_ros2._dynamic import serialize_dynamic

        self.path = Path(path)
        self.include_images = include_images
        self.options = options or RunLogOptions()
        self.options.check()
        self.camera_preview = bool(camera_preview) and not include_images
        if self.camera_preview and not (self.options.preview_hz > 0 and self.options.preview_max_width > 0
                                        and 1 <= self.options.preview_jpeg_quality <= 100):
            raise ValueError(f"run log: the camera preview needs preview_hz > 0, preview_max_width > 0 and a JPEG "
                             f"quality in 1-100, got {self.options.preview_description()}")
        self._last_preview_t = -math.inf
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if self.options.compression not in comp:
            raise ValueError(f"run log: compression must be zstd, lz4 or none, got {self.options.compression!r}")
        self._compression = comp[self.options.compression]
        self._lock = threading.Lock()
        self._keys: list[tuple[str, str | None]] = []
        self._encoders: dict[str, Callable[[Any], bytes]] = {}
        self._definitions: dict[str, str] = {}
        for key in TOPICS:
            if key in ("depth", "rgb") and not include_images:
                continue
            if key == "preview" and not self.camera_preview:
                continue
            datatype = PREVIEW_ROS_TYPE if key == "preview" else ROS_TYPES.get(key)
            if datatype is not None:
                text = ros2msg_definition(datatype)
                self._definitions[key] = text
                self._encoders[key] = serialize_dynamic(datatype, text)[datatype]
            self._keys.append((key, datatype))
        self.run_id = uuid.uuid4().hex
        """The same in every part's metadata: the reader joins only parts of one run."""
        self._meta = {"format": FORMAT, "started_wall_time": repr(time.time()),
                      "include_images": str(bool(include_images)),
                      "camera_preview": self.options.preview_description() if self.camera_preview else "off",
                      "run_id": self.run_id}
        if config is not None:
            self._meta["config"] = json.dumps(to_json(config.to_dict()))
        if metadata:
            self._meta.update({str(k): str(v) for k, v in metadata.items()})
        self.cycles = 0
        self.failed: str | None = None
        """The error line, once the log could not be written (None while it is fine)."""
        self.dropped_cycles = 0
        """Cycles not logged because of the failure."""
        self.parts: list[Path] = []
        """The parts written and still kept, in order (the last is being written)."""
        self._callbacks: list[Callable[[str], None]] = [on_failure] if on_failure is not None else []
        self._finished_bytes = 0
        self._part = -1
        self._part_cycles = 0
        self._part_span_s = 0.0
        self._last_t: float | None = None
        self._dirty = False
        self._closed = False
        self._io_lock = threading.Lock()
        """Held while bytes go to disk (the flush thread, close); never taken by write_cycle."""
        self._queue: list[tuple[int, bytes, bool]] = []
        """(part, bytes, last) to write out in order; part -1: delete the oldest part (keep_parts)."""
        self._files: dict[int, _PartFile] = {}
        self._doomed: list[Path] = []
        self._io_part = 0
        self._stop = threading.Event()
        self._remove_stale_parts()
        with self._lock:
            self._start_part(0)
            queue, self._queue = self._queue, []
        try:
            self._drain(queue)   # the first part's file and header now: a log that cannot be created refuses to start
        except OSError as err:
            for f in self._files.values():
                f.close()
            raise RunLogError(f"run log {self.path}: cannot create it: {_reason(err)}") from None
        self._flusher = threading.Thread(target=self._flush_loop, name="activetrack-runlog-flush", daemon=True)
        self._flusher.start()
        atexit.register(self.close)  # a normal interpreter exit still finishes the file

    # -- parts
    def _remove_stale_parts(self) -> None:
        """Delete the numbered parts of an earlier run at this path (the first part is overwritten anyway)."""
        stale = [p for p in run_parts(self.path) if p != self.path]
        for p in stale:
            try:
                p.unlink()
            except OSError as err:
                log.warning("run log: cannot remove %s of an earlier run: %s", p, _reason(err))
        if stale:
            log.info("run log: removed %d part(s) of an earlier run at %s", len(stale), self.path)

    def _start_part(self, index: int) -> None:
        """Under the lock: part ``index``'s header, schemas, channels and metadata, in memory (the flush thread
        creates the file and writes them out)."""
        from mcap.writer import Writer

        stream = _Pending()
        writer = Writer(stream, compression=self._compression)
        writer.start(profile="ros2", library="activetrack")
        channels: dict[str, int] = {}
        for key, datatype in self._keys:
            topic = TOPICS[key]
            if datatype is not None:
                schema_id = writer.register_schema(name=datatype, encoding="ros2msg", data=self._definitions[key].encode())
                channels[key] = writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema_id)
            else:
                name, schema = SCHEMAS[key]
                schema_id = writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
                channels[key] = writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
        writer.add_metadata("activetrack", {**self._meta, "part": str(index), "part_started_wall_time": repr(time.time())})
        writer.flush()
        self._stream, self._writer, self._channels = stream, writer, channels
        self._part, self._part_cycles, self._part_span_s = index, 0, 0.0
        self._queue.append((index, stream.take(), False))
        self.parts.append(part_path(self.path, index))

    def _rotate_if_due(self, t: float) -> None:
        """Under the lock, before a cycle at log time ``t``: finish the current part and start the next when it is
        full (in memory: the flush thread writes the end of the one and creates the other)."""
        step = 0.0 if self._last_t is None or not t > self._last_t else t - self._last_t
        self._last_t = t
        opts = self.options
        full = self._part_cycles > 0 and (
            (opts.part_max_bytes > 0 and self._stream.tell() >= opts.part_max_bytes)
            or (opts.part_max_s > 0 and self._part_span_s + step >= opts.part_max_s))
        if not full:
            self._part_span_s += step
            return
        self._writer.finish()
        self._finished_bytes += self._stream.tell()
        self._queue.append((self._part, self._stream.take(), True))
        self._start_part(self._part + 1)
        log.info("run log: part %s started (%d cycles so far)", self.parts[-1].name, self.cycles)
        while 0 < opts.keep_parts < len(self.parts):
            self._queue.append((-1, b"", False))   # a deletion, in order after the writes before it
            self._doomed.append(self.parts.pop(0))

    def _drain(self, queue: list[tuple[int, bytes, bool]]) -> None:
        """Under the I/O lock (never the writer's): write the queued bytes out in order, creating each part's file at
        its first bytes and closing it after its last; delete the parts ``keep_parts`` let go.

        Raises:
            OSError: a write failed (:attr:`_io_part` is the part it was for).
        """
        for index, data, last in queue:
            if index < 0:
                self._delete_oldest()
                continue
            self._io_part = index
            f = self._files.get(index)
            if f is None:
                f = self._files[index] = _PartFile(part_path(self.path, index))
            elif f.removed():
                raise FileNotFoundError(errno.ENOENT, "the file (or its folder) was removed")
            if data:
                f.write(data)
            f.flush()
            if last:
                f.close()
                del self._files[index]

    def _delete_oldest(self) -> None:
        with self._lock:
            old = self._doomed.pop(0)
        try:
            old.unlink()
            log.info("run log: removed %s (keep_parts = %d)", old, self.options.keep_parts)
        except OSError as err:
            log.warning("run log: cannot remove %s: %s", old, _reason(err))

    @property
    def _file(self) -> _PartFile | None:
        """The file of the part being written, once the flush thread has created it."""
        return self._files.get(self._part)

    def bytes_written(self) -> int:
        """Bytes of the log so far over all parts (also those since deleted by ``keep_parts``), written out or
        about to be (at most one flush interval's worth)."""
        return self._finished_bytes + self._stream.tell()

    # -- failures
    def add_failure_callback(self, fn: Callable[[str], None]) -> None:
        """Call ``fn(error line)`` once when the log can no longer be written (at once if it already failed)."""
        with self._lock:
            failed = self.failed
            if failed is None:
                self._callbacks.append(fn)
        if failed is not None:
            fn(failed)

    def _fail(self, err: BaseException, doing: str) -> str:
        """Under the I/O lock and the lock: stop writing, keep what was flushed (each open file cut back to its last
        complete flush); returns the error line for :meth:`_report`."""
        where = part_path(self.path, self._io_part)
        then = ("the run stops (stop_on_failure)" if self.options.stop_on_failure
                else "the run goes on without a log")
        kept = ", ".join(p.name for p in self.parts if p.exists()) or "none"
        self.failed = (f"run log {where}: {doing} failed: {_reason(err)}; {then}; the {self.cycles} cycles logged "
                       f"before stay readable up to the last flush (parts: {kept})")
        self._stop.set()
        self._queue.clear()
        for f in self._files.values():
            f.cut_back()
            f.close()
        self._files.clear()
        return self.failed

    def _report(self, line: str) -> None:
        """Under the I/O lock but not the writer's lock (so never in a cycle's way): the one error line,
        then the callbacks (a failing callback is logged)."""
        log.error("%s", line)
        for fn in list(self._callbacks):
            try:
                fn(line)
            except Exception:  # noqa: BLE001 - reporting must not fail the caller
                log.exception("run log failure callback %r failed", fn)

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

    def flush(self, *, finish: bool = False) -> None:
        """Write everything buffered to the file now (the background thread does this twice a second).

        Only the flush thread (and :meth:`close`) touch the disk, under their own lock: a slow or failing disk
        never holds up :meth:`write_cycle`, which only waits for the chunk to be closed in memory.
        """
        with self._io_lock:
            with self._lock:
                if self._closed:
                    return
                self._closed = finish
                if self.failed is not None:
                    return
                if finish:
                    self._writer.finish()
                    self._queue.append((self._part, self._stream.take(), True))
                elif self._dirty:
                    self._writer.flush()
                    self._dirty = False
                    self._queue.append((self._part, self._stream.take(), False))
                queue, self._queue = self._queue, []
            if not queue:
                return
            try:
                self._drain(queue)
                return
            except Exception as err:  # noqa: BLE001 - any failure here would kill the flush thread unseen
                with self._lock:
                    line = self._fail(err, "finishing the file" if finish else "flush")
            # Still under the I/O lock: a flush from another thread that finds the log failed returns only
            # once the failure has been reported (write_cycle never takes this lock).
            self._report(line)

    # -- records
    def write_cycle(self, snapshot: Snapshot, frame: Frame | None,
                    ground_truth: GroundTruth | Mapping[str, Any] | None = None) -> None:
        """Record one cycle: its snapshot, frame (without images unless asked), command, particles, truth.

        Starts the next part first when the current one is full; after a write failure the cycle is
        dropped (counted in :attr:`dropped_cycles`), never raised.

        Args:
            snapshot: what the agent produced.
            frame: the frame it consumed (None when not at hand).
            ground_truth: the truth at this cycle (:class:`tracker.metrics.GroundTruth`), or a mapping
                with the keys ``target_position`` (3,) and ``target_visible``; its other dataclass
                fields / keys are stored as they are.

        Raises:
            RuntimeError: the writer was closed.
        """
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            if self.failed is not None:
                self.dropped_cycles += 1
                return
            self._rotate_if_due(float(snapshot.t))
            self._write_cycle(snapshot, frame, ground_truth)

    def _write_cycle(self, snapshot: Snapshot, frame: Frame | None,
                     ground_truth: GroundTruth | Mapping[str, Any] | None) -> None:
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
            **({"targets": [target_to_json(p) for p in snapshot.targets]} if snapshot.targets else {}),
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
        self._part_cycles += 1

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
        """Record one operator input (marker, override, teleop, stop, resume...); dropped after a write failure."""
        with self._lock:
            if self._closed:
                raise RuntimeError(f"run log {self.path} is closed")
            if self.failed is not None:
                return
            self._add("operator", t, {"t": to_json(float(t)) if isinstance(t, (int, float)) else None,
                                      "wall_time": time.time() if wall_time is None else to_json(float(wall_time)),
                                      "kind": str(kind), "detail": str(detail)})

    def close(self) -> None:
        """Finish the current part (summary and index), write it out and close it; idempotent, and never raises for
        a write failure (after one, the files were already closed where their last flush ended)."""
        atexit.unregister(self.close)
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)
        self.flush(finish=True)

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
            events = getattr(agent, "operator_log", ())
            n = len(events)
            for ev in list(events[seen[0]:n]):   # only the new ones: the log grows for the whole run
                writer.write_operator_event(ev.t, ev.kind, ev.detail, wall_time=getattr(ev, "wall_time", None))
            seen[0] = n

    return listener
