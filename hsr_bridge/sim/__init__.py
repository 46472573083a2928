"""The built-in HSR simulator: worlds, people who move things, an RGB-D camera, scripted scenarios.

Public surface::

    from hsr_bridge.sim import load_world, load_scenario, SimulatedHSR
    sim = SimulatedHSR(None, load_scenario("occlusion"), TrackerConfig(), seed=1)  # sensing="realistic"
    frame = sim.observe(); sim.command(Command(vx=0.1)); truth = sim.ground_truth()
    SimulatedHSR(None, "occlusion", TrackerConfig(), seed=1, sensing="ideal")       # the filter's own model

File formats: ``hsr_bridge/sim/README.md``; sensing parameters and their sources: ``docs/sensing.md``.
"""

from .camera import DepthCamera as DepthCamera
from .camera import RenderResult as RenderResult
from .depth_noise import DepthNoise as DepthNoise
from .detector import InstanceVisibility as InstanceVisibility
from .detector import TruthVisibility as TruthVisibility
from .detector import ideal_recall_falloff as ideal_recall_falloff
from .detector import detect as detect
from .detector import visibility as visibility
from .files import RandomValue as RandomValue
from .files import SimulationFileError as SimulationFileError
from .geometry import Box as Box
from .geometry import Cylinder as Cylinder
from .geometry import Primitive as Primitive
from .geometry import Sphere as Sphere
from .geometry import ray_box as ray_box
from .geometry import ray_cylinder as ray_cylinder
from .geometry import ray_sphere as ray_sphere
from .odometry import HeadEncoders as HeadEncoders
from .odometry import WheelOdometry as WheelOdometry
from .odometry import odom_from_map as odom_from_map
from .realistic_detector import RealisticDetector as RealisticDetector
from .realistic_detector import TwoStateChannel as TwoStateChannel
from .robot_model import HSRModel as HSRModel
from .robot_model import HSRModelParams as HSRModelParams
from .scenario import ActionSpec as ActionSpec
from .scenario import EventSpec as EventSpec
from .scenario import MixedSpec as MixedSpec
from .scenario import Scenario as Scenario
from .scenario import StartSpec as StartSpec
from .scenario import Trigger as Trigger
from .scenario import load_scenario as load_scenario
from .sensing import IDEAL as IDEAL
from .sensing import PROFILE_NAMES as PROFILE_NAMES
from .sensing import REALISTIC as REALISTIC
from .sensing import SENSING_PROFILES as SENSING_PROFILES
from .sensing import CameraSensing as CameraSensing
from .sensing import DepthNoiseParams as DepthNoiseParams
from .sensing import EncoderNoiseParams as EncoderNoiseParams
from .sensing import IdealDetectorParams as IdealDetectorParams
from .sensing import OdometryNoiseParams as OdometryNoiseParams
from .sensing import RealisticDetectorParams as RealisticDetectorParams
from .sensing import SensingParams as SensingParams
from .sensing import SensingSpec as SensingSpec
from .sensing import resolve_sensing as resolve_sensing
from .sensors import SensorSuite as SensorSuite
from .simulator import SimGroundTruth as SimGroundTruth
from .simulator import SimParams as SimParams
from .simulator import SimulatedHSR as SimulatedHSR
from .simulator import TargetStatus as TargetStatus
from .world import FLOOR_ID as FLOOR_ID
from .world import Instance as Instance
from .world import Lookalike as Lookalike
from .world import MovableBox as MovableBox
from .world import NO_HIT_ID as NO_HIT_ID
from .world import PersonSpec as PersonSpec
from .world import SceneState as SceneState
from .world import StaticObject as StaticObject
from .world import TargetSpec as TargetSpec
from .world import World as World
from .world import load_world as load_world
from .world import track_world_targets as track_world_targets
