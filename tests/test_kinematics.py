"""Head kinematic chain against hand computations."""

import math

import numpy as np
import pytest

from tracker.config import HeadChain
from tracker.kinematics import camera_poses, look_at_angles, project, world_to_camera
from tracker.types import CameraIntrinsics


def test_camera_pose_at_zero_configuration():
    h = HeadChain()
    T = camera_poses(np.zeros(5))
    # Optical axis z points along the base's x, image x to the right (-y), image y down (-z).
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)
    expected = np.add(np.add(h.pan_joint_xyz, h.tilt_joint_xyz), h.camera_xyz)
    np.testing.assert_allclose(T[:3, 3], expected, atol=1e-12)


def test_base_yaw_pan_and_tilt_compose():
    # theta = 90 deg and pan = -90 deg cancel: the camera looks along map x again.
    T = camera_poses(np.array([1.0, 2.0, math.pi / 2, -math.pi / 2, 0.0]))
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)
    # Positive tilt looks up: the optical axis gains a +z component sin(tilt).
    up = camera_poses(np.array([0, 0, 0, 0, 0.4]))
    assert up[2, 2] == pytest.approx(math.sin(0.4))
    down = camera_poses(np.array([0, 0, 0, 0, -0.4]))
    assert down[2, 2] == pytest.approx(-math.sin(0.4))


def test_batch_equals_single():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, size=(7, 5))
    batch = camera_poses(q)
    for i in range(7):
        np.testing.assert_allclose(batch[i], camera_poses(q[i]), atol=1e-12)


def test_look_at_centres_the_target_in_the_image():
    intr = CameraIntrinsics.from_fov(160, 120)
    rng = np.random.default_rng(1)
    for _ in range(20):
        base = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-3, 3), 0.0, 0.0])
        target = np.array([base[0] + rng.uniform(1, 4) * math.cos(base[2] + rng.uniform(-1, 1)),
                           base[1] + rng.uniform(1, 4) * math.sin(base[2] + rng.uniform(-1, 1)), rng.uniform(0.2, 1.2)])
        q = base.copy()
        q[3:] = look_at_angles(base, target)
        u, v, z = project(world_to_camera(target[None], camera_poses(q)), intr)
        assert z[0] > 0
        assert abs(u[0] - intr.cx) < 1e-3 and abs(v[0] - intr.cy) < 1e-3


def test_look_at_angles_equals_the_fixed_point_iteration_on_camera_poses():
    """The base's part of the chain is computed once; each step must still be camera_poses'."""
    rng = np.random.default_rng(3)
    q = rng.uniform([-3, -3, -3, 0, 0], [3, 3, 3, 0, 0], (40, 5))
    target = np.array([1.0, -0.5, 0.7])
    ref = q.copy()
    c, s = np.cos(ref[:, 2]), np.sin(ref[:, 2])
    h = HeadChain()
    dx, dy = target[0] - ref[:, 0], target[1] - ref[:, 1]
    bx = c * dx + s * dy - h.pan_joint_xyz[0]
    by = -s * dx + c * dy - h.pan_joint_xyz[1]
    ref[:, 3] = np.arctan2(by, bx)
    ref[:, 4] = np.arctan2(target[2] - h.pan_joint_xyz[2] - h.camera_xyz[2], np.hypot(bx, by))
    for _ in range(8):
        poses = camera_poses(ref)
        pc = np.einsum("mji,mj->mi", poses[:, :3, :3], target - poses[:, :3, 3])
        ref[:, 3] -= np.arctan2(pc[:, 0], pc[:, 2])
        ref[:, 4] -= np.arctan2(pc[:, 1], np.hypot(pc[:, 0], pc[:, 2]))
    ref[:, 3] = (ref[:, 3] + np.pi) % (2 * np.pi) - np.pi
    assert np.array_equal(look_at_angles(q, target), ref[:, 3:5])
    poses = camera_poses(np.column_stack([q[:, :3], ref[:, 3:5]]))
    axis = poses[:, :3, 2]
    to_target = target - poses[:, :3, 3]
    np.testing.assert_allclose(np.einsum("mi,mi->m", axis, to_target / np.linalg.norm(to_target, axis=1, keepdims=True)), 1.0, atol=1e-9)


def test_camera_poses_of_a_batch_match_single_calls_and_a_custom_chain():
    rng = np.random.default_rng(4)
    q = rng.uniform(-2, 2, (10, 5))
    chain = HeadChain(camera_xyz=(0.1, 0.0, 0.3))
    batch = camera_poses(q, chain)
    for k in range(10):
        np.testing.assert_allclose(batch[k], camera_poses(q[k], chain), atol=1e-12)
    assert not np.allclose(batch, camera_poses(q))  # the chain's constants are not mixed up between chains
