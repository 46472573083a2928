"""The simulator's geometric primitives and their analytic ray intersections.

Three primitives make every world: axis-aligned boxes (walls, furniture, movable boxes),
vertical cylinders (the target bottle, a person's body, bins, table legs) and spheres (a
person's head). The same primitive objects feed the ray caster (:mod:`.camera`), the base's
collision test (:mod:`.robot_model`) and the display meshes (:func:`primitive_mesh`), so what
the camera sees and what the dashboard draws cannot drift apart.

Ray functions take one origin ``o`` (3,) and direction components ``dx, dy, dz`` as arrays of
any (equal) shape; they need not be unit length. They return the ray parameter ``t`` of the
first hit in front of the origin (``t > T_EPS``), ``inf`` where the ray misses. With the
camera's directions scaled so that their optical-axis component is 1, ``t`` is the depth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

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
    "ray_primitive",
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


def ray_box(o, dx, dy, dz, lower, upper, *, inv=None) -> np.ndarray:
    """Slab test of rays against an axis-aligned box.

    Args:
        o: (3,) ray origin.
        dx, dy, dz: direction components, arrays of one shape.
        lower, upper: (3,) box corners.
        inv: optional precomputed ``(1/dx, 1/dy, 1/dz)`` (the camera reuses them for every box).

    Returns:
        t of the entry point, ``inf`` for a miss or when the origin is inside the box.
    """
    if inv is None:
        with np.errstate(divide="ignore"):
            inv = (1.0 / np.asarray(dx), 1.0 / np.asarray(dy), 1.0 / np.asarray(dz))
    shape = np.shape(inv[0])
    inv = tuple(np.atleast_1d(x) for x in inv)
    # In place: three temporaries of the rays' shape besides the result, whatever the slabs.
    with np.errstate(invalid="ignore"):
        a = b = c = t_near = t_far = None
        for axis in range(3):
            a = np.multiply(lower[axis] - o[axis], inv[axis], out=a)
            b = np.multiply(upper[axis] - o[axis], inv[axis], out=b)
            if t_near is None:
                t_near = np.fmin(a, b)
                t_far = np.fmax(a, b)
            else:
                c = np.fmin(a, b, out=c)
                np.fmax(t_near, c, out=t_near)
                np.fmax(a, b, out=a)
                np.fmin(t_far, a, out=t_far)
        hit = np.less_equal(t_near, t_far)
        hit &= t_near > T_EPS
    t_near[~hit] = np.inf
    return t_near.reshape(shape)


def ray_cylinder(o, dx, dy, dz, center, radius: float, height: float) -> np.ndarray:
    """Rays against a vertical cylinder (side and both caps).

    The side solves ``|(o + t d - c)_xy|^2 = r^2`` for the smaller root; a cap hit solves
    ``(o + t d)_z = z_cap`` with the hit point inside the disc.

    Returns:
        t of the first hit, ``inf`` where the ray misses or starts inside the cylinder.
    """
    cx, cy, cz = float(center[0]), float(center[1]), float(center[2])
    z0, z1 = cz - 0.5 * height, cz + 0.5 * height
    ox, oy, oz = float(o[0]) - cx, float(o[1]) - cy, float(o[2])
    r2 = radius * radius
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r2
    out = np.full(np.shape(dx), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        if c > 0.0:  # origin outside the infinite cylinder: the side can be hit
            disc = b * b - a * c
            # Stable smaller root: t = c / (-b + sqrt(disc)) for b < 0 (approaching rays).
            t_side = c / (-b + np.sqrt(disc))
            z = oz + t_side * dz
            ok = (disc >= 0.0) & (b < 0.0) & (t_side > T_EPS) & (z >= z0) & (z <= z1)
            out = np.where(ok, t_side, out)
        if oz > z1 or oz < z0:  # a cap faces the origin
            zc = z1 if oz > z1 else z0
            t_cap = (zc - oz) / dz
            px = ox + t_cap * dx
            py = oy + t_cap * dy
            ok = (t_cap > T_EPS) & (px * px + py * py <= r2)
            out = np.where(ok & (t_cap < out), t_cap, out)
    return out


def ray_sphere(o, dx, dy, dz, center, radius: float) -> np.ndarray:
    """Rays against a sphere: smaller root of ``|o + t d - c|^2 = r^2``.

    Returns:
        t of the entry point, ``inf`` for a miss or an origin inside the sphere.
    """
    ox, oy, oz = (float(o[i]) - float(center[i]) for i in range(3))
    c = ox * ox + oy * oy + oz * oz - radius * radius
    if c <= 0.0:
        return np.full(np.shape(dx), np.inf)
    a = dx * dx + dy * dy + dz * dz
    b = ox * dx + oy * dy + oz * dz
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = b * b - a * c
        t = c / (-b + np.sqrt(disc))
        ok = (disc >= 0.0) & (b < 0.0) & (t > T_EPS)
    return np.where(ok, t, np.inf)


def ray_primitive(prim: Primitive, o, dx, dy, dz, *, inv=None) -> np.ndarray:
    """Dispatch to the primitive's ray test."""
    if isinstance(prim, Box):
        return ray_box(o, dx, dy, dz, prim.lower, prim.upper, inv=inv)
    if isinstance(prim, Cylinder):
        return ray_cylinder(o, dx, dy, dz, prim.center, prim.radius, prim.height)
    if isinstance(prim, Sphere):
        return ray_sphere(o, dx, dy, dz, prim.center, prim.radius)
    raise TypeError(f"not a primitive: {prim!r}")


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
