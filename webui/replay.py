"""``activetrack replay RUN.mcap``: play a run log back into the dashboard, with pause, seek and speed.

    activetrack replay RUN.mcap [--world lab] [--port 8080] [--host 127.0.0.1] [--speed 1]

The dashboard shows the logged cycles exactly as it showed them live (scene, belief panels, plots,
metrics), minus the operator controls: a replay has no agent to steer. The particle cloud is the
logged one (the writer may decimate it); the camera view shows the logged images when the run was
logged with them, else the camera preview (a few small JPEG frames a second, scaled to the frame's
size so that the detection boxes fit; each held until the next), else it says that no images
were logged. World geometry comes from ``--world`` or the log's ``world`` metadata (simulator
worlds); otherwise only the floor grid is drawn. Logs of both formats play (:mod:`hsr_bridge.runlog`).
A rotated log plays whole: ``RUN.mcap`` and its parts ``RUN.001.mcap``, ``RUN.002.mcap``... in order, as
one run (parts deleted by ``keep_parts`` are said in the notes).

A truncated log (its writer was killed) plays up to the tear, and a log without images plays without
the camera: the command says so on stderr and the Replay panel shows the same notes (the camera
panel too).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Sequence

import numpy as np

from tracker._cli import CommandParser, positive_seconds, seconds
from tracker.config import TrackerConfig
from tracker.snapshot import Snapshot
from tracker.types import Action, CameraIntrinsics, Frame, RobotConfiguration, WorldMap

from ._serve import DEFAULT_PORT, open_server, serve_until_interrupted

__all__ = ["ReplayCycle", "ReplayPlayer", "NO_IMAGES_NOTE", "load_cycles", "replay_notes", "camera_note", "main"]

log = logging.getLogger(__name__)

REPLAY_SPEEDS: dict[str, float] = {"0.5x": 0.5, "1x": 1.0, "2x": 2.0, "5x": 5.0, "max": math.inf}


@dataclass(frozen=True)
class ReplayCycle:
    """One logged cycle, rebuilt as the dashboard's inputs."""

    snapshot: Snapshot
    frame: Frame | None
    truth: Any


def _intrinsics(d: Any) -> CameraIntrinsics | None:
    try:
        return CameraIntrinsics(fx=float(d["fx"]), fy=float(d["fy"]), cx=float(d["cx"]), cy=float(d["cy"]),
                                width=int(d["width"]), height=int(d["height"]))
    except (KeyError, TypeError, ValueError):
        return None


NO_IMAGES_NOTE = "camera images were not logged (record with the camera preview on to see what the robot saw)"
"""The note of a replay whose log has neither images nor a camera preview."""


def camera_note(run: Any) -> str | None:
    """What the camera panel of this replay shows, when it is not the full images: the preview, or nothing."""
    if run.rgb or run.depth:
        return None
    preview = getattr(run, "preview", [])
    if preview:
        return (f"the camera shows the log's preview ({len(preview)} small JPEG frames, each held until the next), "
                "not the full images")
    return NO_IMAGES_NOTE


def replay_notes(run: Any) -> list[str]:
    """What a viewer of this replay should know about the log: parts missing, truncated, images not logged,
    preview only."""
    notes = list(getattr(run, "notes", []))
    if run.truncated:
        notes.append(f"the run log is truncated (its writer did not finish: {run.error}); "
                     f"it plays the {len(run.snapshots)} cycles before the tear")
    camera = camera_note(run)
    if camera is not None:
        notes.append(camera)
    return notes


def _pixels(images: dict[int, np.ndarray], cycle: int, intr: CameraIntrinsics, channels: int) -> np.ndarray | None:
    """The logged image of ``cycle`` when it fits the frame's intrinsics (``channels`` 3: RGB, 0: depth)."""
    im = images.get(cycle)
    shape = (intr.height, intr.width, channels) if channels else (intr.height, intr.width)
    return im if im is not None and im.shape == shape else None


def _preview_pixels(preview: Sequence[Any], times: np.ndarray, t: float, intr: CameraIntrinsics) -> np.ndarray | None:
    """The last preview frame at or before time ``t``, scaled to the frame's size (None before the first)."""
    import cv2

    k = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
    if k < 0:
        return None
    im = np.asarray(preview[k].pixels, dtype=np.uint8)
    if im.ndim != 3 or im.shape[2] != 3:
        return None
    if im.shape[:2] != (intr.height, intr.width):
        im = cv2.resize(im, (intr.width, intr.height), interpolation=cv2.INTER_LINEAR)
    return im


def load_cycles(run: Any) -> list[ReplayCycle]:
    """Rebuild (snapshot, frame, truth) per logged cycle from a :func:`hsr_bridge.runlog.read_run` record."""
    particles = {p.cycle: p for p in getattr(run, "particles", [])}
    frames = {f.cycle: f for f in getattr(run, "frames", [])}
    rgb = {r.cycle: r.pixels for r in getattr(run, "rgb", [])}
    depth = {r.cycle: r.pixels for r in getattr(run, "depth", [])}
    truths = {g.cycle: g for g in getattr(run, "ground_truth", [])}
    preview = sorted(getattr(run, "preview", []), key=lambda r: r.t)
    preview_t = np.array([r.t for r in preview], dtype=np.float64)
    out: list[ReplayCycle] = []
    for s in run.snapshots:
        if not math.isfinite(s.t):
            continue
        p = particles.get(s.cycle)
        pos = np.zeros((0, 3), np.float32) if p is None else np.asarray(p.positions, np.float32).reshape(-1, 3)
        w = np.zeros(0) if p is None else np.asarray(p.weights, np.float64).ravel()
        snap = Snapshot(
            t=float(s.t), q=RobotConfiguration.from_array(np.nan_to_num(s.q)), particles=pos, weights=w,
            estimate=np.asarray(s.estimate, np.float64), context_belief=np.asarray(s.context_belief, np.float64),
            theta=np.asarray(s.theta, np.float64), action=None if s.action is None else Action(int(s.action)),
            action_status=s.action_status, override=s.override,  # type: ignore[arg-type]
            q_star=None if s.q_star is None else np.asarray(s.q_star, np.float64),
            candidates=np.zeros((0, 5)), candidate_utility=np.zeros(0), command=s.command,
            detections=tuple(s.detections), occluders=tuple(s.occluders), cycle_latency_s=s.cycle_latency_s,
            stopped=s.stopped, failed=s.failed, events=tuple(s.events),
            relocation=np.asarray(s.relocation, np.float64),
        )
        frame = None
        f = frames.get(s.cycle)
        if f is not None:
            intr = _intrinsics(f.intrinsics)
            if intr is not None:
                pixels = _pixels(rgb, s.cycle, intr, 3)
                if pixels is None and preview:
                    pixels = _preview_pixels(preview, preview_t, float(f.t), intr)
                frame = Frame(t=float(f.t), q=snap.q, intrinsics=intr, detections=tuple(f.detections),
                              rgb=pixels, depth=_pixels(depth, s.cycle, intr, 0))
        truth = None
        g = truths.get(s.cycle)
        if g is not None:
            data = {k: (np.asarray(v, np.float64) if isinstance(v, list) else v) for k, v in dict(g.data).items()}
            data.pop("target_position_odom", None)
            odom = g.target_position_odom  # the logged one, or the map position for a log that has none
            truth = SimpleNamespace(target_position=None if g.target_position is None else np.asarray(g.target_position),
                                    target_position_odom=None if odom is None else np.asarray(odom),
                                    target_visible=g.target_visible, **data)
        out.append(ReplayCycle(snap, frame, truth))
    return out


class ReplayPlayer:
    """Plays cycles into a dashboard at a chosen speed; the GUI adds play/pause, a time slider, speed.

    Args:
        dashboard: a :class:`webui.dashboard.Dashboard` in ``"replay"`` mode.
        cycles: the logged cycles, in time order.
        speed: initial playback speed (1 = as logged; ``inf`` = as fast as the dashboard draws).
        notes: lines shown in the Replay panel (:func:`replay_notes`).
        camera_note: a line shown under the camera image (:func:`camera_note`), or None.
    """

    def __init__(self, dashboard: Any, cycles: Sequence[ReplayCycle], *, speed: float = 1.0,
                 notes: Sequence[str] = (), camera_note: str | None = None) -> None:
        if not cycles:
            raise ValueError("replay: the run log has no cycles")
        self.dashboard = dashboard
        self.cycles = list(cycles)
        self.times = np.array([c.snapshot.t for c in self.cycles])
        self.index = 0
        self.speed = float(speed)
        self.playing = False
        self.notes = tuple(notes)
        self.parts: list[Any] = []
        """The files the log was read from (its parts, when rotated); set by :func:`build_replay`."""
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        gui = dashboard.server.gui
        with gui.add_folder("Replay", order=-1.0):
            self.play = gui.add_checkbox("Play", initial_value=False)
            self.play.on_update(lambda e: self.set_playing(bool(self.play.value)))
            t0, t1 = float(self.times[0]), float(self.times[-1])
            self.slider = gui.add_slider("Time (s)", min=t0, max=max(t1, t0 + 1e-3), step=0.1, initial_value=t0)
            self.slider.on_update(self._on_slider)
            self.step_button = gui.add_button("Step")
            self.step_button.on_click(lambda e: self.step())
            self.speed_group = gui.add_button_group("Speed", tuple(REPLAY_SPEEDS))
            self.speed_group.on_click(lambda e: self.set_speed(REPLAY_SPEEDS[self.speed_group.value]))
            self.position = gui.add_markdown("")
            self.notes_panel = gui.add_markdown("\n\n".join(f"**Note:** {n}" for n in self.notes))
        dashboard.panels.set_image_note(f"**Note:** {camera_note}" if camera_note else "")
        self.seek(0)

    # ------------------------------------------------------------------------- controls
    def set_playing(self, playing: bool) -> None:
        with self._lock:
            self.playing = playing
            if playing and self.index >= len(self.cycles) - 1:
                self.seek(0)
        if playing:
            self.start()

    def set_speed(self, speed: float) -> None:
        if not speed > 0:
            raise ValueError(f"replay speed must be > 0, got {speed}")
        self.speed = float(speed)

    def _on_slider(self, event: Any) -> None:
        if event.client is None:  # our own update while playing, not an operator's seek
            return
        self.seek_time(float(self.slider.value))

    def seek_time(self, t: float) -> None:
        """Jump to the last cycle at or before time ``t``."""
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        self.seek(max(k, 0))

    def seek(self, index: int) -> None:
        """Jump to cycle ``index``: the plots are rebuilt from the window before it."""
        with self._lock:
            index = int(np.clip(index, 0, len(self.cycles) - 1))
            self.index = index
            d = self.dashboard
            d.clear_history()
            t = self.times[index]
            window = d.panels._opt.plot_window_s
            first = int(np.searchsorted(self.times, t - window, side="left"))
            for c in self.cycles[first:index + 1]:
                d.record(c.snapshot, c.truth)
            self._show(index)

    def step(self, *, force: bool = True) -> bool:
        """Advance one cycle; False at the end. ``force=False`` (playback) refreshes the heavier
        panels at their own periods."""
        with self._lock:
            if self.index >= len(self.cycles) - 1:
                return False
            self.index += 1
            c = self.cycles[self.index]
            self.dashboard.record(c.snapshot, c.truth)
            self._show(self.index, force=force)
            return True

    def _show(self, index: int, *, force: bool = True) -> None:
        c = self.cycles[index]
        self.dashboard.render(c.snapshot, c.frame, c.truth, force=force)
        self.slider.value = min(max(round(float(c.snapshot.t), 1), self.slider.min), self.slider.max)
        self.position.content = f"cycle {index + 1} / {len(self.cycles)} · t = {c.snapshot.t:.1f} s"

    # --------------------------------------------------------------------------- thread
    def start(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._loop, name="activetrack-replay", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)

    def _loop(self) -> None:
        wall0, t0 = time.monotonic(), float(self.times[self.index])
        last_speed = self.speed
        while not self._stop.is_set():
            if not self.playing:
                self._stop.wait(0.05)
                wall0, t0 = time.monotonic(), float(self.times[self.index])
                continue
            if self.speed != last_speed:
                wall0, t0, last_speed = time.monotonic(), float(self.times[self.index]), self.speed
            nxt = self.index + 1
            if nxt >= len(self.cycles):
                self.playing = False
                self.play.value = False
                continue
            if math.isfinite(self.speed):
                due = wall0 + (self.times[nxt] - t0) / self.speed
                wait = due - time.monotonic()
                if wait > 0:
                    self._stop.wait(min(wait, 0.05))
                    continue
            self.step(force=False)


def build_parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="activetrack replay", description="Play a run log (MCAP) back into the dashboard.")
    p.add_argument("run", help="the run log (.mcap)")
    p.add_argument("--world", default=None, help="simulator world to draw (default: the log's 'world' metadata)")
    p.add_argument("--port", type=int, default=None,
                   help=f"dashboard port; it must be free (0: any free port; left out: {DEFAULT_PORT} or the next free one)")
    p.add_argument("--host", default="127.0.0.1", help="bind address")
    p.add_argument("--speed", type=positive_seconds, default=1.0, help="initial playback speed (a factor > 0)")
    p.add_argument("--paused", action="store_true", help="start paused at the first cycle")
    p.add_argument("--exit-after", type=seconds, default=None, metavar="S", help="quit after S seconds (smoke tests)")
    return p


def build_replay(path: str, *, world: str | None = None, host: str = "127.0.0.1", port: int | None = None,
                 speed: float = 1.0) -> tuple[Any, Any, ReplayPlayer]:
    """(server, dashboard, player) for a run log; the player starts paused at the first cycle.

    Raises:
        InvalidInputError: the address cannot be listened on (see :func:`webui._serve.open_server`).
    """
    from hsr_bridge.runlog import read_run

    from .dashboard import Dashboard

    run = read_run(path, with_particles=True, with_images=True)
    config = run.config or TrackerConfig()
    cycles = load_cycles(run)
    world_name = world or run.metadata.get("world")
    world_map, meshes = WorldMap(), None
    if world_name:
        try:
            from hsr_bridge.sim import load_world

            w = load_world(world_name)
            world_map, meshes = w.world_map(), w.meshes()
        except Exception as err:  # noqa: BLE001 - draw without the world rather than refuse the replay
            log.warning("replay: cannot load world %r: %s", world_name, err)
    server = open_server(host, port)
    dashboard = Dashboard(server, None, config=config, world_map=world_map, meshes=meshes, mode="replay",
                          with_truth=any(c.truth is not None for c in cycles),
                          title=f"activetrack replay · {path.rsplit('/', 1)[-1]}")
    player = ReplayPlayer(dashboard, cycles, speed=speed, notes=replay_notes(run), camera_note=camera_note(run))
    player.parts = list(run.parts)
    return server, dashboard, player


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    try:
        server, dashboard, player = build_replay(args.run, world=args.world, host=args.host, port=args.port,
                                                 speed=args.speed)
    except (OSError, ValueError) as err:
        print(f"activetrack replay: {err}", file=sys.stderr)
        return 2
    for note in player.notes:
        print(f"activetrack replay: {note}", file=sys.stderr)
    parts = len(player.parts)
    print(f"activetrack replay: {len(player.cycles)} cycles{f' from {parts} parts' if parts > 1 else ''}, "
          f"dashboard at http://{args.host}:{server.get_port()}  (Ctrl+C to quit)", flush=True)
    if not args.paused:
        player.play.value = True
    try:
        serve_until_interrupted(args.exit_after)
    finally:
        player.close()
        dashboard.close()
        server.stop()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
