"""Camera pose from the robot configuration q through the HSR's fixed head chain.

The chain is ``map -> base_footprint`` (x, y, theta), ``-> head_pan_link`` (rotation about z by
pan), ``-> head_tilt_link`` (rotation about -y by tilt, so positive tilt looks up),
``-> head_rgbd_sensor_rgb_frame`` (the fixed URDF offset, optical frame z forward). Everything is
vectorised over a batch of configurations, so candidate views are scored in one pass.
"""

from __future__ import annotations

import functools

import numpy as np

from .config import HeadChain
from .types import CameraIntrinsics

__all__ = ["camera_poses", "camera_pose", "rpy_matrix", "world_to_camera", "project", "look_at_angles", "wrap_angle"]


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def _rot_z(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 2] = s
    out[..., 2, 0] = -s
    out[..., 2, 2] = c
    out[..., 1, 1] = 1.0
    return out


@functools.lru_cache(maxsize=32)
def _chain(head: HeadChain) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The head chain's constants, computed once per chain: the optical frame's fixed rotation
    (rpy_matrix of camera_rpy) and the three joint offsets, read-only."""
    out = (rpy_matrix(*head.camera_rpy), np.asarray(head.pan_joint_xyz, dtype=np.float64),
           np.asarray(head.tilt_joint_xyz, dtype=np.float64), np.asarray(head.camera_xyz, dtype=np.float64))
    for a in out:
        a.flags.writeable = False
    return out


_DEFAULT_HEAD = HeadChain()


def _base_part(q: np.ndarray, pan_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R_map_base (M, 3, 3) and the pan joint's position (M, 3) for configurations q (M, 5)."""
    r_base = _rot_z(q[:, 2])
    p_base = np.zeros((q.shape[0], 3))
    p_base[:, 0] = q[:, 0]
    p_base[:, 1] = q[:, 1]
    return r_base, p_base + r_base @ pan_xyz


def _head_part(out: np.ndarray, r_base: np.ndarray, p_pan: np.ndarray, pan: np.ndarray, tilt: np.ndarray,
               chain: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """T_map_camera into ``out`` (M, 4, 4) from the base part and the head angles."""
    r_cam_fixed, _, tilt_xyz, camera_xyz = chain
    r_pan = r_base @ _rot_z(pan)
    r_tilt = r_pan @ _rot_y(-tilt)
    out[:, :3, :3] = r_tilt @ r_cam_fixed
    p_tilt = p_pan + r_pan @ tilt_xyz
    out[:, :3, 3] = p_tilt + r_tilt @ camera_xyz
    return out


def _new_poses(m: int) -> np.ndarray:
    out = np.empty((m, 4, 4))
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0
    return out


def camera_poses(q: np.ndarray, head: HeadChain | None = None) -> np.ndarray:
    """T_map_camera for a batch of configurations.

    Args:
        q: (M, 5) or (5,) array of (x, y, theta, pan, tilt).
        head: the fixed head chain; HSR defaults if None.

    Returns:
        (M, 4, 4) homogeneous transforms (or (4, 4) for a single q) from the optical frame to ``map``.
    """
    chain = _chain(head or _DEFAULT_HEAD)
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    r_base, p_pan = _base_part(q, chain[1])
    out = _head_part(_new_poses(q.shape[0]), r_base, p_pan, q[:, 3], q[:, 4], chain)
    return out[0] if single else out


def camera_pose(q, head: HeadChain | None = None) -> np.ndarray:
    """T_map_camera (4, 4) for one configuration (a RobotConfiguration or a 5-vector)."""
    arr = q.as_array() if hasattr(q, "as_array") else np.asarray(q, dtype=np.float64)
    return camera_poses(arr, head)


def world_to_camera(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Express (N, 3) map points in each camera's optical frame.

    Args:
        points: (N, 3) points in ``map``.
        poses: (M, 4, 4) or (4, 4) camera poses T_map_camera.

    Returns:
        (M, N, 3) (or (N, 3) for a single pose) points in the optical frame.
    """
    poses = np.asarray(poses)
    single = poses.ndim == 2
    poses = poses[None] if single else poses
    r = poses[:, :3, :3]
    t = poses[:, :3, 3]
    # p_cam = R^T (p - t)
    rel = points[None, :, :] - t[:, None, :]
    out = np.einsum("mji,mnj->mni", r, rel)
    return out[0] if single else out


def project(points_cam: np.ndarray, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pinhole projection of optical-frame points: returns (u, v, depth z); u, v are NaN for z <= 0."""
    z = points_cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        safe = np.where(z > 1e-9, z, np.nan)
        u = intrinsics.fx * points_cam[..., 0] / safe + intrinsics.cx
        v = intrinsics.fy * points_cam[..., 1] / safe + intrinsics.cy
    return u, v, z


def look_at_angles(q: np.ndarray, target: np.ndarray, head: HeadChain | None = None, iterations: int = 8) -> np.ndarray:
    """Head (pan, tilt) that put ``target`` on the optical axis for the base poses in ``q``.

    Starts from the geometric angles at the pan joint and corrects for the camera's offset
    with a few fixed-point iterations on the projected angular error; the base's part of the
    chain is computed once, each iteration redoes only the head's.

    Args:
        q: (M, 5) or (5,) configurations; only (x, y, theta) are used.
        target: (3,) point in ``map`` or (M, 3) one per configuration.

    Returns:
        (M, 2) or (2,) array of (pan, tilt), not clamped to joint limits.
    """
    head = head or _DEFAULT_HEAD
    chain = _chain(head)
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q).copy()
    target = np.broadcast_to(np.asarray(target, dtype=np.float64), (q.shape[0], 3))
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    dx = target[:, 0] - q[:, 0]
    dy = target[:, 1] - q[:, 1]
    bx = c * dx + s * dy - head.pan_joint_xyz[0]
    by = -s * dx + c * dy - head.pan_joint_xyz[1]
    dz = target[:, 2] - head.pan_joint_xyz[2] - head.camera_xyz[2]
    pan = q[:, 3]
    tilt = q[:, 4]
    pan[:] = np.arctan2(by, bx)
    tilt[:] = np.arctan2(dz, np.hypot(bx, by))
    r_base, p_pan = _base_part(q, chain[1])
    poses = _new_poses(q.shape[0])
    for _ in range(iterations):
        _head_part(poses, r_base, p_pan, pan, tilt, chain)
        rel = target - poses[:, :3, 3]
        pc = np.einsum("mji,mj->mi", poses[:, :3, :3], rel)
        pan -= np.arctan2(pc[:, 0], pc[:, 2])
        tilt -= np.arctan2(pc[:, 1], np.hypot(pc[:, 0], pc[:, 2]))
    q[:, 3] = wrap_angle(pan)
    out = q[:, 3:5]
    return out[0] if single else out
