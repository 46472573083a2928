"""What the robot believes about its own configuration: drifting wheel odometry and noisy head encoders.

**Odometry** (:class:`WheelOdometry`, parameters :class:`hsr_bridge.sim.sensing.OdometryNoiseParams`).
The believed base pose starts at the true start pose (the odometry frame is the map at t = 0) and
integrates, every physics step, the measured body-frame displacement

    dx_m = (1 + e_t) dx + sigma_t sqrt(|ds|) n_x,   dy_m = (1 + e_t) dy + sigma_t sqrt(|ds|) n_y,
    dth_m = (1 + e_r) dth + sqrt(sigma_ht^2 |ds| + sigma_hr^2 |dth|) n_th,

where (dx, dy, dth) is the true displacement of the step in the base frame (at the mid-step
heading, as the base model integrates), ``|ds| = hypot(dx, dy)``, n ~ N(0, 1), and e_t, e_r are
the run's systematic scale errors (drawn once). This is noise on the wheel velocities with a
variance proportional to speed / dt, so the pose error's variance grows linearly with distance
travelled and rotation, whatever the physics rate (the odometry motion model of Thrun, Burgard &
Fox 2005, sec. 5.4; systematic errors after Borenstein & Feng 1996).

**Head encoders** (:class:`HeadEncoders`, :class:`hsr_bridge.sim.sensing.EncoderNoiseParams`):
``reading = quantise(angle + b + n)``, a per-run calibration offset b and white noise n per
reading. The joint controller servoes the reading onto the goal, so a goal g is reached at the
true angle ``g - b`` (:meth:`HeadEncoders.joint_goal`).

With exact parameters both return the true values themselves and draw nothing.
"""

from __future__ import annotations

import math

import numpy as np

from tracker.kinematics import wrap_angle

from .sensing import EncoderNoiseParams, OdometryNoiseParams

__all__ = ["WheelOdometry", "HeadEncoders", "odom_from_map"]


def _wrap(a: float) -> float:
    return float(wrap_angle(a))


class WheelOdometry:
    """The believed base pose (x, y, theta) of one run.

    Args:
        params: drift parameters.
        start: (3,) the true start pose, where the belief starts.
        rng: the odometry stream (2 draws at construction for the scale errors, 3 per step).
    """

    def __init__(self, params: OdometryNoiseParams, start: np.ndarray, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.exact = params.exact
        self.pose = np.array(start[:3], dtype=np.float64)
        self.scale_error = 0.0
        self.rotation_scale_error = 0.0
        if not self.exact:
            e = rng.standard_normal(2)
            self.scale_error = float(params.scale_error_std * e[0])
            self.rotation_scale_error = float(params.rotation_scale_error_std * e[1])
        self.distance = 0.0
        """True distance travelled (m)."""

    def step(self, before: np.ndarray, after: np.ndarray) -> None:
        """Integrate one physics step of the true base pose from ``before`` to ``after`` ((3,) each)."""
        dth = _wrap(after[2] - before[2])
        mid = before[2] + 0.5 * dth
        c, s = math.cos(mid), math.sin(mid)
        wx, wy = after[0] - before[0], after[1] - before[1]
        dx, dy = c * wx + s * wy, -s * wx + c * wy
        ds = math.hypot(dx, dy)
        self.distance += ds
        if self.exact:
            self.pose[:] = after[:3]
            return
        p = self.params
        n = self.rng.standard_normal(3)
        trans_std = p.translation_noise * math.sqrt(ds)
        mx = (1.0 + self.scale_error) * dx + trans_std * n[0]
        my = (1.0 + self.scale_error) * dy + trans_std * n[1]
        mth = (1.0 + self.rotation_scale_error) * dth + math.sqrt(
            p.heading_noise_per_translation ** 2 * ds + p.heading_noise_per_rotation ** 2 * abs(dth)) * n[2]
        x, y, th = self.pose
        bmid = th + 0.5 * mth
        cb, sb = math.cos(bmid), math.sin(bmid)
        self.pose[:] = (x + cb * mx - sb * my, y + sb * mx + cb * my, _wrap(th + mth))


def odom_from_map(true_pose: np.ndarray, believed_pose: np.ndarray) -> np.ndarray:
    """(4, 4) transform taking map-frame points to the frame the robot believes it is in.

    A point fixed to the true base at ``true_pose`` is at ``believed_pose`` in the believed frame:
    ``T = T(believed) T(true)^-1`` (planar poses (x, y, theta); heights are unchanged). Exactly the
    identity when the two agree.
    """
    if np.array_equal(np.asarray(true_pose)[:3], np.asarray(believed_pose)[:3]):
        return np.eye(4)

    def planar(pose) -> np.ndarray:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        return np.array([[c, -s, 0.0, pose[0]], [s, c, 0.0, pose[1]], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])

    return planar(believed_pose) @ np.linalg.inv(planar(true_pose))


class HeadEncoders:
    """Pan and tilt readings of one run.

    Args:
        params: offset, noise and resolution.
        rng: the encoder stream (2 draws at construction for the offsets, 2 per reading).
    """

    def __init__(self, params: EncoderNoiseParams, rng: np.random.Generator):
        self.params = params
        self.rng = rng
        self.exact = params.exact
        self.offset = np.zeros(2) if self.exact else params.offset_std_rad * rng.standard_normal(2)
        """(2,) calibration offsets (rad) of pan and tilt."""

    def read(self, angles: np.ndarray) -> np.ndarray:
        """(2,) readings of the true (pan, tilt)."""
        if self.exact:
            return np.array(angles, dtype=np.float64)
        p = self.params
        r = np.asarray(angles, dtype=np.float64) + self.offset + p.noise_std_rad * self.rng.standard_normal(2)
        if p.resolution_rad > 0:
            r = np.round(r / p.resolution_rad) * p.resolution_rad
        return r

    def joint_goal(self, pan: float | None, tilt: float | None) -> tuple[float | None, float | None]:
        """The true joint angles at which the readings equal the goals (None stays None)."""
        if self.exact:
            return pan, tilt
        return (None if pan is None else pan - float(self.offset[0]), None if tilt is None else tilt - float(self.offset[1]))
