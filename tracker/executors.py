"""Action executors: turn the chosen high-level action into a Command every cycle (paper 3.3.2).

* :class:`TrackExecutor` keeps the target in view by panning/tilting the head and, when the head
  cannot reach it or the working distance is lost, by turning / driving the base.
* :class:`ActiveMoveExecutor` drives the holonomic base to the view q* chosen by eq. 21 and looks.
* :class:`SearchExecutor` looks for people (the hypothesis that a person moved the target): it scans
  while nobody is known, then approaches the nearest person and sweeps the head around them.

Commands follow :class:`~tracker.types.Command`: base twist (vx, vy, wz) in the BASE frame (map-frame
errors are rotated by -theta) and head pan/tilt POSITION goals. An executor emits the command it
intends (proportional gains, unsaturated); :mod:`tracker.safety` is the one place that clamps it to
``config.limits`` (joints, velocities, accelerations). The executors read the pan limits only to
decide: which of the angles pan + 2 pi n that look at a point the head can reach, and whether the
base must turn because none can.

Statuses (:data:`ExecutorStatus`): ``"running"`` until an executor decides ``"succeeded"`` or
``"failed"``; a terminal status is kept (with a stopped base and the head on the estimate) until
:meth:`Executor.start` is called again. The agent reports it as a
:data:`tracker.snapshot.ActionStatus`, which adds ``"idle"`` (no action running).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from .config import TrackerConfig
from .features import Features
from .kinematics import look_at_angles, wrap_angle
from .types import Action, Command, InvalidInputError, WorldMap

__all__ = [
    "ExecutorStatus",
    "ExecutorInput",
    "Executor",
    "TrackExecutor",
    "ActiveMoveExecutor",
    "SearchExecutor",
    "make_executor",
]

ExecutorStatus = Literal["running", "succeeded", "failed"]
"""How an executor's action stands: still running, or decided (a subset of the snapshot's ActionStatus)."""


@dataclass
class ExecutorInput:
    """What an executor needs each cycle.

    Attributes:
        t: frame time (s).
        q: (5,) robot configuration (x, y, theta, pan, tilt).
        features: this frame's context features (theta_Target drives success counting).
        estimate: (3,) target estimate in ``map`` (weighted particle mean).
        q_star: (5,) next configuration of eq. 21 (ActiveMove's goal), or None.
        people: (P, 3) known person positions in ``map`` (may be empty).
        world: the static world (bounds keep Search's approach goal on the floor).
    """

    t: float
    q: np.ndarray
    features: Features
    estimate: np.ndarray
    q_star: np.ndarray | None = None
    people: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    world: WorldMap = field(default_factory=WorldMap)

    def __post_init__(self) -> None:
        if not (isinstance(self.t, (int, float, np.floating, np.integer)) and math.isfinite(self.t)):
            raise InvalidInputError(f"executor input: t must be a finite time, got {self.t!r}")
        self.q = _finite_vector(self.q, 5, "q (x, y, theta, pan, tilt)")
        self.estimate = _finite_vector(self.estimate, 3, "estimate")
        if self.q_star is not None:
            self.q_star = _finite_vector(self.q_star, 5, "q_star")
        people = np.asarray(self.people, dtype=np.float64)
        if people.size == 0:
            people = np.zeros((0, 3))
        if people.ndim != 2 or people.shape[1] != 3:
            raise InvalidInputError(f"executor input: people must be (P, 3), got shape {people.shape}")
        if not np.all(np.isfinite(people)):
            raise InvalidInputError("executor input: people contains non-finite positions")
        self.people = people


def _finite_vector(v, n: int, name: str) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape != (n,):
        raise InvalidInputError(f"executor input: {name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"executor input: {name} has non-finite values {arr.tolist()}")
    return arr


class Executor:
    """Base class: timing, success counting, head aiming and base commands shared by the actions.

    Args:
        config: the whole tracker configuration (executor, limits and head sections are used).
    """

    action: ClassVar[Action]

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self.ex = config.executor
        self.limits = config.limits
        self._t0: float | None = None
        self._status: ExecutorStatus = "running"
        self._consecutive = 0

    # -------------------------------------------------------------- lifecycle
    def start(self, t: float, inp: ExecutorInput) -> None:
        """Begin the action at time t (resets timers, counters and the terminal status)."""
        self._t0 = float(t)
        self._status = "running"
        self._consecutive = 0
        self._on_start(inp)

    def step(self, inp: ExecutorInput) -> tuple[Command, ExecutorStatus]:
        """One cycle: the command to send and the action's status (starts the action if needed)."""
        if self._t0 is None:
            self.start(inp.t, inp)
        if self._status != "running":
            return self._hold(inp), self._status
        self._consecutive = self._consecutive + 1 if inp.features.target else 0
        command, status = self._step(inp)
        self._status = status
        return command, status

    @property
    def status(self) -> ExecutorStatus:
        return self._status

    @property
    def consecutive_detections(self) -> int:
        """Number of consecutive frames (up to now) with a target detection."""
        return self._consecutive

    def elapsed(self, t: float) -> float:
        """Time (s) since start."""
        return 0.0 if self._t0 is None else float(t) - self._t0

    def _on_start(self, inp: ExecutorInput) -> None:
        """Subclass hook."""

    def _step(self, inp: ExecutorInput) -> tuple[Command, ExecutorStatus]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _hold(self, inp: ExecutorInput) -> Command:
        pan, tilt, _ = self.head_goal(inp.q, inp.estimate)
        return Command(pan=pan, tilt=tilt)

    # -------------------------------------------------------------- helpers
    def head_goal(self, q: np.ndarray, point: np.ndarray) -> tuple[float, float, bool]:
        """Head (pan, tilt) position goal that looks at ``point`` from base pose q.

        Of the pan angles pan + 2 pi n that look at the point, the one within [pan_min, pan_max]
        closest to the current pan is taken: the shortest turn the joint can make (the HSR's pan
        range exceeds 2 pi minus a wedge). This chooses an angle; it clips nothing (the safety layer
        clips a goal the joint cannot reach).

        Returns:
            (pan, tilt, pan_reachable): pan_reachable is False when no pan angle within the limits
            looks at the point (it lies in the unreachable wedge); the pan goal is then the look-at
            angle itself, beyond a limit.
        """
        lim = self.limits
        pan, tilt = (float(a) for a in look_at_angles(q, point, self.config.head))
        if not (math.isfinite(pan) and math.isfinite(tilt)):  # point at the camera itself: keep the head
            pan, tilt = float(q[3]), float(q[4])
        options = [pan + 2.0 * math.pi * n for n in (-1, 0, 1)]
        reachable = [p for p in options if lim.pan_min <= p <= lim.pan_max]
        if reachable:
            pan = min(reachable, key=lambda p: abs(p - float(q[3])))
        return pan, tilt, bool(reachable)

    @staticmethod
    def map_to_base(q: np.ndarray, dx: float, dy: float) -> tuple[float, float]:
        """Rotate a map-frame vector by -theta into the base frame."""
        c, s = math.cos(q[2]), math.sin(q[2])
        return c * dx + s * dy, -s * dx + c * dy

    def drive_to(self, q: np.ndarray, goal_xy: np.ndarray, goal_theta: float | None) -> tuple[float, float, float]:
        """Proportional holonomic twist toward goal_xy (and goal_theta, by the shorter turn), in the base frame."""
        bx, by = self.map_to_base(q, float(goal_xy[0] - q[0]), float(goal_xy[1] - q[1]))
        wz = 0.0 if goal_theta is None else self.ex.yaw_gain * float(wrap_angle(goal_theta - q[2]))
        return self.ex.base_gain * bx, self.ex.base_gain * by, wz


class TrackExecutor(Executor):
    """Track: head look-at the estimate; the base turns / drives only when the head alone cannot keep up.

    The base turns toward the target while no pan angle within the limits reaches it (until the
    bearing is within yaw_tolerance), and drives radially while the horizontal distance differs from
    track_distance by more than track_distance_tolerance (until within goal_tolerance).
    Status: "running" while the target is seen; "failed" once it has been missing for more than
    look_duration_s (counted from the last detection, or from the start). Track never succeeds.
    """

    action = Action.TRACK

    def _on_start(self, inp: ExecutorInput) -> None:
        self._last_seen = self._t0
        self._turning = False
        self._driving = False

    def _step(self, inp: ExecutorInput) -> tuple[Command, ExecutorStatus]:
        ex = self.ex
        q, est = inp.q, inp.estimate
        if inp.features.target:
            self._last_seen = inp.t
        pan, tilt, reachable = self.head_goal(q, est)

        bx, by = self.map_to_base(q, float(est[0] - q[0]), float(est[1] - q[1]))
        bearing = math.atan2(by, bx)
        distance = math.hypot(bx, by)

        if not reachable:
            self._turning = True
        elif self._turning and abs(bearing) < ex.yaw_tolerance:
            self._turning = False
        error = distance - ex.track_distance
        if abs(error) > ex.track_distance_tolerance:
            self._driving = True
        elif self._driving and abs(error) < ex.goal_tolerance:
            self._driving = False

        wz = ex.yaw_gain * bearing if self._turning else 0.0
        vx = vy = 0.0
        if self._driving and distance > 0.0:
            vx, vy = ex.base_gain * error * bx / distance, ex.base_gain * error * by / distance
        status: ExecutorStatus = "failed" if inp.t - self._last_seen > ex.look_duration_s else "running"
        return Command(vx=vx, vy=vy, wz=wz, pan=pan, tilt=tilt), status


class ActiveMoveExecutor(Executor):
    """ActiveMove: drive to q*[:3] (holonomic), head on the estimate on the way, then look (paper 3.3.2).

    The goal is inp.q_star (followed if it changes; the current pose when none was given, which makes
    the action a look in place). Arrival: within goal_tolerance and yaw_tolerance; then the base stops
    and the head takes q*'s pan/tilt for look_duration_s. "succeeded" after success_frames consecutive
    target detections; "failed" when the look ends without that, or after action_timeout_s.
    """

    action = Action.ACTIVE_MOVE

    def _on_start(self, inp: ExecutorInput) -> None:
        self._goal = (inp.q_star if inp.q_star is not None else inp.q).copy()
        self._looking_since: float | None = None

    @property
    def phase(self) -> Literal["moving", "looking"]:
        return "moving" if self._looking_since is None else "looking"

    def _step(self, inp: ExecutorInput) -> tuple[Command, ExecutorStatus]:
        ex = self.ex
        q = inp.q
        if inp.q_star is not None:
            self._goal = inp.q_star.copy()
        goal = self._goal
        dist = math.hypot(goal[0] - q[0], goal[1] - q[1])
        yaw_err = abs(float(wrap_angle(goal[2] - q[2])))
        arrived = dist <= ex.goal_tolerance and yaw_err <= ex.yaw_tolerance
        if self._looking_since is None and arrived:
            self._looking_since = inp.t
        elif self._looking_since is not None and dist > 2.0 * ex.goal_tolerance:
            self._looking_since = None  # the goal moved away: drive again

        if self._consecutive >= ex.success_frames:
            status: ExecutorStatus = "succeeded"
        elif self.elapsed(inp.t) > ex.action_timeout_s:
            status = "failed"
        elif self._looking_since is not None and inp.t - self._looking_since > ex.look_duration_s:
            status = "failed"
        else:
            status = "running"

        if self._looking_since is None:
            vx, vy, wz = self.drive_to(q, goal[:2], float(goal[2]))
            pan, tilt, _ = self.head_goal(q, inp.estimate)
        else:
            vx = vy = wz = 0.0
            pan, tilt = float(goal[3]), float(goal[4])
        return Command(vx=vx, vy=vy, wz=wz, pan=pan, tilt=tilt), status


class SearchExecutor(Executor):
    """Search: look for the people who may have taken the target (paper 3.3.2).

    No person known: first the head looks at the estimate for search_look_first_s (after a quick move
    the belief is often right); then the base turns at search_scan_rate (capped by the safety layer's
    yaw limit) with the head at search_scan_tilt (slightly down, so that the floor near the robot is
    in view), the pan sweeping sinusoidally. Once a person is seen (inp.people non-empty; the nearest is
    remembered for the rest of the action and refreshed whenever people are seen): drive to the point at
    search_person_distance from that person on the robot's side, turning to face them, and sweep the
    head around them between floor and table heights. "succeeded" after success_frames consecutive
    target detections, "failed" after action_timeout_s.
    """

    action = Action.SEARCH

    def _on_start(self, inp: ExecutorInput) -> None:
        self._person: np.ndarray | None = None

    @property
    def person(self) -> np.ndarray | None:
        """The person Search is heading for (map frame), or None while scanning."""
        return None if self._person is None else self._person.copy()

    def approach_goal(self, q: np.ndarray, person: np.ndarray, world: WorldMap) -> np.ndarray:
        """Base (x, y) at search_person_distance from the person, on the line toward the robot, inside the world."""
        away = np.array([q[0] - person[0], q[1] - person[1]])
        norm = float(np.hypot(*away))
        if norm < 1e-9:
            away, norm = -np.array([math.cos(q[2]), math.sin(q[2])]), 1.0
        goal = person[:2] + away / norm * self.ex.search_person_distance
        margin = self.config.view_selection.robot_radius
        x0, x1, y0, y1 = world.bounds
        if x1 - x0 > 2 * margin and y1 - y0 > 2 * margin:
            goal = np.array([np.clip(goal[0], x0 + margin, x1 - margin), np.clip(goal[1], y0 + margin, y1 - margin)])
        return goal

    def _step(self, inp: ExecutorInput) -> tuple[Command, ExecutorStatus]:
        ex = tu = self.ex
        q = inp.q
        tau = self.elapsed(inp.t)
        if inp.people.shape[0] > 0:
            d = np.hypot(inp.people[:, 0] - q[0], inp.people[:, 1] - q[1])
            self._person = inp.people[int(np.argmin(d))].copy()

        if self._consecutive >= ex.success_frames:
            status: ExecutorStatus = "succeeded"
        elif tau > ex.action_timeout_s:
            status = "failed"
        else:
            status = "running"

        if self._person is None and tau < ex.search_look_first_s:
            # The belief's own best guess first: a quick move leaves the estimate close to the target.
            pan, tilt, _ = self.head_goal(q, inp.estimate)
            return Command(pan=pan, tilt=tilt), status
        phase = 2.0 * math.pi * (tau - ex.search_look_first_s) / tu.search_sweep_period_s
        if self._person is None:
            pan = tu.search_pan_amplitude * math.sin(phase)
            return Command(wz=ex.search_scan_rate, pan=pan, tilt=ex.search_scan_tilt), status

        person = self._person
        goal = self.approach_goal(q, person, inp.world)
        facing = math.atan2(person[1] - q[1], person[0] - q[0])
        if math.hypot(goal[0] - q[0], goal[1] - q[1]) > ex.goal_tolerance:
            vx, vy, wz = self.drive_to(q, goal, facing)
        else:
            yaw_err = float(wrap_angle(facing - q[2]))
            vx, vy = 0.0, 0.0
            wz = ex.yaw_gain * yaw_err if abs(yaw_err) > ex.yaw_tolerance else 0.0
        # Sweep: rotate the person's position about the robot by alpha, at a height between floor and table.
        alpha = tu.search_person_sweep * math.sin(phase)
        rel = person[:2] - q[:2]
        ca, sa = math.cos(alpha), math.sin(alpha)
        lo, hi = tu.search_floor_height, tu.search_table_height
        z = 0.5 * (lo + hi) + 0.5 * (hi - lo) * math.cos(0.5 * phase)
        look = np.array([q[0] + ca * rel[0] - sa * rel[1], q[1] + sa * rel[0] + ca * rel[1], z])
        pan, tilt, _ = self.head_goal(q, look)
        return Command(vx=vx, vy=vy, wz=wz, pan=pan, tilt=tilt), status


_EXECUTORS: dict[Action, type[Executor]] = {
    Action.TRACK: TrackExecutor,
    Action.SEARCH: SearchExecutor,
    Action.ACTIVE_MOVE: ActiveMoveExecutor,
}


def make_executor(action: Action, config: TrackerConfig) -> Executor:
    """The executor of a high-level action (Track, Search or ActiveMove)."""
    try:
        cls = _EXECUTORS[Action(action)]
    except (ValueError, KeyError):
        raise InvalidInputError(f"executor: unknown action {action!r}") from None
    return cls(config)
