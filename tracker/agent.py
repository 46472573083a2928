"""The tracking agent: one cycle per perception frame, from camera frame to robot command.

One call of :meth:`TrackerAgent.step` follows the README ("How it works"):

1. features Theta from the frame (eq. 28-31),
2. context belief b(s) (eq. 22-23; transitions only when an action completes, eq. 27),
3. particle prediction with the context-conditioned mixture (eq. 3-6, 35-37) and the FOV-cone,
   occlusion-aware update (eq. 13),
4. planning when the running action completes or the most likely context changes: the next view
   q* (eq. 17-21) and the high-level action from the context POMDP (section 3.3),
5. the action's executor turns it into a command, the safety layer clamps it,
6. a :class:`~tracker.snapshot.Snapshot` records the cycle.

Operator inputs (occlusion markers, overrides, teleop, stop) may come from any thread; they are
validated at once, queued under a lock and applied at the start of the next cycle.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from .config import TrackerConfig
from .context import ContextEstimator
from .context_pomdp import ContextPlanner, PlanningInput
from .executors import Executor, ExecutorInput, make_executor
from .features import FeatureExtractor, Features
from .information import information_gain
from .kinematics import camera_pose, camera_poses, look_at_angles
from .motion import MotionContext
from .particles import ParticleFilter
from .safety import SafetyLayer, is_limit_note
from .sensor import in_fov, occluded, visible
from .snapshot import ActionStatus, Override, Snapshot
from .types import (
    Action,
    BoxOccluder,
    Command,
    Context,
    Frame,
    InvalidInputError,
    Occluder,
    SphereOccluder,
    WorldMap,
)
from .view_selection import select_view

__all__ = ["TrackerAgent", "OperatorEvent", "Method"]

Method = Literal["despot", "pomcp", "greedy", "passive"]
_OVERRIDE_ACTION = {"track": Action.TRACK, "search": Action.SEARCH, "active_move": Action.ACTIVE_MOVE}


@dataclass(frozen=True)
class OperatorEvent:
    """An operator input as it was applied: wall-clock time, agent time, kind and detail."""

    wall_time: float
    t: float
    kind: str
    detail: str


class TrackerAgent:
    """Estimator + context model + planner + executors behind one ``step(frame) -> Snapshot``.

    Args:
        config: every parameter (paper defaults).
        world: the static world the tracker knows (bounds and fixed obstacles).
        rng: random generator; or give ``seed``.
        method: decision method; defaults to ``config.planner.method``. ``despot`` and ``pomcp``
            plan over the context POMDP; ``greedy`` tracks while the target is seen and otherwise
            moves to the best view q* (eq. 21), without the POMDP;
            ``passive`` is a constant-velocity particle filter with head tracking only.
    """

    def __init__(
        self,
        config: TrackerConfig,
        *,
        world: WorldMap,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
        method: Method | None = None,
    ) -> None:
        self.config = config
        self.world = world
        self.method: Method = method or config.planner.method
        self._seed = seed
        self._rng = rng if rng is not None else np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._pending: list[Callable[[], None]] = []
        self.operator_log: list[OperatorEvent] = []
        self._markers: dict[str, Occluder] = {}
        self._override: Override = "auto"
        self._command_override: Command | None = None
        self._marker_counter = 0
        self.safety = SafetyLayer(config)
        self._planner = None
        if self.method in ("despot", "pomcp"):
            # The planner draws from a stream of its own, spawned from the seed: how many trials
            # it runs (a wall-clock budget) never shifts the filter's or the view selection's draws.
            self._planner = ContextPlanner(config, self._rng.spawn(1)[0], method=self.method)
        self._reset_state()

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        cfg = self.config
        self.features = FeatureExtractor(cfg.context, cfg.head)
        self.context = ContextEstimator(cfg.context, cfg.sensor)
        self.filter: ParticleFilter | None = None
        self._last_t: float | None = None
        self._last_q: np.ndarray | None = None
        self._last_target_point: np.ndarray | None = None
        self._last_target_t: float | None = None
        self._velocity = np.zeros(3)
        self._estimated_occluders: list[SphereOccluder] = []
        self._action: Action | None = None
        self._executor: Executor | None = None
        self._status: ActionStatus = "idle"
        self._q_star: np.ndarray | None = None
        self._candidates = np.zeros((0, 5))
        self._utility = np.zeros(0)
        self._last_seen_t: float | None = None
        self._seen_streak = 0
        self._failed = False
        self._prev_context: Context | None = None
        self._held_detections: list[np.ndarray] = []
        self._people_occluders: tuple[BoxOccluder, ...] = ()
        self._taker: np.ndarray | None = None
        self._last_seen_point: np.ndarray | None = None
        self._taker_t = 0.0
        self.last_snapshot: Snapshot | None = None

    # ------------------------------------------------------- operator inputs
    @property
    def occluders(self) -> tuple[Occluder, ...]:
        """The operator's occlusion markers."""
        with self._lock:
            return tuple(self._markers.values())

    @property
    def override(self) -> Override:
        return self._override

    def _queue(self, kind: str, detail: str, fn: Callable[[], None]) -> None:
        t = self._last_t if self._last_t is not None else 0.0

        def apply() -> None:
            fn()
            self.operator_log.append(OperatorEvent(time.time(), t, kind, detail))

        with self._lock:
            self._pending.append(apply)

    def log_operator_event(self, kind: str, detail: str = "") -> None:
        """Record an operator action that is not an agent input (pause, speed, world switch)."""
        self._queue(kind, detail, lambda: None)

    def _validate_marker(self, occluder: Occluder) -> None:
        center = np.asarray(occluder.center, dtype=np.float64)
        if center.shape != (3,) or not np.all(np.isfinite(center)):
            raise InvalidInputError(f"occlusion marker: centre must be 3 finite numbers, got {occluder.center!r}")
        if isinstance(occluder, BoxOccluder):
            size = np.asarray(occluder.size, dtype=np.float64)
            if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0) or np.any(size > 10):
                raise InvalidInputError(f"occlusion marker: box size must be 3 positive numbers up to 10 m, got {occluder.size!r}")
            extent = float(np.max(size)) / 2
        elif isinstance(occluder, SphereOccluder):
            r = occluder.radius
            if not (isinstance(r, (int, float)) and math.isfinite(r) and 0 < r <= 5):
                raise InvalidInputError(f"occlusion marker: sphere radius must be in (0, 5] m, got {r!r}")
            extent = float(r)
        else:
            raise InvalidInputError(f"occlusion marker: unsupported type {type(occluder).__name__}")
        x0, x1, y0, y1 = self.world.bounds
        if not (x0 <= center[0] <= x1 and y0 <= center[1] <= y1):
            raise InvalidInputError(
                f"occlusion marker at ({center[0]:.2f}, {center[1]:.2f}) is outside the world "
                f"[{x0}, {x1}] x [{y0}, {y1}]"
            )
        if self._last_q is not None:
            d = float(np.hypot(center[0] - self._last_q[0], center[1] - self._last_q[1]))
            if d < self.config.agent.marker_min_robot_distance + extent:
                raise InvalidInputError(f"occlusion marker at ({center[0]:.2f}, {center[1]:.2f}) would overlap the robot")

    def add_occluder(self, occluder: Occluder) -> str:
        """Add an operator occlusion marker; returns its (unique) name.

        Raises:
            InvalidInputError: non-finite, outside the world, or on top of the robot.
        """
        self._validate_marker(occluder)
        with self._lock:
            name = occluder.name
            if name in self._markers or not name:
                self._marker_counter += 1
                name = f"marker{self._marker_counter}"
            occ = type(occluder)(**{**occluder.__dict__, "name": name})
            # Visible to the dashboard at once; used by the estimator from the next cycle.
            self._markers[name] = occ
        self._queue("add_occluder", f"{name} at {tuple(round(c, 3) for c in occ.center)}", lambda: None)
        return name

    def remove_occluder(self, name: str) -> None:
        with self._lock:
            if name not in self._markers:
                raise InvalidInputError(f"no occlusion marker named {name!r}")
            del self._markers[name]
        self._queue("remove_occluder", name, lambda: None)

    def move_occluder(self, name: str, center: tuple[float, float, float]) -> None:
        with self._lock:
            if name not in self._markers:
                raise InvalidInputError(f"no occlusion marker named {name!r}")
            old = self._markers[name]
        moved = type(old)(**{**old.__dict__, "center": tuple(float(c) for c in center)})
        self._validate_marker(moved)
        with self._lock:
            self._markers[name] = moved
        self._queue("move_occluder", f"{name} to {tuple(round(float(c), 3) for c in center)}", lambda: None)

    def set_override(self, override: Override) -> None:
        """Replace the planner's action ("track", "search", "active_move"), hold still ("stop"), or "auto"."""
        if override not in ("auto", "track", "search", "active_move", "stop"):
            raise InvalidInputError(f"action override must be auto, track, search, active_move or stop, got {override!r}")

        def apply() -> None:
            self._override = override
            self._action = None  # replan (or apply the forced action) now

        self._queue("override", override, apply)

    def set_command_override(self, command: Command | None) -> None:
        """Teleoperation: send this command instead of the executor's (None gives control back)."""
        if command is not None:
            vals = [command.vx, command.vy, command.wz] + [v for v in (command.pan, command.tilt) if v is not None]
            if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
                raise InvalidInputError(f"teleop command has a non-finite value: {command!r}")

        def apply() -> None:
            self._command_override = command

        self._queue("teleop", "release" if command is None else f"{command}", apply)

    def request_stop(self, reason: str = "operator stop") -> None:
        """Latched stop: zero base velocity from now until :meth:`resume` (takes effect at once)."""
        self.safety.stop(reason)
        self._queue("stop", reason, lambda: None)

    def resume(self) -> None:
        """Release a latched stop (and a declared failure)."""

        def apply() -> None:
            self.safety.resume()
            if self._failed:
                self._failed = False
                self._last_seen_t = self._last_t
                self.context.reset()
                self._action = None

        self._queue("resume", "", apply)

    def reset(self) -> None:
        """Forget everything the tracker believes (operator markers stay)."""
        self._queue("reset", "", self._reset_state)

    # ------------------------------------------------------------ the cycle
    def _apply_pending(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        for fn in pending:
            fn()

    def _ensure_filter(self, frame: Frame, features: Features) -> ParticleFilter:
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

    def _gate_target(self, features: Features) -> Features:
        """Hold back a target detection that the belief finds implausible until it is confirmed.

        A single false positive far from the particle cloud would otherwise re-seed the filter
        and flip the context to Visible; a real re-detection repeats in the next frames.
        """
        if features.target_point is None or self.filter is None:
            self._held_detections.clear()
            return features
        cfg = self.config.agent
        p = np.asarray(features.target_point, dtype=np.float64)
        belief = self.filter.belief
        cov = belief.covariance() + self.config.sensor.detection_variance * np.eye(3)
        diff = p - belief.mean()
        try:
            m2 = float(diff @ np.linalg.solve(cov, diff))
        except np.linalg.LinAlgError:
            m2 = math.inf
        if m2 <= cfg.gate_mahalanobis**2:
            self._held_detections.clear()
            return features
        if self._held_detections and np.linalg.norm(p - self._held_detections[-1]) > cfg.gate_confirm_distance:
            self._held_detections.clear()
        self._held_detections.append(p)
        if len(self._held_detections) >= cfg.gate_confirm_frames:
            self._held_detections.clear()
            return features
        return dataclasses.replace(features, target=False, target_point=None, target_bbox=None,
                                   rejected=features.rejected + ("target detection held back until confirmed",))

    def _occlusion_evidence(self, features: Features, frame: Frame, pose: np.ndarray) -> Features:
        """Keep theta_OR / theta_Depth up while the believed target position stays hidden.

        Eq. 28-30 fire at the onset of an occlusion, from the last target box; once the robot moves
        that box means nothing, and the bare absence of the features would read as Disappearance.
        So after a loss the depth test of eq. 29-30 is also applied at the pixel of the current
        estimate (a reading nearer than the estimate by lambda_depth: something is in front), and
        when the estimate is out of view, an occluder found at the onset or placed by the operator
        that lies on the line of sight keeps theta_OR up.
        """
        if features.target or self.filter is None:
            return features
        est = self.filter.estimate()
        depth_drop, overlap = features.depth_drop, features.overlap
        in_view = bool(in_fov(est[None], pose, frame.intrinsics, self.config.sensor)[0])
        if in_view and frame.depth is not None and frame.depth.shape == (frame.intrinsics.height, frame.intrinsics.width):
            pc = (est - pose[:3, 3]) @ pose[:3, :3]
            u = int(frame.intrinsics.fx * pc[0] / pc[2] + frame.intrinsics.cx)
            v = int(frame.intrinsics.fy * pc[1] / pc[2] + frame.intrinsics.cy)
            r = self.config.agent.estimate_depth_window_px
            patch = frame.depth[max(v - r, 0): v + r + 1, max(u - r, 0): u + r + 1]
            valid = patch[np.isfinite(patch) & (patch > 0)]
            if valid.size:
                depth_drop |= bool(float(np.median(valid)) < pc[2] - self.config.context.lambda_depth)
        elif not in_view:
            with self._lock:
                markers = tuple(self._markers.values())
            found = markers + tuple(self._estimated_occluders)
            if found:
                overlap |= bool(occluded(est[None], pose[:3, 3], found)[0, 0])
        if (depth_drop, overlap) == (features.depth_drop, features.overlap):
            return features
        return dataclasses.replace(features, depth_drop=depth_drop, overlap=overlap)

    def _lift_out_of_furniture(self, positions: np.ndarray) -> None:
        """Particles outside the world are put back on its edge, those inside a static obstacle
        on its top surface (in place): the target is in the room, and never inside furniture."""
        x0, x1, y0, y1 = self.world.bounds
        np.clip(positions[:, 0], x0, x1, out=positions[:, 0])
        np.clip(positions[:, 1], y0, y1, out=positions[:, 1])
        z_max = self.config.motion.target_height_range[1]
        lift = self.config.motion.surface_clearance
        for box in self.world.obstacles:
            lo, hi = box.lower, box.upper
            if hi[2] + lift > z_max:
                continue  # walls and tall cabinets: nothing rests inside or on them
            inside = np.all((positions >= lo) & (positions <= hi), axis=1)
            positions[inside, 2] = hi[2] + lift

    def _all_occluders(self) -> tuple[Occluder, ...]:
        """World obstacles, then operator markers, then occluders found by the features and the
        people seen this cycle (a person hides what stands behind them)."""
        with self._lock:
            markers = tuple(self._markers.values())
        return tuple(self.world.obstacles) + markers + tuple(self._estimated_occluders) + self._people_occluders

    def _occluders_for_frame(self, frame: Frame) -> tuple[Occluder, ...]:
        """Occluders for judging the current view. With a depth image the static world is left
        out: the image itself shows every wall and piece of furniture in view (and testing them
        is most of the sensor model's cost)."""
        occluders = self._all_occluders()
        return occluders[len(self.world.obstacles):] if frame.depth is not None else occluders

    def _visible_now(self, pf: ParticleFilter, pose: np.ndarray, frame: Frame) -> np.ndarray:
        """(N,) the particles this frame could see (fig. 3's S2, depth and occluders considered)."""
        return visible(pf.belief.positions, pose, frame.intrinsics, self.config.sensor,
                       self._occluders_for_frame(frame), depth=frame.depth)

    def _update_taker(self, features: Features, t: float, *, confirmed: bool) -> np.ndarray:
        """The person who may have taken the target: (1, 3) or (0, 3).

        "Objects cannot move by themselves but only by nearby people" (section 1): while the
        target is lost, a person seen within ``taker_radius`` of where it was last seen (confirmed
        by ``success_frames`` detections in a row) is taken
        as the one who has it, and followed from frame to frame by nearest neighbour (gate
        growing at ``taker_speed``). The Disappearance prediction (eq. 37), the Search executor
        and the planner use this person only; people elsewhere in the room had nothing to do
        with it (a target whisked out of view is searched for where it went, not at them).
        """
        cfg = self.config.agent
        people = np.asarray(features.people, dtype=np.float64).reshape(-1, 3)
        if confirmed or self._last_seen_point is None:
            self._taker = None  # the target is back (a single, possibly false, detection is not enough)
            return np.zeros((0, 3))
        if len(people):
            if self._taker is None:
                d = np.hypot(*(people[:, :2] - self._last_seen_point[:2]).T)
                if d.min() <= cfg.taker_radius:
                    self._taker, self._taker_t = people[int(np.argmin(d))].copy(), t
            else:
                d = np.hypot(*(people[:, :2] - self._taker[:2]).T)
                gate = cfg.taker_radius + cfg.taker_speed * (t - self._taker_t)
                if d.min() <= gate:
                    self._taker, self._taker_t = people[int(np.argmin(d))].copy(), t
        if self._taker is None or t - self._taker_t > cfg.taker_memory_s:
            return np.zeros((0, 3))  # unseen for a while: scan for them again (and re-associate)
        return self._taker[None].copy()

    def _set_people_occluders(self, people: np.ndarray) -> None:
        r, h = self.config.agent.person_radius, self.config.agent.person_height
        self._people_occluders = tuple(
            BoxOccluder(center=(float(p[0]), float(p[1]), h / 2), size=(2 * r, 2 * r, h), name="person") for p in people
        )

    def _update_velocity(self, features: Features, t: float) -> None:
        a = self.config.agent.velocity_smoothing
        if features.target_point is not None:
            p = np.asarray(features.target_point, dtype=np.float64)
            if self._last_target_point is not None and self._last_target_t is not None and t > self._last_target_t:
                v = (p - self._last_target_point) / (t - self._last_target_t)
                self._velocity = (1 - a) * self._velocity + a * v
            self._last_target_point, self._last_target_t = p, t
        speed = float(np.linalg.norm(self._velocity))
        vmax = self.config.motion.max_target_speed
        if speed > vmax:
            self._velocity *= vmax / speed

    def _track_estimated_occluders(self, features: Features) -> None:
        if features.target:
            self._estimated_occluders.clear()
        elif features.occluder_point is not None and (features.overlap or features.depth_drop):
            p = tuple(float(c) for c in features.occluder_point)
            self._estimated_occluders = [SphereOccluder(center=p, radius=self.config.agent.estimated_occluder_radius, name="estimated")]

    def _context_belief_for_motion(self) -> np.ndarray:
        if self.method == "passive":
            return np.array([1.0, 0.0, 0.0, 0.0])
        return self.context.belief

    def _info_gain_per_action(self, q: np.ndarray, estimate: np.ndarray, people: np.ndarray, intrinsics, occluders) -> np.ndarray:
        """IG (eq. 17) of the view each action leads to: Track looks at the estimate from here,
        ActiveMove is q*, Search looks around the nearest person (or turns away by search_view_turn)."""
        views = np.repeat(q[None], 3, axis=0)
        views[Action.TRACK, 3:5] = look_at_angles(q, estimate, self.config.head)
        if self._q_star is not None:
            views[Action.ACTIVE_MOVE] = self._q_star
        if len(people):
            nearest = people[np.argmin(np.hypot(people[:, 0] - q[0], people[:, 1] - q[1]))]
            look_z = self.config.executor.search_table_height
            views[Action.SEARCH, 3:5] = look_at_angles(q, np.array([nearest[0], nearest[1], look_z]), self.config.head)
        else:
            views[Action.SEARCH, 2] += self.config.agent.search_view_turn
        lim = self.config.limits
        views[:, 3] = np.clip(views[:, 3], lim.pan_min, lim.pan_max)
        views[:, 4] = np.clip(views[:, 4], lim.tilt_min, lim.tilt_max)
        return information_gain(self.filter.belief, camera_poses(views, self.config.head), intrinsics, self.config.sensor, occluders)

    def _choose_action(self, frame: Frame, features: Features, estimate: np.ndarray, occluders, taker: np.ndarray) -> Action:
        q = frame.q.as_array()
        if self._override in _OVERRIDE_ACTION:
            action = _OVERRIDE_ACTION[self._override]
            if action == Action.ACTIVE_MOVE:
                self._select_view(q, estimate, occluders, frame)
            return action
        if self.method == "passive":
            return Action.TRACK
        if self.method == "greedy":
            if features.target:
                return Action.TRACK
            self._select_view(q, estimate, occluders, frame)
            return Action.ACTIVE_MOVE
        started = time.perf_counter()  # the planning budget covers the view selection too
        self._select_view(q, estimate, occluders, frame)
        ig = self._info_gain_per_action(q, estimate, taker, frame.intrinsics, occluders)
        decision = self._planner.decide(
            PlanningInput(
                context_belief=self.context.belief.copy(),
                particles=self.filter.belief.positions,
                weights=self.filter.belief.weights(),
                q=q,
                q_star=self._q_star,
                people=taker,
                info_gain=ig,
                world=self.world,
            ),
            started_at=started,
        )
        return decision.action

    def _select_view(self, q: np.ndarray, estimate: np.ndarray, occluders, frame: Frame) -> None:
        self._q_star, cands = select_view(
            self.filter.belief, q, estimate, self.world, occluders, self.config, frame.intrinsics, self._rng
        )
        self._candidates, self._utility = cands.q, cands.utility

    def step(self, frame: Frame) -> Snapshot:
        """Run one cycle on ``frame`` and return its snapshot; ``snapshot.command`` goes to the robot."""
        wall0 = time.perf_counter()
        self._apply_pending()
        events: list[str] = []
        cfg = self.config
        q = frame.q.as_array()
        if not np.all(np.isfinite(q)):
            raise InvalidInputError(f"frame at t={frame.t}: robot configuration is not finite: {q.tolist()}")
        if not math.isfinite(frame.t):
            raise InvalidInputError(f"frame time is not finite: {frame.t!r}")
        dt = 0.0 if self._last_t is None else float(np.clip(frame.t - self._last_t, 0.0, cfg.agent.max_cycle_dt))
        self._last_t, self._last_q = frame.t, q

        # 1. features (eq. 28-31); bad detections/depth are dropped with a reason.
        features = self._gate_target(self.features.extract(frame))
        events.extend(features.rejected)
        self._set_people_occluders(np.asarray(features.people, dtype=np.float64).reshape(-1, 3))
        # The failure clock restarts on a confirmed re-detection only (success_frames in a row),
        # so that a stray false positive cannot keep a lost target "found".
        self._seen_streak = self._seen_streak + 1 if features.target else 0
        confirmed = self._seen_streak >= cfg.executor.success_frames
        taker = self._update_taker(features, frame.t, confirmed=confirmed)
        if confirmed or self._last_seen_t is None:
            self._last_seen_t = frame.t
            if features.target_point is not None:
                self._last_seen_point = np.asarray(features.target_point, dtype=np.float64)
        pf = self._ensure_filter(frame, features)
        pose = camera_pose(q, cfg.head)
        features = self._occlusion_evidence(features, frame, pose)
        theta = features.as_array()

        # 2. context belief (eq. 22-23, 27).
        completed = self._status in ("succeeded", "failed")
        target_distance = None
        if features.target_point is not None:
            target_distance = float(np.linalg.norm(np.asarray(features.target_point) - pose[:3, 3]))
        # (passive keeps the belief as an observer only: its motion model stays Visible.)
        # Share of the belief this view could see (eq. 13's f(q), occlusion aware): a miss says
        # little about Visible when the target is believed outside the view.
        in_view = float(np.sum(pf.belief.weights()[self._visible_now(pf, pose, frame)]))
        self.context.step(theta, self._action, completed, target_distance=target_distance,
                          in_view=None if features.target else float(np.clip(in_view, cfg.context.min_in_view, 1.0)))

        # 3. particles: predict with the context mixture (eq. 3-6), update with eq. 13.
        self._update_velocity(features, frame.t)
        if not features.target:
            self._velocity *= cfg.motion.velocity_decay ** dt
        self._track_estimated_occluders(features)
        occluders = self._all_occluders()
        # x_occ of eq. 36: operator markers and occluders found by the features (not walls, not people).
        occluder_points = [np.asarray(o.center) for o in occluders[len(self.world.obstacles):] if o.name != "person"]
        mctx = MotionContext(
            velocity=self._velocity.copy(),
            occluder_points=np.array(occluder_points).reshape(-1, 3),
            camera_position=pose[:3, 3].copy(),
            people=taker,
            last_estimate=pf.estimate(),
        )
        pf.predict(self._context_belief_for_motion(), dt, mctx)
        self._lift_out_of_furniture(pf.belief.positions)
        pf.update(pose, frame.intrinsics, target_point=features.target_point, occluders=self._occluders_for_frame(frame),
                  depth=frame.depth)
        if pf.last_warning:
            events.append(pf.last_warning)
        estimate = pf.estimate()

        # Failure mode: not re-located within the timeout -> Irrecoverable, stop.
        if not self._failed and frame.t - self._last_seen_t > cfg.context.irrecoverable_timeout_s:
            self._failed = True
            events.append(f"target not found for {cfg.context.irrecoverable_timeout_s:.0f} s: Irrecoverable, stopping")
        if self._failed:
            b = np.full(4, cfg.context.belief_floor)
            b[Context.IRRECOVERABLE] = 1.0
            self.context.belief = b / b.sum()

        # 4. planning when the action completed, the context changed, or there is none yet.
        belief = self.context.belief
        most_likely = Context(int(np.argmax(belief)))
        context_changed = most_likely != self._prev_context and belief[most_likely] >= cfg.agent.context_change_confidence
        replan = (
            self._action is None
            or completed
            or (cfg.agent.replan_on_context_change and context_changed)
            or (self.method == "greedy" and features.target != (self._action == Action.TRACK))
        )
        if self._prev_context is None or context_changed:
            self._prev_context = most_likely
        inp = ExecutorInput(t=frame.t, q=q, features=features, estimate=estimate, q_star=self._q_star,
                            people=taker, world=self.world)
        planner_failed = False
        if self._failed or self._override == "stop":
            command, self._status = Command.stop(), "idle"
        else:
            if replan:
                try:
                    action = self._choose_action(frame, features, estimate, occluders, taker)
                except Exception as err:  # a planner fault must not take the robot with it
                    events.append(f"planner error ({type(err).__name__}: {err}); base stopped, falling back to Track")
                    action = Action.TRACK
                    planner_failed = True
                inp = ExecutorInput(t=frame.t, q=q, features=features, estimate=estimate, q_star=self._q_star,
                                    people=taker, world=self.world)
                if action != self._action or completed or self._executor is None:
                    self._executor = make_executor(action, cfg)
                    self._executor.start(frame.t, inp)
                    events.append(f"action {action.name}")
                self._action = action
            # 5. executor -> command.
            try:
                command, self._status = self._executor.step(inp)
            except Exception as err:
                events.append(f"executor error ({type(err).__name__}: {err}); stopping the base")
                command, self._status = Command.stop(), "failed"
            if planner_failed:
                command = Command(pan=command.pan, tilt=command.tilt)  # the head may keep tracking
        if self.method == "passive":
            command = Command(pan=command.pan, tilt=command.tilt)  # head tracking only
        if self._command_override is not None:
            command = self._command_override
        command, reasons = self.safety.filter(command, t=frame.t, q=q, scan=frame.scan)
        # Routine limit clamps happen every cycle; only what the operator should see goes in the notes.
        events.extend(r for r in reasons if not is_limit_note(r))

        weights = pf.belief.weights()
        snap = Snapshot(
            t=frame.t,
            q=frame.q,
            particles=pf.belief.positions.astype(np.float32),
            weights=weights,
            estimate=estimate,
            context_belief=self.context.belief.copy(),
            theta=theta,
            action=self._action,
            action_status=self._status,
            override=self._override,
            q_star=None if self._q_star is None else self._q_star.copy(),
            candidates=self._candidates,
            candidate_utility=self._utility,
            command=command,
            detections=tuple(frame.detections),
            occluders=occluders,
            cycle_latency_s=time.perf_counter() - wall0,
            stopped=self.safety.stopped,
            failed=self._failed,
            events=tuple(events),
        )
        self.last_snapshot = snap
        return snap
