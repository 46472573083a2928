"""Base velocity control for the HSR's omni base: clamp commands to limits, drive to goal poses.

The agent's ActiveMove and Search goals are base poses (x, y, theta) in ``map``; the omni base
takes a twist (vx, vy, wz) in ``base_footprint``. :class:`BaseController` closes that loop with
proportional gains (``ExecutorConfig.base_gain``/``yaw_gain``), keeps every command inside
``RobotLimits`` (speed, yaw rate, acceleration, head joint range) and stops the base the moment
odometry goes stale, because a velocity computed from an old pose drives blind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from tracker.config import ExecutorConfig, RobotLimits
from tracker.kinematics import wrap_angle
from tracker.types import Command

__all__ = ["clamp_command", "BaseController", "ControllerStatus"]

ControllerStatus = Literal["idle", "moving", "reached", "stale"]


def _finite(*values: float | None) -> bool:
    return all(v is None or math.isfinite(v) for v in values)


def clamp_command(command: Command, limits: RobotLimits, *, previous: Command | None = None, dt: float | None = None) -> Command:
    """Keep a command inside the robot's limits.

    - The planar speed |(vx, vy)| is scaled down (direction kept) to ``base_linear_velocity``;
      ``wz`` is clipped to ``base_angular_velocity``.
    - With ``previous`` and ``dt``, the change per axis is limited by the accelerations
      (planar change scaled as a vector).
    - Head goals are clipped to the joint ranges.
    - A non-finite base value gives a zero twist; a non-finite head goal is dropped (None).
    """
    vx, vy, wz = command.vx, command.vy, command.wz
    if not _finite(vx, vy, wz):
        vx = vy = wz = 0.0
    speed = math.hypot(vx, vy)
    vmax = limits.base_linear_velocity
    if speed > vmax:
        s = vmax / speed
        vx, vy = vx * s, vy * s
    wmax = limits.base_angular_velocity
    wz = float(np.clip(wz, -wmax, wmax))
    if previous is not None and dt is not None and dt > 0 and _finite(previous.vx, previous.vy, previous.wz):
        dvx, dvy = vx - previous.vx, vy - previous.vy
        dv = math.hypot(dvx, dvy)
        dv_max = limits.base_linear_acceleration * dt
        if dv > dv_max:
            s = dv_max / dv
            vx, vy = previous.vx + dvx * s, previous.vy + dvy * s
        dw_max = limits.base_angular_acceleration * dt
        wz = float(np.clip(wz, previous.wz - dw_max, previous.wz + dw_max))
    pan, tilt = command.pan, command.tilt
    pan = None if pan is None or not math.isfinite(pan) else float(np.clip(pan, limits.pan_min, limits.pan_max))
    tilt = None if tilt is None or not math.isfinite(tilt) else float(np.clip(tilt, limits.tilt_min, limits.tilt_max))
    return Command(vx=float(vx), vy=float(vy), wz=float(wz), pan=pan, tilt=tilt)


@dataclass
class _Goal:
    x: float
    y: float
    theta: float | None


class BaseController:
    """Drive the omni base to a goal pose through velocity commands within the HSR limits.

    Args:
        limits: speed, yaw-rate and acceleration limits.
        executor: gains and goal tolerances (``base_gain``, ``yaw_gain``, ``goal_tolerance``,
            ``yaw_tolerance``).
        stale_s: odometry older than this (s) stops the base (``AgentConfig.input_stale_s``).
    """

    def __init__(self, limits: RobotLimits | None = None, executor: ExecutorConfig | None = None, *, stale_s: float = 0.5) -> None:
        self.limits = limits or RobotLimits()
        self.executor = executor or ExecutorConfig()
        if not (stale_s > 0):
            raise ValueError(f"base controller: stale_s must be positive, got {stale_s!r}")
        self.stale_s = float(stale_s)
        self._goal: _Goal | None = None
        self._last = Command()
        self._last_now: float | None = None
        self.status: ControllerStatus = "idle"

    @property
    def goal(self) -> tuple[float, float, float | None] | None:
        g = self._goal
        return None if g is None else (g.x, g.y, g.theta)

    def set_goal(self, x: float, y: float, theta: float | None = None) -> None:
        """Goal pose in ``map``; ``theta=None`` leaves the heading free."""
        if not _finite(x, y, theta):
            raise ValueError(f"base controller: goal must be finite, got ({x}, {y}, {theta})")
        self._goal = _Goal(float(x), float(y), None if theta is None else float(theta))
        self.status = "moving"

    def cancel(self) -> None:
        """Forget the goal; the next :meth:`step` commands zero."""
        self._goal = None
        self.status = "idle"

    def step(self, pose: tuple[float, float, float], *, now: float, odom_t: float) -> Command:
        """The twist for this instant.

        Args:
            pose: (x, y, theta) of the base in ``map`` from the latest odometry.
            now: current time (s), same clock as ``odom_t``.
            odom_t: when that odometry was received.

        Returns:
            A base-frame command (no head goals), clamped to limits and acceleration-limited
            against the previous one; zero when there is no goal, the goal is reached, or the
            odometry is stale (``status`` says which).
        """
        dt = None if self._last_now is None else max(0.0, now - self._last_now)
        self._last_now = now
        x, y, theta = pose
        if now - odom_t > self.stale_s or not _finite(x, y, theta):
            # Stale odometry: stop at once (no acceleration ramp: stopping is always allowed).
            self.status = "stale" if self._goal is not None else "idle"
            self._last = Command()
            return self._last
        g = self._goal
        if g is None:
            self.status = "idle"
            self._last = Command()
            return self._last
        ex, ey = g.x - x, g.y - y
        dist = math.hypot(ex, ey)
        eyaw = 0.0 if g.theta is None else float(wrap_angle(g.theta - theta))
        if dist <= self.executor.goal_tolerance and abs(eyaw) <= self.executor.yaw_tolerance:
            self.status = "reached"
            self._goal = None
            self._last = Command()
            return self._last
        c, s = math.cos(theta), math.sin(theta)
        bx, by = c * ex + s * ey, -s * ex + c * ey
        gain = self.executor.base_gain if dist > self.executor.goal_tolerance else 0.0
        raw = Command(vx=gain * bx, vy=gain * by, wz=self.executor.yaw_gain * eyaw)
        self._last = clamp_command(raw, self.limits, previous=self._last, dt=dt)
        self.status = "moving"
        return self._last
