"""The dashboard's read-only panels: context belief, action, Theta, camera image, time plots, metrics.

All elements are created once on the server-level GUI (every browser sees the same panels) and
updated by assigning to their handles. The time plots follow the paper's time analysis (fig. 6):
distance to the target, the context belief b(s) (eq. 22-23) and the action over the last minute.
"""

from __future__ import annotations

import html
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracker.snapshot import Snapshot
from tracker.types import Action, Frame

__all__ = ["PanelOptions", "PanelsView", "CONTEXT_NAMES", "ACTION_NAMES", "THETA_NAMES", "belief_html", "draw_camera_image"]

CONTEXT_NAMES = ("Visible", "Occluded", "Disappearance", "Irrecoverable")
ACTION_NAMES = {Action.TRACK: "Track", Action.SEARCH: "Search", Action.ACTIVE_MOVE: "ActiveMove"}
THETA_NAMES = ("target", "overlap", "depth_drop", "human")  # eq. 31: (theta_Target, theta_OR, theta_Depth, theta_Human)
_CONTEXT_COLORS = ("#2f9e44", "#f08c00", "#7048e8", "#c92a2a")
_BOX_COLORS = {"target": (60, 220, 60), "person": (255, 150, 30), "object": (180, 180, 180)}  # RGB


@dataclass(frozen=True)
class PanelOptions:
    """How much the panels show and how often the heavier ones refresh (display only)."""

    plot_window_s: float = 60.0
    """Time span (s) of the time plots (the paper's fig. 6 covers about a minute)."""
    plot_period_s: float = 0.25
    """Minimum wall time (s) between two refreshes of the plots."""
    image_period_s: float = 0.1
    """Minimum wall time (s) between two refreshes of the camera image."""
    metrics_period_s: float = 1.0
    """Minimum wall time (s) between two recomputations of SR/TR/ART."""
    image_min_width: int = 320
    """The camera image is scaled up (nearest) to at least this width for readability."""


def belief_html(belief: np.ndarray) -> str:
    """Four horizontal bars for b(s) over (V, O, D, I); the argmax row is highlighted and marked."""
    b = np.nan_to_num(np.asarray(belief, dtype=np.float64).ravel(), nan=0.0)
    top = int(np.argmax(b)) if b.size == 4 else -1
    rows = []
    for i, name in enumerate(CONTEXT_NAMES):
        p = float(b[i]) if i < b.size else 0.0
        is_top = i == top
        style = "font-weight:700;background:#fff3bf;" if is_top else "opacity:0.75;"
        mark = " &#9664; argmax" if is_top else ""
        rows.append(
            f'<div class="ctx-row{" ctx-argmax" if is_top else ""}" data-context="{name}" style="{style}padding:1px 4px;">'
            f'<span style="display:inline-block;width:104px">{name}</span>'
            f'<span style="display:inline-block;width:100px;height:10px;background:#e9ecef;vertical-align:middle">'
            f'<span style="display:block;height:10px;width:{100 * min(max(p, 0.0), 1.0):.1f}%;background:{_CONTEXT_COLORS[i]}"></span></span>'
            f' <span class="ctx-p">{p:.2f}</span>{mark}</div>'
        )
    return '<div class="context-belief"><b>Context belief b(s)</b>' + "".join(rows) + "</div>"


def action_html(snapshot: Snapshot) -> str:
    """Action, its status, the override (marked in red when not auto), stop/fail flags and events."""
    name = ACTION_NAMES.get(snapshot.action, "none") if snapshot.action is not None else "none"
    parts = [f'<div class="action-panel"><b>Action:</b> <span class="action-name">{name}</span> '
             f'(<span class="action-status">{html.escape(snapshot.action_status)}</span>)']
    if snapshot.override != "auto":
        parts.append(f'<div class="override-banner" style="background:#c92a2a;color:white;padding:2px 6px;'
                     f'font-weight:700">OVERRIDE: {html.escape(snapshot.override.upper())}</div>')
    else:
        parts.append('<div class="override-auto" style="color:#2f9e44">planner: auto</div>')
    if snapshot.stopped:
        parts.append('<div class="stopped-banner" style="background:#000;color:#ffd43b;padding:2px 6px;'
                     'font-weight:700">STOPPED (press Resume)</div>')
    if snapshot.failed:
        parts.append('<div class="failed-banner" style="color:#c92a2a;font-weight:700">FAILED: target irrecoverable</div>')
    c = snapshot.command
    head = "" if c.pan is None else f", pan {c.pan:+.2f}, tilt {c.tilt if c.tilt is not None else float('nan'):+.2f}"
    parts.append(f'<div class="command" style="font-size:0.85em">cmd vx {c.vx:+.2f} vy {c.vy:+.2f} wz {c.wz:+.2f}{head}</div>')
    for e in snapshot.events[-3:]:
        parts.append(f'<div style="font-size:0.8em;color:#666">{html.escape(e)}</div>')
    parts.append("</div>")
    return "".join(parts)


def theta_html(theta: np.ndarray) -> str:
    """The feature vector Theta of eq. 31 as four on/off chips."""
    t = np.asarray(theta, dtype=np.float64).ravel()
    chips = []
    for i, name in enumerate(THETA_NAMES):
        on = i < t.size and t[i] > 0.5
        bg = "#1971c2" if on else "#dee2e6"
        fg = "white" if on else "#495057"
        chips.append(f'<span class="theta-chip" data-on="{int(on)}" style="background:{bg};color:{fg};'
                     f'padding:1px 5px;margin-right:3px;border-radius:4px">{name}</span>')
    return '<div class="theta"><b>Theta</b> ' + "".join(chips) + "</div>"


def draw_camera_image(frame: Frame | None, *, min_width: int = 320) -> np.ndarray:
    """The frame's RGB image (or its depth, colour-mapped) with the detection boxes drawn (OpenCV)."""
    import cv2

    if frame is None:
        return np.zeros((120, 160, 3), np.uint8)
    h, w = frame.intrinsics.height, frame.intrinsics.width
    if frame.rgb is not None and np.asarray(frame.rgb).shape[:2] == (h, w):
        img = np.ascontiguousarray(np.asarray(frame.rgb, dtype=np.uint8)[..., :3])
    elif frame.depth is not None and np.asarray(frame.depth).shape == (h, w):
        d = np.asarray(frame.depth, dtype=np.float32)
        finite = np.isfinite(d)
        scaled = np.zeros((h, w), np.uint8)
        if finite.any():
            hi = max(float(d[finite].max()), 1e-3)
            scaled[finite] = np.clip(255.0 * (1.0 - d[finite] / hi), 0, 255).astype(np.uint8)
        img = cv2.cvtColor(cv2.applyColorMap(scaled, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)
        img[~finite] = 0
    else:
        img = np.zeros((h, w, 3), np.uint8)
    k = max(1, int(math.ceil(min_width / max(w, 1))))
    if k > 1:
        img = cv2.resize(img, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)
    for d in frame.detections:
        b = np.asarray(d.bbox, dtype=np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            continue
        p0 = (int(round(b[0] * k)), int(round(b[1] * k)))
        p1 = (int(round(b[2] * k)) - 1, int(round(b[3] * k)) - 1)
        color = _BOX_COLORS.get(d.label, (255, 255, 255))
        cv2.rectangle(img, p0, p1, color, 2)
        cv2.putText(img, f"{d.label} {d.score:.2f}", (p0[0], max(p0[1] - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    color, 1, cv2.LINE_AA)
    return img


class PanelsView:
    """Read-only GUI panels, updated through their handles.

    Args:
        gui: ``server.gui`` (server-level).
        with_truth: draw the true distance beside the estimated one (demo and replay with ground truth).
    """

    def __init__(self, gui: Any, *, with_truth: bool, options: PanelOptions = PanelOptions()) -> None:
        import viser.uplot as uplot

        self._opt = options
        self._with_truth = with_truth
        self.action = gui.add_html(action_html_placeholder())
        self.belief = gui.add_html(belief_html(np.full(4, 0.25)))
        self.theta = gui.add_html(theta_html(np.zeros(4)))
        self.image = gui.add_image(np.zeros((120, 160, 3), np.uint8), label="camera", format="jpeg", jpeg_quality=80)
        z = np.zeros(1)
        dist_series = [uplot.Series(label="t (s)"), uplot.Series(label="estimate (m)", stroke="#1971c2", width=2)]
        dist_data = [z, z]
        if with_truth:
            dist_series.append(uplot.Series(label="true (m)", stroke="#2f9e44", width=2, dash=(5.0, 3.0)))
            dist_data.append(z)
        self.plot_distance = gui.add_uplot(tuple(dist_data), tuple(dist_series), title="distance camera-target",
                                           scales={"x": uplot.Scale(time=False)}, aspect=2.0)
        self.plot_context = gui.add_uplot(
            (z, z, z, z, z),
            (uplot.Series(label="t (s)"),) + tuple(uplot.Series(label=n[0], stroke=c, width=2)
                                                   for n, c in zip(CONTEXT_NAMES, _CONTEXT_COLORS)),
            title="context belief b(s)", scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(0.0, 1.0))},
            aspect=2.0)
        self.plot_action = gui.add_uplot(
            (z, z), (uplot.Series(label="t (s)"), uplot.Series(label="action 0=T 1=S 2=AM", stroke="#e8590c", width=2)),
            title="action", scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(-0.5, 2.5))}, aspect=2.5)
        self.metrics = gui.add_markdown("**Metrics so far:** -")
        self.perf = gui.add_markdown("**Rate:** -")
        self._hist_lock = threading.Lock()
        self._hist_t: deque[float] = deque()
        self._hist_rows: deque[tuple[float, ...]] = deque()
        self._wall: deque[float] = deque(maxlen=50)
        self._last_plot = -math.inf
        self._last_image = -math.inf
        self._last_metrics = -math.inf

    # ---------------------------------------------------------------------------- history
    def clear_history(self) -> None:
        with self._hist_lock:
            self._hist_t.clear()
            self._hist_rows.clear()
            self._wall.clear()

    def record(self, snapshot: Snapshot, truth: Any, wall_time: float) -> None:
        """Append this cycle to the time-plot history (kept for plot_window_s)."""
        cam = _camera_position(snapshot)
        est = np.asarray(snapshot.estimate, dtype=np.float64)
        d_est = float(np.linalg.norm(est - cam)) if est.shape == (3,) and np.all(np.isfinite(est)) else 0.0
        d_true = d_est
        tp = None if truth is None else getattr(truth, "target_position", None)
        if tp is not None:
            tp = np.asarray(tp, dtype=np.float64)
            if tp.shape == (3,) and np.all(np.isfinite(tp)):
                d_true = float(np.linalg.norm(tp - cam))
        b = np.nan_to_num(np.asarray(snapshot.context_belief, dtype=np.float64).ravel(), nan=0.0)
        b = b[:4] if b.size >= 4 else np.zeros(4)
        a = float(int(snapshot.action)) if snapshot.action is not None else -1.0
        with self._hist_lock:
            if self._hist_t and snapshot.t < self._hist_t[-1]:  # time went back: a reset or a seek
                self._hist_t.clear()
                self._hist_rows.clear()
            self._hist_t.append(float(snapshot.t))
            self._hist_rows.append((d_est, d_true, *map(float, b), a))
            while self._hist_t and self._hist_t[0] < snapshot.t - self._opt.plot_window_s - 1e-6:
                self._hist_t.popleft()
                self._hist_rows.popleft()
            self._wall.append(wall_time)

    @property
    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """(times (n,), rows (n, 7): d_est, d_true, b_V, b_O, b_D, b_I, action)."""
        with self._hist_lock:
            t, rows = list(self._hist_t), list(self._hist_rows)
        return np.asarray(t, dtype=np.float64), np.asarray(rows, dtype=np.float64).reshape(-1, 7)

    def frame_rate(self) -> float:
        """Cycles per wall-clock second over the last cycles (0 before two cycles)."""
        with self._hist_lock:
            wall = list(self._wall)
        if len(wall) < 2 or wall[-1] <= wall[0]:
            return 0.0
        return (len(wall) - 1) / (wall[-1] - wall[0])

    # ----------------------------------------------------------------------------- render
    def update(self, snapshot: Snapshot, frame: Frame | None, *, now: float, force: bool = False,
               metrics_text: str | None = None, render_cost_s: float | None = None) -> None:
        """Refresh the panels; the heavier ones at most at their configured periods."""
        self.action.content = action_html(snapshot)
        self.belief.content = belief_html(snapshot.context_belief)
        self.theta.content = theta_html(snapshot.theta)
        if force or now - self._last_image >= self._opt.image_period_s:
            self._last_image = now
            self.image.image = draw_camera_image(frame, min_width=self._opt.image_min_width)
        if force or now - self._last_plot >= self._opt.plot_period_s:
            self._last_plot = now
            t, rows = self.history
            if len(t):
                x = t - t[-1]
                cols = [x, rows[:, 0]] + ([rows[:, 1]] if self._with_truth else [])
                self.plot_distance.data = tuple(cols)
                self.plot_context.data = (x, rows[:, 2], rows[:, 3], rows[:, 4], rows[:, 5])
                self.plot_action.data = (x, rows[:, 6])
        if metrics_text is not None:
            self.metrics.content = metrics_text
        cost = "" if render_cost_s is None else f" · dashboard {1000 * render_cost_s:.1f} ms"
        self.perf.content = (f"**Rate:** {self.frame_rate():.1f} cycles/s · cycle latency "
                             f"{1000 * snapshot.cycle_latency_s:.1f} ms{cost} · t = {snapshot.t:.1f} s")

    def metrics_due(self, now: float, *, cost_s: float = 0.0) -> bool:
        """Time to recompute the metrics? At most every metrics_period_s, and never more than 10 % of
        the time (a long run's records make each recomputation slower)."""
        if now - self._last_metrics >= max(self._opt.metrics_period_s, 10.0 * cost_s):
            self._last_metrics = now
            return True
        return False


def action_html_placeholder() -> str:
    return '<div class="action-panel"><b>Action:</b> <span class="action-name">none</span> (waiting for the first cycle)</div>'


def _camera_position(snapshot: Snapshot) -> np.ndarray:
    from tracker.kinematics import camera_pose

    return camera_pose(snapshot.q)[:3, 3]


def metrics_markdown(metrics: Any, n_cycles: int) -> str:
    """SR, TR, ART so far (tracker.metrics.Metrics) as one markdown line."""
    def fmt(v: Any, unit: str = "") -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-"
        return f"{v:.2f}{unit}"

    by = getattr(metrics, "success_by_action", {}) or {}
    by_txt = ", ".join(f"{k} {fmt(v)}" for k, v in by.items())
    return (f"**Metrics so far** ({n_cycles} cycles): SR {fmt(metrics.success_ratio)} · "
            f"TR {fmt(metrics.tracking_ratio)} · ART {fmt(metrics.art_s, ' s')}"
            + (f"  \nSR by action: {by_txt}" if by_txt else ""))
