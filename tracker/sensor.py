"""FOV-cone sensor model with occlusion-aware visibility (paper eq. 13, eq. 32, fig. 3).

The field of view f(q) is the camera frustum: the pixels of the image (from the intrinsics) between
the ranges ``d_min`` and ``d_max`` along the optical axis. A point inside f(q) is *visible* unless
the segment from the camera centre to it crosses an occluder (a box or a sphere) or, for the
current frame, the measured depth at its pixel is nearer than the point by more than
``occlusion_margin``. The visible set is S2(q) of fig. 3; everything else (outside the frustum or
hidden) is S1(q).

All functions are vectorised over N points and M camera poses; the frustum test is one matrix
product against the six bounding planes of each frustum, expressed in the ``map`` frame, and the
occluder tests run in cache-sized blocks, skipping poses an occluder cannot matter to; a box is
tested as the intersection of at most nine half-spaces (its shadow seen from the camera): the
faces turned towards the camera as one comparison per point, the silhouette planes as one matrix
product per block. For many poses, a pose whose frustum holds the points' bounding box (or misses
it) and an occluder whose shadow misses it are decided without a per-pair test; the decision
keeps a margin far above rounding, so the result is the same as the per-pair test's.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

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


_BLOCK_ELEMENTS = 1 << 14
"""The frustum and occluder tests run on blocks of about this many (pose, point) pairs: their
per-pair temporaries then stay in the CPU cache, several times faster than one pass over all M x N."""


def _homogeneous(points: np.ndarray) -> np.ndarray:
    """(4, N) contiguous homogeneous points (rows x, y, z, 1), the right operand of every plane test."""
    ph = np.empty((4, points.shape[0]))
    ph[:3] = points.T
    ph[3] = 1.0
    return ph


def _cloud_box(ph: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(lower, upper) corners of the bounding box of the points ``ph`` (4, N) (contiguous rows
    reduce fast), or None when there are none or one is not finite."""
    if ph.shape[1] == 0:
        return None
    lo, hi = ph[:3].min(axis=1), ph[:3].max(axis=1)
    return (lo, hi) if np.isfinite(lo.sum() + hi.sum()) else None


def _box_sides(planes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For planes (M, P, 4) and the box [lo, hi]: (M, P) bool "every point of the box is on the
    positive side" and "every point is on the negative side", both by a margin.

    A plane's value over the box ranges between sum_i min(n_i lo_i, n_i hi_i) + b and the same
    with max. Exact for the per-point tests: the margin, a 1e-9 share of the value's scale, is
    orders of magnitude above the rounding of either computation.
    """
    normals = planes[..., :3]
    b = planes[..., 3]
    at_lo, at_hi = normals * lo, normals * hi
    top = np.maximum(at_lo, at_hi).sum(axis=-1) + b
    bottom = np.minimum(at_lo, at_hi).sum(axis=-1) + b
    margin = np.abs(at_lo).sum(axis=-1)
    margin += np.abs(at_hi).sum(axis=-1)
    margin += np.abs(b)
    margin *= _CULL_MARGIN
    return bottom > margin, top < -margin


def _frustum_mask(points: np.ndarray, poses: np.ndarray, intrinsics: CameraIntrinsics, cfg: SensorConfig,
                  ph: np.ndarray | None = None, cloud: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(M, N) bool: inside the image rectangle and d_min <= z <= d_max.

    With camera axes r_x, r_y, r_z (columns of R) and centre c, the optical coordinates of p are
    x = r_x.(p - c) etc.; for z > 0, 0 <= u < W is fx x + cx z >= 0 and (W - cx) z - fx x > 0, and
    likewise for v. Each condition is a plane n.p - n.c - offset (>= or >) 0, so the six planes of
    a block of poses are evaluated with one (6 M_b, 4) x (4, N) product on homogeneous points
    ``ph`` (built here when not given). With the points' bounding box ``cloud``, a pose whose
    frustum holds the whole box is all True and one with the box wholly outside a plane all False,
    without a product (:func:`_box_sides`).
    """
    m, n = poses.shape[0], points.shape[0]
    r = poses[:, :3, :3]
    c = poses[:, :3, 3]
    rx, ry, rz = r[:, :, 0], r[:, :, 1], r[:, :, 2]
    k = intrinsics
    planes = np.empty((m, 6, 4))
    normals = planes[:, :, :3]
    np.multiply(k.fx, rx, out=normals[:, 0])
    normals[:, 0] += k.cx * rz  # u >= 0
    np.multiply(k.width - k.cx, rz, out=normals[:, 1])
    normals[:, 1] -= k.fx * rx  # u < W
    np.multiply(k.fy, ry, out=normals[:, 2])
    normals[:, 2] += k.cy * rz  # v >= 0
    np.multiply(k.height - k.cy, rz, out=normals[:, 3])
    normals[:, 3] -= k.fy * ry  # v < H
    normals[:, 4] = rz  # z >= d_min
    np.negative(rz, out=normals[:, 5])  # z <= d_max
    planes[:, :, 3] = -np.einsum("mki,mi->mk", normals, c)
    planes[:, 4, 3] -= cfg.d_min
    planes[:, 5, 3] += cfg.d_max
    if cloud is not None:
        inner, outer = _box_sides(planes, *cloud)
        all_in, all_out = inner.all(axis=1), outer.any(axis=1)
        rest = np.flatnonzero(~all_in & ~all_out)
        if rest.size < m:
            mask = np.empty((m, n), dtype=bool)
            mask[all_in] = True
            mask[all_out] = False
            if rest.size:
                mask[rest] = _frustum_mask_planes(planes[rest], points, ph)
            return mask
    return _frustum_mask_planes(planes, points, ph)


def _frustum_mask_planes(planes: np.ndarray, points: np.ndarray, ph: np.ndarray | None) -> np.ndarray:
    """(M, N) bool: the six frustum planes (M, 6, 4) of :func:`_frustum_mask` against the points."""
    m, n = planes.shape[0], points.shape[0]
    if ph is None:
        ph = _homogeneous(points)
    mask = np.empty((m, n), dtype=bool)
    rows = max(1, _BLOCK_ELEMENTS // max(n, 1))
    flat = planes.reshape(-1, 4)
    for s0 in range(0, m, rows):
        s1 = min(m, s0 + rows)
        # einsum, not matmul: BLAS threads on these thin products stall badly on a busy machine.
        v = np.einsum("ij,jk->ik", flat[6 * s0:6 * s1], ph).reshape(s1 - s0, 6, n)
        block = mask[s0:s1]
        np.greater_equal(v[:, 0], 0.0, out=block)
        block &= v[:, 1] > 0.0
        block &= v[:, 2] >= 0.0
        block &= v[:, 3] > 0.0
        block &= v[:, 4] >= 0.0
        block &= v[:, 5] >= 0.0
    return mask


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
    mask = _frustum_mask(p, t, intrinsics, cfg)
    return mask[0] if single else mask


def _bounds(occ: Occluder) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(occ, BoxOccluder):
        return occ.lower, occ.upper
    c = np.asarray(occ.center, dtype=np.float64)
    return c - occ.radius, c + occ.radius


def _may_hide_in_view(occ: Occluder, poses: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """(M,) bool: False where the occluder's bounding box lies wholly outside one side plane of
    the pose's viewing pyramid (or behind the camera). Such an occluder cannot hide any point in
    the FOV: the segment from the apex to a point of the (convex) pyramid stays inside it."""
    lo, hi = _bounds(occ)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    pc = np.einsum("mkj,mji->mki", corners[None] - poses[:, None, :3, 3], poses[:, :3, :3])  # (M, 8, 3)
    x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
    k = intrinsics
    uz = k.fx * x + k.cx * z
    vz = k.fy * y + k.cy * z
    outside = (
        np.all(z < 0.0, axis=1)
        | np.all(uz < 0.0, axis=1)
        | np.all(vz < 0.0, axis=1)
        | np.all(uz > k.width * z, axis=1)
        | np.all(vz > k.height * z, axis=1)
    )
    return ~outside


def _block_hits(occ: Occluder, pts: Sequence[np.ndarray], o: np.ndarray) -> np.ndarray:
    """(K, N) bool for K origins (K, 3) against all N points (three (N,) rows whose dtype,
    float32 or float64, sets the arithmetic's precision)."""
    o = o.astype(pts[0].dtype)
    d = [pts[j][None, :] - o[:, j : j + 1] for j in range(3)]
    if isinstance(occ, BoxOccluder):
        lo, hi = occ.lower, occ.upper
        t_enter = t_exit = None
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for j in range(3):
                inv = np.divide(1.0, d[j], dtype=d[j].dtype)
                t1 = (lo[j] - o[:, j : j + 1]) * inv
                t2 = np.multiply(hi[j] - o[:, j : j + 1], inv, out=inv)
                near = np.fmin(t1, t2)  # fmin/fmax skip the NaN of 0 * inf (on a slab plane, parallel)
                far = np.fmax(t1, t2, out=t2)
                if t_enter is None:
                    t_enter, t_exit = near, far
                else:
                    np.fmax(t_enter, near, out=t_enter)
                    np.fmin(t_exit, far, out=t_exit)
        np.maximum(t_enter, 0.0, out=t_enter)
        np.minimum(t_exit, 1.0, out=t_exit)
        return t_enter < t_exit
    # Sphere: closest approach of the segment, t* = clip(f.d / d.d, 0, 1), in place (the
    # temporaries are the block's size, each written once).
    c = np.asarray(occ.center, dtype=o.dtype)
    f = [c[j] - o[:, j : j + 1] for j in range(3)]
    dd = np.multiply(d[0], d[0])
    tmp = np.multiply(d[1], d[1])
    dd += tmp
    dd += np.multiply(d[2], d[2], out=tmp)
    fd = np.multiply(f[0], d[0])
    fd += np.multiply(f[1], d[1], out=tmp)
    fd += np.multiply(f[2], d[2], out=tmp)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.divide(fd, dd, out=fd)
    t[~(dd > 0.0)] = 0.0
    np.clip(t, 0.0, 1.0, out=t)
    dist2 = dd  # reused: (f_j - t d_j)^2 summed over j
    for j in range(3):
        e = np.multiply(t, d[j], out=tmp)
        np.subtract(f[j], e, out=e)
        if j == 0:
            np.multiply(e, e, out=dist2)
        else:
            dist2 += np.multiply(e, e, out=e)
    return dist2 < o.dtype.type(float(occ.radius) ** 2)


_PLANE_EPS = 1e-9
"""An origin this close (m) to a box's face plane sees that face edge-on: the box falls back to the
slab test for it."""

_SPHERE_CULL_MIN_POSES = 4
"""Spheres are culled by their bounding box's shadow from this many poses on; for fewer, working
out the culling costs more than the test it saves (2,000 points)."""

_CULL_MIN_POSES = 4
"""The frustum test culls poses by the points' bounding box from this many poses on (the view
selection's candidates); for the frame's one pose the plain test is as fast."""

_CULL_MARGIN = 1e-9
"""Relative margin of the plane culling: a plane must leave the points' bounding box by this share
of its value's scale, orders of magnitude above the rounding of the per-pair test."""

_SPHERE_CULL_PAD = 1e-2
"""A sphere is culled with its bounding box grown by this much (m) plus 1e-4 of the coordinates'
size: far more than the float32 closest-approach test's error (about 1e-6 m at room scale)."""


def _edge_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The 12 edges of a box as which corner their end points take (True: upper, per axis) and the
    indices of their two adjacent faces in the order +x +y +z -x -y -z; the edge of axis c runs
    from lower[c] to upper[c]."""
    e1, e2, fa, fb = [], [], [], []
    for c in range(3):
        a, b = [j for j in range(3) if j != c]
        for ia, ua in ((a, True), (a + 3, False)):
            for ib, ub in ((b, True), (b + 3, False)):
                p = [False, False, False]
                p[a], p[b] = ua, ub
                q = list(p)
                q[c] = True
                e1.append(p)
                e2.append(q)
                fa.append(ia)
                fb.append(ib)
    return np.array(e1), np.array(e2), np.array(fa), np.array(fb)


_EDGE_UPPER_1, _EDGE_UPPER_2, _EDGE_FACE_A, _EDGE_FACE_B = _edge_tables()


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The 12 edges of a box: end points (12, 3) x 2 and the indices of their two adjacent faces
    in the order +x +y +z -x -y -z."""
    return np.where(_EDGE_UPPER_1, hi, lo), np.where(_EDGE_UPPER_2, hi, lo), _EDGE_FACE_A, _EDGE_FACE_B


class _Shadow(NamedTuple):
    """The shadow half-spaces of a box for M origins (see :func:`_box_shadow_planes`)."""

    planes: np.ndarray
    """(M, 9, 4): slots 0-2 the faces turned towards the origin, 3-8 the silhouette planes."""
    inside: np.ndarray
    """(M,) the origin is inside the box (it hides everything)."""
    degenerate: np.ndarray
    """(M,) the origin lies on a face plane (the slab test decides)."""
    face_code: np.ndarray
    """(M,) int: per axis 0 (neither face turned towards o), 1 (the upper one) or 2 (the lower one),
    as sum code_a 3^a: the per-point face test that applies."""
    silhouettes: np.ndarray
    """(M,) int: how many of slots 3-8 hold a silhouette plane (the rest are always positive)."""


def _box_shadow_planes(lo: np.ndarray, hi: np.ndarray, origins: np.ndarray) -> _Shadow:
    """Half-spaces whose intersection is the set of points a box [lo, hi] hides from each origin.

    Seen from an origin o outside the box, the segment o -> p crosses the box exactly when p lies
    strictly inside the cone from o over the box (bounded by the planes through o and the
    silhouette edges: edges between a face turned towards o and one turned away) and strictly
    beyond every face turned towards o (the segment has then entered the box). That is at most
    3 + 6 planes per origin; unused slots hold the always-positive plane (0, 0, 0, 1). A face
    plane is a comparison of one coordinate (p_a < hi_a, or p_a > lo_a), made per point
    (:func:`_face_masks`); the silhouette planes are evaluated for all pairs by one matrix product.
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    o = origins
    m = o.shape[0]
    planes = np.zeros((m, 9, 4))
    planes[:, :, 3] = 1.0
    above = o > hi  # (M, 3): the +axis face is turned towards o
    below = o < lo  # the -axis face is turned towards o
    degenerate = np.any((np.abs(o - hi) < _PLANE_EPS) | (np.abs(o - lo) < _PLANE_EPS), axis=1)
    inside = np.all(~above & ~below, axis=1) & ~degenerate
    for a in range(3):
        # Beyond the face turned towards o: p_a < hi_a (o above) or p_a > lo_a (o below).
        planes[above[:, a], a, a] = -1.0
        planes[above[:, a], a, 3] = hi[a]
        planes[below[:, a], a, a] = 1.0
        planes[below[:, a], a, 3] = -lo[a]
    face_code = (above + 2 * below) @ np.array([1, 3, 9])
    e1, e2, fa, fb = _box_edges(lo, hi)
    toward = np.concatenate([above, below], axis=1)  # (M, 6): faces +x +y +z -x -y -z
    sil = toward[:, fa] ^ toward[:, fb]  # (M, 12): exactly one adjacent face turned towards o
    r1 = e1[None] - o[:, None]  # (M, 12, 3)
    r2 = e2[None] - o[:, None]
    n = np.stack(
        [
            r1[..., 1] * r2[..., 2] - r1[..., 2] * r2[..., 1],
            r1[..., 2] * r2[..., 0] - r1[..., 0] * r2[..., 2],
            r1[..., 0] * r2[..., 1] - r1[..., 1] * r2[..., 0],
        ],
        axis=-1,
    )
    to_centre = 0.5 * (lo + hi) - o  # orient each plane so that the box is on its positive side
    n *= np.where(np.einsum("mei,mi->me", n, to_centre) < 0.0, -1.0, 1.0)[..., None]
    count = np.cumsum(sil, axis=1)
    rows, edges = np.nonzero(sil)
    slots = 3 + (count - 1)[rows, edges]  # a box has at most 6 silhouette edges
    planes[rows, slots, :3] = n[rows, edges]
    planes[rows, slots, 3] = -np.einsum("ki,ki->k", n[rows, edges], o[rows])
    return _Shadow(planes, inside, degenerate, face_code, count[:, -1])


def _separated(shadow: _Shadow, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(M,) bool: some shadow plane leaves the whole box [lo, hi] (the points' bounding box) on its
    outer side, by a margin (:func:`_box_sides`), so the occluder hides none of the points from
    that origin."""
    outside = _box_sides(shadow.planes, lo, hi)[1].any(axis=1)
    return outside & ~shadow.inside & ~shadow.degenerate


def _face_masks(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, codes: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """(27, N) bool, the rows of ``codes`` filled: p_a < hi_a for each axis whose upper face is
    turned towards the origin (code_a 1), p_a > lo_a where the lower one is (code_a 2), and a
    finite point. That is the face planes' test: n.p + b = hi_a - p_a (or p_a - lo_a) exactly,
    the other terms being zeros, so it is > 0 exactly when the comparison holds."""
    n = p.shape[0]
    out = np.empty((27, n), dtype=bool)
    below_hi = p < hi  # (N, 3)
    above_lo = p > lo
    for code in np.unique(codes):
        row = out[code]
        row[:] = finite
        c = int(code)
        for a in range(3):
            side = c % 3
            c //= 3
            if side == 1:
                row &= below_hi[:, a]
            elif side == 2:
                row &= above_lo[:, a]
    return out


def _plane_hits(planes: np.ndarray, ph: np.ndarray) -> np.ndarray:
    """(K, N) bool: n.p + b > 0 for all the planes (K, P, 4) of each row, points ph (4, N)."""
    k, n_planes = planes.shape[:2]
    # einsum, not matmul: BLAS threads on these thin products stall badly on a busy machine.
    v = np.einsum("ij,jk->ik", planes.reshape(-1, 4), ph).reshape(k, n_planes, ph.shape[1])
    hit = v[:, 0] > 0.0
    for j in range(1, n_planes):
        hit &= v[:, j] > 0.0
    return hit


def _box_hits(shadow: _Shadow, faces: np.ndarray, rows: np.ndarray | slice, ph: np.ndarray) -> np.ndarray:
    """(K, N) bool for the origins ``rows`` outside the box: beyond its faces (per point, ``faces``
    of :func:`_face_masks`) and inside the silhouette cone (per pair, only the filled slots)."""
    codes = shadow.face_code[rows]
    k = int(shadow.silhouettes[rows].max())
    hit = _plane_hits(shadow.planes[rows, 3 : 3 + k], ph) if k else np.ones((codes.shape[0], ph.shape[1]), dtype=bool)
    if codes.shape[0] and np.all(codes == codes[0]):
        hit &= faces[codes[0]]
    else:
        hit &= faces[codes]
    return hit


def _hidden(p: np.ndarray, origins: np.ndarray, occluders: Sequence[Occluder], candidates: np.ndarray | None,
            relevant: Sequence[np.ndarray] | None, ph: np.ndarray | None = None,
            cloud: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(M, N) bool: the segment origin_m -> p_n crosses an occluder.

    Blockwise over the origins. Boxes: the shadow half-spaces of :func:`_box_shadow_planes`
    (float64), with the slab test for an origin on a face plane; spheres: closest approach of the
    segment in float32 (errors around 1e-6 m at room scale). Only the pairs of origins holding a
    candidate pair (``candidates``, e.g. the FOV mask) are tested, per occluder only the origins
    where it is ``relevant`` and where no shadow plane of its bounding box leaves all the points
    outside (:func:`_separated`: a wall behind the particles, furniture off to the side); other
    pairs are reported not hidden.
    """
    m, n = origins.shape[0], p.shape[0]
    hit = np.zeros((m, n), dtype=bool)
    if m == 0 or n == 0:
        return hit
    for occ in occluders:
        if not isinstance(occ, (BoxOccluder, SphereOccluder)):
            raise InvalidInputError(f"occluders: unsupported occluder type {type(occ).__name__}")
    if ph is None:
        ph = _homogeneous(p)
    if cloud is None:
        cloud = _cloud_box(ph)
    finite = np.ones(n, dtype=bool) if cloud is not None else np.isfinite(p).all(axis=1)
    p_lo, p_hi = cloud if cloud is not None else (None, None)
    wanted = np.ones(m, dtype=bool) if candidates is None else candidates.any(axis=1)
    tests = []
    for i, occ in enumerate(occluders):
        rel = wanted if relevant is None else wanted & relevant[i]
        if not rel.any():
            continue
        if isinstance(occ, BoxOccluder):
            shadow = _box_shadow_planes(occ.lower, occ.upper, origins)
        elif m >= _SPHERE_CULL_MIN_POSES:  # culled with its (padded) bounding box, tested exactly
            lo, hi = _bounds(occ)
            pad = _SPHERE_CULL_PAD + 1e-4 * float(np.abs(hi).max())
            shadow = _box_shadow_planes(lo - pad, hi + pad, origins)
        else:
            shadow = None
        if p_lo is not None and shadow is not None:
            rel = rel & ~_separated(shadow, p_lo, p_hi)
            if not rel.any():
                continue
        tests.append((occ, shadow, rel))
    if not tests:
        return hit
    pts64 = [np.ascontiguousarray(p[:, j]) for j in range(3)]
    pts32 = [a.astype(np.float32) for a in pts64] if any(isinstance(t[0], SphereOccluder) for t in tests) else None
    faces = {}
    rows = max(1, _BLOCK_ELEMENTS // n)
    for s in range(0, m, rows):
        e = min(m, s + rows)
        block = hit[s:e]
        for i, (occ, shadow, rel) in enumerate(tests):
            idx = s + np.flatnonzero(rel[s:e])
            if not idx.size:
                continue
            if isinstance(occ, BoxOccluder):
                plain = idx[~shadow.inside[idx] & ~shadow.degenerate[idx]]
                if plain.size:
                    if i not in faces:
                        faces[i] = _face_masks(p, occ.lower, occ.upper, shadow.face_code[rel & ~shadow.inside], finite)
                    if plain.size == e - s:
                        block |= _box_hits(shadow, faces[i], slice(s, e), ph)
                    else:
                        block[plain - s] |= _box_hits(shadow, faces[i], plain, ph)
                block[idx[shadow.inside[idx]] - s] = True
                idx = idx[shadow.degenerate[idx]]
                if not idx.size:
                    continue
            pts = pts64 if isinstance(occ, BoxOccluder) else pts32  # the box fallback needs float64 on a face plane
            if idx.size == e - s:
                block |= _block_hits(occ, pts, origins[s:e])
            else:
                block[idx - s] |= _block_hits(occ, pts, origins[idx])
    return hit


def occluded(points: np.ndarray, origins: np.ndarray, occluders: Sequence[Occluder]) -> np.ndarray:
    """Whether the segment from each origin to each point crosses an occluder (fig. 3, S1).

    Boxes use their shadow half-spaces (equivalent to the slab test, which remains the fallback
    for an origin on a face plane), spheres the segment's closest approach to the centre. A
    point inside an occluder counts as occluded (a solid hides what is inside it); a segment
    that only touches a box face does not.

    Args:
        points: (N, 3) points in ``map``.
        origins: (M, 3) or (3,) segment origins (camera centres).
        occluders: boxes and spheres; a Python loop over them (they are few), vectorised over
            M x N in cache-sized blocks (boxes in float64, spheres in float32 with errors
            around 1e-6 m at room scale).

    Returns:
        (M, N) bool (also for a single (3,) origin, as M = 1).
    """
    p = _as_points(points)
    o = np.atleast_2d(np.asarray(origins, dtype=np.float64))
    if o.ndim != 2 or o.shape[1] != 3:
        raise InvalidInputError(f"origins: expected shape (M, 3) or (3,), got {np.shape(origins)}")
    if not np.all(np.isfinite(o)):
        raise InvalidInputError("origins: non-finite value")
    return _hidden(p, o, tuple(occluders), None, None)


def _check_depth(depth: np.ndarray) -> np.ndarray:
    d = np.asarray(depth)
    if d.ndim != 2 or d.size == 0:
        raise InvalidInputError(f"depth: expected a non-empty (H, W) image, got shape {d.shape}")
    return d


def _depth_hidden(points: np.ndarray, pose: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
                  cfg: SensorConfig) -> np.ndarray:
    """(N,) bool: the depth at the point's pixel is nearer by > margin; meaningful for the points
    in the frustum only (the caller masks the rest; their pixel is clipped into the image).

    Computed for every point rather than gathered for the candidates: the product row for a point
    is the same either way, and a gather of the points costs more than the rows it would save.
    A depth image of another size than the intrinsics is indexed at the proportionally scaled pixel.
    NaN, inf or non-positive depth means no information (not hidden).
    """
    r = pose[:3, :3]
    c = pose[:3, 3]
    pc = (points - c) @ r  # optical coordinates, (N, 3)
    z = pc[:, 2]
    h, w = depth.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * pc[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * pc[:, 1] / z + intrinsics.cy
        col = np.clip((u * (w / intrinsics.width)).astype(np.int64), 0, w - 1)
        row = np.clip((v * (h / intrinsics.height)).astype(np.int64), 0, h - 1)
        measured = depth[row, col].astype(np.float64)
        return np.isfinite(measured) & (measured > 0.0) & (measured < z - cfg.occlusion_margin)


def _visible(p: np.ndarray, t: np.ndarray, intrinsics: CameraIntrinsics, cfg: SensorConfig,
             occluders: tuple[Occluder, ...], depth: np.ndarray | None) -> np.ndarray:
    """:func:`visible` on checked arrays: points (N, 3), poses (M, 4, 4); (M, N) bool."""
    ph = _homogeneous(p)
    cloud = _cloud_box(ph) if occluders or t.shape[0] >= _CULL_MIN_POSES else None
    mask = _frustum_mask(p, t, intrinsics, cfg, ph, cloud if t.shape[0] >= _CULL_MIN_POSES else None)
    if occluders and mask.any():
        relevant = [_may_hide_in_view(occ, t, intrinsics) for occ in occluders]
        mask &= ~_hidden(p, t[:, :3, 3], occluders, mask, relevant, ph, cloud)
    if depth is not None:
        d = _check_depth(depth)
        if mask.any():
            mask[0] &= ~_depth_hidden(p, t[0], d, intrinsics, cfg)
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
    The occluder test runs blockwise, skipping the poses with no point inside the frustum and,
    per occluder, the poses whose viewing pyramid it lies wholly outside or whose shadow misses
    the points' bounding box.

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
