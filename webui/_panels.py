"""The dashboard's read-only panels: context belief, action, Theta, camera image, time plots, metrics.

All elements are created once on the server-level GUI (every browser sees the same panels) and
updated by assigning to their handles. What an operator must always see (the action, the context
bars with the planner's re-location models beside them, Theta) comes first, without a folder; the
camera, the plots and the metrics follow in folders that can be collapsed. The time plots follow
the paper's time analysis (fig. 6): distance to the target, the context belief b(s) (eq. 22-23)
and the action over the last minute, of the served target; with several targets a fourth plot has
each target's b(Visible) in its colour, the served one marked. Their legends show the latest
values (the series labels are rewritten at each refresh), not uPlot's ``--`` of a cursor off the
plot. The contexts have the colours of :mod:`hsr_bridge.palette`, as in the evaluation report's
figures.
"""

from __future__ import annotations

import html
import math
import threading
from collections import deque
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from hsr_bridge.palette import CONTEXT_COLORS, CONTEXT_NAMES
from tracker.snapshot import Snapshot, TargetSnapshot
from tracker.types import Action, Frame

from ._scene import DETECTION_COLORS, target_color

__all__ = ["PanelOptions", "PanelsView", "CONTEXT_NAMES", "ACTION_NAMES", "THETA_NAMES", "belief_html", "targets_html",
           "compare_belief_html", "relocation_html", "relocation_text", "draw_camera_image", "metrics_markdown", "NO_IMAGE_TEXT"]

ACTION_NAMES = {Action.TRACK: "Track", Action.SEARCH: "Search", Action.ACTIVE_MOVE: "ActiveMove"}
THETA_NAMES = ("target", "overlap", "depth_drop", "human")  # eq. 31: (theta_Target, theta_OR, theta_Depth, theta_Human)
NO_IMAGE_TEXT = "no camera image"
"""Written on the camera panel for a frame without an image (a replay of a log without images)."""
_LABEL_FONT_SCALE = 0.5
"""OpenCV font scale of a detection's label on the camera image (at the image's drawn size)."""
_LABEL_PAD_PX = 2
"""Padding (px) of the filled box behind a detection's label."""
_PAD = "10px"
"""Side padding of the HTML panels, so that their text keeps clear of the panel's edges."""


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
    image_min_width: int = 480
    """The camera image is scaled up (nearest) to at least this width, so that its labels stay readable."""


ESTIMATOR_LABELS = {"bayes": "naive Bayes, eq. 22-23", "learned": "learned GRU"}
"""How the belief bars name the context estimator that runs (``context.estimator``)."""


def _belief_values(belief: np.ndarray) -> tuple[list[float], int]:
    """The four probabilities (NaN and missing entries as 0) and the argmax (-1 unless there are four)."""
    b = np.nan_to_num(np.asarray(belief, dtype=np.float64).ravel(), nan=0.0)
    return [float(b[i]) if i < b.size else 0.0 for i in range(len(CONTEXT_NAMES))], int(np.argmax(b)) if b.size == 4 else -1


def _bar(p: float, i: int, width_px: int) -> str:
    """One bar of ``width_px`` filled to ``p`` in context ``i``'s colour."""
    return (f'<span style="display:inline-block;width:{width_px}px;height:10px;background:#e9ecef;vertical-align:middle">'
            f'<span style="display:block;height:10px;width:{100 * min(max(p, 0.0), 1.0):.1f}%;background:{CONTEXT_COLORS[i]}"></span></span>')


def belief_html(belief: np.ndarray, estimator: str | None = None, *, shadow: np.ndarray | None = None,
                shadow_estimator: str | None = None) -> str:
    """Four horizontal bars for b(s) over (V, O, D, I); the argmax row is highlighted and marked.

    Args:
        belief: the deciding belief, ``Snapshot.context_belief``.
        estimator: its estimator (``context.estimator``), named in the title when given.
        shadow: the other estimator's belief (``Snapshot.shadow_context_belief``, ``context.compare``):
            when given, both bar sets are drawn side by side, each headed by its estimator, the first
            marked as the one deciding (:func:`compare_belief_html`).
        shadow_estimator: the other estimator's name (``Snapshot.shadow_context_estimator``).
    """
    if shadow is not None:
        return compare_belief_html(belief, shadow, estimator=estimator, shadow_estimator=shadow_estimator)
    values, top = _belief_values(belief)
    rows = []
    for i, name in enumerate(CONTEXT_NAMES):
        p = values[i]
        is_top = i == top
        style = "font-weight:700;background:#fff3bf;" if is_top else "opacity:0.75;"
        mark = " &#9664; argmax" if is_top else ""
        rows.append(
            f'<div class="ctx-row{" ctx-argmax" if is_top else ""}" data-context="{name}" style="{style}padding:1px 4px;">'
            f'<span style="display:inline-block;width:104px">{name}</span>'
            f'{_bar(p, i, 100)}'
            f' <span class="ctx-p">{p:.2f}</span>{mark}</div>'
        )
    which = "" if estimator is None else f' <span class="ctx-estimator">({ESTIMATOR_LABELS.get(estimator, estimator)})</span>'
    return (f'<div class="context-belief" style="padding:0 {_PAD}"><b>Context belief b(s)</b>{which}' + "".join(rows)
            + "</div>")


def targets_html(parts: Sequence[TargetSnapshot]) -> str:
    """Several targets: one row each in its colour, the served one marked, with its most likely
    context (a bar of its probability), the time since it was last seen, and whether it is lost for
    good; empty with one target (the belief panel is its)."""
    if len(parts) < 2:
        return ""
    rows = []
    for k, part in enumerate(parts):
        values, top = _belief_values(part.context_belief)
        color = "#%02x%02x%02x" % target_color(k)
        state = "lost for good" if part.failed else f"unseen {part.unseen_s:.0f} s" if part.unseen_s >= 1.0 else "in view"
        served = " &#9664; served" if part.served else ""
        style = "font-weight:700;background:#fff3bf;" if part.served else ""
        context = (f'{_bar(values[top], top, 60)} <span class="ctx-p">{CONTEXT_NAMES[top]} {values[top]:.2f}</span>'
                   if top >= 0 else "")
        rows.append(f'<div class="target-row" data-target="{html.escape(part.name)}" style="{style}padding:1px 4px;">'
                    f'<span style="display:inline-block;width:10px;height:10px;background:{color};margin-right:4px"></span>'
                    f'<span style="display:inline-block;width:70px">{html.escape(part.name)}</span>{context}'
                    f' <span class="target-state">{state}</span>{served}</div>')
    return f'<div class="targets" style="padding:0 {_PAD}"><b>Targets</b>' + "".join(rows) + "</div>"


def compare_belief_html(belief: np.ndarray, shadow: np.ndarray, *, estimator: str | None = None,
                        shadow_estimator: str | None = None) -> str:
    """The deciding belief and the compared one (``context.compare``) as two bar sets side by side.

    One row per context (its name once, then a bar and the probability in each set); each set is
    headed by its estimator, the deciding one marked so, the other ``shadow (display only)``; each
    set's argmax cell is highlighted and marked. A cell carries ``data-estimator`` (the set's
    estimator, or ``deciding``/``shadow`` when unnamed), ``data-role`` and ``data-context``.
    """
    sets = [(belief, estimator, "deciding"), (shadow, shadow_estimator, "shadow")]
    header = ['<span></span>']
    columns = []
    for values, name, role in sets:
        label = html.escape(ESTIMATOR_LABELS.get(name, name) if name else role)
        key = html.escape(name or role)
        what = ('<span style="color:#2f9e44">&#10003; deciding</span>' if role == "deciding"
                else '<span style="color:#666">shadow (display only)</span>')
        header.append(f'<span class="ctx-estimator" data-estimator="{key}" data-role="{role}"><b>{label}</b><br>{what}</span>')
        columns.append((key, role, *_belief_values(values)))
    cells = []
    for i, name in enumerate(CONTEXT_NAMES):
        cells.append(f'<span class="ctx-name" data-context="{name}">{name}</span>')
        for key, role, values, top in columns:
            is_top = i == top
            style = "font-weight:700;background:#fff3bf;" if is_top else "opacity:0.75;"
            cells.append(
                f'<span class="ctx-cell{" ctx-argmax" if is_top else ""}" data-estimator="{key}" data-role="{role}" '
                f'data-context="{name}" style="{style}padding:1px 2px;white-space:nowrap">'
                f'{_bar(values[i], i, 56)} <span class="ctx-p">{values[i]:.2f}</span>{" &#9664;" if is_top else ""}</span>')
    return (f'<div class="context-belief context-compare" style="padding:0 {_PAD}"><b>Context belief b(s)</b>'
            '<div style="display:grid;grid-template-columns:auto 1fr 1fr;gap:1px 6px;align-items:center">'
            + "".join(header + cells) + "</div></div>")


def relocation_text(relocation: np.ndarray, action: Action) -> str:
    """``"p=0.62 in 3.1 s"`` for one action's row of ``Snapshot.relocation``; ``"—"`` where it is NaN."""
    r = np.asarray(relocation, dtype=np.float64).reshape(-1, 2) if np.size(relocation) else np.full((3, 2), np.nan)
    if int(action) >= len(r):
        return "—"
    p, d = (float(v) for v in r[int(action)])
    if not math.isfinite(p):
        return "—"
    return f"p={p:.2f} in {d:.1f} s" if math.isfinite(d) else f"p={p:.2f}"


def relocation_html(relocation: np.ndarray) -> str:
    """The planner's action models (``Snapshot.relocation``): per action, the probability that it re-locates
    the target and in how long; "—" where the method computes none."""
    cells = [f'<div class="reloc" data-action="{ACTION_NAMES[a]}"><b>{ACTION_NAMES[a]}</b><br>'
             f'{html.escape(relocation_text(relocation, a))}</div>' for a in ACTION_NAMES]
    return (f'<div class="relocation" style="font-size:0.85em;padding:2px {_PAD}">'
            '<b>Re-locates the target</b> <span style="color:#666">(planner: probability, in how long)</span>'
            '<div style="display:grid;grid-template-columns:1fr 1fr 1fr;gap:0 6px">' + "".join(cells) + "</div></div>")


def action_html(snapshot: Snapshot) -> str:
    """Action, its status, the override (marked in red when not auto), stop/fail flags and events."""
    name = ACTION_NAMES.get(snapshot.action, "none") if snapshot.action is not None else "none"
    parts = [f'<div class="action-panel" style="padding:0 {_PAD}"><b>Action:</b> <span class="action-name">{name}</span> '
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
    return f'<div class="theta" style="padding:0 {_PAD}"><b>Theta</b> ' + "".join(chips) + "</div>"


def draw_camera_image(frame: Frame | None, *, min_width: int = 480, no_image_text: str = NO_IMAGE_TEXT) -> np.ndarray:
    """The frame's RGB image (or its depth, colour-mapped) with the detection boxes drawn (OpenCV).

    Each box is labelled (label and score) in black on a filled patch of the box's colour, above the
    box (inside it at the image's top edge). A frame with neither image is drawn black with
    ``no_image_text`` written across it, and its boxes.

    Args:
        frame: the frame; None draws a small black image.
        min_width: the image is scaled up (nearest) by an integer factor to at least this width.
        no_image_text: written on a frame without RGB or depth.
    """
    import cv2

    if frame is None:
        return np.zeros((120, 160, 3), np.uint8)
    h, w = frame.intrinsics.height, frame.intrinsics.width
    has_pixels = True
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
        has_pixels = False
    k = max(1, int(math.ceil(min_width / max(w, 1))))
    if k > 1:
        img = cv2.resize(img, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    img = np.ascontiguousarray(img)
    font = cv2.FONT_HERSHEY_SIMPLEX
    if not has_pixels and no_image_text:
        (tw, th), _ = cv2.getTextSize(no_image_text, font, _LABEL_FONT_SCALE, 1)
        cv2.putText(img, no_image_text, ((img.shape[1] - tw) // 2, (img.shape[0] + th) // 2), font, _LABEL_FONT_SCALE,
                    (255, 255, 255), 1, cv2.LINE_AA)
    for d in frame.detections:
        b = np.asarray(d.bbox, dtype=np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            continue
        p0 = (int(round(b[0] * k)), int(round(b[1] * k)))
        p1 = (int(round(b[2] * k)) - 1, int(round(b[3] * k)) - 1)
        color = DETECTION_COLORS.get(d.label, (255, 255, 255))
        cv2.rectangle(img, p0, p1, color, 2)
        text = f"{d.label} {d.score:.2f}" if math.isfinite(d.score) else d.label
        (tw, th), base = cv2.getTextSize(text, font, _LABEL_FONT_SCALE, 1)
        pad = _LABEL_PAD_PX
        top = p0[1] - th - base - 2 * pad
        if top < 0:  # no room above the box: inside it, at its top
            top = max(p0[1], 0)
        x0 = min(max(p0[0], 0), max(img.shape[1] - tw - 2 * pad, 0))
        cv2.rectangle(img, (x0, top), (x0 + tw + 2 * pad, top + th + base + 2 * pad), color, cv2.FILLED)
        cv2.putText(img, text, (x0 + pad, top + pad + th), font, _LABEL_FONT_SCALE, (0, 0, 0), 1, cv2.LINE_AA)
    return img


class PanelsView:
    """Read-only GUI panels, updated through their handles.

    Args:
        gui: ``server.gui`` (server-level).
        with_truth: draw the true distance beside the estimated one (demo and replay with ground truth).
    """

    def __init__(self, gui: Any, *, with_truth: bool, options: PanelOptions = PanelOptions(),
                 estimator: str | None = None) -> None:
        import viser.uplot as uplot

        self._opt = options
        self._estimator = estimator
        self._with_truth = with_truth
        self._uplot = uplot
        self.action = gui.add_html(action_html_placeholder())
        self.belief = gui.add_html(belief_html(np.full(4, 0.25), estimator) + relocation_html(np.full((3, 2), np.nan)))
        self.theta = gui.add_html(theta_html(np.zeros(4)))
        self.targets = gui.add_html("")
        with gui.add_folder("Camera", expand_by_default=True):
            self.image = gui.add_image(np.zeros((120, 160, 3), np.uint8), label=None, format="jpeg", jpeg_quality=80)
            self.image_note = gui.add_markdown("")
        z = np.zeros(1)
        self._gui = gui
        self._plots = gui.add_folder("Plots (last minute)", expand_by_default=True)
        with self._plots:
            self.plot_distance = gui.add_uplot((z,) * (3 if with_truth else 2), self._distance_series(None),
                                               title="distance camera-target (m)", legend=uplot.Legend(live=False),
                                               scales={"x": uplot.Scale(time=False)}, aspect=2.0)
            self.plot_context = gui.add_uplot(
                (z,) * 5, self._context_series(None), title="context belief b(s)", legend=uplot.Legend(live=False),
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(0.0, 1.0))}, aspect=2.0)
            self.plot_action = gui.add_uplot(
                (z, z), self._action_series(None), title="action (0 Track, 1 Search, 2 ActiveMove)",
                legend=uplot.Legend(live=False),
                scales={"x": uplot.Scale(time=False), "y": uplot.Scale(range=(-0.5, 2.5))}, aspect=2.5)
        with gui.add_folder("Metrics", expand_by_default=True):
            self.metrics = gui.add_markdown("**Metrics so far:** -")
            self.perf = gui.add_markdown("**Rate:** -")
        self.plot_targets: Any | None = None
        """Several targets: each one's b(Visible) over time (None with one target)."""
        self._plot_target_names: tuple[str, ...] = ()
        self._hist_lock = threading.Lock()
        self._hist_t: deque[float] = deque()
        self._hist_rows: deque[tuple[float, ...]] = deque()
        self._target_names: tuple[str, ...] = ()
        self._served = ""
        self._target_t: deque[float] = deque()
        self._target_rows: deque[tuple[float, ...]] = deque()
        self._wall: deque[float] = deque(maxlen=50)
        self._last_plot = -math.inf
        self._last_image = -math.inf
        self._last_metrics = -math.inf

    # ------------------------------------------------------------------------ plot legends
    def _distance_series(self, row: np.ndarray | None) -> tuple[Any, ...]:
        """The distance plot's series, labelled with the latest values (``row``: a history row, or None)."""
        u = self._uplot
        out = [u.Series(label="t (s)"),
               u.Series(label=f"estimate {_value(row, 0, ' m')}", stroke="#1971c2", width=2)]
        if self._with_truth:
            out.append(u.Series(label=f"true {_value(row, 1, ' m')}", stroke="#2b8a3e", width=2, dash=(5.0, 3.0)))
        return tuple(out)

    def _context_series(self, row: np.ndarray | None) -> tuple[Any, ...]:
        u = self._uplot
        return (u.Series(label="t (s)"),) + tuple(
            u.Series(label=f"{n} {_value(row, 2 + i)}", stroke=c, width=2)
            for i, (n, c) in enumerate(zip(CONTEXT_NAMES, CONTEXT_COLORS)))

    def _action_series(self, row: np.ndarray | None) -> tuple[Any, ...]:
        u = self._uplot
        name = "none" if row is None or row[6] < 0 else ACTION_NAMES.get(Action(int(row[6])), "none")
        return u.Series(label="t (s)"), u.Series(label=f"action {name}", stroke="#e8590c", width=2)

    def _targets_series(self, names: Sequence[str], served: str, row: np.ndarray | None) -> tuple[Any, ...]:
        u = self._uplot
        return (u.Series(label="t (s)"),) + tuple(
            u.Series(label=f"{name}{' (served)' if name == served else ''} {_value(row, k)}",
                     stroke="#%02x%02x%02x" % target_color(k), width=3 if name == served else 1.5)
            for k, name in enumerate(names))

    def _update_targets_plot(self) -> None:
        """The targets' plot, made anew when the set of targets changes (a series per target)."""
        with self._hist_lock:
            names, t, rows, served = self._target_names, list(self._target_t), list(self._target_rows), self._served
        if names != self._plot_target_names:
            if self.plot_targets is not None:
                self.plot_targets.remove()
                self.plot_targets = None
            self._plot_target_names = names
            if names:
                z = np.zeros(1)
                with self._plots:
                    self.plot_targets = self._gui.add_uplot(
                        (z,) * (len(names) + 1), self._targets_series(names, served, None), title="each target: b(Visible)",
                        legend=self._uplot.Legend(live=False),
                        scales={"x": self._uplot.Scale(time=False), "y": self._uplot.Scale(range=(0.0, 1.0))}, aspect=2.0)
        if self.plot_targets is None or not t:
            return
        x = np.asarray(t, dtype=np.float64)
        values = np.asarray(rows, dtype=np.float64).reshape(len(t), len(names))
        self.plot_targets.data = (x - x[-1],) + tuple(values.T)
        self.plot_targets.series = self._targets_series(names, served, values[-1])

    # ---------------------------------------------------------------------------- history
    def set_image_note(self, text: str) -> None:
        """A line under the camera image (a replay says there that the images were not logged)."""
        self.image_note.content = text

    def clear_history(self) -> None:
        with self._hist_lock:
            self._hist_t.clear()
            self._hist_rows.clear()
            self._target_t.clear()
            self._target_rows.clear()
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
        names = tuple(part.name for part in snapshot.targets)
        visible = tuple(_belief_values(part.context_belief)[0][0] for part in snapshot.targets)
        start = float(snapshot.t) - self._opt.plot_window_s - 1e-6
        with self._hist_lock:
            if self._hist_t and snapshot.t < self._hist_t[-1]:  # time went back: a reset or a seek
                self._hist_t.clear()
                self._hist_rows.clear()
            if names != self._target_names or (self._target_t and snapshot.t < self._target_t[-1]):
                self._target_t.clear()  # another set of targets: its plot starts anew
                self._target_rows.clear()
                self._target_names = names
            self._served = next((part.name for part in snapshot.targets if part.served), "")
            self._hist_t.append(float(snapshot.t))
            self._hist_rows.append((d_est, d_true, *map(float, b), a))
            if names:
                self._target_t.append(float(snapshot.t))
                self._target_rows.append(visible)
            for times, rows in ((self._hist_t, self._hist_rows), (self._target_t, self._target_rows)):
                while times and times[0] < start:
                    times.popleft()
                    rows.popleft()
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
        self.belief.content = belief_html(snapshot.context_belief, self._estimator, shadow=snapshot.shadow_context_belief,
                                          shadow_estimator=snapshot.shadow_context_estimator) + relocation_html(snapshot.relocation)
        self.theta.content = theta_html(snapshot.theta)
        text = targets_html(snapshot.targets)
        if text != self.targets.content:
            self.targets.content = text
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
                last = rows[-1]
                self.plot_distance.series = self._distance_series(last)
                self.plot_context.series = self._context_series(last)
                self.plot_action.series = self._action_series(last)
            self._update_targets_plot()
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
    return (f'<div class="action-panel" style="padding:0 {_PAD}"><b>Action:</b> <span class="action-name">none</span> '
            '(waiting for the first cycle)</div>')


def _camera_position(snapshot: Snapshot) -> np.ndarray:
    from tracker.kinematics import camera_pose

    return camera_pose(snapshot.q)[:3, 3]


def _value(row: np.ndarray | None, i: int, unit: str = "") -> str:
    """A history row's value ``i`` for a legend: two decimals and the unit, "—" before the first cycle."""
    if row is None or not math.isfinite(float(row[i])):
        return "—"
    return f"{float(row[i]):.2f}{unit}"


def metrics_markdown(metrics: Any, n_cycles: int, *, window_s: float | None = None) -> str:
    """SR, TR, ART so far (tracker.metrics.Metrics) as markdown; over the last ``window_s`` of frame time
    when given (the dashboard's bounded window, once older cycles were dropped).

    SR counts the closed losses only (re-located or failed): a loss that is still open when the
    metrics are taken is not a failure yet, so it is shown apart as ``loss open 4.2 s`` (its length so
    far) instead of pulling SR down to 0.00 while the tracker may still find the target.
    """
    def fmt(v: Any, unit: str = "") -> str:
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "-"
        return f"{v:.2f}{unit}"

    events = tuple(getattr(metrics, "loss_events", ()) or ())
    is_open = bool(events) and not events[-1].relocated and not events[-1].failed
    closed = events[:-1] if is_open else events
    sr = sum(e.relocated for e in closed) / len(closed) if closed else None
    by: dict[str, list[bool]] = {}
    for e in closed:
        by.setdefault(e.action or "none", []).append(e.relocated)
    by_txt = ", ".join(f"{k} {fmt(float(np.mean(v)))}" for k, v in sorted(by.items()))
    open_txt = f" · **loss open {events[-1].duration_s:.1f} s**" if is_open else ""
    span = "so far" if window_s is None else f"of the last {window_s / 60:.0f} min"
    return (f"**Metrics {span}** ({n_cycles} cycles): SR {fmt(sr)} ({sum(e.relocated for e in closed)}/{len(closed)} "
            f"losses re-located) · TR {fmt(metrics.tracking_ratio)} · ART {fmt(metrics.art_s, ' s')}{open_txt}"
            + (f"  \nSR by action: {by_txt}" if by_txt else ""))
