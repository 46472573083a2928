"""Snapshot: everything one agent cycle believed and decided, for the dashboard and the run log."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .types import Action, Command, Detection, Occluder, RobotConfiguration

__all__ = ["Snapshot", "TargetSnapshot", "ActionStatus", "Override"]

ActionStatus = Literal["idle", "running", "succeeded", "failed"]
Override = Literal["auto", "track", "search", "active_move", "stop"]


@dataclass(frozen=True)
class TargetSnapshot:
    """One target's part of a cycle (:attr:`Snapshot.targets`): a :class:`tracker.metrics.SnapshotFields`.

    Attributes:
        name: the target's name.
        t: frame time (s).
        estimate: (3,) weighted mean of its particles.
        context_belief: (4,) its b(s).
        theta: (4,) its features of eq. 31.
        action: the running action while it is served, else None.
        failed: declared Irrecoverable.
        served: the target the robot serves.
        particles: (N, 3) float32 particle positions in ``map``.
        weights: (N,) their normalised weights.
        unseen_s: seconds since its last confirmed sighting.
    """

    name: str
    t: float
    estimate: np.ndarray
    context_belief: np.ndarray
    theta: np.ndarray
    action: Action | None
    failed: bool
    served: bool
    particles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0))
    unseen_s: float = 0.0


@dataclass(frozen=True)
class Snapshot:
    """One agent cycle.

    Attributes:
        t: frame time (s).
        q: robot configuration of the frame.
        particles: (N, 3) float32 particle positions in ``map``.
        weights: (N,) normalised particle weights.
        estimate: (3,) weighted mean of the particles.
        context_belief: (4,) b(s) over (Visible, Occluded, Disappearance, Irrecoverable).
        theta: (4,) feature vector (target, overlap, depth_drop, human) of eq. 31, as 0/1 floats.
        action: the high-level action being executed (None before the first decision).
        action_status: status the executor reported this cycle.
        override: the operator's action override ("auto" when the planner decides).
        q_star: (5,) chosen next configuration, or None.
        candidates: (M, 5) scored candidate configurations (may be empty).
        candidate_utility: (M,) utility J of each candidate.
        command: the command sent to the robot this cycle (after safety clamping).
        detections: the frame's detections.
        occluders: occluders the tracker used (world map, estimated, injected by the operator).
        cycle_latency_s: wall time of this cycle.
        stopped: the safety layer holds the robot stopped (operator Stop or watchdog).
        failed: the agent declared every target Irrecoverable (lost for too long) and stopped.
        events: short human-readable notes from this cycle (replans, refusals, faults).
        taker: (1, 3) position of the person believed to carry the target (section 1), or (0, 3).
        relocation: (3, 2) the planner's action models at its last decision, rows indexed by
            :class:`~tracker.types.Action` (Track, Search, ActiveMove): the probability that the
            action re-locates the target and its expected duration in seconds
            (:mod:`tracker.action_models`); NaN for a method that computes none.
        shadow_context_belief: (4,) b(s) of the other context estimator, run beside the deciding one
            for display only (``context.compare``; :class:`~tracker.context_learned.ShadowContext`),
            or None when there is no comparison.
        shadow_context_estimator: that estimator's name (``bayes`` or ``learned``), or None.
        targets: with several targets, every target's part, in the targets' order (empty with one);
            the fields above are the served target's (``failed`` aside: every target Irrecoverable).
    """

    t: float
    q: RobotConfiguration
    particles: np.ndarray
    weights: np.ndarray
    estimate: np.ndarray
    context_belief: np.ndarray
    theta: np.ndarray
    action: Action | None
    action_status: ActionStatus
    override: Override
    q_star: np.ndarray | None
    candidates: np.ndarray
    candidate_utility: np.ndarray
    command: Command
    detections: tuple[Detection, ...] = ()
    occluders: tuple[Occluder, ...] = ()
    cycle_latency_s: float = 0.0
    stopped: bool = False
    failed: bool = False
    events: tuple[str, ...] = field(default_factory=tuple)
    taker: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    relocation: np.ndarray = field(default_factory=lambda: np.full((3, 2), np.nan))
    shadow_context_belief: np.ndarray | None = None
    shadow_context_estimator: str | None = None
    targets: tuple[TargetSnapshot, ...] = ()
