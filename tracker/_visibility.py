"""Compiled per-pair visibility tests behind :func:`tracker.sensor.visible` and ``occluded`` (numba).

Per pose, the whole test of fig. 3 without (M, N) temporaries: the six frustum planes over the
pose's row of points (branch-free, so it vectorises), then, only for the points inside the
frustum, the segment from the camera centre to the point against each occluder that can matter
to the pose. numpy evaluated every plane and every occluder for every pair and wrote each
intermediate to memory.

Exactness: every decision is the per-pair test itself or a comparison that implies it.

* A pose is skipped (no point visible) only when the points' bounding box lies wholly outside
  one of its frustum planes by a relative margin of ``CULL_MARGIN``, far above the rounding of
  the per-pair plane value.
* An occluder is skipped for a pose when its bounding box and the bounding box of the camera
  centre and the points do not overlap (pure comparisons: every segment lies in the latter box),
  or when ``tracker.sensor._may_hide_in_view`` found it wholly outside the pose's viewing pyramid.
* Boxes use the slab test in float64 (a segment that only touches a face does not cross; a point
  inside counts as hidden); spheres the segment's closest approach to the centre in float32, as
  the numpy code before it did (the same rows), their culling box padded far beyond its error.

Compiled on first use and cached next to this file (``cache=True``): the first process after an
install pays the compilation (``python bench/startup.py --cold`` prints it), later ones load it.
"""

from __future__ import annotations

import numba
import numpy as np

CULL_MARGIN = 1e-9
"""Relative margin of the pose culling: a frustum plane must leave the points' bounding box by
this share of its value's scale (orders of magnitude above the rounding of the per-pair value)."""

SPHERE_PAD = 1e-2
"""A sphere is culled with its bounding box grown by this much (m) plus 1e-4 of the coordinates'
size: far more than the float32 closest-approach test's error (about 1e-6 m at room scale)."""


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _slab(lo, hi, d, t0, t1):
    """One axis of the slab test: the parameter interval [t0, t1] cut to the slab between lo and hi
    (relative to the origin) along d; d = 0 keeps the interval when the origin lies strictly
    between the two planes and empties it otherwise. Divisions, not a product with 1 / d: a point
    on a face plane (a particle kept on a wall's face by the world's bounds) then gives t = 1
    exactly, not hidden. Branch-free (selects), so that the loop over points vectorises."""
    ta = lo / d
    tb = hi / d
    near = min(ta, tb)
    far = max(ta, tb)
    between = (lo < 0.0) & (0.0 < hi)
    parallel = d == 0.0
    near = (-np.inf if between else np.inf) if parallel else near
    far = (np.inf if between else -np.inf) if parallel else far
    return max(t0, near), min(t1, far)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _hide(ox, oy, oz, xs, ys, zs, idx, count, boxes, use_b, k_b, spheres, use_s, k_s, scratch, scratch32, hid) -> None:
    """hid[k] = some listed box (use_b[:k_b]) or sphere (use_s[:k_s]) hides the point idx[k] from
    o = (ox, oy, oz), for k < count (points xs, ys, zs; scratch (3, N) float64, scratch32 (3, N)
    float32).

    Boxes (lower boxes[b, 0:3], upper boxes[b, 3:6]): the slab test in float64, the segment enters
    the box with t_enter < t_exit over t in [0, 1]. Spheres (centre spheres[s, 0:3], radius
    spheres[s, 3]): the closest approach in float32 (errors around 1e-6 m at room scale; the numpy
    code before it used float32, and so keeps its rows), at t* = clip(f.d / d.d, 0, 1) with
    f = c - o, nearer than the radius. The points are
    gathered once (d = p - o), then each occluder is one branch-free loop.
    """
    dx, dy, dz = scratch[0], scratch[1], scratch[2]
    for k in range(count):
        i = idx[k]
        dx[k] = xs[i] - ox
        dy[k] = ys[i] - oy
        dz[k] = zs[i] - oz
        hid[k] = False
    for j in range(k_b):
        b = use_b[j]
        lx, ly, lz = boxes[b, 0] - ox, boxes[b, 1] - oy, boxes[b, 2] - oz
        hx, hy, hz = boxes[b, 3] - ox, boxes[b, 4] - oy, boxes[b, 5] - oz
        for k in range(count):
            t0, t1 = _slab(lx, hx, dx[k], 0.0, 1.0)
            t0, t1 = _slab(ly, hy, dy[k], t0, t1)
            t0, t1 = _slab(lz, hz, dz[k], t0, t1)
            hid[k] |= t0 < t1
    if not k_s:
        return
    ex32, ey32, ez32 = scratch32[0], scratch32[1], scratch32[2]
    ox32, oy32, oz32 = np.float32(ox), np.float32(oy), np.float32(oz)
    for k in range(count):
        i = idx[k]
        ex32[k] = np.float32(xs[i]) - ox32
        ey32[k] = np.float32(ys[i]) - oy32
        ez32[k] = np.float32(zs[i]) - oz32
    zero, one = np.float32(0.0), np.float32(1.0)
    for j in range(k_s):
        c = use_s[j]
        fx, fy, fz = np.float32(spheres[c, 0]) - ox32, np.float32(spheres[c, 1]) - oy32, np.float32(spheres[c, 2]) - oz32
        r2 = np.float32(spheres[c, 3] * spheres[c, 3])
        for k in range(count):
            ddx, ddy, ddz = ex32[k], ey32[k], ez32[k]
            dd = ddx * ddx + ddy * ddy + ddz * ddz
            t = (fx * ddx + fy * ddy + fz * ddz) / dd
            t = zero if not dd > zero else min(max(t, zero), one)
            qx, qy, qz = fx - t * ddx, fy - t * ddy, fz - t * ddz
            hid[k] |= qx * qx + qy * qy + qz * qz < r2


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _may_cross(o, lo, hi, occ_lo, occ_hi) -> bool:
    """False when the occluder's box [occ_lo, occ_hi] and the box of o and [lo, hi] do not overlap:
    no segment from o to a point of [lo, hi] can then reach the occluder."""
    for j in range(3):
        if occ_lo[j] > max(o[j], hi[j]) or occ_hi[j] < min(o[j], lo[j]):
            return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _occluders_for(o, lo, hi, boxes, spheres, in_view, m, use_b, use_s):
    """Which boxes and spheres to test for the pose m (``in_view`` (M, B + S): may hide in its view)."""
    nb_ = boxes.shape[0]
    k_b = 0
    for b in range(nb_):
        if in_view[m, b] and _may_cross(o, lo, hi, boxes[b, 0:3], boxes[b, 3:6]):
            use_b[k_b] = b
            k_b += 1
    k_s = 0
    for s in range(spheres.shape[0]):
        c = spheres[s, 0:3]
        pad = spheres[s, 3] + SPHERE_PAD + 1e-4 * max(abs(c[0]), abs(c[1]), abs(c[2]))
        if in_view[m, nb_ + s] and _may_cross(o, lo, hi, c - pad, c + pad):
            use_s[k_s] = s
            k_s += 1
    return k_b, k_s


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _pose_misses_cloud(pl, lo, hi) -> bool:
    """Some frustum plane (rows of pl (6, 4)) leaves the whole box [lo, hi] on its negative side."""
    for k in range(6):
        top = pl[k, 3]
        scale = abs(pl[k, 3])
        for j in range(3):
            a = pl[k, j] * lo[j]
            b = pl[k, j] * hi[j]
            top += max(a, b)
            scale += abs(a) + abs(b)
        if top < -CULL_MARGIN * scale:
            return True
    return False


@numba.njit(cache=True, nogil=True, error_model="numpy")
def cloud_box(points):
    """(lower, upper) corners of the bounding box of the finite points of (3, N) ``points`` (lower
    above upper when there are none): the tests below cull poses and occluders with it."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(points.shape[1]):
        x, y, z = points[0, i], points[1, i], points[2, i]
        if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
            lo[0], lo[1], lo[2] = min(lo[0], x), min(lo[1], y), min(lo[2], z)
            hi[0], hi[1], hi[2] = max(hi[0], x), max(hi[1], y), max(hi[2], z)
    return lo, hi


@numba.njit(cache=True, nogil=True, error_model="numpy")
def visible_from(points, planes, origins, boxes, spheres, in_view, lo, hi, out) -> None:
    """out[m, n] = point n is inside pose m's frustum and no occluder hides it from origins[m].

    The frustum test runs over a pose's whole row without branches (it vectorises); the occluder
    test then over the points inside the frustum only.

    Args:
        points: (3, N) points, one row per coordinate (a non-finite one is not seen).
        planes: (M, 6, 4) frustum planes n.p + b, rows u >= 0, u < W, v >= 0, v < H, z >= d_min,
            z <= d_max (strict where the image edge is exclusive).
        origins: (M, 3) camera centres.
        boxes: (B, 6) lower and upper corners; spheres: (S, 4) centre and radius.
        in_view: (M, B + S) bool: the occluder may hide something in the pose's view.
        lo, hi: (3,) the points' bounding box (:func:`cloud_box`).
        out: (M, N) bool, written whole.
    """
    n = points.shape[1]
    xs, ys, zs = points[0], points[1], points[2]
    use_b = np.empty(boxes.shape[0], dtype=np.int64)
    use_s = np.empty(spheres.shape[0], dtype=np.int64)
    inside = np.empty(n, dtype=np.int64)
    scratch = np.empty((3, n))
    scratch32 = np.empty((3, n), dtype=np.float32)
    hid = np.empty(n, dtype=np.bool_)
    for m in range(planes.shape[0]):
        pl = planes[m]
        row = out[m]
        if _pose_misses_cloud(pl, lo, hi):
            row[:] = False
            continue
        a0, b0, c0, e0 = pl[0, 0], pl[0, 1], pl[0, 2], pl[0, 3]
        a1, b1, c1, e1 = pl[1, 0], pl[1, 1], pl[1, 2], pl[1, 3]
        a2, b2, c2, e2 = pl[2, 0], pl[2, 1], pl[2, 2], pl[2, 3]
        a3, b3, c3, e3 = pl[3, 0], pl[3, 1], pl[3, 2], pl[3, 3]
        a4, b4, c4, e4 = pl[4, 0], pl[4, 1], pl[4, 2], pl[4, 3]
        a5, b5, c5, e5 = pl[5, 0], pl[5, 1], pl[5, 2], pl[5, 3]
        for i in range(n):
            x, y, z = xs[i], ys[i], zs[i]
            row[i] = (
                (a0 * x + b0 * y + c0 * z + e0 >= 0.0)
                & (a1 * x + b1 * y + c1 * z + e1 > 0.0)
                & (a2 * x + b2 * y + c2 * z + e2 >= 0.0)
                & (a3 * x + b3 * y + c3 * z + e3 > 0.0)
                & (a4 * x + b4 * y + c4 * z + e4 >= 0.0)
                & (a5 * x + b5 * y + c5 * z + e5 >= 0.0)
            )
        o = origins[m]
        ox, oy, oz = o[0], o[1], o[2]
        k_b, k_s = _occluders_for(o, lo, hi, boxes, spheres, in_view, m, use_b, use_s)
        if k_b + k_s:
            count = 0
            for i in range(n):  # the points inside the frustum, without a branch
                inside[count] = i
                count += row[i]
            _hide(ox, oy, oz, xs, ys, zs, inside, count, boxes, use_b, k_b, spheres, use_s, k_s, scratch, scratch32, hid)
            for k in range(count):
                row[inside[k]] = not hid[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def hidden_from(points, origins, boxes, spheres, lo, hi, out) -> None:
    """out[m, n] = the segment origins[m] -> points[n] crosses a box or a sphere (all pairs).

    Args:
        points: (3, N) points, one row per coordinate; a non-finite one is never hidden.
        origins: (M, 3) finite segment origins.
        boxes: (B, 6) lower and upper corners; spheres: (S, 4) centre and radius.
        lo, hi: (3,) the finite points' bounding box.
        out: (M, N) bool, written whole.
    """
    n = points.shape[1]
    xs, ys, zs = points[0], points[1], points[2]
    in_view = np.ones((origins.shape[0], boxes.shape[0] + spheres.shape[0]), dtype=np.bool_)
    use_b = np.empty(boxes.shape[0], dtype=np.int64)
    use_s = np.empty(spheres.shape[0], dtype=np.int64)
    finite = np.empty(n, dtype=np.int64)
    count = 0
    for i in range(n):
        finite[count] = i
        count += np.isfinite(xs[i]) & np.isfinite(ys[i]) & np.isfinite(zs[i])
    scratch = np.empty((3, n))
    scratch32 = np.empty((3, n), dtype=np.float32)
    hid = np.empty(n, dtype=np.bool_)
    for m in range(origins.shape[0]):
        o = origins[m]
        k_b, k_s = _occluders_for(o, lo, hi, boxes, spheres, in_view, m, use_b, use_s)
        row = out[m]
        row[:] = False
        _hide(o[0], o[1], o[2], xs, ys, zs, finite, count, boxes, use_b, k_b, spheres, use_s, k_s, scratch, scratch32, hid)
        for k in range(count):
            row[finite[k]] = hid[k]


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _optical(r, cx, cy, cz, px, py, pz):
    """Optical-frame coordinates R^T (p - c) of the point p, R the (3, 3) upper-left of ``r``."""
    dx, dy, dz = px - cx, py - cy, pz - cz
    return (dx * r[0, 0] + dy * r[1, 0] + dz * r[2, 0],
            dx * r[0, 1] + dy * r[1, 1] + dz * r[2, 1],
            dx * r[0, 2] + dy * r[1, 2] + dz * r[2, 2])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def depth_unhide(points, rotation, centre, fx, fy, cx, cy, sx, sy, depth, margin, row) -> None:
    """row[n] = False where the point n, seen so far (row[n] True), lies more than ``margin``
    behind the depth measured at its pixel; NaN, inf or non-positive depth hides nothing.

    Args:
        points: (3, N) points; rotation (3, 3) and centre (3,): the camera pose.
        fx, fy, cx, cy: intrinsics; sx, sy: image columns and rows per intrinsics pixel (a
            depth image of another size is indexed at the proportionally scaled pixel).
        depth: (H, W) depth image (m).
        row: (N,) bool, updated in place.
    """
    h, w = depth.shape
    for i in range(points.shape[1]):
        if not row[i]:
            continue
        x, y, z = _optical(rotation, centre[0], centre[1], centre[2], points[0, i], points[1, i], points[2, i])
        col = min(max(int((fx * x / z + cx) * sx), 0), w - 1)
        line = min(max(int((fy * y / z + cy) * sy), 0), h - 1)
        measured = np.float64(depth[line, col])
        if np.isfinite(measured) and measured > 0.0 and measured < z - margin:
            row[i] = False


@numba.njit(cache=True, nogil=True, error_model="numpy")
def frustum_planes(poses, fx, fy, cx, cy, width, height, d_min, d_max, out) -> None:
    """out[m] = the six planes n.p + b of pose m's field of view (see ``tracker.sensor._frustum_planes``)."""
    for m in range(poses.shape[0]):
        r = poses[m]
        for j in range(3):
            x, y, z = r[j, 0], r[j, 1], r[j, 2]  # the j-th components of the camera axes
            out[m, 0, j] = fx * x + cx * z  # u >= 0
            out[m, 1, j] = (width - cx) * z - fx * x  # u < W
            out[m, 2, j] = fy * y + cy * z  # v >= 0
            out[m, 3, j] = (height - cy) * z - fy * y  # v < H
            out[m, 4, j] = z  # z >= d_min
            out[m, 5, j] = -z  # z <= d_max
        for k in range(6):
            out[m, k, 3] = -(out[m, k, 0] * r[0, 3] + out[m, k, 1] * r[1, 3] + out[m, k, 2] * r[2, 3])
        out[m, 4, 3] -= d_min
        out[m, 5, 3] += d_max


@numba.njit(cache=True, nogil=True, error_model="numpy")
def may_hide_in_view(lo, hi, poses, fx, fy, cx, cy, width, height, out) -> None:
    """out[m, k] = False where occluder k's bounding box [lo[k], hi[k]] lies wholly outside one side
    plane of pose m's viewing pyramid, or behind the camera: it cannot hide a point in the field of
    view (the segment from the apex to a point of the convex pyramid stays inside it)."""
    for m in range(poses.shape[0]):
        r = poses[m]
        for k in range(lo.shape[0]):
            behind = left = top = right = bottom = True
            for corner in range(8):
                px = hi[k, 0] if corner & 1 else lo[k, 0]
                py = hi[k, 1] if corner & 2 else lo[k, 1]
                pz = hi[k, 2] if corner & 4 else lo[k, 2]
                x, y, z = _optical(r, r[0, 3], r[1, 3], r[2, 3], px, py, pz)
                uz = fx * x + cx * z
                vz = fy * y + cy * z
                behind &= z < 0.0
                left &= uz < 0.0
                top &= vz < 0.0
                right &= uz > width * z
                bottom &= vz > height * z
            out[m, k] = not (behind or left or top or right or bottom)
