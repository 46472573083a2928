"""Evaluation criteria of section 4.3: Success Ratio, Tracking Ratio, Average Restoring Time, Failure Time.

The paper defines the four criteria in prose; this module fixes them precisely so that they can be
recomputed from a run log plus the simulator's ground truth:

* A **loss event** starts at the first cycle without a target detection after a cycle with one, and
  counts if the target stays undetected for at least ``min_loss_s`` (a single missed frame at
  p_d = 0.95 is not a loss). It ends with a **re-location** at the first cycle where the target is
  detected *and* the estimate lies within ``relocation_distance`` of the true target (when the truth
  is known), or as a **failure** when the agent declares Irrecoverable or the run ends first.
* An event is attributed to the high-level **action** running when it ended (the action that
  re-located the target, or the last one tried).
* **SR** = re-located events / all events, overall and per action (fig. 8).
* **TR** = time the agent believed Visible (argmax of b(s)) / total time; the ratio of time the
  target was truly visible is reported beside it.
* **ART** = mean duration of the re-located events, overall and per action.
* **FT** = time from the start until the agent declared failure (None if it never did).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from .types import Action, Context

__all__ = ["GroundTruth", "SnapshotFields", "CycleRecord", "LossEvent", "Metrics", "compute_metrics", "ACTION_NAMES"]

ACTION_NAMES = {int(a): a.name.lower() for a in Action}


class GroundTruth(Protocol):
    """What the metrics need to know of the world at one cycle, from whoever knows it.

    The simulator's ``hsr_bridge.sim.SimGroundTruth``, the fake HSR's debug topic
    (``hsr_bridge.ros.ros_robot.RosGroundTruth``) and a logged cycle
    (``hsr_bridge.runlog.GroundTruthRecord``) satisfy it; each may carry more (people, boxes...).
    """

    @property
    def target_position(self) -> np.ndarray | Sequence[float] | None:
        """(3,) true centre of the target in ``map`` (m); None when unknown."""
        ...

    @property
    def target_visible(self) -> bool | None:
        """The target could be seen in the current image (without detector misses); None when unknown."""
        ...


class SnapshotFields(Protocol):
    """The fields of a :class:`tracker.snapshot.Snapshot` that a :class:`CycleRecord` is made of.

    A logged snapshot (``hsr_bridge.runlog.SnapshotRecord``) has them too.
    """

    @property
    def t(self) -> float:
        """Frame time (s)."""
        ...

    @property
    def context_belief(self) -> np.ndarray:
        """(4,) b(s) over (Visible, Occluded, Disappearance, Irrecoverable)."""
        ...

    @property
    def theta(self) -> np.ndarray:
        """(4,) feature vector; ``theta[0]`` is the target detection."""
        ...

    @property
    def action(self) -> int | None:
        """The high-level action being executed (None before the first decision)."""
        ...

    @property
    def estimate(self) -> np.ndarray:
        """(3,) the target estimate."""
        ...

    @property
    def failed(self) -> bool:
        """The agent declared Irrecoverable."""
        ...


@dataclass(frozen=True)
class CycleRecord:
    """What the metrics need of one agent cycle (from a Snapshot plus optional ground truth).

    Build one with :meth:`from_snapshot`.
    """

    t: float
    """Frame time (s)."""
    believed_context: int
    """argmax of b(s) as a :class:`~tracker.types.Context` value; -1 when b(s) is empty or not finite."""
    action: int | None
    """The running :class:`~tracker.types.Action` value, None before the first decision."""
    target_detected: bool
    """theta_Target: the target was detected in this cycle's frame."""
    estimate: tuple[float, float, float]
    """The target estimate in ``map`` (m)."""
    failed: bool = False
    """The agent declared Irrecoverable."""
    truth_position: tuple[float, float, float] | None = None
    """True target centre (m); None when unknown (no truth, or not three finite numbers)."""
    truth_visible: bool | None = None
    """The target was truly visible; None when unknown."""

    @classmethod
    def from_snapshot(cls, snapshot: SnapshotFields, truth: GroundTruth | None = None) -> CycleRecord:
        """The metrics' view of one cycle: what the agent believed, joined with the truth if known.

        Args:
            snapshot: the cycle (a :class:`~tracker.snapshot.Snapshot`, or a logged one).
            truth: the ground truth at that cycle, None when nobody knows it.
        """
        belief = np.asarray(snapshot.context_belief, dtype=np.float64)
        theta = np.asarray(snapshot.theta, dtype=np.float64).ravel()
        position = None if truth is None or truth.target_position is None else np.asarray(truth.target_position, dtype=np.float64)
        visible = None if truth is None else truth.target_visible
        return cls(
            t=float(snapshot.t),
            believed_context=int(np.argmax(belief)) if belief.size and np.all(np.isfinite(belief)) else -1,
            action=None if snapshot.action is None else int(snapshot.action),
            target_detected=bool(theta.size > 0 and theta[0] > 0.5),
            estimate=tuple(map(float, snapshot.estimate)),
            failed=bool(snapshot.failed),
            truth_position=(tuple(map(float, position))
                            if position is not None and position.shape == (3,) and np.all(np.isfinite(position)) else None),
            truth_visible=None if visible is None else bool(visible),
        )


@dataclass(frozen=True)
class LossEvent:
    """One loss of the target: when it started and ended, whether and by which action it was restored."""

    start_t: float
    end_t: float
    relocated: bool
    action: str | None

    @property
    def duration_s(self) -> float:
        return self.end_t - self.start_t


@dataclass(frozen=True)
class Metrics:
    """The four criteria of one run (see the module docstring for the definitions)."""

    duration_s: float
    success_ratio: float | None
    success_by_action: dict[str, float]
    tracking_ratio: float
    true_visible_ratio: float | None
    art_s: float | None
    art_by_action: dict[str, float]
    failure_time_s: float | None
    loss_events: tuple[LossEvent, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        return {
            "duration_s": self.duration_s,
            "success_ratio": self.success_ratio,
            "tracking_ratio": self.tracking_ratio,
            "true_visible_ratio": self.true_visible_ratio,
            "art_s": self.art_s,
            "failure_time_s": self.failure_time_s,
            "num_loss_events": len(self.loss_events),
            "num_relocated": sum(e.relocated for e in self.loss_events),
            **{f"sr_{k}": v for k, v in self.success_by_action.items()},
            **{f"art_{k}_s": v for k, v in self.art_by_action.items()},
        }


def _relocated(rec: CycleRecord, relocation_distance: float) -> bool:
    if not rec.target_detected:
        return False
    if rec.truth_position is None:
        return True
    return float(np.linalg.norm(np.subtract(rec.estimate, rec.truth_position))) <= relocation_distance


def compute_metrics(records: Sequence[CycleRecord], *, relocation_distance: float, min_loss_s: float = 0.5) -> Metrics:
    """SR, TR, ART and FT of one run.

    Args:
        records: the run's cycles in time order.
        relocation_distance: a re-detection counts as re-location only within this distance (m) of the truth.
        min_loss_s: shorter detection gaps are not loss events.
    """
    if not records:
        return Metrics(0.0, None, {}, 0.0, None, None, {}, None, ())
    t = np.array([r.t for r in records], dtype=np.float64)
    if np.any(np.diff(t) < 0):
        raise ValueError("metrics: records are not in time order")
    # Each cycle stands for the time until the next one (the last one for the median period).
    dts = np.diff(t)
    last_dt = float(np.median(dts)) if len(dts) else 0.0
    dt = np.append(dts, last_dt)
    duration = float(t[-1] - t[0] + last_dt)

    visible_belief = np.array([r.believed_context == int(Context.VISIBLE) for r in records])
    tracking_ratio = float(np.sum(dt[visible_belief]) / duration) if duration > 0 else 0.0
    truth = [r.truth_visible for r in records]
    true_visible_ratio = None
    if all(v is not None for v in truth):
        tv = np.array(truth, dtype=bool)
        true_visible_ratio = float(np.sum(dt[tv]) / duration) if duration > 0 else 0.0

    failure_time = None
    for r in records:
        if r.failed:
            failure_time = float(r.t - t[0])
            break

    events: list[LossEvent] = []
    seen_target = False
    loss_start: float | None = None
    last_action: int | None = None
    for r in records:
        if r.action is not None:
            last_action = r.action
        if loss_start is None:
            if r.target_detected:
                seen_target = True
            elif seen_target:
                loss_start = r.t
            if r.failed:
                break
            continue
        # In a loss.
        if _relocated(r, relocation_distance) or r.failed:
            relocated = not r.failed and _relocated(r, relocation_distance)
            if r.t - loss_start >= min_loss_s or not relocated:
                events.append(LossEvent(loss_start, r.t, relocated, ACTION_NAMES.get(last_action) if last_action is not None else None))
            loss_start = None
            if r.failed:
                break
    if loss_start is not None and records[-1].t - loss_start >= min_loss_s:
        events.append(LossEvent(loss_start, float(records[-1].t), False, ACTION_NAMES.get(last_action) if last_action is not None else None))

    success_ratio = float(np.mean([e.relocated for e in events])) if events else None
    by_action: dict[str, list[LossEvent]] = {}
    for e in events:
        by_action.setdefault(e.action or "none", []).append(e)
    success_by_action = {k: float(np.mean([e.relocated for e in v])) for k, v in sorted(by_action.items())}
    restored = [e for e in events if e.relocated]
    art = float(np.mean([e.duration_s for e in restored])) if restored else None
    art_by_action = {
        k: float(np.mean([e.duration_s for e in v if e.relocated]))
        for k, v in sorted(by_action.items())
        if any(e.relocated for e in v)
    }
    return Metrics(
        duration_s=duration,
        success_ratio=success_ratio,
        success_by_action=success_by_action,
        tracking_ratio=tracking_ratio,
        true_visible_ratio=true_visible_ratio,
        art_s=art,
        art_by_action=art_by_action,
        failure_time_s=failure_time,
        loss_events=tuple(events),
    )
