"""HSR motion model: omnidirectional base and pan/tilt head with the real robot's limits.

The base follows the last velocity command (base frame) with the speed limits and acceleration
limits of :class:`tracker.config.RobotLimits`; like the real omni base it zeroes the command
0.5 s after the last one. It never drives into walls, furniture, boxes or people: a step that
would make the footprint disc overlap an obstacle (or deepen an existing overlap) is refused
for the translation and the base's linear velocity is zeroed (rotation in place still happens).
Head goals are clamped to the joint limits and approached at the head velocity limit. A goal of
None leaves the previous goal in force (like a trajectory controller finishing its trajectory).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.config import RobotLimits
from tracker.kinematics import wrap_angle
from tracker.types import Command, InvalidInputError, RobotConfiguration

from .geometry import footprint_clearance

__all__ = ["HSRModelParams", "HSRModel"]


@dataclass(frozen=True)
class HSRModelParams:
    """Base model parameters not in :class:`RobotLimits`.

    Attributes:
        command_timeout_s: base velocity is zeroed this long after the last command (real base: 0.5 s).
        footprint_radius: base disc radius (m) for collisions (HSR: about 0.215 m).
    """

    command_timeout_s: float = 0.5
    footprint_radius: float = 0.22


class HSRModel:
    """State and integration of the simulated HSR (base pose, base velocity, head joints).

    Args:
        limits: joint, velocity and acceleration limits.
        start: start configuration (head angles are clamped into the joint limits).
        params: timeout and footprint.
    """

    def __init__(self, limits: RobotLimits, start: RobotConfiguration, params: HSRModelParams | None = None):
        self.limits = limits
        self.params = params or HSRModelParams()
        self.q = start.as_array()
        self.q[3] = float(np.clip(self.q[3], limits.pan_min, limits.pan_max))
        self.q[4] = float(np.clip(self.q[4], limits.tilt_min, limits.tilt_max))
        self.v = np.zeros(3)  # current (vx, vy, wz), base frame
        self.v_goal = np.zeros(3)
        self.head_goal = self.q[3:5].copy()
        self.last_command_t = -np.inf
        self.collided = False

    @property
    def configuration(self) -> RobotConfiguration:
        return RobotConfiguration.from_array(self.q)

    def clamp_head(self, pan: float, tilt: float) -> tuple[float, float]:
        """Head goal clamped into the joint limits."""
        lim = self.limits
        return float(np.clip(pan, lim.pan_min, lim.pan_max)), float(np.clip(tilt, lim.tilt_min, lim.tilt_max))

    def set_command(self, command: Command, t: float) -> None:
        """Store a command received at time t; velocities are clamped to the limits here."""
        vals = np.array([command.vx, command.vy, command.wz], dtype=np.float64)
        if not np.all(np.isfinite(vals)):
            raise InvalidInputError(f"command: non-finite base velocity {vals.tolist()}")
        lim = self.limits
        speed = float(np.hypot(vals[0], vals[1]))
        if speed > lim.base_linear_velocity:
            vals[:2] *= lim.base_linear_velocity / speed
        vals[2] = float(np.clip(vals[2], -lim.base_angular_velocity, lim.base_angular_velocity))
        self.v_goal = vals
        self.last_command_t = t
        pan = self.head_goal[0] if command.pan is None else command.pan
        tilt = self.head_goal[1] if command.tilt is None else command.tilt
        if not (np.isfinite(pan) and np.isfinite(tilt)):
            raise InvalidInputError(f"command: non-finite head goal ({pan}, {tilt})")
        self.head_goal = np.array(self.clamp_head(pan, tilt))

    def step(self, dt: float, t: float, rects: np.ndarray, circles: np.ndarray) -> None:
        """Advance by dt seconds (t is the time at the start of the step).

        Args:
            rects: (R, 4) obstacle rectangles (x_min, x_max, y_min, y_max).
            circles: (C, 3) obstacle circles (x, y, r).
        """
        lim = self.limits
        goal = self.v_goal if t - self.last_command_t <= self.params.command_timeout_s else np.zeros(3)
        # acceleration limits: linear as a vector, angular separately
        dv = goal[:2] - self.v[:2]
        n = float(np.hypot(dv[0], dv[1]))
        max_dv = lim.base_linear_acceleration * dt
        if n > max_dv:
            dv *= max_dv / n
        self.v[:2] += dv
        dw = float(np.clip(goal[2] - self.v[2], -lim.base_angular_acceleration * dt, lim.base_angular_acceleration * dt))
        self.v[2] += dw
        # integrate at the mid-step heading
        th = self.q[2] + 0.5 * self.v[2] * dt
        c, s = np.cos(th), np.sin(th)
        new_xy = self.q[:2] + dt * np.array([c * self.v[0] - s * self.v[1], s * self.v[0] + c * self.v[1]])
        self.collided = False
        if self.v[0] != 0.0 or self.v[1] != 0.0:
            r = self.params.footprint_radius
            now = footprint_clearance(self.q[:2], r, rects, circles)
            after = footprint_clearance(new_xy, r, rects, circles)
            if after < 0.0 and after <= now:
                self.collided = True
                self.v[:2] = 0.0
            else:
                self.q[:2] = new_xy
        self.q[2] = float(wrap_angle(self.q[2] + self.v[2] * dt))
        # head: approach the goal at the velocity limit
        step = np.clip(self.head_goal - self.q[3:5], -lim.head_velocity * dt, lim.head_velocity * dt)
        self.q[3:5] += step
