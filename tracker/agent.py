"""The tracking agent: one cycle per perception frame, from camera frame to robot command.

One call of :meth:`TrackerAgent.step` is the README's pipeline ("How it works"), each stage a
module that owns its state:

1. perception (:mod:`tracker.features`): Theta from the frame (eq. 28-31), the detection gate,
   the sighting history, the person who took the target (:mod:`tracker.people`) and the
   persistent occlusion evidence;
2. the context belief b(s) (:mod:`tracker.context`, eq. 22-23; transitions only when an action
   completes, eq. 27), and with ``context.compare`` the other estimator beside it, for display only
   (:class:`~tracker.context_learned.ShadowContext`);
3. the particles (:mod:`tracker.particles`): prediction with the context-conditioned mixture
   (eq. 3-6, 35-37), then the FOV-cone, occlusion-aware update (eq. 13);
4. the decision (:mod:`tracker.decision`) when the running action completes or the most likely
   context changes: the next view q* (eq. 17-21) and the high-level action;
5. the action's executor (:mod:`tracker.executors`) turns it into the intended command, and the
   safety layer (:mod:`tracker.safety`) clamps it to the robot's limits;
6. a :class:`~tracker.snapshot.Snapshot` records the cycle.

Operator inputs (:mod:`tracker.operator`: occlusion markers, overrides, teleop, stop) may come
from any thread; they are validated at once and applied at the start of the next cycle.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from .action_models import TakenTargetBelief
from .config import TrackerConfig
from .context import ContextBelief
from .context_learned import ShadowContext, agent_signals, make_context_belief, make_shadow_context
from .decision import DecisionInput, Method, method_spec, motion_belief
from .executors import Executor, ExecutorInput, make_executor
from .features import DetectionGate, FeatureExtractor, Features, OcclusionEvidence, Sightings
from .information import in_view_share
from .kinematics import camera_pose
from .motion import MotionContext, VelocityEstimate, keep_in_world
from .occluders import SceneOccluders
from .operator import OVERRIDE_ACTIONS, OperatorEvent, OperatorInputs
from .particles import ParticleBelief, ParticleFilter
from .people import PersonTracks, TakerTracker, person_occluders
from .safety import SafetyLayer, is_limit_note
from .snapshot import ActionStatus, Override, Snapshot
from .types import Action, Command, Context, Frame, Occluder, WorldMap
from .view_selection import ViewPlanner

__all__ = ["TrackerAgent", "OperatorEvent", "Method"]


class TrackerAgent:
    """Estimator + context model + planner + executors behind one ``step(frame) -> Snapshot``.

    Args:
        config: every parameter (paper defaults).
        world: the static world the tracker knows (bounds and fixed obstacles).
        rng: random generator; or give ``seed``.
        method: decision method, a name in :data:`tracker.decision.POLICIES`; defaults to
            ``config.planner.method``.
        context_truth: the true context of the frame being processed, for a method whose context
            belief is the oracle's (``oracle-context``, the evaluation's; the simulator knows it).

    Raises:
        ValueError: an unknown method, or an oracle method without ``context_truth``.
        ContextModelError: the learned context belief is chosen or compared (``context.estimator``,
            ``context.compare``) and torch or a usable model file is missing.
    """

    def __init__(
        self,
        config: TrackerConfig,
        *,
        world: WorldMap,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        method: Method | None = None,
        context_truth: Callable[[], Context] | None = None,
    ) -> None:
        self.config = config
        self.world = world
        self.method: Method = method or config.planner.method
        spec = method_spec(self.method)
        if spec.context == "oracle" and context_truth is None:
            raise ValueError(f"decision method {self.method!r} reads the true context: give context_truth (evaluation only)")
        self._context_truth = context_truth if spec.context == "oracle" else None
        self._rng = rng if rng is not None else np.random.default_rng(seed)
        self.operator = OperatorInputs(config.agent, world)
        self.safety = SafetyLayer(config)
        # The planner draws from a stream of its own, spawned from the seed: how many trials
        # it runs (a wall-clock budget) never shifts the filter's or the view selection's draws.
        self.policy = spec.make_policy(config, self._rng.spawn(1)[0])
        self._reset_state()

    def _reset_state(self) -> None:
        cfg = self.config
        self.extractor = FeatureExtractor(cfg.context, cfg.head)
        self.gate = DetectionGate(cfg.agent, cfg.sensor.detection_variance)
        self.sightings = Sightings(cfg.executor.success_frames)
        self.taker = TakerTracker(cfg.agent)
        self.crowd = PersonTracks(cfg.agent)
        self.spread = TakenTargetBelief(cfg)
        self.evidence = OcclusionEvidence(cfg)
        self.velocity = VelocityEstimate(cfg.motion, cfg.agent.velocity_smoothing)
        # Bayes (eq. 22-23), learned (a GRU; torch loaded only then) or the oracle's: cfg.context.estimator.
        self.context: ContextBelief = make_context_belief(cfg, truth=self._context_truth,
                                                          signals=lambda: agent_signals(self))
        # context.compare: the other estimator on the same inputs, for the snapshot only (never read back).
        self.shadow_context: ShadowContext | None = make_shadow_context(cfg, signals=lambda: agent_signals(self))
        self.views = ViewPlanner(cfg, self.world, self._rng)
        self.filter: ParticleFilter | None = None
        self._last_t: float | None = None
        self._action: Action | None = None
        self._executor: Executor | None = None
        self._status: ActionStatus = "idle"
        self._failed = False
        self._prev_context: Context | None = None
        self.last_snapshot: Snapshot | None = None
        self.operator.note_robot(None, None)

    # ------------------------------------------------------- operator inputs
    @property
    def occluders(self) -> tuple[Occluder, ...]:
        """The operator's occlusion markers."""
        return self.operator.markers

    @property
    def override(self) -> Override:
        return self.operator.override

    @property
    def operator_log(self) -> list[OperatorEvent]:
        return self.operator.log

    def log_operator_event(self, kind: str, detail: str = "") -> None:
        """Record an operator action that is not an agent input (pause, speed, world switch)."""
        self.operator.queue(kind, detail, lambda: None)

    def add_occluder(self, occluder: Occluder) -> str:
        """Add an operator occlusion marker; returns its (unique) name (see :meth:`OperatorInputs.add_marker`)."""
        return self.operator.add_marker(occluder)

    def remove_occluder(self, name: str) -> None:
        self.operator.remove_marker(name)

    def move_occluder(self, name: str, center: tuple[float, float, float]) -> None:
        self.operator.move_marker(name, center)

    def set_override(self, override: Override) -> None:
        """Replace the planner's action ("track", "search", "active_move"), hold still ("stop"), or "auto"."""
        self.operator.set_override(override)

    def set_command_override(self, command: Command | None) -> None:
        """Teleoperation: send this command instead of the executor's (None gives control back)."""
        self.operator.set_command_override(command)

    def request_stop(self, reason: str = "operator stop") -> None:
        """Latched stop: zero base velocity from now until :meth:`resume` (takes effect at once)."""
        self.safety.stop(reason)
        self.operator.queue("stop", reason, lambda: None)

    def resume(self) -> None:
        """Release a latched stop (and a declared failure)."""
        self.operator.queue("resume", "", self._resume)

    def reset(self) -> None:
        """Forget everything the tracker believes (operator markers stay)."""
        self.operator.queue("reset", "", self._reset_state)

    def _resume(self) -> None:
        self.safety.resume()
        if self._failed:
            self._failed = False
            self.sightings.restart_clock(self._last_t)
            self.context.reset()
            if self.shadow_context is not None:
                self.shadow_context.reset()
            self._action = None

    # ------------------------------------------------------------ the cycle
    def step(self, frame: Frame) -> Snapshot:
        """Run one cycle on ``frame`` and return its snapshot; ``snapshot.command`` goes to the robot."""
        wall0 = time.perf_counter()
        if "override" in self.operator.begin_cycle():
            self._action = None  # replan (or apply the forced action) now
        cfg = self.config
        q = frame.q.as_array()  # finite: a Frame checks its values when it is built
        dt = 0.0 if self._last_t is None else float(np.clip(frame.t - self._last_t, 0.0, cfg.agent.max_cycle_dt))
        self._last_t = frame.t
        self.operator.note_robot(frame.t, q)
        events: list[str] = []

        # 1. perception: features (eq. 28-31), bad detections/depth dropped with a reason.
        features = self.gate.apply(self.extractor.extract(frame), None if self.filter is None else self.filter.belief)
        events.extend(features.rejected)
        seen_people = np.asarray(features.people, dtype=np.float64).reshape(-1, 3)
        people = person_occluders(seen_people, cfg.agent)
        passersby = self.crowd.update(seen_people, frame.t)
        last_seen_point = self.sightings.last_seen_point
        confirmed = self.sightings.update(features, frame.t)
        taker = self.taker.update(features.people, frame.t, last_seen_point=last_seen_point, confirmed=confirmed)
        pf = self._filter_for(frame, features)
        pose = camera_pose(q, cfg.head)
        markers = self.operator.markers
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

        # 2. context belief (eq. 22-23, 27).
        completed = self._status in ("succeeded", "failed")
        target_distance = None
        if features.target_point is not None:
            target_distance = float(np.linalg.norm(np.asarray(features.target_point) - pose[:3, 3]))
        in_view_share_m = None if features.target else float(np.clip(in_view, cfg.context.min_in_view, 1.0))
        self.context.step(theta, self._action, completed, target_distance=target_distance, in_view=in_view_share_m)
        shadow = self.shadow_context
        if shadow is not None:  # after the deciding belief, on the same inputs; its faults only make a note
            note = shadow.step(theta, self._action, completed, target_distance=target_distance, in_view=in_view_share_m)
            if note:
                events.append(note)

        # 3. particles: predict with the context mixture (eq. 3-6), update with eq. 13.
        self.velocity.update(features.target_point, frame.t, dt, seen=features.target)
        scene = self._scene(markers, people)
        mctx = MotionContext(
            velocity=self.velocity.velocity,
            occluder_points=scene.occluder_points(),
            camera_position=pose[:3, 3].copy(),
            people=taker,
            last_estimate=pf.estimate(),
        )
        pf.predict(motion_belief(self.policy, self.context.belief), dt, mctx)
        keep_in_world(pf.belief.positions, self.world, cfg.motion)
        pf.update(pose, frame.intrinsics, target_point=features.target_point,
                  occluders=scene.for_view(with_depth_image=with_depth), depth=frame.depth)
        if pf.last_warning:
            events.append(pf.last_warning)
        estimate = pf.estimate()

        # Failure mode: not re-located within the timeout -> Irrecoverable, stop.
        if not self._failed and frame.t - self.sightings.last_seen_t > cfg.context.irrecoverable_timeout_s:
            self._failed = True
            events.append(f"target not found for {cfg.context.irrecoverable_timeout_s:.0f} s: Irrecoverable, stopping")
        if self._failed:
            self.context.declare(Context.IRRECOVERABLE)
            if shadow is not None:
                shadow.declare(Context.IRRECOVERABLE)

        # 4. decision, 5. executor -> command -> safety.
        command = self._act(frame, q, features, estimate, scene.all, taker, passersby, completed, events)

        snap = Snapshot(
            t=frame.t,
            q=frame.q,
            particles=pf.belief.positions.astype(np.float32),
            weights=pf.belief.weights(),
            estimate=estimate,
            context_belief=self.context.belief.copy(),
            theta=theta,
            action=self._action,
            action_status=self._status,
            override=self.operator.override,
            q_star=None if self.views.q_star is None else self.views.q_star.copy(),
            candidates=self.views.candidates,
            candidate_utility=self.views.utility,
            command=command,
            detections=tuple(frame.detections),
            occluders=scene.all,
            cycle_latency_s=time.perf_counter() - wall0,
            stopped=self.safety.stopped,
            failed=self._failed,
            events=tuple(events),
            taker=taker.copy(),
            relocation=self.policy.explanation[0].copy(),
            shadow_context_belief=None if shadow is None else shadow.belief,
            shadow_context_estimator=None if shadow is None or shadow.context is None else shadow.estimator,
        )
        self.last_snapshot = snap
        return snap

    # ------------------------------------------------------------ its stages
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

    def _scene(self, markers: tuple[Occluder, ...], people) -> SceneOccluders:
        return SceneOccluders(world=tuple(self.world.obstacles), markers=markers, estimated=self.evidence.estimated,
                              people=people)

    def _act(self, frame: Frame, q: np.ndarray, features: Features, estimate: np.ndarray,
             occluders: tuple[Occluder, ...], taker: np.ndarray, passersby: np.ndarray, completed: bool,
             events: list[str]) -> Command:
        """Replan if due, step the action's executor, apply overrides and the safety layer."""
        cfg = self.config
        belief = self.context.belief
        most_likely = Context(int(np.argmax(belief)))
        context_changed = most_likely != self._prev_context and belief[most_likely] >= cfg.agent.context_change_confidence
        replan = (
            self._action is None
            or completed
            or (cfg.agent.replan_on_context_change and context_changed)
            or self.policy.wants_replan(target_seen=features.target, action=self._action)
        )
        if self._prev_context is None or context_changed:
            self._prev_context = most_likely
        inp = ExecutorInput(t=frame.t, q=q, features=features, estimate=estimate, q_star=self.views.q_star,
                            people=taker, world=self.world)
        planner_failed = False
        if self._failed or self.operator.override == "stop":
            command, self._status = Command.stop(), "idle"
        else:
            if replan:
                try:
                    action = self._decide(frame, q, features, estimate, occluders, taker, passersby)
                    note = self.policy.explanation[1]
                    if note and self.operator.override == "auto":
                        events.append(note)
                except Exception as err:  # a planner fault must not take the robot with it
                    events.append(f"planner error ({type(err).__name__}: {err}); base stopped, falling back to Track")
                    action = Action.TRACK
                    planner_failed = True
                inp = ExecutorInput(t=frame.t, q=q, features=features, estimate=estimate, q_star=self.views.q_star,
                                    people=taker, world=self.world)
                if action is None:  # the policy holds still (and is asked again next cycle)
                    if self._executor is not None:
                        events.append("holding still")
                    self._executor = None
                elif action != self._action or completed or self._executor is None:
                    self._executor = make_executor(action, cfg)
                    self._executor.start(frame.t, inp)
                    events.append(f"action {action.name}")
                self._action = action
            if self._executor is None:
                command, self._status = Command.stop(), "idle"
            else:
                try:
                    command, self._status = self._executor.step(inp)
                except Exception as err:
                    events.append(f"executor error ({type(err).__name__}: {err}); stopping the base")
                    command, self._status = Command.stop(), "failed"
            if planner_failed:
                command = Command(pan=command.pan, tilt=command.tilt)  # the head may keep tracking
        if not self.policy.moves_base:
            command = Command(pan=command.pan, tilt=command.tilt)  # head tracking only
        if self.operator.command_override is not None:
            command = self.operator.command_override
        command, reasons = self.safety.filter(command, t=frame.t, q=q, scan=frame.scan)
        # Routine limit clamps happen every cycle; only what the operator should see goes in the notes.
        events.extend(r for r in reasons if not is_limit_note(r))
        return command

    def _decide(self, frame: Frame, q: np.ndarray, features: Features, estimate: np.ndarray,
                occluders: tuple[Occluder, ...], taker: np.ndarray, passersby: np.ndarray) -> Action | None:
        """The operator's forced action, else the policy's (None: hold still)."""
        inp = DecisionInput(q=q, target_seen=features.target, context_belief=self.context.belief,
                            belief=self.filter.belief, estimate=estimate, people=taker, intrinsics=frame.intrinsics,
                            occluders=occluders, world=self.world, views=self.views, passersby=passersby,
                            spread=self.spread)
        forced = OVERRIDE_ACTIONS.get(self.operator.override)
        if forced is not None:
            if forced == Action.ACTIVE_MOVE:
                self.views.select(inp.belief, q, estimate, occluders, frame.intrinsics)
            return forced
        return self.policy.decide(inp)
