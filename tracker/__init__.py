"""activetrack's estimator, context model, planners, agent loop and metrics (numpy only).

The public surface is re-exported here; the modules behind it are one concept each.
"""

from .config import ConfigError, TrackerConfig
from .kinematics import camera_pose, camera_poses, look_at_angles
from .robot import Robot
from .snapshot import Snapshot
from .types import (
    Action,
    BoxOccluder,
    CameraIntrinsics,
    Command,
    Context,
    Detection,
    Frame,
    InvalidInputError,
    Occluder,
    RobotConfiguration,
    SphereOccluder,
    WorldMap,
)

__all__ = [
    "Action",
    "BoxOccluder",
    "CameraIntrinsics",
    "Command",
    "ConfigError",
    "Context",
    "Detection",
    "Frame",
    "InvalidInputError",
    "Occluder",
    "Robot",
    "RobotConfiguration",
    "Snapshot",
    "SphereOccluder",
    "TrackerConfig",
    "WorldMap",
    "camera_pose",
    "camera_poses",
    "look_at_angles",
]
