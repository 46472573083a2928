"""Core data types shared by the tracker, the robots and the dashboard.

Frames follow ROS REP-103: world ``map`` with x forward, y left, z up; the camera optical frame
has z forward, x right, y down. SI units and radians throughout.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

__all__ = [
    "Context",
    "Action",
    "RobotConfiguration",
    "CameraIntrinsics",
    "Detection",
    "Frame",
    "Command",
    "BoxOccluder",
    "SphereOccluder",
    "Occluder",
    "InvalidInputError",
    "WorldMap",
]


class InvalidInputError(ValueError):
    """An input (frame, detection, image, operator request) is malformed; the message says how."""


class Context(enum.IntEnum):
    """The four context states of section 3.3; the integer is the index into belief vectors."""

    VISIBLE = 0
    OCCLUDED = 1
    DISAPPEARANCE = 2
    IRRECOVERABLE = 3


class Action(enum.IntEnum):
    """The high-level actions of section 3.3.2; the integer is the POMDP action index."""

    TRACK = 0
    SEARCH = 1
    ACTIVE_MOVE = 2


@dataclass(frozen=True)
class RobotConfiguration:
    """q = (x, y, theta, pan, tilt): base pose in ``map`` and head joint angles (positive tilt looks up)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    pan: float = 0.0
    tilt: float = 0.0

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta, self.pan, self.tilt], dtype=np.float64)

    @classmethod
    def from_array(cls, q: Sequence[float] | np.ndarray) -> "RobotConfiguration":
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (5,):
            raise InvalidInputError(f"robot configuration: expected 5 values (x, y, theta, pan, tilt), got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise InvalidInputError(f"robot configuration: non-finite value in {q.tolist()}")
        return cls(*map(float, q))


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the optical frame, in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"camera intrinsics: {name} must be a positive finite number, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise InvalidInputError(f"camera intrinsics: {name} must be finite, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, np.integer)) and v > 0):
                raise InvalidInputError(f"camera intrinsics: {name} must be a positive integer, got {v!r}")

    @classmethod
    def from_fov(cls, width: int, height: int, fov_horizontal_deg: float = 58.0, fov_vertical_deg: float = 45.0) -> "CameraIntrinsics":
        """Intrinsics of an ideal camera with the given field of view (Xtion: 58 x 45 deg)."""
        fx = (width / 2.0) / math.tan(math.radians(fov_horizontal_deg) / 2.0)
        fy = (height / 2.0) / math.tan(math.radians(fov_vertical_deg) / 2.0)
        return cls(fx=fx, fy=fy, cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


Label = Literal["target", "person", "object"]


@dataclass(frozen=True)
class Detection:
    """One detector output.

    Attributes:
        label: ``"target"`` (the tracked object), ``"person"``, or ``"object"`` (anything else
            that can occlude, e.g. a box).
        bbox: pixel box (u_min, v_min, u_max, v_max), u right and v down, inclusive-exclusive.
        score: detector confidence in [0, 1].
        point: optional 3D point of the detection in the ``map`` frame (e.g. median depth in the box).
    """

    label: str
    bbox: tuple[float, float, float, float]
    score: float = 1.0
    point: tuple[float, float, float] | None = None

    def validated(self, intrinsics: CameraIntrinsics) -> "Detection":
        """Return this detection with its bbox clipped to the image, or raise InvalidInputError.

        Rejects non-finite values, inverted boxes and boxes wholly outside the image.
        """
        b = np.asarray(self.bbox, dtype=np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)):
            raise InvalidInputError(f"detection {self.label!r}: bbox must be 4 finite numbers, got {self.bbox!r}")
        if b[2] <= b[0] or b[3] <= b[1]:
            raise InvalidInputError(f"detection {self.label!r}: bbox {self.bbox!r} is empty or inverted")
        clipped = np.array([
            np.clip(b[0], 0, intrinsics.width), np.clip(b[1], 0, intrinsics.height),
            np.clip(b[2], 0, intrinsics.width), np.clip(b[3], 0, intrinsics.height),
        ])
        if clipped[2] <= clipped[0] or clipped[3] <= clipped[1]:
            raise InvalidInputError(f"detection {self.label!r}: bbox {self.bbox!r} lies outside the {intrinsics.width}x{intrinsics.height} image")
        if not (isinstance(self.score, (int, float)) and math.isfinite(self.score)):
            raise InvalidInputError(f"detection {self.label!r}: score must be finite, got {self.score!r}")
        point = self.point
        if point is not None:
            p = np.asarray(point, dtype=np.float64)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise InvalidInputError(f"detection {self.label!r}: point must be 3 finite numbers, got {point!r}")
            point = tuple(map(float, p))
        return Detection(label=str(self.label), bbox=tuple(map(float, clipped)), score=float(np.clip(self.score, 0.0, 1.0)), point=point)


@dataclass(frozen=True)
class Frame:
    """One perception frame: what the robot saw at time ``t`` from configuration ``q``.

    Attributes:
        t: time in seconds (simulation or ROS clock).
        q: robot configuration at capture time.
        intrinsics: camera intrinsics of ``depth`` and ``rgb``.
        detections: detector outputs for this image.
        depth: optional (H, W) float32 depth in metres along the optical axis, NaN where unknown.
        rgb: optional (H, W, 3) uint8 image, for display.
        scan: optional laser scan as (angles, ranges) arrays in the base frame.
    """

    t: float
    q: RobotConfiguration
    intrinsics: CameraIntrinsics
    detections: tuple[Detection, ...] = ()
    depth: np.ndarray | None = None
    rgb: np.ndarray | None = None
    scan: tuple[np.ndarray, np.ndarray] | None = None

    def detections_of(self, label: str) -> list[Detection]:
        return [d for d in self.detections if d.label == label]


@dataclass(frozen=True)
class Command:
    """A robot command: base twist in the base frame and optional head joint goals.

    Attributes:
        vx, vy: base linear velocity (m/s), x forward and y left in the base frame.
        wz: base yaw rate (rad/s).
        pan, tilt: head joint position goals (rad); None keeps the head where it is.
    """

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    pan: float | None = None
    tilt: float | None = None

    @classmethod
    def stop(cls) -> "Command":
        """Zero base velocity, head left where it is."""
        return cls()

    @property
    def is_base_zero(self) -> bool:
        return self.vx == 0.0 and self.vy == 0.0 and self.wz == 0.0


@dataclass(frozen=True)
class BoxOccluder:
    """An axis-aligned box that hides what lies behind it (furniture, an operator's marker)."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    name: str = "box"

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.center) - 0.5 * np.asarray(self.size)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.center) + 0.5 * np.asarray(self.size)


@dataclass(frozen=True)
class SphereOccluder:
    """A sphere that hides what lies behind it (the paper's occlusion marker, fig. 5)."""

    center: tuple[float, float, float]
    radius: float
    name: str = "sphere"


Occluder = BoxOccluder | SphereOccluder


@dataclass(frozen=True)
class WorldMap:
    """What the tracker knows of the static world: its extent and the fixed obstacles.

    Attributes:
        bounds: (x_min, x_max, y_min, y_max) of the floor in ``map`` (m).
        obstacles: static boxes (walls, furniture); they block the base and hide what is behind them.
    """

    bounds: tuple[float, float, float, float] = (-5.0, 5.0, -5.0, 5.0)
    obstacles: tuple[BoxOccluder, ...] = ()
