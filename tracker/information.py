"""Entropy of the particle belief and the information gain of a view, eq. 14-17.

The entropy of the weighted particle set is H = -sum_i w_i log w_i (eq. 15). Splitting the
particles into the set a view q would see, S(q), and the rest (eq. 16), the information gain of
the view is the entropy carried by the particles it would see (eq. 17):

    IG(q) = -sum_{i in S(q)} w_i log w_i,

written with the sign that makes it a gain (>= 0; the paper's eq. 17 carries the opposite sign
together with the expectation's minus). S(q) is the occlusion-aware visible set of
:func:`tracker.sensor.visible`. With ``weighting="depth"`` each term is also multiplied by the
depth coefficient xi(d) of eq. 32, the chance that the target would actually be recognised there.
"""

from __future__ import annotations

from typing import Literal, Sequence

import numpy as np

from .config import SensorConfig, TrackerConfig
from .kinematics import camera_poses, look_at_angles
from .sensor import depth_coefficient, visible
from .types import Action, CameraIntrinsics, InvalidInputError, Occluder

__all__ = ["entropy", "entropy_terms", "information_gain", "visible_mass", "in_view_share", "action_information_gain"]

_PAIRS_PER_CHUNK = 1 << 19
"""Candidate poses are scored in chunks of about this many (pose, particle) pairs, which bounds
the temporaries at tens of MB whatever N and M are (100,000 particles x 256 poses)."""


def _chunks(m: int, n: int):
    step = max(1, _PAIRS_PER_CHUNK // max(n, 1))
    for i in range(0, m, step):
        yield slice(i, min(i + step, m))


def entropy_terms(weights: np.ndarray) -> np.ndarray:
    """Per-particle terms -w_i log w_i (0 where w_i = 0)."""
    w = np.asarray(weights, dtype=np.float64)
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise InvalidInputError("weights: must be finite and non-negative")
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w > 0.0, -w * np.log(np.where(w > 0.0, w, 1.0)), 0.0)


def entropy(weights: np.ndarray) -> float:
    """Shannon entropy of normalised particle weights, eq. 15: -sum_i w_i log w_i (nats)."""
    return float(entropy_terms(weights).sum())


def _belief_arrays(belief) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(belief.positions, dtype=np.float64), np.asarray(belief.weights(), dtype=np.float64)


def information_gain(
    belief,
    poses: np.ndarray,
    intrinsics: CameraIntrinsics,
    sensor_cfg: SensorConfig,
    occluders: Sequence[Occluder] = (),
    *,
    weighting: Literal["none", "depth"] = "none",
) -> np.ndarray:
    """IG(q) = -sum_{i in S(q)} w_i log w_i for M candidate camera poses, eq. 16-17.

    One vectorised pass over all poses (in chunks of about ``_PAIRS_PER_CHUNK`` pose-particle
    pairs, a single chunk for 256 poses x 2,000 particles).

    Args:
        belief: a :class:`tracker.particles.ParticleBelief` (positions and weights).
        poses: (M, 4, 4) camera poses of the candidate configurations (or one (4, 4) pose).
        intrinsics: camera intrinsics.
        sensor_cfg: sensor section (FOV depth range, eq. 32 slope).
        occluders: boxes and spheres hiding particles from a view.
        weighting: ``"none"`` for eq. 17 as written; ``"depth"`` to weight each term by xi(d).

    Returns:
        (M,) information gains (nats), or a 0-d array for a single pose.
    """
    x, w = _belief_arrays(belief)
    h = entropy_terms(w)
    if weighting not in ("none", "depth"):
        raise InvalidInputError(f"weighting: {weighting!r} is not one of ['none', 'depth']")
    p = np.asarray(poses, dtype=np.float64)
    single = p.ndim == 2
    p = p[None] if single else p
    out = np.empty(p.shape[0])
    for sl in _chunks(p.shape[0], x.shape[0]):
        vis = visible(x, p[sl], intrinsics, sensor_cfg, occluders)
        if weighting == "none":
            # einsum, not matmul: a threaded BLAS gemv stalls badly on a busy machine.
            out[sl] = np.einsum("mn,n->m", vis, h)
        else:
            d = np.linalg.norm(x[None, :, :] - p[sl, None, :3, 3], axis=-1)
            out[sl] = np.einsum("mn,n->m", vis * depth_coefficient(d, sensor_cfg), h)
    return out[0] if single else out


def visible_mass(belief, poses: np.ndarray, intrinsics: CameraIntrinsics, sensor_cfg: SensorConfig, occluders: Sequence[Occluder] = ()) -> np.ndarray:
    """Sum of the weights of the particles each view would see: (M,) in [0, 1] (or 0-d for one pose)."""
    x, w = _belief_arrays(belief)
    p = np.asarray(poses, dtype=np.float64)
    single = p.ndim == 2
    p = p[None] if single else p
    out = np.empty(p.shape[0])
    for sl in _chunks(p.shape[0], x.shape[0]):
        out[sl] = np.einsum("mn,n->m", visible(x, p[sl], intrinsics, sensor_cfg, occluders), w)
    return out[0] if single else out


def in_view_share(belief, pose: np.ndarray, intrinsics: CameraIntrinsics, sensor_cfg: SensorConfig,
                  occluders: Sequence[Occluder] = (), *, depth: np.ndarray | None = None) -> float:
    """Share of the belief the current view sees: eq. 13's f(q), occlusion aware, with the depth image.

    The single-pose counterpart of :func:`visible_mass`, for the frame just taken: its depth image
    also hides the particles behind what it measured (:func:`tracker.sensor.visible`).
    """
    x, w = _belief_arrays(belief)
    return float(np.sum(w[visible(x, pose, intrinsics, sensor_cfg, occluders, depth=depth)]))


def action_information_gain(
    belief,
    q: np.ndarray,
    estimate: np.ndarray,
    *,
    q_star: np.ndarray | None,
    people: np.ndarray,
    intrinsics: CameraIntrinsics,
    occluders: Sequence[Occluder],
    config: TrackerConfig,
) -> np.ndarray:
    """IG (eq. 17) of the view each high-level action leads to, indexed by :class:`Action`.

    Track looks at the estimate from here; ActiveMove is q* (here when there is none); Search looks
    at the nearest known person at table height, or, with nobody known, turns the base by
    ``agent.search_view_turn``. Head angles are held within the joint limits.

    Returns:
        (3,) information gains (nats).
    """
    views = np.repeat(np.asarray(q, dtype=np.float64)[None], 3, axis=0)
    views[Action.TRACK, 3:5] = look_at_angles(q, estimate, config.head)
    if q_star is not None:
        views[Action.ACTIVE_MOVE] = q_star
    if len(people):
        nearest = people[np.argmin(np.hypot(people[:, 0] - q[0], people[:, 1] - q[1]))]
        look_z = config.executor.search_table_height
        views[Action.SEARCH, 3:5] = look_at_angles(q, np.array([nearest[0], nearest[1], look_z]), config.head)
    else:
        views[Action.SEARCH, 2] += config.agent.search_view_turn
    lim = config.limits
    views[:, 3] = np.clip(views[:, 3], lim.pan_min, lim.pan_max)
    views[:, 4] = np.clip(views[:, 4], lim.tilt_min, lim.tilt_max)
    return information_gain(belief, camera_poses(views, config.head), intrinsics, config.sensor, occluders)
