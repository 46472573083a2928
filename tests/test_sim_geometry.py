"""Ray casting of the built-in simulator against analytic answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsr_bridge.sim import load_world
from hsr_bridge.sim.camera import DepthCamera
from hsr_bridge.sim.geometry import Box, Cylinder, Sphere, ray_box, ray_cylinder, ray_sphere
from tracker.types import CameraIntrinsics

INTR = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)


def pose_looking(origin, forward, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """T_map_camera of an optical frame (z forward, x right, y down) at ``origin``."""
    z = np.asarray(forward, float) / np.linalg.norm(forward)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, 0], t[:3, 1], t[:3, 2], t[:3, 3] = x, y, z, origin
    return t


def pixel_rays(pose):
    """Map-frame ray directions (H, W, 3) with optical-axis component 1, computed independently."""
    u = (np.arange(INTR.width) + 0.5 - INTR.cx) / INTR.fx
    v = (np.arange(INTR.height) + 0.5 - INTR.cy) / INTR.fy
    uu, vv = np.meshgrid(u, v)
    d_cam = np.stack([uu, vv, np.ones_like(uu)], axis=-1)
    return d_cam @ pose[:3, :3].T


def test_box_face_depth_is_the_distance_to_the_face():
    cam = DepthCamera(INTR, d_min=0.1, d_max=10.0)
    pose = pose_looking((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    box = Box((3.5, 0.0, 1.0), (1.0, 2.0, 1.0))  # front face at x = 3
    r = cam.render(pose, [(2, box)], num_ids=3)
    d = pixel_rays(pose)
    # independent hit test on the plane x = 3
    t = 3.0 / d[..., 0]
    hy, hz = t * d[..., 1], 1.0 + t * d[..., 2]
    on_face = (np.abs(hy) <= 1.0) & (hz >= 0.5) & (hz <= 1.5)
    assert on_face.sum() > 1000
    np.testing.assert_allclose(r.depth[on_face], 3.0, atol=1e-5)
    assert np.all(r.labels[on_face] == 2)
    assert not np.any(r.labels[~on_face] == 2)


def test_box_face_depth_from_an_oblique_camera():
    """Depth is the optical-axis z of the hit point, not the ray length."""
    cam = DepthCamera(INTR, d_min=0.1, d_max=20.0)
    yaw = math.radians(25.0)
    pose = pose_looking((0.0, 0.0, 1.0), (math.cos(yaw), math.sin(yaw), -0.1))
    box = Box((4.0, 0.0, 1.0), (2.0, 6.0, 2.0))  # front face x = 3
    r = cam.render(pose, [(2, box)], num_ids=3)
    d = pixel_rays(pose)
    t = 3.0 / d[..., 0]
    hit = np.stack([t * d[..., 0], t * d[..., 1], 1.0 + t * d[..., 2]], axis=-1)
    on_face = (np.abs(hit[..., 1]) <= 3.0) & (hit[..., 2] >= 0.0) & (hit[..., 2] <= 2.0)
    z_axis = pose[:3, 2]
    expected = (hit - pose[:3, 3]) @ z_axis
    np.testing.assert_allclose(r.depth[on_face], expected[on_face], rtol=1e-5)
    # the centre pixels see the face at 3 / cos(yaw)-ish distance, clearly not 3
    assert abs(float(r.depth[60, 80]) - 3.0 / math.cos(yaw) * math.cos(0.1)) < 0.1


def test_cylinder_seen_edge_on_depth_and_silhouette():
    """Side view of a vertical cylinder: depth from the circle equation, width from the tangents."""
    cam = DepthCamera(INTR, d_min=0.1, d_max=10.0)
    pose = pose_looking((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    dist, rad = 2.0, 0.3
    cyl = Cylinder((dist, 0.0, 1.0), rad, 1.0)
    r = cam.render(pose, [(2, cyl)], num_ids=3)
    d = pixel_rays(pose)
    row = 60
    hit_cols = []
    for col in range(INTR.width):
        dx, dy, dz = d[row, col]
        # (t dx - D)^2 + (t dy)^2 = r^2
        roots = np.roots([dx * dx + dy * dy, -2 * dist * dx, dist * dist - rad * rad])
        roots = roots[np.isreal(roots)].real
        z = 1.0 + roots * dz
        roots = roots[(roots > 0) & (np.abs(z - 1.0) <= 0.5)]
        if roots.size:
            hit_cols.append(col)
            assert abs(float(r.depth[row, col]) - roots.min()) < 1e-6
        else:
            assert r.labels[row, col] != 2
    # silhouette half-angle asin(r / D) -> pixel columns
    half = math.asin(rad / dist)
    expected = sum(1 for col in range(INTR.width) if abs(math.atan((col + 0.5 - INTR.cx) / INTR.fx)) <= half)
    assert abs(len(hit_cols) - expected) <= 1
    # the nearest point of the side is D - r away, at the image centre
    assert abs(float(np.nanmin(r.depth)) - (dist - rad)) < 2e-3


def test_cylinder_cap_seen_from_above_is_a_disc_at_constant_depth():
    cam = DepthCamera(INTR, d_min=0.1, d_max=10.0)
    pose = pose_looking((0.0, 0.0, 3.0), (0.0, 0.0, -1.0), up=(1.0, 0.0, 0.0))
    cyl = Cylinder((0.0, 0.0, 0.5), 0.4, 1.0)  # top cap at z = 1, 2 m below the camera
    r = cam.render(pose, [(2, cyl)], num_ids=3)
    d = pixel_rays(pose)
    t = 2.0 / -d[..., 2]
    in_disc = (t * d[..., 0]) ** 2 + (t * d[..., 1]) ** 2 <= 0.4 ** 2
    np.testing.assert_allclose(r.depth[in_disc], 2.0, atol=1e-6)
    assert np.all(r.labels[in_disc] == 2)
    # outside the disc the camera sees the floor at 3 m
    np.testing.assert_allclose(r.depth[r.labels == 1], 3.0, atol=1e-6)


def test_sphere_depth_matches_the_quadratic():
    cam = DepthCamera(INTR, d_min=0.1, d_max=10.0)
    pose = pose_looking((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    c, rad = np.array([2.5, 0.3, 1.2]), 0.4
    r = cam.render(pose, [(2, Sphere(tuple(c), rad))], num_ids=3)
    d = pixel_rays(pose).reshape(-1, 3)
    oc = np.array([0.0, 0.0, 1.0]) - c
    a = (d * d).sum(1)
    b = 2 * (d @ oc)
    cc = oc @ oc - rad * rad
    disc = b * b - 4 * a * cc
    hit = disc >= 0
    t = (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a)
    hit &= t > 0
    depth = r.depth.reshape(-1)
    labels = r.labels.reshape(-1)
    assert hit.sum() > 500
    np.testing.assert_allclose(depth[hit], t[hit], rtol=1e-9, atol=1e-6)
    assert np.all(labels[hit] == 2) and not np.any(labels[~hit] == 2)
    # the sphere's nearest optical-axis depth is its front point c_x - r
    assert abs(depth[hit].min() - (c[0] - rad)) < 1e-3


def test_nearest_primitive_wins_and_range_limits_give_nan():
    cam = DepthCamera(INTR, d_min=0.5, d_max=4.0)
    pose = pose_looking((0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
    near = Box((2.0, 0.0, 1.0), (0.2, 0.2, 0.2))
    far = Box((3.0, 0.0, 1.0), (0.2, 2.0, 2.0))
    beyond = Box((6.0, 0.0, 1.0), (0.2, 20.0, 20.0))
    r = cam.render(pose, [(3, far), (2, near), (4, beyond)], num_ids=5)
    assert r.labels[60, 80] == 2 and abs(r.depth[60, 80] - 1.9) < 1e-6
    assert r.labels[60, 120] == 3 and abs(r.depth[60, 120] - 2.9) < 1e-6
    # the wall at 5.9 m lies beyond d_max: NaN depth, label 0; so does the sky
    assert np.isnan(r.depth[5, 5]) and r.labels[5, 5] == 0
    # the far box alone would cover more pixels than it shows: projected counts the hidden part
    assert r.projected[3] > np.count_nonzero(r.labels == 3)


def test_ray_functions_handle_inside_origins_and_horizontal_rays():
    d = np.array([1.0, 0.0, -1.0])
    dz0 = np.array([0.0, 0.0, 0.0])
    # origin inside: no hit
    assert np.isinf(ray_box(np.zeros(3), d, dz0 + 0.0, dz0, -np.ones(3), np.ones(3))).all()
    assert np.isinf(ray_sphere(np.zeros(3), d, dz0, dz0, (0.0, 0.0, 0.0), 1.0)).all()
    # horizontal rays (dz = 0), e.g. the laser: box at x in [2, 3]
    t = ray_box(np.array([0.0, 0.0, 0.2]), np.array([1.0, -1.0]), np.zeros(2), np.zeros(2),
                np.array([2.0, -1.0, 0.0]), np.array([3.0, 1.0, 1.0]))
    assert t[0] == pytest.approx(2.0) and np.isinf(t[1])
    t = ray_cylinder(np.array([0.0, 0.0, 0.2]), np.array([1.0]), np.array([0.0]), np.array([0.0]), (2.0, 0.0, 0.5), 0.5, 1.0)
    assert t[0] == pytest.approx(1.5)


def test_world_meshes_agree_with_the_ray_caster():
    """The dashboard's meshes come from the same primitives: mesh ray hits match the depth."""
    import trimesh

    world = load_world("lab")
    cam = DepthCamera(INTR, d_min=0.1, d_max=10.0)
    pose = pose_looking((0.3, 0.0, 0.97), (1.0, 0.15, -0.2))
    r = cam.render(pose, world.primitives(), world.num_ids)
    scene = trimesh.util.concatenate([m for _, m, _ in world.meshes()])
    rng = np.random.default_rng(0)
    vs, us = rng.integers(0, INTR.height, 150), rng.integers(0, INTR.width, 150)
    d = pixel_rays(pose)[vs, us]
    # Moller-Trumbore against every triangle (independent of the analytic ray functions)
    tri = scene.triangles  # (T, 3, 3)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    o = pose[:3, 3]
    p = np.cross(d[:, None, :], e2[None])  # (R, T, 3)
    det = np.einsum("rtk,tk->rt", p, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - tri[:, 0]  # (T, 3)
        u = np.einsum("rtk,tk->rt", p, s) * inv
        qv = np.cross(s, e1)  # (T, 3)
        v = np.einsum("rk,tk->rt", d, qv) * inv
        t = np.einsum("tk,tk->t", e2, qv)[None] * inv
    ok_tri = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-6)
    t_mesh = np.where(ok_tri, t, np.inf).min(axis=1)  # d has optical-axis component 1: t is depth
    depth = r.depth[vs, us]
    ok = np.isfinite(depth)
    assert ok.sum() > 100
    np.testing.assert_allclose(depth[ok], t_mesh[ok], atol=0.02)


def _slab_reference(o, d, lower, upper):
    """The textbook slab test, one ray at a time."""
    t_near, t_far = -np.inf, np.inf
    for a in range(3):
        if d[a] == 0.0:
            if not lower[a] <= o[a] <= upper[a]:
                return np.inf
            continue
        t1, t2 = (lower[a] - o[a]) / d[a], (upper[a] - o[a]) / d[a]
        t_near, t_far = max(t_near, min(t1, t2)), min(t_far, max(t1, t2))
    return t_near if t_near <= t_far and t_near > 1e-6 else np.inf


def test_ray_box_in_place_equals_a_per_ray_slab_test():
    rng = np.random.default_rng(2)
    lower, upper = np.array([0.5, -0.4, 0.0]), np.array([1.5, 0.6, 0.9])
    for o in (np.array([-1.0, 0.1, 0.5]), np.array([1.0, 0.1, 0.5]), np.array([0.7, -2.0, 1.3])):
        d = rng.normal(size=(3, 40, 30))
        d[0, :5] = 0.0  # rays parallel to a slab
        d[2, 5:10] = 0.0
        got = ray_box(o, d[0], d[1], d[2], lower, upper)
        ref = np.array([[_slab_reference(o, d[:, i, j], lower, upper) for j in range(30)] for i in range(40)])
        np.testing.assert_allclose(got, ref, rtol=1e-12)
        assert np.isfinite(got).any() or np.all(np.isinf(ref))
    assert float(ray_box(np.zeros(3), np.float64(1.0), np.float64(0.0), np.float64(0.0), lower - [0, 0, 0.1], upper)) == 0.5


def test_ray_directions_are_the_pixel_rays_rotated_into_map():
    cam = DepthCamera(INTR)
    pose = np.eye(4)
    pose[:3, :3] = np.linalg.qr(np.random.default_rng(3).normal(size=(3, 3)))[0]
    dx, dy, dz = cam.ray_directions(pose)
    u, v = 17, 93
    ray = np.array([(u + 0.5 - INTR.cx) / INTR.fx, (v + 0.5 - INTR.cy) / INTR.fy, 1.0])
    np.testing.assert_allclose([dx[v, u], dy[v, u], dz[v, u]], pose[:3, :3] @ ray, rtol=1e-13)
    assert dx.flags.c_contiguous and dx.shape == (INTR.height, INTR.width)
