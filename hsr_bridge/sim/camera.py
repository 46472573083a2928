"""Simulated RGB-D camera: depth, instance labels and flat-shaded RGB by ray casting.

Each pixel (u, v) casts one ray through its centre, ``d_cam = ((u + .5 - cx) / fx, (v + .5 - cy) / fy, 1)``
in the optical frame; because the optical-axis component is 1, the ray parameter of a hit
*is* the depth (optical-axis z). Per frame the directions are rotated into ``map`` once; then
every primitive is tested only against the rays inside its projected bounding rectangle
(near-plane clipped), so small objects cost a few pixels and primitives outside the frustum
or beyond range cost nothing. The floor (z = 0) is a closed-form plane hit. The loop over
pixels and primitives is compiled (numba, :func:`_cast`), with the ray tests of :mod:`.geometry`.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numba
import numpy as np

from tracker.types import CameraIntrinsics

from .geometry import BOX, CYLINDER, Primitive, aabb, box_t, cylinder_t, primitive_table, sphere_t, surface_normals
from .world import FLOOR_ID, NO_HIT_ID

__all__ = ["RenderResult", "DepthCamera"]

_NEAR = 1e-3
# corner index pairs of the 12 edges of a box whose corners are enumerated as bits (x, y, z)
_EDGES = np.array([(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)])
_CORNER_BITS = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _cast(o, rays, kinds, params, rects, ids, d_min, d_max, hit_t, labels, depth, prim_index, projected, front) -> None:
    """Every pixel's ray against the floor and, inside each primitive's rectangle, the primitives.

    Writes hit_t (nearest t, ``inf`` none), labels (instance ids; 0 beyond d_max), depth (float32,
    NaN outside [d_min, d_max]), prim_index (the nearest primitive's row, when it has the image's
    shape), projected[id] (pixels within d_max each instance would cover alone) and front[k] (the
    primitive is the nearest somewhere).

    Args:
        o: (3,) camera centre; rays: (6, H, W), rows 0-2 the ray direction components in ``map``,
            rows 3-5 written with their inverses.
        kinds, params: the primitive table (:func:`.geometry.primitive_table`), K rows.
        rects: (K, 4) pixel rectangles (v0, v1, u0, u1); an empty one is culled.
        ids: (K,) instance ids.
    """
    dx, dy, dz, ix, iy, iz = rays[0], rays[1], rays[2], rays[3], rays[4], rays[5]
    h, w = dx.shape
    oz = o[2]
    for v in range(h):
        for u in range(w):
            ix[v, u], iy[v, u], iz[v, u] = 1.0 / dx[v, u], 1.0 / dy[v, u], 1.0 / dz[v, u]
    for v in range(h):
        for u in range(w):
            t = -oz * iz[v, u] if (oz > 0) & (dz[v, u] < 0) else np.inf  # the floor z = 0, from above
            hit_t[v, u] = t
            labels[v, u] = FLOOR_ID if t < np.inf else NO_HIT_ID
    index = prim_index.shape[0] == h
    t_row = np.empty(w)
    for k in range(kinds.shape[0]):
        v0, v1, u0, u1 = rects[k, 0], rects[k, 1], rects[k, 2], rects[k, 3]
        if v1 <= v0 or u1 <= u0:
            continue
        count = 0
        prm = params[k]
        kind = kinds[k]
        for v in range(v0, v1):
            if kind == BOX:  # one loop per kind, branch-free inside: it vectorises
                for u in range(u0, u1):
                    t_row[u] = box_t(o, ix[v, u], iy[v, u], iz[v, u], prm)
            elif kind == CYLINDER:
                for u in range(u0, u1):
                    t_row[u] = cylinder_t(o, dx[v, u], dy[v, u], dz[v, u], prm)
            else:
                for u in range(u0, u1):
                    t_row[u] = sphere_t(o, dx[v, u], dy[v, u], dz[v, u], prm)
            for u in range(u0, u1):
                t = t_row[u]
                count += t <= d_max
                if t < hit_t[v, u]:
                    hit_t[v, u] = t
                    labels[v, u] = ids[k]
                    front[k] = True
                    if index:
                        prim_index[v, u] = k
        projected[ids[k]] += count
    for v in range(h):
        for u in range(w):
            t = hit_t[v, u]
            if t > d_max:
                labels[v, u] = NO_HIT_ID
            depth[v, u] = np.nan if (t < d_min) | (t > d_max) else np.float32(t)


@dataclass
class RenderResult:
    """One rendered image.

    Attributes:
        depth: (H, W) float32 optical-axis depth (m); NaN for no hit, nearer than d_min or beyond d_max.
        labels: (H, W) int32 instance ids (see :mod:`.world`); 0 where nothing is hit within d_max.
        rgb: (H, W, 3) uint8 flat-shaded colours, or None if not requested.
        projected: (num_ids,) int: pixels each instance would cover with nothing in front of it
            (within d_max): the denominator of the visible fraction.
        rects: instance id -> (v0, v1, u0, u1) pixel rectangle that bounds its projection.
        hit_t: (H, W) float64 nearest hit (inf = none), before range cuts.
        extents: instance id -> (u_lo, u_hi, v_lo, v_hi) projection of its bounding box in pixel
            coordinates, not clipped to the image (for the share of an object inside the image);
            the same instances as ``rects``.
    """

    depth: np.ndarray
    labels: np.ndarray
    rgb: np.ndarray | None
    projected: np.ndarray
    rects: dict[int, tuple[int, int, int, int]]
    hit_t: np.ndarray
    extents: dict[int, tuple[float, float, float, float]] = field(default_factory=dict)


class DepthCamera:
    """Ray-casting RGB-D camera with fixed intrinsics and range limits.

    Args:
        intrinsics: pinhole intrinsics (use ``CameraIntrinsics.from_fov(w, h, 58, 45)`` for an Xtion).
        d_min, d_max: depth range (m); depth outside it is NaN. Labels extend to d_max.
    """

    def __init__(self, intrinsics: CameraIntrinsics, *, d_min: float = 0.4, d_max: float = 10.0):
        self.intrinsics = intrinsics
        self.d_min = float(d_min)
        self.d_max = float(d_max)
        w, h = intrinsics.width, intrinsics.height
        u = (np.arange(w) + 0.5 - intrinsics.cx) / intrinsics.fx
        v = (np.arange(h) + 0.5 - intrinsics.cy) / intrinsics.fy
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((h, w))), axis=-1).reshape(-1, 3)
        self._rays_cam_t = np.ascontiguousarray(rays.T)
        """(3, H W) optical-frame ray directions, one row per component: R @ this gives each map-frame
        component as one contiguous image (the same products as rays @ R^T, row by row)."""
        self._aabbs: dict = {}
        """Primitive -> (lower, upper) of the last frame's primitives (:meth:`_bounds`)."""
        self._scratch = np.empty((6, h, w))
        """Each frame's map-frame ray directions (rows 0-2) and their inverses (rows 3-5), written in
        place: a frame of 320 x 240 would otherwise allocate (and the allocator map and fault in)
        3.7 MB of temporaries. :meth:`render` holds ``_lock`` while it uses them."""
        self._lock = threading.Lock()

    def ray_directions(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Map-frame direction components (H, W) of every pixel ray for a camera pose T_map_camera."""
        h, w = self.intrinsics.height, self.intrinsics.width
        d = np.asarray(pose)[:3, :3] @ self._rays_cam_t
        return d[0].reshape(h, w), d[1].reshape(h, w), d[2].reshape(h, w)

    def _directions(self, pose: np.ndarray) -> np.ndarray:
        """:meth:`ray_directions` into the camera's scratch rows 0-2 ((3, H, W), valid until the next frame)."""
        d = self._scratch[:3]
        np.matmul(pose[:3, :3], self._rays_cam_t, out=d.reshape(3, -1))
        return d

    def _bounds(self, primitives: list[tuple[int, Primitive]]) -> tuple[np.ndarray, np.ndarray]:
        """(K, 3) lower and upper corners of the primitives' bounding boxes.

        The cache keeps the boxes of the last frame's primitives only: the static world's recur and
        are worked out once, a moving primitive is a new object every frame and is dropped a frame
        later (a cache that kept them filled and emptied itself, which fragmented the allocator's
        arenas over a run of hours).
        """
        last, cache = self._aabbs, {}
        boxes = []
        for _, prim in primitives:
            b = last.get(prim)
            if b is None:
                b = aabb(prim)
            cache[prim] = b
            boxes.append(b)
        self._aabbs = cache
        return np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])

    def _rects(self, pose: np.ndarray, lowers: np.ndarray, uppers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K, 4) pixel rectangles (v0, v1, u0, u1) bounding the primitives' boxes (empty = culled),
        and (K, 4) the unclipped extents (u_lo, u_hi, v_lo, v_hi) in pixel coordinates."""
        k = lowers.shape[0]
        intr = self.intrinsics
        corners = lowers[:, None, :] + _CORNER_BITS[None] * (uppers - lowers)[:, None, :]  # (K, 8, 3)
        r = pose[:3, :3]
        pc = (corners - pose[:3, 3]) @ r  # (K, 8, 3) optical frame
        z = pc[..., 2]
        a = pc[:, _EDGES[:, 0]]
        b = pc[:, _EDGES[:, 1]]
        za, zb = a[..., 2], b[..., 2]
        crosses = (za - _NEAR) * (zb - _NEAR) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(crosses, (_NEAR - za) / (zb - za), 0.0)
        clip = a + s[..., None] * (b - a)  # points on the near plane
        pts = np.concatenate([pc, clip], axis=1)  # (K, 20, 3)
        valid = np.concatenate([z >= _NEAR, crosses], axis=1)
        pz = np.where(valid, pts[..., 2], 1.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            uu = intr.fx * pts[..., 0] / pz + intr.cx
            vv = intr.fy * pts[..., 1] / pz + intr.cy
        big = 1e9
        u_lo = np.where(valid, uu, big).min(axis=1)
        u_hi = np.where(valid, uu, -big).max(axis=1)
        v_lo = np.where(valid, vv, big).min(axis=1)
        v_hi = np.where(valid, vv, -big).max(axis=1)
        out = np.empty((k, 4), dtype=np.int64)
        out[:, 0] = np.clip(np.floor(v_lo) - 1, 0, intr.height)
        out[:, 1] = np.clip(np.floor(v_hi) + 2, 0, intr.height)
        out[:, 2] = np.clip(np.floor(u_lo) - 1, 0, intr.width)
        out[:, 3] = np.clip(np.floor(u_hi) + 2, 0, intr.width)
        culled = ~valid.any(axis=1) | (z.min(axis=1) > self.d_max)
        out[culled] = 0
        return out, np.stack([u_lo, u_hi, v_lo, v_hi], axis=1)

    def render(self, pose: np.ndarray, primitives: list[tuple[int, Primitive]], num_ids: int, *,
               colors: np.ndarray | None = None, rgb: bool = False) -> RenderResult:
        """Cast every pixel's ray against the floor and the primitives.

        Args:
            pose: (4, 4) T_map_camera (optical frame).
            primitives: (instance id, primitive) pairs.
            num_ids: number of instance ids (size of ``projected``).
            colors: (num_ids, 3) uint8 colours, required for ``rgb``.
            rgb: also produce a flat-shaded colour image.
        """
        with self._lock:
            return self._render(np.asarray(pose, dtype=np.float64), primitives, num_ids, colors=colors, rgb=rgb)

    def _render(self, pose: np.ndarray, primitives: list[tuple[int, Primitive]], num_ids: int, *,
                colors: np.ndarray | None, rgb: bool) -> RenderResult:
        h, w = self.intrinsics.height, self.intrinsics.width
        o = np.ascontiguousarray(pose[:3, 3])
        dx, dy, dz = self._directions(pose)
        hit_t = np.empty((h, w))
        labels = np.empty((h, w), dtype=np.int32)
        depth = np.empty((h, w), dtype=np.float32)
        prim_index = np.full((h, w), -1, dtype=np.int32) if rgb else np.empty((0, 0), dtype=np.int32)
        projected = np.zeros(num_ids, dtype=np.int64)
        rects: dict[int, tuple[int, int, int, int]] = {}
        extents: dict[int, tuple[float, float, float, float]] = {}
        prim_rects: list[tuple[int, int, int, int, int]] = []
        if primitives:
            lowers, uppers = self._bounds(primitives)
            rect_arr, extent_arr = self._rects(pose, lowers, uppers)
            ids = np.array([iid for iid, _ in primitives], dtype=np.int64)
            kinds, params = primitive_table([prim for _, prim in primitives])
        else:
            rect_arr, extent_arr = np.zeros((0, 4), dtype=np.int64), np.zeros((0, 4))
            ids, kinds, params = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 6))
        front = np.zeros(len(primitives), dtype=np.bool_)
        _cast(o, self._scratch, kinds, params, rect_arr, ids, self.d_min, self.d_max, hit_t, labels, depth, prim_index, projected, front)
        rect_list, extent_list = rect_arr.tolist(), extent_arr.tolist()
        for k in np.flatnonzero(front).tolist():  # the primitives nearest somewhere, in order
            iid = int(ids[k])
            v0, v1, u0, u1 = rect_list[k]
            if rgb:
                prim_rects.append((k, v0, v1, u0, u1))
            r = rects.get(iid)
            rects[iid] = (v0, v1, u0, u1) if r is None else (min(r[0], v0), max(r[1], v1), min(r[2], u0), max(r[3], u1))
            e, x = extents.get(iid), tuple(extent_list[k])
            extents[iid] = x if e is None else (min(e[0], x[0]), max(e[1], x[1]), min(e[2], x[2]), max(e[3], x[3]))
        image = None
        if rgb:
            image = self._shade(o, (dx, dy, dz), hit_t, labels, prim_index, prim_rects, primitives, colors)
        return RenderResult(depth=depth, labels=labels, rgb=image, projected=projected, rects=rects, hit_t=hit_t,
                            extents=extents)

    def _shade(self, o, d, hit_t, labels, prim_index, prim_rects, primitives, colors) -> np.ndarray:
        """Flat colour per instance times a Lambert-like factor 0.35 + 0.65 |n . view|; fog with depth."""
        if colors is None:
            raise ValueError("render(rgb=True) needs colors (num_ids, 3)")
        dx, dy, dz = d
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        # floor (normal +z) and anything else start from the floor's factor
        shade = 0.35 + 0.65 * np.abs(dz) / norm
        for k, v0, v1, u0, u1 in prim_rects:
            sl = (slice(v0, v1), slice(u0, u1))
            m = prim_index[sl] == k
            if not m.any():
                continue
            t = hit_t[sl][m]
            ddx, ddy, ddz = dx[sl][m], dy[sl][m], dz[sl][m]
            nx, ny, nz = surface_normals(primitives[k][1], o[0] + t * ddx, o[1] + t * ddy, o[2] + t * ddz)
            shade[sl][m] = 0.35 + 0.65 * np.abs(nx * ddx + ny * ddy + nz * ddz) / norm[sl][m]
        col = np.asarray(colors, dtype=np.float32)[labels]
        fog = np.clip(1.0 - 0.03 * np.where(np.isfinite(hit_t), hit_t, 0.0), 0.6, 1.0)
        img = col * (shade * fog)[..., None].astype(np.float32)
        img[labels == NO_HIT_ID] = (25, 25, 35)
        return np.clip(img, 0, 255).astype(np.uint8)
