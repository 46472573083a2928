"""Core data types shared by the tracker, the robots and the dashboard.

Frames follow ROS REP-103: world ``map`` with x forward, y left, z up; the camera optical frame
has z forward, x right, y down. SI units and radians throughout.

The inputs of the tracker (:class:`Frame` and what it holds, :class:`Command`) check their values
when they are constructed and raise :class:`InvalidInputError` naming what is wrong, so the code
that receives one can rely on it.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass
from typing import Any, Literal, Sequence, get_args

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


def _is_number(value: Any) -> bool:
    """A real number (Python or NumPy), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_finite_number(value: Any) -> bool:
    try:
        return _is_number(value) and math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        return False


def _check_finite_numbers(what: str, value: Any, n: int) -> None:
    """Raise InvalidInputError unless ``value`` is a sequence of ``n`` finite real numbers."""
    try:
        entries = list(value)
    except TypeError:
        entries = None
    if entries is None or len(entries) != n or not all(_is_finite_number(v) for v in entries):
        raise InvalidInputError(f"{what} must be {n} finite numbers, got {value!r}")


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

    def __post_init__(self) -> None:
        for name in ("x", "y", "theta", "pan", "tilt"):
            v = getattr(self, name)
            if not _is_finite_number(v):
                raise InvalidInputError(f"robot configuration: {name} must be a finite number, got {v!r}")

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta, self.pan, self.tilt], dtype=np.float64)

    @classmethod
    def from_array(cls, q: Sequence[float] | np.ndarray) -> "RobotConfiguration":
        """From (x, y, theta, pan, tilt); raises InvalidInputError for another shape or a non-finite value."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (5,):
            raise InvalidInputError(f"robot configuration: expected 5 values (x, y, theta, pan, tilt), got shape {q.shape}")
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
            if not (_is_finite_number(v) and v > 0):
                raise InvalidInputError(f"camera intrinsics: {name} must be a positive finite number, got {v!r}")
        for name in ("cx", "cy"):
            v = getattr(self, name)
            if not _is_finite_number(v):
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
        target: the name of the target a ``"target"`` detection is of, from a detector that tells
            targets apart (an ArUco id, an ONNX class, a colour range per target); None when it
            does not, and for the other labels (:mod:`tracker.association` places it by position).
    """

    label: Label
    bbox: tuple[float, float, float, float]
    score: float = 1.0
    point: tuple[float, float, float] | None = None
    target: str | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.label, str) and self.label in get_args(Label)):
            raise InvalidInputError(f"detection: label must be one of {get_args(Label)}, got {self.label!r}")
        _check_finite_numbers(f"detection {self.label!r}: bbox", self.bbox, 4)
        u0, v0, u1, v1 = self.bbox
        if u1 <= u0 or v1 <= v0:
            raise InvalidInputError(f"detection {self.label!r}: bbox {self.bbox!r} is empty or inverted")
        if not _is_finite_number(self.score):
            raise InvalidInputError(f"detection {self.label!r}: score must be a finite number, got {self.score!r}")
        if self.point is not None:
            _check_finite_numbers(f"detection {self.label!r}: point", self.point, 3)
        if self.target is not None and not (isinstance(self.target, str) and self.target and self.label == "target"):
            raise InvalidInputError(f"detection {self.label!r}: target must be a non-empty name on a 'target' detection, "
                                    f"got {self.target!r}")

    def validated(self, intrinsics: CameraIntrinsics) -> "Detection":
        """Return this detection with its bbox clipped to the image and its score to [0, 1].

        Raises:
            InvalidInputError: the box lies wholly outside the image.
        """
        b = np.asarray(self.bbox, dtype=np.float64)
        clipped = np.array([
            np.clip(b[0], 0, intrinsics.width), np.clip(b[1], 0, intrinsics.height),
            np.clip(b[2], 0, intrinsics.width), np.clip(b[3], 0, intrinsics.height),
        ])
        if clipped[2] <= clipped[0] or clipped[3] <= clipped[1]:
            raise InvalidInputError(f"detection {self.label!r}: bbox {self.bbox!r} lies outside the {intrinsics.width}x{intrinsics.height} image")
        point = None if self.point is None else tuple(map(float, np.asarray(self.point, dtype=np.float64)))
        return Detection(label=str(self.label), bbox=tuple(map(float, clipped)), score=float(np.clip(self.score, 0.0, 1.0)), point=point,
                         target=self.target)


@dataclass(frozen=True)
class Frame:
    """One perception frame: what the robot saw at time ``t`` from configuration ``q``.

    Attributes:
        t: time in seconds (simulation or ROS clock).
        q: robot configuration at capture time.
        intrinsics: camera intrinsics of ``depth`` and ``rgb``.
        detections: detector outputs for this image.
        depth: optional (H, W) float32 depth in metres along the optical axis, NaN where unknown;
            (H, W) is the intrinsics' (height, width).
        rgb: optional (H, W, 3) uint8 image, for display.
        scan: optional laser scan as (angles, ranges) arrays of one length in the base frame; angles
            are finite, a NaN, infinite or non-positive range is no return.

    Raises:
        InvalidInputError: at construction, naming the first field that is malformed (a non-finite
            time, a ``q`` that is not a :class:`RobotConfiguration`, an image of another size than
            the intrinsics', ...).
    """

    t: float
    q: RobotConfiguration
    intrinsics: CameraIntrinsics
    detections: tuple[Detection, ...] = ()
    depth: np.ndarray | None = None
    rgb: np.ndarray | None = None
    scan: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        if not _is_finite_number(self.t):
            raise InvalidInputError(f"frame: t must be a finite time, got {self.t!r}")
        what = f"frame at t={self.t}"
        if not isinstance(self.q, RobotConfiguration):
            raise InvalidInputError(f"{what}: q must be a RobotConfiguration, got {self.q!r}")
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise InvalidInputError(f"{what}: intrinsics must be CameraIntrinsics, got {self.intrinsics!r}")
        if not (isinstance(self.detections, tuple) and all(isinstance(d, Detection) for d in self.detections)):
            raise InvalidInputError(f"{what}: detections must be a tuple of Detection, got {self.detections!r}")
        size = (self.intrinsics.height, self.intrinsics.width)
        if self.depth is not None:
            d = self.depth
            if not (isinstance(d, np.ndarray) and d.dtype.kind in "fiu" and d.shape == size):
                raise InvalidInputError(f"{what}: depth must be a numeric {size} array (the intrinsics' height, width), "
                                        f"got {_describe(d)}")
        if self.rgb is not None:
            c = self.rgb
            if not (isinstance(c, np.ndarray) and c.dtype == np.uint8 and c.shape == (*size, 3)):
                raise InvalidInputError(f"{what}: rgb must be a uint8 {(*size, 3)} array, got {_describe(c)}")
        if self.scan is not None:
            _check_scan(what, self.scan)

    def detections_of(self, label: str) -> list[Detection]:
        return [d for d in self.detections if d.label == label]


def _check_scan(what: str, scan: Any) -> None:
    """Raise InvalidInputError unless ``scan`` is (angles, ranges): numeric 1-D arrays of one length, angles finite."""
    if not (isinstance(scan, tuple) and len(scan) == 2 and all(isinstance(a, np.ndarray) for a in scan)):
        raise InvalidInputError(f"{what}: scan must be a tuple (angles, ranges) of two arrays, got {scan!r}")
    angles, ranges = scan
    if not (angles.ndim == 1 and angles.shape == ranges.shape and angles.dtype.kind in "fiu" and ranges.dtype.kind in "fiu"):
        raise InvalidInputError(f"{what}: scan angles and ranges must be numeric 1-D arrays of one length, "
                                f"got {_describe(angles)} and {_describe(ranges)}")
    if not np.all(np.isfinite(angles)):
        raise InvalidInputError(f"{what}: scan angles must be finite")


def _describe(value: Any) -> str:
    """Shape and dtype of an array, else the value's type."""
    if isinstance(value, np.ndarray):
        return f"shape {value.shape} of {value.dtype}"
    return type(value).__name__


@dataclass(frozen=True)
class Command:
    """A robot command: base twist in the base frame and optional head joint goals.

    Every value is a real number (pan and tilt may be None). A non-finite value is let through on
    purpose: :class:`tracker.safety.SafetyLayer` is the one place that turns it into a stop (with
    a reason); an operator's command is refused at its entry point instead
    (``TrackerAgent.set_command_override``).

    Attributes:
        vx, vy: base linear velocity (m/s), x forward and y left in the base frame.
        wz: base yaw rate (rad/s).
        pan, tilt: head joint position goals (rad); None keeps the head where it is.

    Raises:
        InvalidInputError: at construction, for a value that is not a number.
    """

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    pan: float | None = None
    tilt: float | None = None

    def __post_init__(self) -> None:
        for name in ("vx", "vy", "wz"):
            v = getattr(self, name)
            if not _is_number(v):
                raise InvalidInputError(f"command: {name} must be a number, got {v!r}")
        for name in ("pan", "tilt"):
            v = getattr(self, name)
            if v is not None and not _is_number(v):
                raise InvalidInputError(f"command: {name} must be a number or None, got {v!r}")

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
