"""One tracked target: what the tracker believes about it, brought up to date by each frame.

A :class:`TargetTrack` owns the first three stages of the agent's cycle (:mod:`tracker.agent`) for
its target: the target's features and detection gate, its sighting history and the person who took
it, its occlusion evidence and Disappearance spread, its context belief b(s) (eq. 22-23, 27), its
particle filter (eq. 3-6, 13) and its Irrecoverable declaration. What the frame says about the
robot and the people in it, the operator's inputs, the decision and the command are the agent's,
shared by every target it tracks.

The agent serves one target at a time: the decision reads that target's belief and the executors
its features.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .action_models import TakenTargetBelief
from .config import TrackerConfig
from .context import ContextBelief
from .context_learned import ContextSignals, ShadowContext, make_context_belief, make_shadow_context
from .decision import DecisionPolicy, motion_belief
from .features import DetectionGate, FeatureExtractor, Features, OcclusionEvidence, Sightings
from .information import in_view_share
from .motion import MotionContext, VelocityEstimate, keep_in_world
from .occluders import SceneOccluders
from .particles import ParticleBelief, ParticleFilter
from .people import TakerTracker
from .snapshot import ActionStatus
from .types import Action, Context, Frame, Occluder, WorldMap

__all__ = ["context_change", "TargetTrack", "TargetUpdate"]


@dataclass(frozen=True)
class TargetUpdate:
    """What one frame made of one target (the outputs of :meth:`TargetTrack.update`).

    Attributes:
        features: Theta and the gated detection (eq. 28-31), with the occlusion evidence.
        theta: ``features`` as the context model's input vector.
        taker: the person who took the target, (3,) map point or empty.
        scene: the occluders the target's update saw (world, markers, estimated, people).
        estimate: the particle estimate after the update.
        completed: the running action completed before this frame (eq. 27's transition point).
    """

    features: Features
    theta: np.ndarray
    taker: np.ndarray
    scene: SceneOccluders
    estimate: np.ndarray
    completed: bool


def context_change(belief: np.ndarray, last: Context | None, *, confidence: float) -> tuple[bool, Context]:
    """Whether the most likely context of ``belief`` is a change from ``last`` (another context,
    held with at least ``confidence``: ``agent.context_change_confidence``), and the context to
    remember: the new one on a change or when there was none, else ``last``."""
    most_likely = Context(int(np.argmax(belief)))
    changed = most_likely != last and belief[most_likely] >= confidence
    return changed, most_likely if last is None or changed else last


class TargetTrack:
    """The estimator and context model of one target (features, filter, b(s), failure clock).

    Args:
        name: the target's name.
        config: every parameter (paper defaults).
        world: the static world the tracker knows.
        rng: the agent's random generator (the filter draws from it).
        context_truth: the true context of the frame, for the oracle's belief (evaluation only), or None.

    Raises:
        ContextModelError: the learned context belief is chosen or compared, and torch or a usable
            model file is missing.
    """

    def __init__(self, name: str, config: TrackerConfig, *, world: WorldMap, rng: np.random.Generator,
                 context_truth: Callable[[], Context] | None) -> None:
        self.name = name
        self.config = config
        self.world = world
        self._rng = rng
        self._context_truth = context_truth
        self.reset()

    def reset(self) -> None:
        """Forget everything believed about the target."""
        cfg = self.config
        self.extractor = FeatureExtractor(cfg.context, cfg.head)
        self.gate = DetectionGate(cfg.agent, cfg.sensor.detection_variance)
        self.sightings = Sightings(cfg.executor.success_frames)
        self.taker = TakerTracker(cfg.agent)
        self.spread = TakenTargetBelief(cfg)
        self.evidence = OcclusionEvidence(cfg)
        self.velocity = VelocityEstimate(cfg.motion, cfg.agent.velocity_smoothing)
        # Bayes (eq. 22-23), learned (a GRU; torch loaded only then) or the oracle's: cfg.context.estimator.
        self.context: ContextBelief = make_context_belief(cfg, truth=self._context_truth, signals=self.signals)
        # context.compare: the other estimator on the same inputs, for the snapshot only (never read back).
        self.shadow_context: ShadowContext | None = make_shadow_context(cfg, signals=self.signals)
        self.filter: ParticleFilter | None = None
        self.failed = False
        self.seen = False  # a confirmed sighting at the last frame
        self.confident_context: Context | None = None
        """The last most likely context held with ``agent.context_change_confidence`` (None before the first)."""
        self.context_changed = False
        """At the last frame, the most likely context changed to another held with that confidence (a replanning point)."""
        self._t: float | None = None
        self._status: ActionStatus = "idle"

    def signals(self) -> ContextSignals:
        """What the learned belief reads each cycle besides the arguments of its ``step``."""
        spread = None
        pf = self.filter
        if pf is not None:
            w = pf.belief.weights()
            xy = pf.belief.positions[:, :2]
            mean = w @ xy
            spread = float(math.sqrt(max(float(w @ np.sum((xy - mean) ** 2, axis=1)), 0.0)))
        return ContextSignals(t=self._t, last_seen_t=self.sightings.last_seen_t, status=self._status, spread=spread)

    def unseen_s(self, t: float) -> float:
        """Seconds from the last confirmed sighting (or the first frame) to ``t``."""
        return t - self.sightings.last_seen_t

    def sense(self, frame: Frame) -> Features:
        """Theta from the frame (eq. 28-31); a detection the belief rules out is dropped with a reason."""
        return self.gate.apply(self.extractor.extract(frame), None if self.filter is None else self.filter.belief)

    def update(self, frame: Frame, features: Features, *, pose: np.ndarray, dt: float, markers: tuple[Occluder, ...],
               people: tuple[Occluder, ...], action: Action | None, status: ActionStatus, policy: DecisionPolicy,
               events: list[str], alone: bool = True) -> TargetUpdate:
        """The rest of the target's cycle on ``features`` of :meth:`sense`: sightings, context, particles.

        Args:
            frame: the frame being processed.
            features: this frame's features of the target (:meth:`sense`).
            pose: the camera pose of the frame, (4, 4) map <- optical.
            dt: time since the previous frame (s), clipped to the agent's limit.
            markers: the operator's occlusion markers.
            people: the seen people as occluders.
            action: the running action (eq. 27's transition).
            status: the running action's status before this frame.
            policy: the decision policy (its model's transition rows give eq. 3's mixture weights).
            events: notes for the operator are appended here.
            alone: the only target tracked (its loss stops the robot; the notes need no name).
        """
        cfg = self.config
        self._t, self._status = frame.t, status
        last_seen_point = self.sightings.last_seen_point
        confirmed = self.seen = self.sightings.update(features, frame.t)
        taker = self.taker.update(features.people, frame.t, last_seen_point=last_seen_point, confirmed=confirmed)
        pf = self._filter_for(frame, features)
        with_depth = frame.depth is not None
        # Share of the Visible prediction this view could see (eq. 13's f(q), occlusion aware):
        # a miss says little about Visible where a target that keeps moving (eq. 35) would be
        # outside the view, as after a fast move out of it.
        visible_prediction = ParticleBelief(pf.belief.positions + self.velocity.velocity * dt, pf.belief.log_weights)
        in_view = in_view_share(visible_prediction, pose, frame.intrinsics, cfg.sensor,
                                self._scene(markers, people).for_view(with_depth_image=with_depth), depth=frame.depth)
        features = self.evidence.update(features, estimate=pf.estimate(), pose=pose, frame=frame, markers=markers,
                                        last_seen=self.sightings.last_seen_point)
        self.spread.update(seen=features.target, anchor=self.sightings.last_seen_point, pose=pose,
                           intrinsics=frame.intrinsics, occluders=tuple(self.world.obstacles) + markers)
        theta = features.as_array()

        # The context belief (eq. 22-23; it transitions only when an action completes, eq. 27).
        completed = status in ("succeeded", "failed")
        target_distance = None
        if features.target_point is not None:
            target_distance = float(np.linalg.norm(np.asarray(features.target_point) - pose[:3, 3]))
        in_view_share_m = None if features.target else float(np.clip(in_view, cfg.context.min_in_view, 1.0))
        self.context.step(theta, action, completed, target_distance=target_distance, in_view=in_view_share_m)
        shadow = self.shadow_context
        if shadow is not None:  # after the deciding belief, on the same inputs; its faults only make a note
            note = shadow.step(theta, action, completed, target_distance=target_distance, in_view=in_view_share_m)
            if note:
                events.append(note)

        # The particles: predict with the context mixture (eq. 3-6), update with eq. 13.
        self.velocity.update(features.target_point, frame.t, dt, seen=features.target)
        scene = self._scene(markers, people)
        mctx = MotionContext(
            velocity=self.velocity.velocity,
            occluder_points=scene.occluder_points(),
            camera_position=pose[:3, 3].copy(),
            people=taker,
            last_estimate=pf.estimate(),
        )
        pf.predict(motion_belief(policy, self.context.belief), dt, mctx)
        keep_in_world(pf.belief.positions, self.world, cfg.motion)
        pf.update(pose, frame.intrinsics, target_point=features.target_point,
                  occluders=scene.for_view(with_depth_image=with_depth), depth=frame.depth)
        if pf.last_warning:
            events.append(pf.last_warning)
        estimate = pf.estimate()

        # Failure mode: not re-located within the timeout -> Irrecoverable.
        if not self.failed and self.unseen_s(frame.t) > cfg.context.irrecoverable_timeout_s:
            self.failed = True
            who, then = ("target", ", stopping") if alone else (self.name, "")
            events.append(f"{who} not found for {cfg.context.irrecoverable_timeout_s:.0f} s: Irrecoverable{then}")
        if self.failed:
            self.context.declare(Context.IRRECOVERABLE)
            if shadow is not None:
                shadow.declare(Context.IRRECOVERABLE)
        self._note_context()
        return TargetUpdate(features, theta, taker, scene, estimate, completed)

    def _note_context(self) -> None:
        """:attr:`context_changed` and :attr:`confident_context` after this frame's belief."""
        self.context_changed, self.confident_context = context_change(
            self.context.belief, self.confident_context, confidence=self.config.agent.context_change_confidence)

    def recover(self, t: float | None) -> None:
        """The operator resumed after a declared failure: count the time unseen from ``t``, start b(s) afresh."""
        self.failed = False
        self.sightings.restart_clock(t)
        self.context.reset()
        if self.shadow_context is not None:
            self.shadow_context.reset()

    def _filter_for(self, frame: Frame, features: Features) -> ParticleFilter:
        """The particle filter, created at the first frame around its detection or the initial guess."""
        if self.filter is None:
            if features.target_point is not None:
                mean = np.asarray(features.target_point, dtype=np.float64)
                cov = self.config.sensor.detection_variance
            else:
                q = frame.q
                ahead, height = self.config.agent.initial_guess
                mean = np.array([q.x + ahead * math.cos(q.theta), q.y + ahead * math.sin(q.theta), height])
                cov = self.config.agent.initial_variance
            self.filter = ParticleFilter(self.config, self._rng, initial_mean=mean, initial_cov=cov)
        return self.filter

    def _scene(self, markers: tuple[Occluder, ...], people: tuple[Occluder, ...]) -> SceneOccluders:
        return SceneOccluders(world=tuple(self.world.obstacles), markers=markers, estimated=self.evidence.estimated,
                              people=people)
