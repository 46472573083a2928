"""The live dashboard: a viser scene, belief panels and operator controls bound to an AgentRunner.

One :class:`Dashboard` per process. It builds every node and GUI element once on the server-level
API (so every connected browser sees the same state and an action from one appears in all), then
follows the agent: the runner calls :meth:`Dashboard.on_cycle` after each cycle (cheap: it records
the cycle and wakes the render thread), and the render thread applies the newest cycle to the
handles at most ``max_update_hz`` times a second, so a slow browser link or a fast simulator never
slows the agent. Tests and benchmarks call :meth:`Dashboard.update` to render synchronously.

Ground truth (demo mode) comes from ``truth_fn`` called in the runner thread right after the cycle,
so it matches the snapshot it is drawn with.

What the operator sees (top to bottom of the side panel, then the 3D view). Everything an operator
needs to act (the demo's next-event clock, Stop, Override, the action, the context bars with the
planner's re-location models, Theta) comes first and fits a 1600x900 window without scrolling; the
rest sits in folders that collapse:

* **Next event** (demo) - the scenario running, and which comes next in how many seconds.
* **STOP / Resume** - latched stop: zero base command at once (sent to the robot immediately and
  held by the safety layer until Resume). **Override** - Auto (planner decides) or a forced
  Track / Search / ActiveMove / Stop; anything but Auto shows a red ``OVERRIDE`` banner.
* **Action** - the running high-level action and its executor status, the command sent, this
  cycle's notes (replans, safety clamps); ``STOPPED`` / ``FAILED`` banners.
* **Context belief b(s)** - bars over Visible / Occluded / Disappearance / Irrecoverable
  (eq. 22-23), the argmax highlighted, in the colours of :mod:`hsr_bridge.palette` (the report's
  figures use the same); under them **Re-locates the target**: per action, the planner's
  probability that it re-locates the target and in how long (``Snapshot.relocation``; "—" where
  the method computes none). **Theta** - the features of eq. 31 (target seen, bbox overlap, depth
  drop, human) lit when on.
* Folders: **3D view legend** - every kind of node and its colour (:func:`webui._scene.legend_html`).
  **Camera** - the frame (RGB, or depth colour-mapped) with labelled detection boxes:
  target green, person orange, object grey. **Plots (last minute)**, like the paper's fig. 6 -
  distance camera-target (estimate; truth dashed in the demo), context belief, action; each legend
  shows the latest values. **Metrics** - SR, TR, ART (tracker.metrics) over this run, a loss still
  open shown as open (``loss open 4.2 s``), not as a failure; **Rate** - cycles/s, agent cycle
  latency, the dashboard's own update cost. **Teleop** (hold a button to drive or turn the base /
  move the head, release to give control back), **Occlusion markers** (click the floor or type a
  position to place a sphere/box the tracker uses at once; drag its gizmo; delete), **Simulation**
  (demo: pause, single step, speed 1x/2x/5x/max, reset, world + scenario switch, show ground
  truth), **Operator log**.
* 3D view (:mod:`webui._scene`, whose legend the panel shows): world meshes, robot base + head +
  camera frame (labelled), FOV frustum (blue), q* ghost frustum and arrow (green), scored
  candidate bases (light to dark green with utility), particles (yellow to dark red with weight),
  estimate (magenta, labelled), the taker (purple disc, labelled), detection points, occluders
  the tracker uses (orange wireframes), operator markers (orange, with gizmos), true target
  (green wireframe, labelled) and people (demo).

Access: the dashboard binds 127.0.0.1 by default. Binding any other address needs an operator
token (viewers without it see everything and control nothing; each browser unlocks itself in its
own "Operator token" field) or an explicit ``--insecure`` (:func:`bind_error` is the start-up
check). STOP is always allowed for every browser, token or not: stopping is never harmful, and a
viewer who sees danger must be able to stop the robot; Resume and every other control need the
token (see ``webui._controls``).
"""

from __future__ import annotations

import ipaddress
import logging
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

from tracker.config import TrackerConfig
from tracker.metrics import CycleRecord, GroundTruth, compute_metrics
from tracker.snapshot import Snapshot
from tracker.types import Frame, WorldMap

from ._controls import ControlOptions, ControlsView, SimulationControl
from ._panels import PanelOptions, PanelsView, metrics_markdown
from ._scene import SceneOptions, SceneView, legend_html

NOTICE_ORDER_STEP = 0.01
"""The failure notice sits this far after the title in the GUI's order (before the next element)."""

__all__ = ["Dashboard", "DashboardOptions", "DashboardMode", "cycle_record", "is_loopback", "bind_error"]

log = logging.getLogger(__name__)

DashboardMode = Literal["demo", "ros", "replay"]


@dataclass(frozen=True)
class DashboardOptions:
    """Display options of the dashboard (none of them changes what the tracker does)."""

    max_update_hz: float = 20.0
    """The render thread applies at most this many cycles a second to the browser (newest wins)."""
    shadows: bool = False
    """Shadow maps in the browser (costly with software WebGL; off by default)."""
    environment_map: bool = False
    """Image-based lighting in the browser; off by default: with software WebGL it costs several
    times the frame time of plain lights (measured: 5 vs 12+ frames/s while cycles stream in)."""
    metrics_window_s: float = 3600.0
    """The metrics panel covers at most this much frame time, the newest (s): memory and the metrics'
    cost stay bounded on a run of hours. The run log keeps every cycle (``activetrack metrics``)."""
    scene: SceneOptions = field(default_factory=SceneOptions)
    panels: PanelOptions = field(default_factory=PanelOptions)
    controls: ControlOptions = field(default_factory=ControlOptions)


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ``::1`` and ``localhost`` (a dashboard only this machine can reach)."""
    h = str(host).strip().strip("[]").lower()
    if h in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def bind_error(host: str, token: str | None, insecure: bool) -> str | None:
    """Why the dashboard must not start on ``host`` (None: it may).

    A non-loopback address needs an operator token or an explicit ``insecure``.
    """
    if is_loopback(host) or token or insecure:
        return None
    return (f"refusing to bind the dashboard to {host!r} without an operator token: anyone who can reach it "
            "could drive the robot. Pass --token TOKEN (or set ACTIVETRACK_TOKEN) so that only browsers that "
            "enter it operate, or --insecure to let every browser operate.")


cycle_record = CycleRecord.from_snapshot
"""Deprecated alias of :meth:`tracker.metrics.CycleRecord.from_snapshot`, kept for existing callers."""


class Dashboard:
    """Scene + panels + controls for one run.

    Args:
        server: a ``viser.ViserServer``.
        runner: the :class:`tracker.runner.AgentRunner` to show and steer; None in replay mode
            (no operator controls).
        config: the tracker configuration (FOV, head chain).
        world_map: what the tracker knows of the world (drawn when ``meshes`` is None).
        meshes: the simulator's ``world.meshes()``.
        mode: ``"demo"`` (simulator: ground truth, run controls), ``"ros"``, or ``"replay"``.
        sim: run controls (pause/step/speed/reset/world switch) in demo mode.
        truth_fn: returns the current ground truth (demo) or None; the scene also draws the
            simulator's people and boxes when the truth has them.
        with_truth: show ground truth (true target, people, true distance); default: demo mode or a truth_fn.
        title: page title.
        operator_token: with a token, only browsers that entered it operate (STOP works for all);
            None: every browser operates (a loopback-only dashboard).
    """

    def __init__(self, server: Any, runner: Any | None, *, config: TrackerConfig,
                 world_map: WorldMap | None = None, meshes: Sequence[tuple[str, Any, tuple[int, int, int]]] | None = None,
                 mode: DashboardMode = "demo", sim: SimulationControl | None = None,
                 truth_fn: Callable[[], GroundTruth | None] | None = None, with_truth: bool | None = None,
                 title: str = "activetrack",
                 options: DashboardOptions = DashboardOptions(), operator_token: str | None = None) -> None:
        self.server = server
        self.runner = runner
        self.config = config
        self.mode: DashboardMode = mode
        self.options = options
        self._truth_fn = truth_fn
        self._lock = threading.Lock()
        self._render_lock = threading.Lock()
        self._pending: tuple[Snapshot, Frame | None, GroundTruth | None] | None = None
        self._wake = threading.Event()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self.records: deque[CycleRecord] = deque()
        """The cycles the metrics panel covers (at most ``options.metrics_window_s`` of frame time)."""
        self._records_dropped = False
        self.renders = 0
        self.last_render_s = 0.0
        self._metrics_cost = 0.0
        self._truth_known = (truth_fn is not None or mode == "demo") if with_truth is None else bool(with_truth)
        try:
            server.gui.configure_theme(titlebar_content=None, control_width="large", dark_mode=False)
        except Exception:  # noqa: BLE001 - cosmetic
            pass
        server.scene.set_up_direction("+z")  # REP-103: z up
        server.scene.configure_default_lights(enabled=True, cast_shadow=options.shadows)
        if not options.environment_map:
            server.scene.configure_environment_map(None)
            server.scene.add_light_ambient("/lights/ambient", intensity=1.2)
        self.title = server.gui.add_markdown(f"### {title}")
        self.notice: Any = None
        """The failure notice under the title (:meth:`notify`), created by the first one."""
        self._notice: tuple[str, str] | None = None
        self._sim = sim if mode == "demo" else None
        self.schedule = server.gui.add_markdown(self._sim.schedule(0.0)) if self._sim is not None else None
        self.scene = SceneView(server.scene, config, world_map=world_map, meshes=meshes,
                               show_truth=mode in ("demo", "replay") and self._truth_known, options=options.scene)
        self.controls: ControlsView | None = None
        if runner is not None and mode != "replay":
            self.controls = ControlsView(server, runner, sim=sim if mode == "demo" else None,
                                         on_truth_toggle=self._set_truth_visible if mode == "demo" else None,
                                         options=options.controls, operator_token=operator_token)
        self.panels = PanelsView(server.gui, with_truth=self._truth_known, options=options.panels,
                                 estimator=config.context.estimator)
        # Right under the operator's state (before the camera), so that a first-time viewer finds it.
        with server.gui.add_folder("3D view legend", expand_by_default=True, order=self.panels.theta.order + 0.5):
            self.legend = server.gui.add_html(legend_html(with_truth=self.scene.truth_enabled))
        if self.controls is not None:
            self.controls.build()
        self._world_map = world_map or WorldMap()
        server.on_client_connect(self._on_connect)

    def notify(self, title: str, body: str) -> None:
        """Tell the operator about a failure (the run log cannot be written): a line under the title, which
        stays, and a red pop-up in every browser, now and in each that connects later.
        Thread-safe; never raises."""
        self._notice = (title, body)
        text = f"**\u26a0 {title}:** `{body}`"
        try:
            if self.notice is None:
                self.notice = self.server.gui.add_markdown(text, order=self.title.order + NOTICE_ORDER_STEP)
            else:
                self.notice.content = text
            for client in list(self.server.get_clients().values()):
                self._pop_up(client)
        except Exception:  # noqa: BLE001 - the notice is a courtesy: the log line already went to the terminal
            log.warning("dashboard: could not show the notice %r", title, exc_info=True)

    def _pop_up(self, client: Any) -> None:
        if self._notice is not None:
            client.add_notification(self._notice[0], self._notice[1], color="red", with_close_button=True)

    def _on_connect(self, client: Any) -> None:
        """Start each new browser with an overview of the world from behind the robot's left."""
        if client.client_id not in self.server.get_clients():
            return  # it left before its connect callback ran: nothing to show it
        try:
            self._pop_up(client)
        except Exception:  # noqa: BLE001 - cosmetic
            log.debug("could not show the notice", exc_info=True)
        try:
            x0, x1, y0, y1 = self._world_map.bounds
            cx, cy, span = (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0)
            client.camera.position = (cx - 0.55 * span, cy - 0.45 * span, 0.6 * span)
            client.camera.look_at = (cx, cy, 0.0)
            client.camera.up_direction = (0.0, 0.0, 1.0)
        except Exception:  # noqa: BLE001 - cosmetic
            log.debug("could not set the initial view", exc_info=True)

    # ---------------------------------------------------------------------------- wiring
    def attach(self) -> None:
        """Listen to the runner's cycles and start the render thread."""
        if self.runner is not None:
            self.runner.add_listener(self.on_cycle)
        self.start()

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._render_loop, name="activetrack-dashboard", daemon=True)
            self._thread.start()

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self.controls is not None:
            self.controls.close()

    def set_world(self, world_map: WorldMap, meshes: Sequence[tuple[str, Any, tuple[int, int, int]]] | None = None) -> None:
        """A world switch: redraw the static geometry and forget the history."""
        with self._render_lock:
            self._world_map = world_map
            self.scene.set_world(world_map, meshes)
            self.clear_history()

    def clear_history(self) -> None:
        with self._lock:
            self.records = deque()
            self._records_dropped = False
        self.panels.clear_history()

    def _set_truth_visible(self, value: bool) -> None:
        with self._render_lock:
            self.scene.truth_visible = value

    # ---------------------------------------------------------------------------- cycles
    def on_cycle(self, snapshot: Snapshot, frame: Frame | None) -> None:
        """Runner listener (runner thread): record the cycle, hand the newest one to the render thread."""
        truth = None
        if self._truth_fn is not None:
            try:
                truth = self._truth_fn()
            except Exception:  # noqa: BLE001 - a missing truth must not break the loop
                truth = None
        self.record(snapshot, truth)
        with self._lock:
            self._pending = (snapshot, frame, truth)
        self._wake.set()

    def record(self, snapshot: Snapshot, truth: GroundTruth | None = None) -> None:
        """Append one cycle to the metrics records and the time-plot history."""
        rec = CycleRecord.from_snapshot(snapshot, truth)
        with self._lock:
            self.records.append(rec)
            while rec.t - self.records[0].t > self.options.metrics_window_s:
                self.records.popleft()
                self._records_dropped = True
            self.panels.record(snapshot, truth, time.perf_counter())

    def update(self, snapshot: Snapshot, frame: Frame | None = None, truth: GroundTruth | None = None, *, record: bool = True,
               force: bool = True) -> float:
        """Record (optionally) and render one cycle synchronously; returns the render's wall time (s)."""
        if record:
            self.record(snapshot, truth)
        return self.render(snapshot, frame, truth, force=force)

    def flush(self) -> float:
        """Render the pending cycle now (tests); returns its wall time (0 when nothing was pending)."""
        with self._lock:
            pending, self._pending = self._pending, None
        return 0.0 if pending is None else self.render(*pending, force=True)

    def render(self, snapshot: Snapshot, frame: Frame | None, truth: GroundTruth | None, *, force: bool = False) -> float:
        """Apply one cycle to every handle (one atomic batch for the browsers)."""
        t0 = time.perf_counter()
        with self._render_lock, self.server.atomic():
            names = frozenset()
            if self.controls is not None:
                self.controls.sync_markers()
                self.controls.sync_override(snapshot.override)
                self.controls.sync_targets(tuple(p.name for p in snapshot.targets), getattr(self.controls.agent, "pinned", None))
                self.controls.render_log()
                names = frozenset(self.controls.markers)
            self.scene.update(snapshot, frame, truth, operator_names=names)
            if self.schedule is not None:
                text = self._sim.schedule(float(snapshot.t))
                if text != self.schedule.content:
                    self.schedule.content = text
            metrics_text = None
            if self.panels.metrics_due(time.perf_counter(), cost_s=self._metrics_cost) or force:
                t_m = time.perf_counter()
                metrics_text = self._metrics()
                self._metrics_cost = time.perf_counter() - t_m
            self.panels.update(snapshot, frame, now=time.perf_counter(), force=force, metrics_text=metrics_text,
                               render_cost_s=self.last_render_s)
        self.last_render_s = time.perf_counter() - t0
        self.renders += 1
        return self.last_render_s

    def _metrics(self) -> str:
        with self._lock:
            records, windowed = list(self.records), self._records_dropped
        if len(records) < 2:
            return "**Metrics so far:** -"
        try:
            m = compute_metrics(records)
        except Exception as err:  # noqa: BLE001 - a metrics bug must not blank the dashboard
            log.exception("metrics failed")
            return f"**Metrics so far:** unavailable ({type(err).__name__})"
        return metrics_markdown(m, len(records), window_s=self.options.metrics_window_s if windowed else None)

    def _render_loop(self) -> None:
        period = 1.0 / self.options.max_update_hz if self.options.max_update_hz > 0 else 0.0
        while not self._closed.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            if self._closed.is_set():
                break
            with self._lock:
                pending, self._pending = self._pending, None
            if pending is None:
                continue
            t0 = time.perf_counter()
            try:
                self.render(*pending)
            except Exception:  # noqa: BLE001 - keep showing later cycles
                log.exception("dashboard render failed")
            spent = time.perf_counter() - t0
            if period > spent and not math.isinf(period):
                self._closed.wait(period - spent)

    # ---------------------------------------------------------------------------- info
    @property
    def operator_log(self) -> list[Any]:
        """Every operator action: the agent's log (as applied) plus the run controls' log."""
        out: list[Any] = []
        if self.runner is not None:
            out.extend(getattr(self.runner.agent, "operator_log", []))
        if self.controls is not None:
            out.extend(self.controls.operator_log)
        return out
