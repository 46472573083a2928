"""Next sensor configuration q* = argmax_q J(x, q_now, q), eq. 18-21.

J = IG - zeta_travel - zeta_perception (eq. 18) with

* IG(q): entropy of the particles the view would see, eq. 17 (:func:`tracker.information.information_gain`);
* zeta_travel = beta (q - q_now)^T Q (q - q_now), eq. 19, angle differences wrapped to (-pi, pi];
* zeta_perception = gamma (|x - S_d q| - working_distance)^2, eq. 20. Variant: the paper penalises
  |x - S_d q|^2, which pulls the camera onto the target; we penalise the deviation from a preferred
  working distance instead (the camera cannot see closer than d_min). S_d q is the camera centre.

Sampling-based search (section 3.2): candidate base positions around the estimate (at distances in
[d_min + 0.3, base_reach]) and around the robot (within base_reach), the current base re-aimed and
the current configuration itself; the heading faces the estimate and the head looks at it
(look_at_angles), clamped to the joint limits. Bases inside an obstacle inflated by the robot
radius or closer than the radius to the edge of the world are rejected. Then greedy refinement:
refine_iterations rounds of refine_samples perturbations of (x, y, theta) of the best so far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .config import TrackerConfig
from .information import information_gain
from .kinematics import camera_poses, look_at_angles, wrap_angle
from .types import CameraIntrinsics, InvalidInputError, Occluder, WorldMap

__all__ = ["ViewCandidates", "ViewPlanner", "select_view", "base_is_free", "path_is_free", "score_candidates"]


@dataclass
class ViewCandidates:
    """All scored candidate configurations of one view selection.

    Attributes:
        q: (M, 5) configurations (x, y, theta, pan, tilt).
        ig: (M,) information gain, eq. 17.
        travel: (M,) travel cost, eq. 19.
        perception: (M,) perception cost, eq. 20.
        utility: (M,) J = ig - travel - perception, eq. 18.
    """

    q: np.ndarray
    ig: np.ndarray
    travel: np.ndarray
    perception: np.ndarray
    utility: np.ndarray

    def __len__(self) -> int:
        return self.q.shape[0]

    def best(self) -> int:
        """Index of the candidate with the highest utility."""
        return int(np.argmax(self.utility))


def base_is_free(xy: np.ndarray, world: WorldMap, robot_radius: float) -> np.ndarray:
    """(M,) bool: the base at each (x, y) is inside the world bounds shrunk by the robot radius
    and outside every obstacle's footprint inflated by it (a disc against a rectangle)."""
    xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
    x0, x1, y0, y1 = world.bounds
    r = robot_radius
    ok = (xy[:, 0] >= x0 + r) & (xy[:, 0] <= x1 - r) & (xy[:, 1] >= y0 + r) & (xy[:, 1] <= y1 - r)
    ok &= np.all(np.isfinite(xy), axis=1)
    for box in world.obstacles:
        lo, hi = box.lower, box.upper
        dx = np.maximum(np.maximum(lo[0] - xy[:, 0], xy[:, 0] - hi[0]), 0.0)
        dy = np.maximum(np.maximum(lo[1] - xy[:, 1], xy[:, 1] - hi[1]), 0.0)
        ok &= dx * dx + dy * dy > r * r
    return ok


def path_is_free(start_xy: np.ndarray, goal_xy: np.ndarray, world: WorldMap, robot_radius: float) -> np.ndarray:
    """(M,) bool: the straight drive from ``start_xy`` to each goal clears every obstacle.

    Each obstacle's footprint is inflated by the robot radius (to its bounding rectangle, a slight
    over-approximation at the corners) and the segment is slab-tested against it. Obstacles that
    already contain the start are ignored, so a robot touching furniture can still drive away.
    The executors drive straight to their goals, so a view behind furniture is only worth its
    information if this path exists.
    """
    start = np.asarray(start_xy, dtype=np.float64)[:2]
    goal = np.atleast_2d(np.asarray(goal_xy, dtype=np.float64))[:, :2]
    d = goal - start
    ok = np.ones(goal.shape[0], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    for box in world.obstacles:
        lo = box.lower[:2] - robot_radius
        hi = box.upper[:2] + robot_radius
        if np.all(start > lo) and np.all(start < hi):
            continue
        with np.errstate(invalid="ignore"):
            t1 = (lo - start) * inv
            t2 = (hi - start) * inv
        # A zero direction component: inside the slab for all t, or never.
        inside = (start >= lo) & (start <= hi)
        tmin = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        tmax = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        t_enter = np.max(tmin, axis=1)
        t_exit = np.min(tmax, axis=1)
        ok &= ~((t_enter <= t_exit) & (t_exit >= 0.0) & (t_enter <= 1.0))
    return ok


def _reachable(q: np.ndarray, q_now: np.ndarray, world: WorldMap, robot_radius: float) -> np.ndarray:
    return base_is_free(q[:, :2], world, robot_radius) & path_is_free(q_now[:2], q[:, :2], world, robot_radius)


def _aim(base: np.ndarray, estimate: np.ndarray, config: TrackerConfig, *, face: bool = True) -> np.ndarray:
    """(M, 5) configurations: the given bases (M, 3), heading facing the estimate when ``face``,
    head looking at the estimate, pan/tilt clamped to the joint limits."""
    q = np.zeros((base.shape[0], 5))
    q[:, :3] = base
    if face:
        q[:, 2] = np.arctan2(estimate[1] - base[:, 1], estimate[0] - base[:, 0])
    q[:, 2] = wrap_angle(q[:, 2])
    q[:, 3:5] = look_at_angles(q, estimate, config.head)
    lim = config.limits
    q[:, 3] = np.clip(q[:, 3], lim.pan_min, lim.pan_max)
    q[:, 4] = np.clip(q[:, 4], lim.tilt_min, lim.tilt_max)
    return q


def score_candidates(
    q: np.ndarray,
    belief,
    q_now: np.ndarray,
    estimate: np.ndarray,
    occluders: Sequence[Occluder],
    config: TrackerConfig,
    intrinsics: CameraIntrinsics,
) -> ViewCandidates:
    """Score configurations with J = IG - travel - perception (eq. 18-20) in one vectorised pass."""
    vs = config.view_selection
    poses = camera_poses(q, config.head)
    ig = np.atleast_1d(information_gain(belief, poses, intrinsics, config.sensor, occluders))
    dq = q - q_now
    dq[:, 2:5] = wrap_angle(dq[:, 2:5])
    travel = vs.travel_weight * (dq * dq) @ np.asarray(vs.travel_q)
    dist = np.linalg.norm(estimate - poses[:, :3, 3], axis=1)
    perception = vs.perception_weight * (dist - vs.working_distance) ** 2
    return ViewCandidates(q=q, ig=ig, travel=travel, perception=perception, utility=ig - travel - perception)


def _concat(a: ViewCandidates, b: ViewCandidates) -> ViewCandidates:
    return ViewCandidates(*(np.concatenate([getattr(a, k), getattr(b, k)]) for k in ("q", "ig", "travel", "perception", "utility")))


def select_view(
    belief,
    q_now: np.ndarray,
    estimate: np.ndarray,
    world: WorldMap,
    occluders: Sequence[Occluder],
    config: TrackerConfig,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
) -> tuple[np.ndarray, ViewCandidates]:
    """q* = argmax J over sampled configurations plus greedy refinement, eq. 21.

    Args:
        belief: the target's :class:`tracker.particles.ParticleBelief`.
        q_now: (5,) current configuration q_{k-1}.
        estimate: (3,) target estimate x_k.
        world: bounds and static obstacles; obstacles also hide particles.
        occluders: further occluders (estimated, injected by the operator); they hide particles
            but do not block the base. World obstacles repeated here are counted once.
        config: the tracker configuration (view_selection, sensor, limits, head).
        intrinsics: camera intrinsics.
        rng: random generator.

    Returns:
        (q*, candidates): q* (5,) within the joint limits with a free base reachable on a straight
        path (:func:`path_is_free`), and every scored
        candidate (initial and refined). If no sampled base is free, q* is the current
        configuration with its head clamped to the limits.
    """
    q_now = np.asarray(q_now, dtype=np.float64)
    est = np.asarray(estimate, dtype=np.float64)
    if q_now.shape != (5,) or not np.all(np.isfinite(q_now)):
        raise InvalidInputError(f"q_now: expected 5 finite numbers, got {q_now!r}")
    if est.shape != (3,) or not np.all(np.isfinite(est)):
        raise InvalidInputError(f"estimate: expected 3 finite numbers, got {estimate!r}")
    vs = config.view_selection
    lim = config.limits
    all_occ = tuple(world.obstacles) + tuple(o for o in occluders if o not in world.obstacles)
    m = vs.num_candidates

    # Initial samples: around the estimate (annulus) and around the robot (disc), half each.
    n_est = (m + 1) // 2
    n_rob = m - n_est
    r_min = config.sensor.d_min + 0.3
    r_max = max(vs.base_reach, r_min)
    r = np.sqrt(rng.uniform(r_min**2, r_max**2, n_est))
    a = rng.uniform(-math.pi, math.pi, n_est)
    around_est = est[:2] + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    r = vs.base_reach * np.sqrt(rng.random(n_rob))
    a = rng.uniform(-math.pi, math.pi, n_rob)
    around_rob = q_now[:2] + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    bases = np.concatenate([around_est, around_rob, q_now[None, :2]])
    bases = np.concatenate([bases, np.zeros((bases.shape[0], 1))], axis=1)
    q = _aim(bases, est, config)
    current = q_now.copy()[None]
    current[:, 3] = np.clip(current[:, 3], lim.pan_min, lim.pan_max)
    current[:, 4] = np.clip(current[:, 4], lim.tilt_min, lim.tilt_max)
    # The current base with its own heading, head re-aimed, and the current configuration as is.
    q = np.concatenate([q, _aim(q_now[None, :3].copy(), est, config, face=False), current])
    q = q[_reachable(q, q_now, world, vs.robot_radius)]
    if q.shape[0] == 0:
        empty = np.zeros(0)
        return current[0], ViewCandidates(np.zeros((0, 5)), empty, empty, empty, empty)
    cands = score_candidates(q, belief, q_now, est, all_occ, config, intrinsics)

    sigma = np.asarray(vs.refine_sigma)
    for _ in range(vs.refine_iterations):
        best = cands.q[cands.best()]
        base = best[:3] + rng.normal(0.0, 1.0, (vs.refine_samples, 3)) * sigma
        qr = _aim(base, est, config, face=False)
        qr = qr[_reachable(qr, q_now, world, vs.robot_radius)]
        if qr.shape[0]:
            cands = _concat(cands, score_candidates(qr, belief, q_now, est, all_occ, config, intrinsics))
    return cands.q[cands.best()].copy(), cands


class ViewPlanner:
    """The view selection the agent runs at a replanning point; keeps its last result.

    Args:
        config: the tracker configuration.
        world: the static world (bounds and obstacles).
        rng: random generator of the candidate samples.

    Attributes:
        q_star: (5,) the last q* (eq. 21), or None before the first selection.
        candidates: (M, 5) the last selection's scored candidates.
        utility: (M,) their utility J (eq. 18).
    """

    def __init__(self, config: TrackerConfig, world: WorldMap, rng: np.random.Generator) -> None:
        self.config = config
        self.world = world
        self.rng = rng
        self.reset()

    def reset(self) -> None:
        """Forget the last selection."""
        self.q_star: np.ndarray | None = None
        self.candidates = np.zeros((0, 5))
        self.utility = np.zeros(0)

    def select(self, belief, q_now: np.ndarray, estimate: np.ndarray, occluders: Sequence[Occluder],
               intrinsics: CameraIntrinsics) -> np.ndarray:
        """q* by :func:`select_view` for the current belief; also kept as :attr:`q_star`."""
        self.q_star, cands = select_view(belief, q_now, estimate, self.world, occluders, self.config, intrinsics, self.rng)
        self.candidates, self.utility = cands.q, cands.utility
        return self.q_star
