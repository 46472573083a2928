"""The simulator's geometric primitives and their analytic ray intersections.

Three primitives make every world: axis-aligned boxes (walls, furniture, movable boxes),
vertical cylinders (the target bottle, a person's body, bins, table legs) and spheres (a
person's head). The same primitive objects feed the ray caster (:mod:`.camera`), the base's
collision test (:mod:`.robot_model`) and the display meshes (:func:`primitive_mesh`), so what
the camera sees and what the dashboard draws cannot drift apart.

Ray functions take one origin ``o`` (3,) and direction components ``dx, dy, dz`` as arrays of
any (equal) shape; they need not be unit length. They return the ray parameter ``t`` of the
first hit in front of the origin (``t > T_EPS``), ``inf`` where the ray misses. With the
camera's directions scaled so that their optical-axis component is 1, ``t`` is the depth. The
per-ray tests are compiled (numba; :func:`box_t`, :func:`cylinder_t`, :func:`sphere_t`) and
shared by the camera's render loop and the laser.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

import numba
import numpy as np

__all__ = [
    "T_EPS",
    "Box",
    "Cylinder",
    "Sphere",
    "Primitive",
    "ray_box",
    "ray_cylinder",
    "ray_sphere",
    "ray_nearest",
    "primitive_table",
    "surface_normals",
    "aabb",
    "primitive_mesh",
    "footprint_clearance",
]

T_EPS = 1e-6
"""Hits nearer than this (in ray-parameter units) are ignored (a ray never hits its own origin)."""


@dataclass(frozen=True)
class Box:
    """Axis-aligned box given by its centre and full edge lengths (m)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.center, dtype=np.float64) - 0.5 * np.asarray(self.size, dtype=np.float64)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.center, dtype=np.float64) + 0.5 * np.asarray(self.size, dtype=np.float64)


@dataclass(frozen=True)
class Cylinder:
    """Cylinder with a vertical axis through ``center`` (its middle), radius and full height (m)."""

    center: tuple[float, float, float]
    radius: float
    height: float


@dataclass(frozen=True)
class Sphere:
    """Sphere given by centre and radius (m)."""

    center: tuple[float, float, float]
    radius: float


Primitive = Union[Box, Cylinder, Sphere]


BOX, CYLINDER, SPHERE = 0, 1, 2
"""Kinds of the rows of a primitive table (:func:`primitive_table`)."""


def primitive_table(primitives: Sequence[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    """The primitives as (K,) kinds and (K, 6) parameters, the compiled ray tests' input: a box's
    lower and upper corners, a cylinder's centre, radius and full height, a sphere's centre and
    radius."""
    kinds = np.empty(len(primitives), dtype=np.int64)
    params = np.zeros((len(primitives), 6))
    for k, prim in enumerate(primitives):
        if isinstance(prim, Box):
            kinds[k] = BOX
            params[k, :3], params[k, 3:] = prim.lower, prim.upper
        elif isinstance(prim, Cylinder):
            kinds[k] = CYLINDER
            params[k, :3], params[k, 3], params[k, 4] = prim.center, prim.radius, prim.height
        elif isinstance(prim, Sphere):
            kinds[k] = SPHERE
            params[k, :3], params[k, 3] = prim.center, prim.radius
        else:
            raise TypeError(f"not a primitive: {prim!r}")
    return kinds, params


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _fmin(a: float, b: float) -> float:
    """numpy's fmin: the smaller, ignoring a NaN (0 x inf of a ray on a slab plane); selects only."""
    return b if a != a else (a if b != b else (a if a < b else b))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def _fmax(a: float, b: float) -> float:
    """numpy's fmax: the larger, ignoring a NaN; selects only."""
    return b if a != a else (a if b != b else (a if a > b else b))


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def box_t(o, ix, iy, iz, prm) -> float:
    """Slab test of one ray (origin o, inverse direction components ix, iy, iz) against the box
    prm[0:3] - prm[3:6]: the entry t, ``inf`` for a miss or when the origin is inside the box.
    Branch-free, so that a loop of it over rays vectorises."""
    a = (prm[0] - o[0]) * ix
    b = (prm[3] - o[0]) * ix
    t_near, t_far = _fmin(a, b), _fmax(a, b)
    a = (prm[1] - o[1]) * iy
    b = (prm[4] - o[1]) * iy
    t_near, t_far = _fmax(t_near, _fmin(a, b)), _fmin(t_far, _fmax(a, b))
    a = (prm[2] - o[2]) * iz
    b = (prm[5] - o[2]) * iz
    t_near, t_far = _fmax(t_near, _fmin(a, b)), _fmin(t_far, _fmax(a, b))
    return t_near if (t_near <= t_far) & (t_near > T_EPS) else np.inf


@numba.njit(cache=True, nogil=True, error_model="numpy")
def cylinder_t(o, dx, dy, dz, prm) -> float:
    """One ray against the vertical cylinder of centre prm[0:3], radius prm[3], full height prm[4].

    The side solves ``|(o + t d - c)_xy|^2 = r^2`` for the smaller root, in the stable form
    ``t = c / (-b + sqrt(disc))`` for approaching rays (b < 0); a cap hit solves ``(o + t d)_z =
    z_cap`` with the hit point inside the disc. ``inf`` where the ray misses or starts inside.
    """
    z0, z1 = prm[2] - 0.5 * prm[4], prm[2] + 0.5 * prm[4]
    ox, oy, oz = o[0] - prm[0], o[1] - prm[1], o[2]
    r2 = prm[3] * prm[3]
    c = ox * ox + oy * oy - r2
    out = np.inf
    if c > 0.0:  # origin outside the infinite cylinder: the side can be hit
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        disc = b * b - a * c
        t_side = c / (-b + np.sqrt(disc))
        z = oz + t_side * dz
        if disc >= 0.0 and b < 0.0 and t_side > T_EPS and z >= z0 and z <= z1:
            out = t_side
    if oz > z1 or oz < z0:  # a cap faces the origin
        zc = z1 if oz > z1 else z0
        t_cap = (zc - oz) / dz
        px = ox + t_cap * dx
        py = oy + t_cap * dy
        if t_cap > T_EPS and px * px + py * py <= r2 and t_cap < out:
            out = t_cap
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sphere_t(o, dx, dy, dz, prm) -> float:
    """One ray against the sphere of centre prm[0:3], radius prm[3]: the smaller root of
    ``|o + t d - c|^2 = r^2``; ``inf`` for a miss or an origin inside the sphere."""
    ox, oy, oz = o[0] - prm[0], o[1] - prm[1], o[2] - prm[2]
    c = ox * ox + oy * oy + oz * oz - prm[3] * prm[3]
    if c <= 0.0:
        return np.inf
    a = dx * dx + dy * dy + dz * dz
    b = ox * dx + oy * dy + oz * dz
    disc = b * b - a * c
    t = c / (-b + np.sqrt(disc))
    return t if disc >= 0.0 and b < 0.0 and t > T_EPS else np.inf


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def primitive_t(kind, o, dx, dy, dz, ix, iy, iz, prm) -> float:
    """The ray parameter of one ray's first hit on a primitive of the table (``inf``: none)."""
    if kind == BOX:
        return box_t(o, ix, iy, iz, prm)
    if kind == CYLINDER:
        return cylinder_t(o, dx, dy, dz, prm)
    return sphere_t(o, dx, dy, dz, prm)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _nearest(o, dx, dy, dz, kinds, params, out) -> None:
    """out[i] = the nearest hit of ray i over the table's primitives (``inf``: none)."""
    for i in range(dx.shape[0]):
        ix, iy, iz = 1.0 / dx[i], 1.0 / dy[i], 1.0 / dz[i]
        best = np.inf
        for k in range(kinds.shape[0]):
            best = min(best, primitive_t(kinds[k], o, dx[i], dy[i], dz[i], ix, iy, iz, params[k]))
        out[i] = best


def _ray_table(o, dx, dy, dz, kinds: np.ndarray, params: np.ndarray) -> np.ndarray:
    shape = np.broadcast_shapes(np.shape(dx), np.shape(dy), np.shape(dz))
    d = [np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=np.float64), shape)).ravel() for x in (dx, dy, dz)]
    out = np.empty(d[0].shape[0])
    _nearest(np.asarray(o, dtype=np.float64), *d, kinds, params, out)
    return out.reshape(shape)


def ray_nearest(o, dx, dy, dz, primitives: Sequence[Primitive]) -> np.ndarray:
    """Rays (one origin ``o`` (3,), direction components of one shape) against primitives: the t
    of each ray's first hit in front of the origin, ``inf`` where it hits none (compiled)."""
    return _ray_table(o, dx, dy, dz, *primitive_table(primitives))


def ray_box(o, dx, dy, dz, lower, upper) -> np.ndarray:
    """Slab test of rays against the axis-aligned box [lower, upper]: t of the entry point, ``inf``
    for a miss or when the origin is inside the box."""
    return _ray_table(o, dx, dy, dz, np.array([BOX]), np.concatenate([lower, upper]).astype(np.float64)[None])


def ray_cylinder(o, dx, dy, dz, center, radius: float, height: float) -> np.ndarray:
    """Rays against a vertical cylinder (side and both caps): t of the first hit, ``inf`` where the
    ray misses or starts inside the cylinder."""
    return ray_nearest(o, dx, dy, dz, [Cylinder(tuple(center), float(radius), float(height))])


def ray_sphere(o, dx, dy, dz, center, radius: float) -> np.ndarray:
    """Rays against a sphere: t of the entry point, ``inf`` for a miss or an origin inside the
    sphere."""
    return ray_nearest(o, dx, dy, dz, [Sphere(tuple(center), float(radius))])


def surface_normals(prim: Primitive, px, py, pz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Outward unit normals at surface points (px, py, pz) of ``prim`` (for shading)."""
    if isinstance(prim, Sphere):
        c = prim.center
        nx, ny, nz = px - c[0], py - c[1], pz - c[2]
    elif isinstance(prim, Cylinder):
        c = prim.center
        nx, ny = px - c[0], py - c[1]
        on_cap = np.abs(np.abs(pz - c[2]) - 0.5 * prim.height) < 1e-4
        nz = np.where(on_cap, np.sign(pz - c[2]), 0.0)
        nx = np.where(on_cap, 0.0, nx)
        ny = np.where(on_cap, 0.0, ny)
    else:
        c = np.asarray(prim.center)
        h = 0.5 * np.asarray(prim.size)
        rel = np.stack([(px - c[0]) / h[0], (py - c[1]) / h[1], (pz - c[2]) / h[2]])
        axis = np.argmax(np.abs(rel), axis=0)
        sign = np.sign(np.take_along_axis(rel, axis[None], 0)[0])
        nx = np.where(axis == 0, sign, 0.0)
        ny = np.where(axis == 1, sign, 0.0)
        nz = np.where(axis == 2, sign, 0.0)
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    norm = np.where(norm > 0, norm, 1.0)
    return nx / norm, ny / norm, nz / norm


def aabb(prim: Primitive) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box (lower, upper) of a primitive."""
    c = np.asarray(prim.center, dtype=np.float64)
    if isinstance(prim, Box):
        h = 0.5 * np.asarray(prim.size, dtype=np.float64)
    elif isinstance(prim, Cylinder):
        h = np.array([prim.radius, prim.radius, 0.5 * prim.height])
    else:
        h = np.full(3, prim.radius)
    return c - h, c + h


def primitive_mesh(prim: Primitive, *, sections: int = 24):
    """A trimesh mesh of the primitive in the map frame (the dashboard draws these)."""
    import trimesh

    if isinstance(prim, Box):
        mesh = trimesh.creation.box(extents=np.asarray(prim.size, dtype=np.float64))
    elif isinstance(prim, Cylinder):
        mesh = trimesh.creation.cylinder(radius=prim.radius, height=prim.height, sections=sections)
    elif isinstance(prim, Sphere):
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=prim.radius)
    else:
        raise TypeError(f"not a primitive: {prim!r}")
    mesh.apply_translation(np.asarray(prim.center, dtype=np.float64))
    return mesh


def footprint_clearance(xy, radius: float, rects: np.ndarray, circles: np.ndarray) -> float:
    """Smallest gap (m) between a disc footprint and 2D obstacles; negative when overlapping.

    Args:
        xy: (2,) disc centre.
        radius: disc radius.
        rects: (R, 4) rectangles (x_min, x_max, y_min, y_max).
        circles: (C, 3) circles (x, y, radius).
    """
    x, y = float(xy[0]), float(xy[1])
    best = np.inf
    if len(rects):
        ddx = np.maximum(np.maximum(rects[:, 0] - x, x - rects[:, 1]), 0.0)
        ddy = np.maximum(np.maximum(rects[:, 2] - y, y - rects[:, 3]), 0.0)
        outside = np.hypot(ddx, ddy)
        # Inside a rectangle: negative distance to its nearest edge.
        inside = -np.minimum(np.minimum(x - rects[:, 0], rects[:, 1] - x), np.minimum(y - rects[:, 2], rects[:, 3] - y))
        d = np.where((ddx == 0) & (ddy == 0), inside, outside)
        best = min(best, float(d.min()))
    if len(circles):
        d = np.hypot(circles[:, 0] - x, circles[:, 1] - y) - circles[:, 2]
        best = min(best, float(d.min()))
    return best - radius
