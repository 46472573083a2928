"""FOV-cone sensor model with occlusion-aware visibility (paper eq. 13, eq. 32, fig. 3).

The field of view f(q) is the camera frustum: the pixels of the image (from the intrinsics) between
the ranges ``d_min`` and ``d_max`` along the optical axis. A point inside f(q) is *visible* unless
the segment from the camera centre to it crosses an occluder (a box or a sphere) or, for the
current frame, the measured depth at its pixel is nearer than the point by more than
``occlusion_margin``. The visible set is S2(q) of fig. 3; everything else (outside the frustum or
hidden) is S1(q).

All functions take N points and M camera poses at once. The per-pair test (the frustum's six
planes in the ``map`` frame, then the segment to each occluder that can matter to the pose) is
compiled (:mod:`tracker._visibility`, numba): a pair stops at its first failed plane or occluder
hit, and no (M, N) temporaries are made. The depth image's test of the frame just taken is one
numpy lookup per point.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from . import _visibility
from .config import SensorConfig
from .types import BoxOccluder, CameraIntrinsics, InvalidInputError, Occluder, SphereOccluder

__all__ = [
    "depth_coefficient",
    "frustum_volume",
    "in_fov",
    "occluded",
    "visible",
    "SensorModel",
]

_LOG_2PI = math.log(2.0 * math.pi)


def depth_coefficient(d: np.ndarray | float, cfg: SensorConfig) -> np.ndarray:
    """Depth coefficient xi(d) = 1 / (1 + exp(beta (d - d_max))), eq. 32.

    Args:
        d: distance(s) (m) from the camera centre to the point.
        cfg: sensor section; ``depth_slope`` is beta, ``d_max`` is d_max.

    Returns:
        xi(d) in [0, 1], same shape as ``d`` (0.5 at d = d_max); it multiplies p_d in eq. 13.
    """
    x = cfg.depth_slope * (np.asarray(d, dtype=np.float64) - cfg.d_max)
    return 0.5 * (1.0 - np.tanh(0.5 * x))  # = 1 / (1 + e^x) without overflow


def frustum_volume(intrinsics: CameraIntrinsics, cfg: SensorConfig) -> float:
    """Volume (m^3) of the field of view f(q): the image pyramid between d_min and d_max.

    At optical depth z the image covers (W / fx) z by (H / fy) z metres, so the volume is
    (W / fx) (H / fy) (d_max^3 - d_min^3) / 3.
    """
    area_at_unit_depth = (intrinsics.width / intrinsics.fx) * (intrinsics.height / intrinsics.fy)
    return float(area_at_unit_depth * (cfg.d_max**3 - cfg.d_min**3) / 3.0)


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"points: expected shape (N, 3), got {p.shape}")
    return p


def _as_poses(poses: np.ndarray) -> tuple[np.ndarray, bool]:
    t = np.asarray(poses, dtype=np.float64)
    single = t.ndim == 2
    if single:
        t = t[None]
    if t.ndim != 3 or t.shape[1:] != (4, 4):
        raise InvalidInputError(f"camera poses: expected shape (4, 4) or (M, 4, 4), got {np.shape(poses)}")
    if not np.all(np.isfinite(t)):
        raise InvalidInputError("camera poses: non-finite value in a camera pose")
    return t, single


def _frustum_planes(poses: np.ndarray, intrinsics: CameraIntrinsics, cfg: SensorConfig) -> np.ndarray:
    """(M, 6, 4) planes n.p + b of each pose's field of view, in ``map``.

    With camera axes r_x, r_y, r_z (columns of R) and centre c, the optical coordinates of p are
    x = r_x.(p - c) etc.; for z > 0, 0 <= u < W is fx x + cx z >= 0 and (W - cx) z - fx x > 0, and
    likewise for v; then z >= d_min and z <= d_max. Each condition is a plane n.p - n.c - offset
    (>= or >) 0, in this order (the compiled test of :mod:`tracker._visibility` reads them so).
    """
    k = intrinsics
    planes = np.empty((poses.shape[0], 6, 4))
    _visibility.frustum_planes(poses, k.fx, k.fy, k.cx, k.cy, float(k.width), float(k.height), cfg.d_min, cfg.d_max, planes)
    return planes


def _occluder_arrays(occluders: Sequence[Occluder]) -> tuple[np.ndarray, np.ndarray]:
    """The occluders as (B, 6) boxes (lower, upper) and (S, 4) spheres (centre, radius), in the order
    given within each kind."""
    boxes, spheres = [], []
    for occ in occluders:
        if isinstance(occ, BoxOccluder):
            boxes.append(np.concatenate([occ.lower, occ.upper]))
        elif isinstance(occ, SphereOccluder):
            spheres.append([*np.asarray(occ.center, dtype=np.float64), float(occ.radius)])
        else:
            raise InvalidInputError(f"occluders: unsupported occluder type {type(occ).__name__}")
    return np.array(boxes, dtype=np.float64).reshape(-1, 6), np.array(spheres, dtype=np.float64).reshape(-1, 4)


def in_fov(points: np.ndarray, poses: np.ndarray, intrinsics: CameraIntrinsics, cfg: SensorConfig) -> np.ndarray:
    """Whether points lie in the field of view f(q) of each camera pose (the cone of eq. 13).

    Inside means: the projection falls on the image, 0 <= u < W and 0 <= v < H, and the optical
    depth satisfies d_min <= z <= d_max.

    Args:
        points: (N, 3) points in ``map``.
        poses: (M, 4, 4) or (4, 4) camera poses T_map_camera (optical frame).
        intrinsics: camera intrinsics (they define the 58 x 45 deg frustum of the Xtion).
        cfg: sensor section (d_min, d_max).

    Returns:
        (M, N) bool, or (N,) for a single pose.
    """
    p = _as_points(points)
    t, single = _as_poses(poses)
    mask = _visible(p, t, intrinsics, cfg, (), None)
    return mask[0] if single else mask


def _may_hide_in_view(boxes: np.ndarray, spheres: np.ndarray, poses: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(M, B + S) bool: False where the occluder's bounding box lies wholly outside one side plane
    of the pose's viewing pyramid (or behind the camera); such an occluder cannot hide any point in
    the FOV (:func:`tracker._visibility.may_hide_in_view`)."""
    lo = np.concatenate([boxes[:, :3], spheres[:, :3] - spheres[:, 3:]])
    hi = np.concatenate([boxes[:, 3:], spheres[:, :3] + spheres[:, 3:]])
    k = intrinsics
    out = np.empty((poses.shape[0], lo.shape[0]), dtype=bool)
    _visibility.may_hide_in_view(lo, hi, poses, k.fx, k.fy, k.cx, k.cy, float(k.width), float(k.height), out)
    return out


def occluded(points: np.ndarray, origins: np.ndarray, occluders: Sequence[Occluder]) -> np.ndarray:
    """Whether the segment from each origin to each point crosses an occluder (fig. 3, S1).

    Boxes use the slab test in float64, spheres the segment's closest approach to the centre in
    float32 (errors around 1e-6 m at room scale; :mod:`tracker._visibility`). A point inside an
    occluder counts as occluded (a solid hides what is inside it); a segment that only touches a
    box face does not; a non-finite point is not.

    Args:
        points: (N, 3) points in ``map``.
        origins: (M, 3) or (3,) segment origins (camera centres).
        occluders: boxes and spheres.

    Returns:
        (M, N) bool (also for a single (3,) origin, as M = 1).
    """
    p = _as_points(points)
    o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
    if o.ndim != 2 or o.shape[1] != 3:
        raise InvalidInputError(f"origins: expected shape (M, 3) or (3,), got {np.shape(origins)}")
    if not np.all(np.isfinite(o)):
        raise InvalidInputError("origins: non-finite value")
    boxes, spheres = _occluder_arrays(occluders)
    out = np.empty((o.shape[0], p.shape[0]), dtype=bool)
    pts = np.ascontiguousarray(p.T)
    _visibility.hidden_from(pts, np.ascontiguousarray(o), boxes, spheres, *_visibility.cloud_box(pts), out)
    return out


def _check_depth(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.size == 0:
        raise InvalidInputError(f"depth: expected a non-empty (H, W) image, got shape {d.shape}")
    return d


def _visible(p: np.ndarray, t: np.ndarray, intrinsics: CameraIntrinsics, cfg: SensorConfig,
             occluders: Sequence[Occluder], depth: np.ndarray | None) -> np.ndarray:
    """:func:`visible` on checked arrays: points (N, 3), poses (M, 4, 4); (M, N) bool."""
    boxes, spheres = _occluder_arrays(occluders)
    m, n = t.shape[0], p.shape[0]
    in_view = _may_hide_in_view(boxes, spheres, t, intrinsics) if len(occluders) else np.ones((m, 0), dtype=bool)
    pts = np.ascontiguousarray(p.T)
    mask = np.empty((m, n), dtype=bool)
    _visibility.visible_from(pts, _frustum_planes(t, intrinsics, cfg), np.ascontiguousarray(t[:, :3, 3]), boxes, spheres,
                             in_view, *_visibility.cloud_box(pts), mask)
    if depth is not None:
        d = _check_depth(depth)
        if d.dtype not in (np.float32, np.float64):
            d = d.astype(np.float64)
        h, w = d.shape
        k = intrinsics
        _visibility.depth_unhide(pts, np.ascontiguousarray(t[0, :3, :3]), np.ascontiguousarray(t[0, :3, 3]),
                                 k.fx, k.fy, k.cx, k.cy, w / k.width, h / k.height, d, cfg.occlusion_margin, mask[0])
    return mask


def visible(
    points: np.ndarray,
    poses: np.ndarray,
    intrinsics: CameraIntrinsics,
    cfg: SensorConfig,
    occluders: Sequence[Occluder] = (),
    depth: np.ndarray | None = None,
) -> np.ndarray:
    """Occlusion-aware visible set S2(q) of fig. 3: in the FOV and not hidden.

    Hidden means the camera-to-point segment crosses an occluder, or (single pose with a depth
    image only) the measured depth at the point's pixel is nearer than the point's optical depth
    by more than ``cfg.occlusion_margin``; NaN depth carries no information and hides nothing.
    Per pose, an occluder is tested only when it may lie in the viewing pyramid and may cross a
    segment to the points' bounding box (:mod:`tracker._visibility`).

    Args:
        points: (N, 3) points in ``map``.
        poses: (M, 4, 4) or (4, 4) camera poses.
        intrinsics: camera intrinsics.
        cfg: sensor section.
        occluders: boxes and spheres in ``map``.
        depth: optional (H, W) depth image (m) of the single pose; another resolution than the
            intrinsics' is indexed at the proportionally scaled pixel.

    Returns:
        (M, N) bool, or (N,) for a single pose.
    """
    p = _as_points(points)
    t, single = _as_poses(poses)
    if depth is not None and t.shape[0] != 1:
        raise InvalidInputError(f"depth: a depth image belongs to one pose, got {t.shape[0]} poses")
    mask = _visible(p, t, intrinsics, cfg, tuple(occluders), depth)
    return mask[0] if single else mask


class SensorModel:
    """The target sensor model p(z | x, q) of eq. 13 with the depth coefficient of eq. 32.

    With xi(d) the depth coefficient at the particle's distance d from the camera centre and S2(q)
    the occlusion-aware visible set:

    * miss (no target detection): 1 - p_d xi(d) for x in S2(q), 1 - p_e otherwise;
    * hit z: p_d xi(d) N(z; x, Sigma I) for x in S2(q), p_e / V otherwise.

    Variant: the paper writes p_e for a detection of a target outside the FOV, a probability
    where the in-FOV branch is a density (m^-3). We use the density of a false detection spread
    uniformly over the field of view, p_e / V with V = :func:`frustum_volume`, so that both
    branches have the same unit and the comparison between them does not depend on the unit
    of length. Sigma is ``cfg.detection_variance`` (m^2, isotropic).
    """

    def __init__(self, cfg: SensorConfig) -> None:
        self.cfg = cfg

    def clutter_log_density(self, intrinsics: CameraIntrinsics) -> float:
        """log(p_e / V): log-density of a detection produced by something other than the target."""
        if self.cfg.p_e <= 0.0:
            return -math.inf
        return math.log(self.cfg.p_e) - math.log(frustum_volume(intrinsics, self.cfg))

    def log_likelihood(
        self,
        points: np.ndarray,
        pose: np.ndarray,
        intrinsics: CameraIntrinsics,
        *,
        target_point: np.ndarray | None = None,
        occluders: Sequence[Occluder] = (),
        depth: np.ndarray | None = None,
    ) -> np.ndarray:
        """log p(z | x_i, q) for every particle, eq. 13.

        Args:
            points: (N, 3) particle positions x_i in ``map``.
            pose: (4, 4) camera pose T_map_camera of the frame.
            intrinsics: camera intrinsics.
            target_point: (3,) detected target point z in ``map``, or None for a miss.
            occluders: boxes and spheres hiding the target.
            depth: optional (H, W) depth image of this frame.

        Returns:
            (N,) log-likelihoods (may be -inf where p_d xi(d) = 1 on a miss, never NaN).

        Raises:
            InvalidInputError: malformed or non-finite pose, points or target point.
        """
        p = _as_points(points)
        t, single = _as_poses(pose)
        if not single:
            raise InvalidInputError(f"pose: expected one (4, 4) camera pose, got {np.shape(pose)}")
        z = None
        if target_point is not None:
            z = np.asarray(target_point, dtype=np.float64)
            if z.shape != (3,) or not np.all(np.isfinite(z)):
                raise InvalidInputError(f"target_point: expected 3 finite numbers, got {target_point!r}")
        cfg = self.cfg
        vis = _visible(p, t, intrinsics, cfg, tuple(occluders), depth)[0]
        diff = p - t[0, :3, 3]
        dist = np.sqrt(np.einsum("ni,ni->n", diff, diff))
        pd_xi = cfg.p_d * depth_coefficient(dist, cfg)
        with np.errstate(divide="ignore"):
            if z is None:
                out = np.full(p.shape[0], math.log1p(-cfg.p_e))
                out[vis] = np.log1p(-pd_xi[vis])
                return out
            out = np.full(p.shape[0], self.clutter_log_density(intrinsics))
            sigma = cfg.detection_variance
            r = p[vis] - z
            sq = np.einsum("ni,ni->n", r, r)
            out[vis] = np.log(pd_xi[vis]) - 1.5 * (_LOG_2PI + math.log(sigma)) - 0.5 * sq / sigma
            return out
