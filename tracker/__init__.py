"""activetrack's estimator, context model, planners, agent loop and metrics (numpy only).

A user of the library starts from :class:`TrackerAgent` (one cycle per :class:`Frame`) or
:class:`AgentRunner` (the loop around a :class:`Robot`), configured by :class:`TrackerConfig`::

    from tracker import AgentRunner, TrackerAgent, TrackerConfig
    runner = AgentRunner(robot, TrackerAgent(TrackerConfig()))

The public surface is the re-exports below; the modules behind them are one concept each.
"""

from .agent import TrackerAgent as TrackerAgent
from .config import ConfigError as ConfigError
from .config import TrackerConfig as TrackerConfig
from .kinematics import camera_pose as camera_pose
from .kinematics import camera_poses as camera_poses
from .kinematics import look_at_angles as look_at_angles
from .metrics import CycleRecord as CycleRecord
from .metrics import GroundTruth as GroundTruth
from .metrics import Metrics as Metrics
from .metrics import compute_metrics as compute_metrics
from .robot import Robot as Robot
from .runner import AgentRunner as AgentRunner
from .snapshot import Snapshot as Snapshot
from .target import TargetTrack as TargetTrack
from .types import Action as Action
from .types import BoxOccluder as BoxOccluder
from .types import CameraIntrinsics as CameraIntrinsics
from .types import Command as Command
from .types import Context as Context
from .types import Detection as Detection
from .types import Frame as Frame
from .types import InvalidInputError as InvalidInputError
from .types import Occluder as Occluder
from .types import RobotConfiguration as RobotConfiguration
from .types import SphereOccluder as SphereOccluder
from .types import WorldMap as WorldMap
