"""FOV-cone sensor model (eq. 13, 32) and occlusion-aware visibility (fig. 3)."""

import math

import numpy as np
import pytest

from tracker.config import SensorConfig
from tracker.kinematics import camera_poses, look_at_angles, project, world_to_camera
from tracker.sensor import SensorModel, depth_coefficient, frustum_volume, in_fov, occluded, visible
from tracker.types import BoxOccluder, CameraIntrinsics, InvalidInputError, SphereOccluder

K = CameraIntrinsics.from_fov(160, 120, 58.0, 45.0)
CFG = SensorConfig()


def axis_pose(origin=(0.0, 0.0, 1.0)):
    """Optical frame looking along map +x: z_cam = +x, x_cam = -y, y_cam = -z."""
    t = np.eye(4)
    t[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t[:3, 3] = origin
    return t


def reference_in_fov(points, pose, cfg):
    u, v, z = project(world_to_camera(points, pose), K)
    with np.errstate(invalid="ignore"):
        return (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height) & (z >= cfg.d_min) & (z <= cfg.d_max)


def test_depth_coefficient_matches_eq32():
    cfg = SensorConfig(d_max=4.0, depth_slope=2.0)
    d = np.array([0.0, 3.5, 4.0, 5.0, 100.0])
    expect = [1.0 / (1.0 + math.exp(2.0 * (x - 4.0))) for x in d[:4]] + [0.0]
    np.testing.assert_allclose(depth_coefficient(d, cfg), expect, rtol=1e-12, atol=1e-300)
    assert depth_coefficient(4.0, cfg) == pytest.approx(0.5, abs=1e-15)


def test_in_fov_angles_and_range_on_axis_camera():
    pose = axis_pose()
    h = math.radians(29.0)
    pts = np.array([
        [5.0, 0.0, 1.0],  # on the axis
        [5.0, 5.0 * math.tan(h - 0.01), 1.0],  # 28.4 deg left: inside
        [5.0, 5.0 * math.tan(h + 0.01), 1.0],  # 29.6 deg left: outside
        [5.0, 0.0, 1.0 + 5.0 * math.tan(math.radians(22.5) - 0.01)],  # just under the top edge
        [5.0, 0.0, 1.0 + 5.0 * math.tan(math.radians(22.5) + 0.01)],  # above it
        [0.3, 0.0, 1.0],  # nearer than d_min = 0.4
        [10.5, 0.0, 1.0],  # beyond d_max = 10
        [-2.0, 0.0, 1.0],  # behind the camera
    ])
    assert in_fov(pts, pose, K, CFG).tolist() == [True, True, False, True, False, False, False, False]


def test_in_fov_matches_projection_for_many_poses():
    rng = np.random.default_rng(1)
    q = np.column_stack([rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7), rng.uniform(-3, 3, 7), rng.uniform(-1, 1, 7), rng.uniform(-0.8, 0.4, 7)])
    poses = camera_poses(q)
    pts = rng.uniform([-6, -6, 0], [6, 6, 2], (3000, 3))
    got = in_fov(pts, poses, K, CFG)
    assert got.shape == (7, 3000)
    ref = np.stack([reference_in_fov(pts, p, CFG) for p in poses])
    assert np.array_equal(got, ref)
    assert 0.05 < got.mean() < 0.5  # the test exercises both outcomes


def dense_segment_reference(origins, points, inside):
    s = np.linspace(0.0, 1.0, 20001)
    out = np.zeros((len(origins), len(points)), dtype=bool)
    for i, o in enumerate(origins):
        for j, p in enumerate(points):
            out[i, j] = inside(o[None] + s[:, None] * (p - o)[None]).any()
    return out


def test_occluded_box_matches_dense_sampling():
    rng = np.random.default_rng(2)
    box = BoxOccluder(center=(1.5, 0.2, 0.6), size=(0.4, 1.0, 0.8))
    lo, hi = box.lower, box.upper
    origins = np.array([[0.0, 0.0, 1.0], [0.2, -1.0, 1.3], [3.0, 0.5, 0.2]])
    pts = rng.uniform([0.5, -1.5, 0.0], [3.0, 1.5, 1.5], (60, 3))
    got = occluded(pts, origins, [box])
    ref = dense_segment_reference(origins, pts, lambda x: np.all((x > lo) & (x < hi), axis=1))
    assert np.array_equal(got, ref)
    assert 0.1 < got.mean() < 0.9


def test_occluded_box_analytic_cases():
    box = BoxOccluder(center=(2.0, 0.0, 0.5), size=(0.4, 1.0, 1.0))
    o = np.array([0.0, 0.0, 0.5])
    pts = np.array([
        [3.0, 0.0, 0.5],  # straight through (segment parallel to y and z faces)
        [1.5, 0.0, 0.5],  # in front of the box
        [3.0, 0.8, 0.5],  # enters at x = 1.8 with y = 0.48 < 0.5
        [2.0, 0.0, 0.5],  # inside the box
        [3.0, 0.0, 1.2],  # z at x = 1.8 is 0.92 < 1: crosses the box
        [3.0, 0.0, 2.0],  # over the top: z at x=1.8 is 1.40
    ])
    # Row 2: y(x) = 0.8 x / 3, entering x = 1.8 at y = 0.48 < 0.5: crosses the corner region.
    assert occluded(pts, o, [box])[0].tolist() == [True, False, True, True, True, False]
    assert occluded(np.array([[3.0, 1.0, 0.5]]), o, [box])[0, 0] == False  # y = 0.6 at x = 1.8  # noqa: E712


def test_occluded_sphere_matches_dense_sampling():
    rng = np.random.default_rng(3)
    sph = SphereOccluder(center=(1.5, 0.0, 0.8), radius=0.35)
    c = np.asarray(sph.center)
    origins = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.5]])
    pts = rng.uniform([0.5, -1.0, 0.0], [3.0, 1.0, 1.6], (80, 3))
    got = occluded(pts, origins, [sph])
    ref = dense_segment_reference(origins, pts, lambda x: np.sum((x - c) ** 2, axis=1) < sph.radius**2)
    assert np.array_equal(got, ref)
    assert 0.1 < got.mean() < 0.9


def test_visible_hides_behind_box_and_nearer_depth():
    pose = axis_pose()
    box = BoxOccluder(center=(2.0, 1.0, 1.0), size=(0.2, 0.6, 0.6))
    pts = np.array([
        [4.0, 0.0, 1.0],  # plain in view; depth reading farther (5 m): visible
        [4.0, 2.0, 1.0],  # behind the box: hidden
        [4.0, -1.0, 1.0],  # depth reading 2 m: nearer by 2 m > margin: hidden
        [4.0, -0.5, 0.5],  # depth reading 3.9 m: nearer by 0.1 m < margin 0.15: visible
        [4.0, 0.5, 1.5],  # NaN depth: no information: visible
        [-4.0, 0.0, 1.0],  # behind the camera
    ])
    depth = np.full((K.height, K.width), np.nan, dtype=np.float32)
    u, v, z = project(world_to_camera(pts, pose), K)
    for i, val in [(0, 5.0), (2, 2.0), (3, 3.9)]:
        depth[int(v[i]), int(u[i])] = val
    assert visible(pts, pose, K, CFG, [box], depth).tolist() == [True, False, False, True, True, False]
    # The same with a half-resolution depth image indexed at the scaled pixel.
    small = np.full((K.height // 2, K.width // 2), np.nan, dtype=np.float32)
    for i, val in [(0, 5.0), (2, 2.0), (3, 3.9)]:
        small[int(v[i] / 2), int(u[i] / 2)] = val
    assert visible(pts, pose, K, CFG, [box], small).tolist() == [True, False, False, True, True, False]


def test_visible_many_poses_equals_single_pose_calls():
    rng = np.random.default_rng(4)
    base = np.column_stack([rng.uniform(-1, 0, 16), rng.uniform(-1, 1, 16), np.zeros(16)])
    q = np.column_stack([base, np.zeros((16, 2))])
    q[:, 3:5] = look_at_angles(q, np.array([2.0, 0.0, 0.6]))
    poses = camera_poses(q)
    pts = rng.normal([2.0, 0.0, 0.6], 0.5, (500, 3))
    occ = [BoxOccluder(center=(1.2, 0.0, 0.5), size=(0.3, 0.8, 1.0)), SphereOccluder(center=(1.0, 0.6, 0.9), radius=0.2)]
    got = visible(pts, poses, K, CFG, occ)
    for m in range(16):
        ref = reference_in_fov(pts, poses[m], CFG) & ~occluded(pts, poses[m, :3, 3], occ)[0]
        assert np.array_equal(got[m], ref)


def test_frustum_volume_from_fov_angles():
    cfg = SensorConfig()
    expect = (2 * math.tan(math.radians(29.0))) * (2 * math.tan(math.radians(22.5))) * (10.0**3 - 0.4**3) / 3.0
    assert frustum_volume(K, cfg) == pytest.approx(expect, rel=1e-12)


def test_log_likelihood_miss_and_hit_match_eq13():
    cfg = SensorConfig(d_max=4.0, depth_slope=2.0, p_d=0.9, p_e=0.1, detection_variance=0.3)
    model = SensorModel(cfg)
    pose = axis_pose()
    pts = np.array([[3.5, 0.0, 1.0], [2.0, 0.2, 0.9], [-1.0, 0.0, 1.0]])  # two in view, one behind
    d = np.linalg.norm(pts - pose[:3, 3], axis=1)
    xi = 1.0 / (1.0 + np.exp(2.0 * (d - 4.0)))
    miss = model.log_likelihood(pts, pose, K)
    np.testing.assert_allclose(miss, [math.log(1 - 0.9 * xi[0]), math.log(1 - 0.9 * xi[1]), math.log(0.9)], rtol=1e-12)
    zpt = np.array([3.0, 0.1, 1.1])
    hit = model.log_likelihood(pts, pose, K, target_point=zpt)
    gauss = [(2 * math.pi * 0.3) ** -1.5 * math.exp(-np.sum((p - zpt) ** 2) / (2 * 0.3)) for p in pts[:2]]
    vol = frustum_volume(K, cfg)
    np.testing.assert_allclose(np.exp(hit), [0.9 * xi[0] * gauss[0], 0.9 * xi[1] * gauss[1], 0.1 / vol], rtol=1e-10)


def test_bad_inputs_raise():
    pose = axis_pose()
    with pytest.raises(InvalidInputError, match="points"):
        in_fov(np.zeros((4, 2)), pose, K, CFG)
    bad = pose.copy()
    bad[0, 3] = np.nan
    with pytest.raises(InvalidInputError, match="camera poses"):
        visible(np.zeros((4, 3)), bad, K, CFG)
    with pytest.raises(InvalidInputError, match="target_point"):
        SensorModel(CFG).log_likelihood(np.zeros((4, 3)), pose, K, target_point=[np.inf, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="depth"):
        visible(np.zeros((4, 3)), np.stack([pose, pose]), K, CFG, depth=np.zeros((120, 160)))


def slab_reference(origins, points, box):
    """Plain float64 slab test of every segment origin -> point against one box (t in (0, 1))."""
    o = origins[:, None, :]
    d = points[None, :, :] - o
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (box.lower - o) / d
        t2 = (box.upper - o) / d
    t_enter = np.maximum(np.nanmax(np.fmin(t1, t2), axis=2), 0.0)
    t_exit = np.minimum(np.nanmin(np.fmax(t1, t2), axis=2), 1.0)
    return t_enter < t_exit


def test_box_shadow_kernel_equals_slab_test_including_origins_on_faces_and_inside():
    rng = np.random.default_rng(5)
    generic = []
    for _ in range(20):
        box = BoxOccluder(center=tuple(rng.uniform([-1, -1, 0.2], [1, 1, 1.2])), size=tuple(rng.uniform(0.2, 1.5, 3)))
        origins = rng.uniform([-3, -3, 0], [3, 3, 2], (60, 3))
        origins[::6, 0] = box.upper[0]  # on the +x face plane
        origins[1::6, 2] = box.lower[2]  # on the -z face plane
        origins[2::6] = box.center  # inside the box
        pts = rng.uniform([-4, -4, 0], [4, 4, 2], (400, 3))
        got = occluded(pts, origins, [box])
        ref = slab_reference(origins, pts, box)
        assert np.array_equal(got, ref)
        assert got[2::6].all()  # an origin inside a box sees nothing
        generic.append(got[3::6].mean())
    assert 0.05 < np.mean(generic) < 0.5  # the test exercises both outcomes


def test_occluder_culling_keeps_masks_for_views_away_from_the_occluder():
    rng = np.random.default_rng(6)
    q = np.column_stack([rng.uniform(-2, 2, (200, 2)), rng.uniform(-np.pi, np.pi, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-0.8, 0.4, 200)])
    poses = camera_poses(q)
    occ = [BoxOccluder(center=(2.5, 0.5, 0.6), size=(0.6, 0.8, 1.2)), SphereOccluder(center=(-2.0, -1.0, 0.9), radius=0.4)]
    pts = rng.uniform([-5, -5, 0], [5, 5, 2], (1500, 3))
    got = visible(pts, poses, K, CFG, occ)
    ref = np.stack([reference_in_fov(pts, p, CFG) for p in poses])
    ref &= ~slab_reference(poses[:, :3, 3], pts, occ[0])
    c = np.asarray(occ[1].center)
    d = pts[None] - poses[:, None, :3, 3]
    f = c - poses[:, None, :3, 3]
    t = np.clip(np.sum(f * d, axis=2) / np.sum(d * d, axis=2), 0.0, 1.0)
    ref &= ~(np.sum((f - t[..., None] * d) ** 2, axis=2) < occ[1].radius ** 2)
    assert np.array_equal(got, ref)
    hidden = np.stack([reference_in_fov(pts, p, CFG) for p in poses]) & ~ref
    assert hidden.sum() > 100  # both occluders hide particles from some views


def test_culled_batched_visibility_equals_per_pose_calls_in_a_furnished_room():
    """Many poses (bounding-box culling of frustum and occluders on) against one call per pose
    (culling off), for a tracked and a broad belief among walls, furniture and spheres."""
    rng = np.random.default_rng(11)
    walls = [BoxOccluder(center=(0.0, 3.05, 1.25), size=(8.2, 0.1, 2.5)), BoxOccluder(center=(4.05, 0.0, 1.25), size=(0.1, 6.0, 2.5)),
             BoxOccluder(center=(1.6, 0.0, 0.36), size=(1.0, 1.6, 0.72)), BoxOccluder(center=(-2.5, 1.2, 0.35), size=(0.8, 0.8, 0.7))]
    occ = walls + [SphereOccluder(center=(1.0, 0.3, 0.9), radius=0.2), BoxOccluder(center=(1.1, -0.4, 0.6), size=(0.2, 0.3, 1.2))]
    target = np.array([2.2, 0.1, 0.8])
    m = 48
    q = np.column_stack([rng.uniform(-3, 3.5, m), rng.uniform(-2.5, 2.5, m), np.zeros((m, 3))])
    q[:, 2] = np.arctan2(target[1] - q[:, 1], target[0] - q[:, 0]) + rng.normal(0.0, 0.4, m)
    q[:, 3:5] = look_at_angles(q, target)
    poses = camera_poses(q)
    for spread in (0.05, 0.6):
        pts = rng.normal(target, spread, (700, 3))
        got = visible(pts, poses, K, CFG, occ)
        for k in range(m):
            assert np.array_equal(got[k], visible(pts, poses[k], K, CFG, occ))
        seen = got.mean()
        assert 0.05 < seen < 0.95  # both outcomes occur


def test_depth_hidden_points_match_a_per_point_lookup():
    rng = np.random.default_rng(12)
    pose = axis_pose((0.0, 0.0, 1.0))
    pts = rng.uniform([0.2, -2.0, -0.5], [6.0, 2.0, 2.5], (3000, 3))
    depth = rng.uniform(0.3, 5.0, (120, 160)).astype(np.float32)
    depth[rng.random((120, 160)) < 0.1] = np.nan
    for image in (depth, depth[::2, ::2]):  # also at half the intrinsics' resolution
        got = visible(pts, pose, K, CFG, depth=image)
        fov = reference_in_fov(pts, pose, CFG)
        u, v, z = project(world_to_camera(pts, pose), K)
        h, w = image.shape
        ref = fov.copy()
        for i in np.flatnonzero(fov):
            d = float(image[min(int(v[i] * h / K.height), h - 1), min(int(u[i] * w / K.width), w - 1)])
            if math.isfinite(d) and d > 0.0 and d < z[i] - CFG.occlusion_margin:
                ref[i] = False
        assert np.array_equal(got, ref)
        assert 0 < (fov & ~got).sum() < fov.sum()  # the depth image hides some of the points in view


def test_points_on_a_wall_face_are_not_hidden_by_that_wall():
    """Particles kept in the room by its bounds lie exactly on a wall's face plane: the segment to
    them ends on the face without entering the wall (a product with 1 / d instead of a division
    made t_enter one ulp below 1 and hid about half of them)."""
    rng = np.random.default_rng(13)
    wall = BoxOccluder(center=(4.05, 0.0, 1.25), size=(0.1, 6.0, 2.5))
    pts = np.column_stack([np.full(400, 4.0), rng.uniform(-2.5, 2.5, 400), rng.uniform(0.1, 2.0, 400)])
    origins = rng.uniform([-2.0, -2.0, 0.5], [3.5, 2.0, 1.3], (30, 3))
    assert not occluded(pts, origins, [wall]).any()
    q = np.column_stack([origins[:, :2], np.zeros((30, 3))])
    q[:, 3:5] = look_at_angles(q, np.array([4.0, 0.0, 1.0]))
    poses = camera_poses(q)
    assert np.array_equal(visible(pts, poses, K, CFG, [wall]), visible(pts, poses, K, CFG))
    assert visible(pts, poses, K, CFG).mean() > 0.1  # many of them are in view
