"""Action models: what each high-level action is expected to achieve, from the particle belief and the geometry.

At each decision, for each action a of section 3.3.2 (Track, Search, ActiveMove), the views the
action's executor (:mod:`tracker.executors`) will take are laid out from the current
configuration, and every particle is tested against them with the occlusion-aware visible set
S(q) of eq. 16 (:func:`tracker.sensor.visible`):

* ``sight[a, i]``: 1 if a's views see a target at particle i before the action reports its end,
  0 otherwise;
* ``relocate[a] = sum_i w_i sight[a, i]``: the probability that a re-locates a target that is
  where the belief says (eq. 17's visible set weighted by mass instead of entropy);
* ``duration[a]``: the action's expected run time, ``sum_i w_i (sight t_hit + (1 - sight) t_fail)``,
  from the travel time at the base and head speed limits (``config.limits``) and the executors'
  look and time-out durations (:meth:`ActionModels.summary` mixes in, for Search, the carried
  target of a Disappearance);
* ``carried_sight``: for a target carried off by a person (Disappearance), the chance that Search
  finds it: whether the person's spot at table height is visible from Search's approach view
  (None while no person is known).

The views of each action:

* Track keeps the base and looks at the estimate. A particle hidden from that view only by a
  *moving* person counts as seen once the person has crossed the line of sight, after
  ``2 person_radius / v_perp`` seconds (v_perp the person's speed across the camera ray), if that
  is within Track's ``look_duration_s``; a person slower than ``agent.moving_person_speed`` is
  treated like furniture, which does not move away;
* ActiveMove drives to q* and looks with q*'s head angles (no view when there is no q*);
* Search, with a person known, drives to ``search_person_distance`` of them and looks at them;
  with nobody known it looks at the estimate, then turns the base through a full circle with the
  head at ``search_scan_tilt``, one view per horizontal field of view.

The planner (:mod:`tracker.context_pomdp`) uses ``sight`` in its transitions and ``duration`` in
its per-action discounts; the dashboard shows ``relocate`` and ``duration``. The models are laid
out from the configuration of the decision only: deeper steps of the planner's tree reuse them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .config import TrackerConfig
from .kinematics import camera_poses, look_at_angles, wrap_angle
from .people import person_occluders
from .sensor import occluded, visible
from .types import Action, CameraIntrinsics, Context, InvalidInputError, Occluder

__all__ = ["ActionModels", "TakenTargetBelief", "build_action_models", "travel_time", "crossing_time"]

_NUM_ACTIONS = len(Action)
_SPREAD_RINGS = 5
_SPREAD_ANGLES = 16
"""The lattice over the Disappearance spread (:func:`_spread_lattice`): 5 rings of 16 points."""


@dataclass(frozen=True)
class ActionModels:
    """The action models of one decision (see the module docstring).

    Attributes:
        sight: (3, N) 0/1 per action (indexed by :class:`~tracker.types.Action`) and particle.
        hit_time: (3, N) seconds until the action sees particle i (where ``sight`` is 1).
        fail_time: (3,) seconds until the action reports its end without a sighting.
        weights: (N,) the particle weights the sums below use.
        carried_sight: probability that Search finds a target carried by the known person, or None.
        carried_time: seconds until Search sees what the known person carries (when it does).
        spread_sight: (3,) per action, the share of a target taken off by someone unknown that its
            views see: the Disappearance spread (:class:`TakenTargetBelief`, or a fresh
            N(estimate, ``motion.irrecoverable_sigma2`` I) without one).
        spread_time: (3,) the expected duration of each action on that spread target (s).
    """

    sight: np.ndarray
    hit_time: np.ndarray
    fail_time: np.ndarray
    weights: np.ndarray
    carried_sight: float | None = None
    carried_time: float = 0.0
    spread_sight: np.ndarray = field(default_factory=lambda: np.zeros(3))
    spread_time: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def relocate(self) -> np.ndarray:
        """(3,) p(the action re-locates the target | the target is where the belief says)."""
        return self.sight @ self.weights

    @property
    def duration(self) -> np.ndarray:
        """(3,) expected run time (s): t_hit where the action sees the target, t_fail elsewhere."""
        t = np.where(self.sight > 0, self.hit_time, self.fail_time[:, None])
        return t @ self.weights

    def summary(self, context_belief: np.ndarray | None = None) -> np.ndarray:
        """(3, 2) rows (relocate, expected duration in s) per action, for the planner and the dashboard.

        With a context belief, each row mixes in, with the belief's Disappearance share, the case
        the belief calls Disappearance: someone took the target, so it is not where the particles
        say but anywhere in the spread (``spread_sight``), and, if the person is known, Search
        finds what they carry with ``carried_sight`` after ``carried_time``.
        """
        out = np.column_stack([self.relocate, self.duration])
        if context_belief is None:
            return out
        d = float(np.asarray(context_belief, dtype=np.float64)[Context.DISAPPEARANCE])
        taken = np.column_stack([self.spread_sight, self.spread_time])
        if self.carried_sight is not None:
            p = self.carried_sight
            taken[Action.SEARCH] = [p, p * self.carried_time + (1.0 - p) * self.fail_time[Action.SEARCH]]
        return (1.0 - d) * out + d * taken

    def sees_anything(self) -> bool:
        """Whether any action's views see any particle."""
        return bool(np.any(self.sight[:, self.weights > 0] > 0))


def travel_time(q_from: np.ndarray, q_to: np.ndarray, config: TrackerConfig) -> np.ndarray:
    """Seconds to move from ``q_from`` (5,) to each of ``q_to`` (M, 5) at the speed limits.

    The base drives and turns at ``limits.base_linear_velocity`` and ``base_angular_velocity`` and
    the head at ``head_velocity``, all at once: the slowest of the four motions sets the time.
    """
    lim = config.limits
    a = np.asarray(q_from, dtype=np.float64).reshape(5)
    b = np.atleast_2d(np.asarray(q_to, dtype=np.float64))
    drive = np.hypot(b[:, 0] - a[0], b[:, 1] - a[1]) / max(lim.base_linear_velocity, 1e-9)
    turn = np.abs(wrap_angle(b[:, 2] - a[2])) / max(lim.base_angular_velocity, 1e-9)
    head = np.max(np.abs(b[:, 3:5] - a[3:5]), axis=1) / max(lim.head_velocity, 1e-9)
    return np.maximum.reduce([drive, turn, head])


def crossing_time(camera_xy: np.ndarray, people: np.ndarray, radius: float, min_speed: float) -> np.ndarray:
    """(P,) seconds each person takes to clear a line of sight from ``camera_xy`` through them.

    A person of radius r moving at v_perp across the camera ray has left it after 2 r / v_perp;
    slower than ``min_speed`` they are a static occluder (infinite time).

    Args:
        camera_xy: (2,) camera position on the floor plane.
        people: (P, 6) person positions (x, y, z) and velocities (vx, vy, vz).
        radius: person radius (m).
        min_speed: slowest crossing speed of a moving occluder (m/s).
    """
    people = np.asarray(people, dtype=np.float64).reshape(-1, 6)
    ray = people[:, :2] - np.asarray(camera_xy, dtype=np.float64)[:2]
    norm = np.maximum(np.hypot(ray[:, 0], ray[:, 1]), 1e-9)
    v_perp = np.abs(ray[:, 0] * people[:, 4] - ray[:, 1] * people[:, 3]) / norm
    with np.errstate(divide="ignore"):
        return np.where(v_perp >= min_speed, 2.0 * radius / np.maximum(v_perp, 1e-12), np.inf)


def _limit_head(views: np.ndarray, config: TrackerConfig) -> np.ndarray:
    lim = config.limits
    views[:, 3] = np.clip(views[:, 3], lim.pan_min, lim.pan_max)
    views[:, 4] = np.clip(views[:, 4], lim.tilt_min, lim.tilt_max)
    return views


def _scan_views(q: np.ndarray, intrinsics: CameraIntrinsics, config: TrackerConfig) -> np.ndarray:
    """Search's scan with nobody known: one view per horizontal field of view around a full turn."""
    hfov = 2.0 * math.atan(intrinsics.width / (2.0 * intrinsics.fx))
    n = max(1, math.ceil(2.0 * math.pi / hfov))
    views = np.repeat(q[None], n, axis=0)
    views[:, 2] = q[2] + np.arange(n) * (2.0 * math.pi / n)
    views[:, 3] = 0.0
    views[:, 4] = config.executor.search_scan_tilt
    return views


def build_action_models(
    positions: np.ndarray,
    weights: np.ndarray,
    q: np.ndarray,
    estimate: np.ndarray,
    *,
    q_star: np.ndarray | None,
    taker: np.ndarray,
    people: np.ndarray,
    static_occluders: Sequence[Occluder],
    intrinsics: CameraIntrinsics,
    config: TrackerConfig,
    spread: TakenTargetBelief | None = None,
) -> ActionModels:
    """The action models of one decision (see the module docstring).

    Args:
        positions: (N, 3) particle positions in ``map``.
        weights: (N,) normalised particle weights.
        q: (5,) robot configuration.
        estimate: (3,) target estimate.
        q_star: (5,) ActiveMove's goal, or None.
        taker: (P, 3) the person believed to carry the target (at most one; may be empty).
        people: (P, 6) every person seen this frame, position and velocity (may be empty).
        static_occluders: the occluders that stay: world, markers, found occluders (no people).
        intrinsics: camera intrinsics.
        config: the tracker configuration.
        spread: the Disappearance spread with what has been seen of it since the loss; None
            lays a fresh one around the estimate.

    Raises:
        InvalidInputError: arrays of the wrong shape or with non-finite values.
    """
    x = np.asarray(positions, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64).reshape(5)
    people = np.asarray(people, dtype=np.float64).reshape(-1, 6)
    taker = np.asarray(taker, dtype=np.float64).reshape(-1, 3)
    if x.ndim != 2 or x.shape[1] != 3 or w.shape != (len(x),):
        raise InvalidInputError(f"action models: positions (N, 3) and weights (N,) expected, got {x.shape} and {w.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(w)) and np.all(np.isfinite(people)) and np.all(np.isfinite(taker))):
        raise InvalidInputError("action models: particle, weight and person values must be finite")
    ex, agent, head = config.executor, config.agent, config.head
    confirm_s = ex.success_frames / config.camera.perception_rate
    static = tuple(static_occluders)
    estimate = np.asarray(estimate, dtype=np.float64).reshape(3)

    # Track looks at the estimate from here; moving people clear the line of sight in time.
    track_view = q.copy()
    track_view[3:5] = look_at_angles(q, estimate, head)
    track_pose = camera_poses(_limit_head(track_view[None], config), head)
    clear_after = crossing_time(track_pose[0, :2, 3], people, agent.person_radius, agent.moving_person_speed)
    moving = clear_after <= ex.look_duration_s
    boxes = person_occluders(people[:, :3], config.agent)
    standing = tuple(b for b, m in zip(boxes, moving) if not m)
    walking = [(b, t) for b, m, t in zip(boxes, moving, clear_after) if m]
    # ActiveMove drives to q* and looks; the people who are walking will have moved on.
    goal_pose, drive = None, 0.0
    if q_star is not None:
        goal = _limit_head(np.asarray(q_star, dtype=np.float64).reshape(1, 5).copy(), config)
        goal_pose, drive = camera_poses(goal, head), float(travel_time(q, goal, config)[0])
    # Search approaches the person who has it and looks at them, or scans a full turn.
    approach_pose, arrive, spot = None, 0.0, None
    if len(taker):
        person = taker[0]
        away = q[:2] - person[:2]
        dist = max(float(np.hypot(*away)), 1e-9)
        stand = person[:2] + away / dist * min(dist, ex.search_person_distance)
        view = np.array([stand[0], stand[1], math.atan2(-away[1], -away[0]), 0.0, 0.0])
        spot = np.array([person[0], person[1], ex.search_table_height])
        view[3:5] = look_at_angles(view, spot, head)
        view = _limit_head(view[None], config)
        approach_pose, arrive = camera_poses(view, head), float(travel_time(q, view, config)[0])
    scan = _scan_views(q, intrinsics, config)
    scan_pose = camera_poses(scan, head)

    # Every view that sees through the same occluders (the standing people and what stays) in one call:
    # Track's, ActiveMove's and, with nobody known, Search's scan; over the particles and the spread at once.
    shared = [track_pose] + ([goal_pose] if goal_pose is not None else []) + ([scan_pose] if approach_pose is None else [])
    shared_poses = np.concatenate(shared)
    scan_row = 1 + int(goal_pose is not None)
    track_origin = track_pose[0, :3, 3]

    def sights(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sight, hit time) (3, M) of each action for target positions ``points`` (M, 3)."""
        m = len(points)
        sight, hit = np.zeros((_NUM_ACTIONS, m)), np.zeros((_NUM_ACTIONS, m))
        seen = visible(points, shared_poses, intrinsics, config.sensor, static + standing)
        # Track: seen now unless a walking person is in the way; seen once the last of them has crossed.
        track = seen[0]
        blocked_for = np.zeros(m)
        in_way = np.zeros(m, dtype=bool)
        for box, t_clear in walking:
            hidden = track & occluded(points, track_origin, (box,))[0]
            in_way |= hidden
            blocked_for = np.where(hidden, np.maximum(blocked_for, t_clear), blocked_for)
        sight[Action.TRACK] = track
        hit[Action.TRACK] = confirm_s + np.where(in_way, blocked_for, 0.0)
        if goal_pose is not None:
            sight[Action.ACTIVE_MOVE] = seen[1]
            hit[Action.ACTIVE_MOVE] = drive + confirm_s
        if approach_pose is not None:
            sight[Action.SEARCH] = visible(points, approach_pose, intrinsics, config.sensor, static)[0]
            hit[Action.SEARCH] = arrive + ex.search_sweep_period_s / 2.0 + confirm_s
        else:
            scanned = seen[scan_row:]
            first = np.where(scanned.any(axis=0), scanned.argmax(axis=0), 0)
            ahead = track & (hit[Action.TRACK] <= ex.search_look_first_s + confirm_s)
            sight[Action.SEARCH] = scanned.any(axis=0) | ahead
            turn = np.abs(wrap_angle(scan[first, 2] - q[2])) / max(ex.search_scan_rate, 1e-9)
            hit[Action.SEARCH] = np.where(ahead, hit[Action.TRACK], ex.search_look_first_s + turn + confirm_s)
        return sight, hit

    fail = np.array([ex.look_duration_s, ex.action_timeout_s,
                     min(drive + ex.look_duration_s, ex.action_timeout_s) if goal_pose is not None else 0.0])
    lattice, lattice_w = _spread_lattice(estimate, config) if spread is None or spread.points is None else (
        spread.points, spread.weights)
    both, both_hit = sights(np.concatenate([x, lattice]))
    sight, hit = both[:, :len(x)], both_hit[:, :len(x)]
    lattice_sight, lattice_hit = both[:, len(x):], both_hit[:, len(x):]
    carried, carried_time = None, 0.0
    if approach_pose is not None:
        carried = float(visible(spot[None], approach_pose, intrinsics, config.sensor, static)[0, 0])
        carried_time = arrive + ex.search_sweep_period_s / 2.0 + confirm_s
    return ActionModels(sight=sight, hit_time=hit, fail_time=fail, weights=w / max(w.sum(), 1e-300), carried_sight=carried,
                        carried_time=carried_time, spread_sight=lattice_sight @ lattice_w,
                        spread_time=np.where(lattice_sight > 0, lattice_hit, fail[:, None]) @ lattice_w)


class TakenTargetBelief:
    """Where a target taken by someone unknown may be (the Disappearance case with nobody seen).

    A fixed polar lattice over N(last sighting, ``motion.irrecoverable_sigma2`` I)
    (:func:`_spread_lattice`), laid out when the target is lost and weighted by what the camera
    has seen since: each frame, every lattice point the view sees (occlusion aware) without a
    detection is multiplied by 1 - p(theta_Target = 1 | Visible), the negative information of
    eq. 13. A failed look therefore lowers the next decision's hope in the same look. A sighting
    clears it.

    Args:
        config: the tracker configuration (motion, sensor and context sections).
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self._anchor: np.ndarray | None = None
        self.points: np.ndarray | None = None
        self.weights: np.ndarray | None = None

    def update(self, *, seen: bool, anchor: np.ndarray | None, pose: np.ndarray, intrinsics: CameraIntrinsics,
               occluders: Sequence[Occluder]) -> None:
        """Fold in one frame: ``anchor`` is where the target was last seen (None before any sighting)."""
        if seen or anchor is None:
            self._anchor = self.points = self.weights = None
            return
        anchor = np.asarray(anchor, dtype=np.float64)
        if self._anchor is None or not np.array_equal(anchor, self._anchor):
            self._anchor = anchor.copy()
            self.points, self.weights = _spread_lattice(anchor, self.config)
        miss = 1.0 - self.config.context.observation_table[0][Context.VISIBLE]
        looked = visible(self.points, pose, intrinsics, self.config.sensor, occluders)
        w = self.weights * np.where(looked, miss, 1.0)
        self.weights = w / w.sum() if w.sum() > 0.0 else np.full(len(w), 1.0 / len(w))


def _spread_lattice(estimate: np.ndarray, config: TrackerConfig) -> tuple[np.ndarray, np.ndarray]:
    """A fixed polar lattice over N(estimate, irrecoverable_sigma2 I) on the floor plane, with its weights.

    Rings at 0.5, 1, ..., 2.5 sigma, ``_SPREAD_ANGLES`` points each at the estimate's height, each
    point weighted by the Gaussian density times its ring's area (the weights sum to 1).
    """
    sigma = math.sqrt(config.motion.irrecoverable_sigma2)
    radii = sigma * np.arange(1, _SPREAD_RINGS + 1) * 0.5
    angles = np.arange(_SPREAD_ANGLES) * (2.0 * math.pi / _SPREAD_ANGLES)
    r, a = np.meshgrid(radii, angles, indexing="ij")
    points = np.column_stack([estimate[0] + (r * np.cos(a)).ravel(), estimate[1] + (r * np.sin(a)).ravel(),
                              np.full(r.size, estimate[2])])
    w = (r * np.exp(-0.5 * (r / sigma) ** 2)).ravel()
    return points, w / w.sum()
