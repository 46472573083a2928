"""Evaluation criteria of section 4.3: Success Ratio, Tracking Ratio, Average Restoring Time, Failure Time.

The paper defines the four criteria in prose; this module fixes them strictly enough that a bad tracker
cannot score well, from per-cycle records (a run log plus the simulator's ground truth). The judge's
constants are the module constants below, not fields of :class:`~tracker.config.TrackerConfig`: the
judge is not tuned with the judged. Distances are taken in the frame the tracker works in (its
odometry frame, :attr:`GroundTruth.target_position_odom`), so odometry drift is not a tracking error.

* A cycle **confirms** the target when the target is detected in it and the estimate lies within
  :data:`RELOCATION_DISTANCE_M` of the truth (the detection alone when the truth is unknown).
* A **loss** starts at the first cycle that does not confirm after the target was located, and ends
  with a **re-location** at the first of :data:`RELOCATION_CYCLES` consecutive confirming cycles. A
  trial starts with the target not yet located: finding it is scored like a loss from the first cycle.
* Shorter runs of confirming cycles within a loss are **glimpses**: they do not end it, and are counted
  per loss (a run cut off by the failure or the trial's end is not counted).
* A loss is a **loss event** if it lasts :data:`MIN_LOSS_S` or more.
* A loss whose re-location has not begun (its first confirming cycle) within :data:`FAILURE_AFTER_S`
  of its start **fails** at start + :data:`FAILURE_AFTER_S`, whatever the agent declares; the trial
  ends there. A loss still open when the trial ends counts as not re-located (nor failed).
* The **action credited** with a loss event is the one whose execution ended it: the action chosen in
  the last cycle before the event's end (the frame of cycle k is taken while the action chosen in
  cycle k-1 runs). For a re-location that is the cycle before its first confirming detection, whatever
  the confirming cycles replan to; for a failure the last cycle before it; else the last cycle.
* **SR** per loss = re-located events / events, overall and per credited action (fig. 8). **SR per
  trial** = 1 if every loss event of the trial was re-located (also when there was none), else 0; its
  mean over trials is the share of trials whose every loss was re-located.
* **TR** = time with the target truly visible *and* the estimate within :data:`RELOCATION_DISTANCE_M`
  / duration (None when some cycle's truth is unknown). Beside it: the **believed-Visible ratio**
  (argmax of b(s) is Visible, the paper's wording) and the **true-visible ratio**.
* **ART** = mean duration (start to first confirming detection) of the re-located events, overall
  and per credited action.
* **FT** = time from the first cycle to the failure; None for a trial that never failed, which is
  censored at its duration. A report computes a Kaplan-Meier median and a restricted mean from the
  trials' (duration, FT) pairs, never a mean over the failed trials alone. The agent's own failure
  declaration (Irrecoverable) is reported beside it.

Each cycle stands for the time until the next one (the last one for the median period); the trial's
duration runs from the first cycle to the failure, or to the end of the last cycle.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Mapping, Protocol, Sequence

import numpy as np

from .types import Action, Context

__all__ = [
    "RELOCATION_CYCLES", "RELOCATION_DISTANCE_M", "MIN_LOSS_S", "FAILURE_AFTER_S",
    "GroundTruth", "SnapshotFields", "CycleRecord", "LossEvent", "Metrics", "TrialScorer", "compute_metrics",
    "overall_metrics", "ACTION_NAMES",
]

ACTION_NAMES = {int(a): a.name.lower() for a in Action}

RELOCATION_CYCLES = 3
"""Consecutive confirming cycles that re-locate the target; a shorter run is a glimpse."""
RELOCATION_DISTANCE_M = 0.5
"""A detection confirms the target only with the estimate within this distance (m) of the truth."""
MIN_LOSS_S = 0.5
"""Losses shorter than this (s) are not loss events: a missed frame at p_d = 0.95 is not a loss."""
FAILURE_AFTER_S = 60.0
"""A loss not re-located within this time (s) fails; section 4.3: "not found within 1 minute"."""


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
    def target_position_odom(self) -> np.ndarray | Sequence[float] | None:
        """(3,) true centre of the target in the odometry frame the tracker works in (m); None when unknown.

        That is the frame the robot believes it is in, so the estimate is judged against this position
        and odometry drift does not count as a tracking error. Equal to ``target_position`` when the
        odometry is exact.
        """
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
    """The :class:`~tracker.types.Action` value chosen in this cycle (it runs until the next frame); None
    before the first decision."""
    target_detected: bool
    """theta_Target: the target was detected in this cycle's frame."""
    estimate: tuple[float, float, float]
    """The target estimate in the tracker's (odometry) frame (m)."""
    failed: bool = False
    """The agent declared Irrecoverable (reported beside FT; no part of the criteria)."""
    truth_position: tuple[float, float, float] | None = None
    """True target centre in the tracker's (odometry) frame (m), :attr:`GroundTruth.target_position_odom`;
    None when unknown (no truth, or not three finite numbers)."""
    truth_visible: bool | None = None
    """The target was truly visible; None when unknown."""

    @classmethod
    def from_snapshot(cls, snapshot: SnapshotFields, truth: GroundTruth | None = None) -> CycleRecord:
        """The metrics' view of one cycle: what the agent believed, joined with the truth if known.

        Args:
            snapshot: the cycle (a :class:`~tracker.snapshot.Snapshot`, or a logged one).
            truth: the ground truth at that cycle, None when nobody knows it.

        Returns:
            The cycle's record; the truth position is the truth's ``target_position_odom``.
        """
        belief = np.asarray(snapshot.context_belief, dtype=np.float64)
        theta = np.asarray(snapshot.theta, dtype=np.float64).ravel()
        position = (None if truth is None or truth.target_position_odom is None
                    else np.asarray(truth.target_position_odom, dtype=np.float64))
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
    """One loss of the target: when it started and ended, how it ended, and the action credited."""

    start_t: float
    """Time of the first cycle that did not confirm the target (the first cycle for the initial search) (s)."""
    end_t: float
    """Time of the re-location's first confirming detection; start + FAILURE_AFTER_S for a failure; the
    trial's end for a loss still open then (s)."""
    relocated: bool
    """Re-located by RELOCATION_CYCLES consecutive confirming cycles within FAILURE_AFTER_S."""
    failed: bool
    """Not re-located within FAILURE_AFTER_S: the trial's failure."""
    action: str | None
    """Name of the credited action (chosen in the last cycle before ``end_t``); None if none was chosen."""
    glimpses: int
    """Runs of 1 to RELOCATION_CYCLES - 1 confirming cycles during the loss."""

    @property
    def duration_s(self) -> float:
        """From the loss's start to its end (s)."""
        return self.end_t - self.start_t


@dataclass(frozen=True)
class Metrics:
    """The criteria of one trial (see the module docstring for the definitions)."""

    duration_s: float
    """Observed duration: from the first cycle to the failure, or to the end of the last cycle (s)."""
    success_ratio: float | None
    """SR per loss event: re-located events / events; None without events."""
    success_ratio_per_trial: float | None
    """SR per trial: 1.0 if every loss event was re-located (also with none), else 0.0; None when empty."""
    success_by_action: dict[str, float]
    """SR per loss event by credited action name ("none" before the first decision)."""
    tracking_ratio: float | None
    """TR: share of the duration with the target truly visible and the estimate within
    RELOCATION_DISTANCE_M of it; None when some cycle's truth is unknown."""
    believed_visible_ratio: float | None
    """Share of the duration with Visible the most likely context; None when empty."""
    true_visible_ratio: float | None
    """Share of the duration with the target truly visible; None when some cycle's visibility is unknown."""
    art_s: float | None
    """ART: mean duration of the re-located events (s); None without any."""
    art_by_action: dict[str, float]
    """ART by credited action name (s), for the actions with a re-located event."""
    failure_time_s: float | None
    """FT: time from the first cycle to the failure (s); None when the trial never failed (censored at
    ``duration_s``)."""
    declared_failure_time_s: float | None
    """Time from the first cycle to the agent's own Irrecoverable declaration (s); None if it never did."""
    loss_events: tuple[LossEvent, ...] = field(default_factory=tuple)
    """The trial's loss events in time order."""

    @property
    def num_glimpses(self) -> int:
        """Glimpses during the loss events."""
        return sum(e.glimpses for e in self.loss_events)

    def as_dict(self) -> dict:
        """The scalar criteria, flat (``sr_<action>``, ``art_<action>_s`` by credited action)."""
        return {
            "duration_s": self.duration_s,
            "success_ratio": self.success_ratio,
            "success_ratio_per_trial": self.success_ratio_per_trial,
            "tracking_ratio": self.tracking_ratio,
            "believed_visible_ratio": self.believed_visible_ratio,
            "true_visible_ratio": self.true_visible_ratio,
            "art_s": self.art_s,
            "failure_time_s": self.failure_time_s,
            "declared_failure_time_s": self.declared_failure_time_s,
            "num_loss_events": len(self.loss_events),
            "num_relocated": sum(e.relocated for e in self.loss_events),
            "num_glimpses": self.num_glimpses,
            **{f"sr_{k}": v for k, v in self.success_by_action.items()},
            **{f"art_{k}_s": v for k, v in self.art_by_action.items()},
        }


@dataclass
class _OpenLoss:
    """The loss in progress, in :class:`TrialScorer`."""

    start_t: float
    glimpses: int = 0
    run: int = 0
    """Consecutive confirming cycles so far."""
    run_start_t: float | None = None
    """Time of the first of them (None when ``run`` is 0)."""


class TrialScorer:
    """Scores one trial cycle by cycle: the only implementation of the criteria.

    Online, the evaluation adds each cycle's record and stops the trial when :attr:`failed`;
    :func:`compute_metrics` feeds it a whole log. :meth:`metrics` may be asked at any time.

    Args:
        relocation_distance: a detection confirms the target only with the estimate within this
            distance (m) of the truth; a sensitivity check may change it, the tracker's config never does.
        min_loss_s: shorter losses are not loss events (s).
    """

    def __init__(self, *, relocation_distance: float = RELOCATION_DISTANCE_M, min_loss_s: float = MIN_LOSS_S) -> None:
        self.relocation_distance = relocation_distance
        self.min_loss_s = min_loss_s
        self._t: list[float] = []
        self._action: list[int | None] = []
        self._believed_visible: list[bool] = []
        self._truth_visible: list[float] = []  # 1.0, 0.0, or NaN when unknown
        self._distance: list[float] = []  # estimate to truth (m), NaN when the truth is unknown
        self._declared: list[bool] = []
        self._events: list[LossEvent] = []
        self._loss: _OpenLoss | None = None
        self._failure_t: float | None = None

    @property
    def failed(self) -> bool:
        """The trial has failed (a loss not re-located within FAILURE_AFTER_S); later cycles are ignored."""
        return self._failure_t is not None

    def add(self, record: CycleRecord) -> None:
        """Score the next cycle.

        Args:
            record: the cycle, not earlier than the previous one; ignored once the trial has failed.

        Raises:
            ValueError: the record is earlier than the previous one.
        """
        if self.failed:
            return
        if self._t and record.t < self._t[-1]:
            raise ValueError("metrics: records are not in time order")
        distance = math.nan if record.truth_position is None else math.dist(record.estimate, record.truth_position)
        self._t.append(record.t)
        self._action.append(record.action)
        self._believed_visible.append(record.believed_context == int(Context.VISIBLE))
        self._truth_visible.append(math.nan if record.truth_visible is None else float(record.truth_visible))
        self._distance.append(distance)
        self._declared.append(record.failed)
        confirms = record.target_detected and (math.isnan(distance) or distance <= self.relocation_distance)
        if self._loss is None and (len(self._t) == 1 or not confirms):
            self._loss = _OpenLoss(start_t=record.t)
        if self._loss is not None:
            self._follow(self._loss, record.t, confirms)

    def _follow(self, loss: _OpenLoss, t: float, confirms: bool) -> None:
        """One cycle of a loss: count the confirming run, end the loss by re-location or failure."""
        if confirms:
            loss.run_start_t = t if loss.run == 0 else loss.run_start_t
            loss.run += 1
        else:
            loss.glimpses += loss.run > 0
            loss.run, loss.run_start_t = 0, None
        deadline = loss.start_t + FAILURE_AFTER_S
        if loss.run_start_t is not None and loss.run_start_t < deadline:
            if loss.run == RELOCATION_CYCLES:
                self._end(loss, loss.run_start_t, relocated=True)
        elif t >= deadline:
            self._failure_t = deadline
            self._end(loss, deadline, failed=True)

    def _end(self, loss: _OpenLoss, end_t: float, *, relocated: bool = False, failed: bool = False) -> None:
        """Close the loss at ``end_t``; keep it as an event if it lasted ``min_loss_s``."""
        self._loss = None
        if end_t - loss.start_t >= self.min_loss_s:
            self._events.append(self._event(loss, end_t, relocated=relocated, failed=failed))

    def _event(self, loss: _OpenLoss, end_t: float, *, relocated: bool, failed: bool) -> LossEvent:
        """The loss as an event ending at ``end_t``, credited to the action chosen in the last cycle before it."""
        k = bisect_left(self._t, end_t) - 1
        action = self._action[k] if k >= 0 else None
        return LossEvent(start_t=loss.start_t, end_t=end_t, relocated=relocated, failed=failed,
                         action=None if action is None else ACTION_NAMES[action], glimpses=loss.glimpses)

    def metrics(self) -> Metrics:
        """The criteria of the trial so far (a loss still open counts as not re-located)."""
        if not self._t:
            return Metrics(duration_s=0.0, success_ratio=None, success_ratio_per_trial=None, success_by_action={},
                           tracking_ratio=None, believed_visible_ratio=None, true_visible_ratio=None, art_s=None,
                           art_by_action={}, failure_time_s=None, declared_failure_time_s=None)
        t = np.asarray(self._t)
        if self._failure_t is not None:
            end, n = self._failure_t, bisect_left(self._t, self._failure_t)
        else:
            end, n = float(t[-1] + (np.median(np.diff(t)) if len(t) > 1 else 0.0)), len(t)
        t = t[:n]
        weight = np.diff(np.append(t, end))
        duration = float(end - t[0])
        visible = np.asarray(self._truth_visible[:n])
        distance = np.asarray(self._distance[:n])
        visibility_known, position_known = not np.isnan(visible).any(), not np.isnan(distance).any()

        def share(mask: np.ndarray) -> float:
            return float(weight @ mask) / duration if duration > 0 else 0.0

        events = self._events
        if self._loss is not None and end - self._loss.start_t >= self.min_loss_s:
            events = [*events, self._event(self._loss, end, relocated=False, failed=False)]
        by_action: dict[str, list[LossEvent]] = {}
        for e in events:
            by_action.setdefault(e.action or "none", []).append(e)
        restored_s = [e.duration_s for e in events if e.relocated]
        declared = np.flatnonzero(self._declared[:n])
        return Metrics(
            duration_s=duration,
            success_ratio=len(restored_s) / len(events) if events else None,
            success_ratio_per_trial=float(len(restored_s) == len(events)),
            success_by_action={k: float(np.mean([e.relocated for e in v])) for k, v in sorted(by_action.items())},
            tracking_ratio=(share((visible == 1.0) & (distance <= self.relocation_distance))
                            if visibility_known and position_known else None),
            believed_visible_ratio=share(np.asarray(self._believed_visible[:n])),
            true_visible_ratio=share(visible == 1.0) if visibility_known else None,
            art_s=float(np.mean(restored_s)) if restored_s else None,
            art_by_action={k: float(np.mean([e.duration_s for e in v if e.relocated]))
                           for k, v in sorted(by_action.items()) if any(e.relocated for e in v)},
            failure_time_s=None if self._failure_t is None else self._failure_t - float(t[0]),
            declared_failure_time_s=float(t[declared[0]] - t[0]) if declared.size else None,
            loss_events=tuple(events),
        )


def compute_metrics(records: Sequence[CycleRecord], *, relocation_distance: float = RELOCATION_DISTANCE_M,
                    min_loss_s: float = MIN_LOSS_S) -> Metrics:
    """The criteria of one trial from its whole log (cycles after its failure are not part of it).

    Args:
        records: the trial's cycles in time order.
        relocation_distance: see :class:`TrialScorer`.
        min_loss_s: see :class:`TrialScorer`.

    Returns:
        :meth:`TrialScorer.metrics` after every record.

    Raises:
        ValueError: the records are not in time order.
    """
    scorer = TrialScorer(relocation_distance=relocation_distance, min_loss_s=min_loss_s)
    for record in records:
        scorer.add(record)
    return scorer.metrics()


_LEAST_OF = ("failure_time_s", "declared_failure_time_s", "success_ratio_per_trial")
"""Criteria whose overall figure over several targets is the least: FT the first target lost for
good, SR per trial 1 only when every target's losses were all re-located."""


def overall_metrics(per_target: Mapping[str, Mapping[str, float | None]]) -> dict:
    """The overall criteria of a trial with several targets, from each target's :meth:`Metrics.as_dict`.

    FT (``failure_time_s``, and the declared one) is the time until the first target is lost for
    good (None while none is); SR per trial holds when it holds for every target; the counts
    (``num_*``) add up; the duration is the trial's; every other criterion (TR, SR per loss, ART and
    their per-action forms) is the mean over the targets for which it is defined (None for none).
    """
    keys = list(dict.fromkeys(k for m in per_target.values() for k in m))
    out: dict = {}
    for key in keys:
        values = [m[key] for m in per_target.values() if m.get(key) is not None]
        if key in _LEAST_OF:
            out[key] = min(values) if values else None
        elif key.startswith("num_"):
            out[key] = sum(values)
        elif key == "duration_s":
            out[key] = max(values) if values else 0.0
        else:
            out[key] = float(np.mean(values)) if values else None
    return out
