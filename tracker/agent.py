"""The tracking agent: one cycle per perception frame, from camera frame to robot command.

One call of :meth:`TrackerAgent.step` is the README's pipeline ("How it works"), each stage a
module that owns its state. Stages 1-3 are each target's (:class:`~tracker.target.TargetTrack`),
the rest the agent's, for the target it serves:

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

from .action_models import build_action_models
from .association import frames_by_target
from .attention import TargetValue, choose_target, target_value
from .config import ConfigError, TrackerConfig, check_target_names
from .decision import DecisionInput, Method, method_spec
from .executors import Executor, ExecutorInput, make_executor
from .features import Features
from .kinematics import camera_pose
from .operator import OVERRIDE_ACTIONS, OperatorEvent, OperatorInputs
from .people import PERSON_OCCLUDER, PersonTracks, person_occluders
from .safety import SafetyLayer, is_limit_note
from .snapshot import ActionStatus, Override, Snapshot, TargetSnapshot
from .target import TargetTrack, TargetUpdate, context_change
from .types import Action, Command, Context, Frame, InvalidInputError, Occluder, WorldMap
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

    The targets are ``config.targets.names`` (one, ``target``, by default), the first served;
    :meth:`add_target` and :meth:`remove_target` change them while running.

    Raises:
        ValueError: an unknown method, an oracle method without ``context_truth`` or with several targets.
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
        if spec.context == "oracle" and len(config.targets.names) > 1:
            raise ValueError(f"decision method {self.method!r} reads one target's true context: it is not defined for "
                             f"several targets ({', '.join(config.targets.names)})")
        self._context_truth = context_truth if spec.context == "oracle" else None
        self.attention = spec.attention or config.targets.attention  # how the served target is chosen among several
        self._rng = rng if rng is not None else np.random.default_rng(seed)
        self.operator = OperatorInputs(config.agent, world)
        self.safety = SafetyLayer(config)
        # The planner draws from a stream of its own, spawned from the seed: how many trials
        # it runs (a wall-clock budget) never shifts the filter's or the view selection's draws.
        self.policy = spec.make_policy(config, self._rng.spawn(1)[0])
        self.targets: dict[str, TargetTrack] = {}
        self.pinned: str | None = None  # the operator's: serve this target only
        self._priorities: dict[str, float] = {}  # the operator's w_t, over the configuration's
        self._reset_state()

    def _reset_state(self) -> None:
        cfg = self.config
        names = tuple(self.targets) or cfg.targets.names  # a reset keeps the targets added while running
        self.targets = {names[0]: self._new_target(names[0], self._rng)}
        for name in names[1:]:
            self._add_target(name)
        self.served: TargetTrack = self.targets[names[0]]
        self._served_since: float | None = None
        self._watched = False
        self.crowd = PersonTracks(cfg.agent)
        self.views = ViewPlanner(cfg, self.world, self._rng)
        self._last_t: float | None = None
        self._action: Action | None = None
        self._executor: Executor | None = None
        self._status: ActionStatus = "idle"
        self._prev_context: Context | None = None
        self.last_snapshot: Snapshot | None = None
        self.operator.note_robot(None, None)

    def _new_target(self, name: str, rng: np.random.Generator) -> TargetTrack:
        return TargetTrack(name, self.config, world=self.world, rng=rng, context_truth=self._context_truth)

    def _add_target(self, name: str) -> None:
        # Each target after the first draws from a stream of its own: tracking more targets never
        # shifts the first one's draws or the view selection's.
        # A new dict, not an insertion: another thread may be reading the old one.
        self.targets = {**self.targets, name: self._new_target(name, self._rng.spawn(1)[0])}

    def _remove_target(self, name: str) -> None:
        if name not in self.targets or len(self.targets) == 1:
            return  # removed meanwhile by another input, or the last one (refused when asked)
        self.targets = {n: t for n, t in self.targets.items() if n != name}
        if self.pinned == name:
            self.pinned = None
        if self.served.name == name:
            self._serve(next(iter(self.targets)), None)

    def _serve(self, name: str, t: float | None) -> None:
        self.served, self._served_since = self.targets[name], t
        self._watched = False  # found since it began to be served (tracker.attention: the dwell restarts once)
        self._action = None  # replan for the target served now
        self._prev_context = None

    def priority(self, name: str) -> float:
        """w_t of a target: the operator's, else the configuration's (:mod:`tracker.attention`)."""
        return self._priorities.get(name, self.config.targets.priority(name))

    @property
    def failed(self) -> bool:
        """Every target was declared Irrecoverable (the base holds still until the operator resumes)."""
        return all(track.failed for track in self.targets.values())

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

    def add_target(self, name: str) -> None:
        """Track another target from the next cycle (its belief starts afresh).

        Raises:
            InvalidInputError: ``name`` is empty, not a string, or already tracked.
        """
        try:
            check_target_names((*self.targets, name), "target")
        except ConfigError as err:
            raise InvalidInputError(str(err)) from None
        self.operator.queue("add target", name, lambda: None if name in self.targets else self._add_target(name))

    def remove_target(self, name: str) -> None:
        """Stop tracking a target from the next cycle; the next one is served if it was.

        Raises:
            InvalidInputError: no target has that name, or it is the last one.
        """
        self._require_target(name)
        if len(self.targets) == 1:
            raise InvalidInputError(f"target: {name!r} is the only target; add another before removing it")
        self.operator.queue("remove target", name, lambda: self._remove_target(name))

    def pin_target(self, name: str | None) -> None:
        """Serve only ``name`` from the next cycle (None: let the agent choose again).

        Raises:
            InvalidInputError: no target has that name.
        """
        if name is not None:
            self._require_target(name)
        self.operator.queue("pin target", name or "", lambda: self._pin(name))

    def _pin(self, name: str | None) -> None:
        self.pinned = name if name in self.targets else None
        if self.pinned is not None and self.served.name != self.pinned:
            self._serve(self.pinned, self._last_t)

    def set_target_priority(self, name: str, priority: float) -> None:
        """Set w_t of a target (from the next cycle).

        Raises:
            InvalidInputError: no target has that name, or ``priority`` is not a finite number > 0.
        """
        self._require_target(name)
        if isinstance(priority, bool) or not (isinstance(priority, (int, float)) and math.isfinite(priority) and priority > 0):
            raise InvalidInputError(f"target priority: expected a finite number > 0, got {priority!r}")
        self.operator.queue("target priority", f"{name} {float(priority):g}",
                            lambda: self._priorities.__setitem__(name, float(priority)))

    def _require_target(self, name: str) -> None:
        if name not in self.targets:
            raise InvalidInputError(f"target: no target named {name!r} (tracked: {', '.join(self.targets)})")

    def reset(self) -> None:
        """Forget everything the tracker believes (operator markers stay)."""
        self.operator.queue("reset", "", self._reset_state)

    def _resume(self) -> None:
        self.safety.resume()
        failed = [track for track in self.targets.values() if track.failed]
        for track in failed:
            track.recover(self._last_t)
        if failed:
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

        # 1-3. each target: features (eq. 28-31), bad detections/depth dropped with a reason, then
        # its sightings, context belief (eq. 22-23, 27) and particles (eq. 3-6, 13).
        frames = frames_by_target(frame, {name: None if t.filter is None else t.filter.belief for name, t in self.targets.items()},
                                  gate_mahalanobis=cfg.agent.gate_mahalanobis, detection_variance=cfg.sensor.detection_variance)
        sensed = {name: track.sense(frames[name]) for name, track in self.targets.items()}
        for features in sensed.values():
            events.extend(features.rejected)
        seen_people = np.asarray(sensed[self.served.name].people, dtype=np.float64).reshape(-1, 3)  # the frame's, alike for every target
        people = person_occluders(seen_people, cfg.agent)
        passersby = self.crowd.update(seen_people, frame.t)
        pose = camera_pose(q, cfg.head)
        markers = self.operator.markers
        seen_before = {name: track.seen for name, track in self.targets.items()}
        alone = len(self.targets) == 1
        updates = {name: track.update(frames[name], sensed[name], pose=pose, dt=dt, markers=markers, people=people,
                                      action=self._action, status=self._status, policy=self.policy, events=events,
                                      alone=alone)
                   for name, track in self.targets.items()}
        if not alone:
            self._attend(frame, q, updates, seen_before, passersby, events)
        served = self.served
        now = updates[served.name]
        pf = served.filter
        shadow = served.shadow_context

        # 4. decision, 5. executor -> command -> safety.
        particles, weights = pf.belief.positions.astype(np.float32), pf.belief.weights()
        command = self._act(frame, q, now.features, now.estimate, now.scene.all, now.taker, passersby, now.completed, events)

        snap = Snapshot(
            t=frame.t,
            q=frame.q,
            particles=particles,
            weights=weights,
            estimate=now.estimate,
            context_belief=served.context.belief.copy(),
            theta=now.theta,
            action=self._action,
            action_status=self._status,
            override=self.operator.override,
            q_star=None if self.views.q_star is None else self.views.q_star.copy(),
            candidates=self.views.candidates,
            candidate_utility=self.views.utility,
            command=command,
            detections=tuple(frame.detections),
            occluders=now.scene.all,
            cycle_latency_s=time.perf_counter() - wall0,
            stopped=self.safety.stopped,
            failed=self.failed,
            events=tuple(events),
            taker=now.taker.copy(),
            relocation=self.policy.explanation[0].copy(),
            shadow_context_belief=None if shadow is None else shadow.belief,
            shadow_context_estimator=None if shadow is None or shadow.context is None else shadow.estimator,
            targets=tuple(TargetSnapshot(name=name, t=frame.t, estimate=updates[name].estimate,
                                         context_belief=track.context.belief.copy(), theta=updates[name].theta,
                                         action=self._action if track is served else None, failed=track.failed,
                                         served=track is served, unseen_s=track.unseen_s(frame.t),
                                         particles=(particles if track is served
                                                    else track.filter.belief.positions.astype(np.float32)),
                                         weights=weights if track is served else track.filter.belief.weights())
                          for name, track in self.targets.items()) if not alone else (),
        )
        self.last_snapshot = snap
        return snap

    # ------------------------------------------------------------ its stages
    def _act(self, frame: Frame, q: np.ndarray, features: Features, estimate: np.ndarray,
             occluders: tuple[Occluder, ...], taker: np.ndarray, passersby: np.ndarray, completed: bool,
             events: list[str]) -> Command:
        """Replan if due, step the action's executor, apply overrides and the safety layer."""
        cfg = self.config
        # The served target's own change, counted from when it began to be served (unlike
        # TargetTrack.context_changed, which the choice of the target reads, counted throughout).
        context_changed, self._prev_context = context_change(self.served.context.belief, self._prev_context,
                                                             confidence=cfg.agent.context_change_confidence)
        replan = (
            self._action is None
            or completed
            or (cfg.agent.replan_on_context_change and context_changed)
            or self.policy.wants_replan(target_seen=features.target, action=self._action)
        )
        inp = ExecutorInput(t=frame.t, q=q, features=features, estimate=estimate, q_star=self.views.q_star,
                            people=taker, world=self.world)
        planner_failed = False
        if self.served.failed or self.operator.override == "stop":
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

    def _attend(self, frame: Frame, q: np.ndarray, updates: dict[str, TargetUpdate], seen_before: dict[str, bool],
                passersby: np.ndarray, events: list[str]) -> None:
        """Choose the target to serve at a replanning point (:mod:`tracker.attention`)."""
        cfg = self.config
        if self._served_since is None:
            self._served_since = frame.t
        if self.pinned is not None:
            return
        found = [n for n, t in self.targets.items() if t.seen and not seen_before.get(n, False)]
        lost = [n for n, t in self.targets.items() if seen_before.get(n, False) and not t.seen]
        due = (updates[self.served.name].completed or found or lost or self.served.failed or self._action is None
               or any(t.context_changed for t in self.targets.values()) or self.attention == "turns")
        if not due:
            return
        if self.attention == "value" and self.served.name in found and not self._watched:
            # the dwell restarts at the served target's first finding: it is watched before the robot
            # turns away (once: a target that flickers in and out of detection does not hold the robot)
            self._served_since, self._watched = frame.t, True
        values = {}
        for name, track in self.targets.items():
            unseen = track.unseen_s(frame.t)
            if self.attention == "turns" or unseen <= 0.0 or track.failed:
                # v_t = 0 whatever the re-location chance (in view, or Irrecoverable), and the turns read
                # only who is Irrecoverable: no action models to build
                values[name] = TargetValue(unseen_s=unseen, relocation=0.0, priority=self.priority(name), failed=track.failed)
                continue
            upd = updates[name]
            belief = track.filter.belief
            models = build_action_models(belief.positions, belief.weights(), q, upd.estimate, q_star=None, taker=upd.taker,
                                         people=passersby, static_occluders=[o for o in upd.scene.all if o.name != PERSON_OCCLUDER],
                                         intrinsics=frame.intrinsics, config=cfg, spread=track.spread)
            values[name] = target_value(models, track.context.belief, unseen_s=unseen, priority=self.priority(name),
                                        failed=track.failed, config=cfg)
        chosen = choose_target(values, served=self.served.name, served_since_s=frame.t - self._served_since,
                               attention=self.attention, config=cfg)
        if chosen != self.served.name:
            self._serve(chosen, frame.t)
            events.append(f"serving {chosen}")

    def _decide(self, frame: Frame, q: np.ndarray, features: Features, estimate: np.ndarray,
                occluders: tuple[Occluder, ...], taker: np.ndarray, passersby: np.ndarray) -> Action | None:
        """The operator's forced action, else the policy's (None: hold still)."""
        served = self.served
        inp = DecisionInput(q=q, target_seen=features.target, context_belief=served.context.belief,
                            belief=served.filter.belief, estimate=estimate, people=taker, intrinsics=frame.intrinsics,
                            occluders=occluders, world=self.world, views=self.views, passersby=passersby,
                            spread=served.spread)
        forced = OVERRIDE_ACTIONS.get(self.operator.override)
        if forced is not None:
            if forced == Action.ACTIVE_MOVE:
                self.views.select(inp.belief, q, estimate, occluders, frame.intrinsics)
            return forced
        return self.policy.decide(inp)
