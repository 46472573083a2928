"""The built-in HSR simulator: worlds, people who move things, an RGB-D camera, scripted scenarios.

Public surface::

    from hsr_bridge.sim import load_world, load_scenario, SimulatedHSR
    sim = SimulatedHSR(None, load_scenario("occlusion"), TrackerConfig(), seed=1)
    frame = sim.observe(); sim.command(Command(vx=0.1)); truth = sim.ground_truth()

File formats: ``hsr_bridge/sim/README.md``.
"""

from .camera import DepthCamera as DepthCamera
from .camera import RenderResult as RenderResult
from .detector import DetectorParams as DetectorParams
from .detector import InstanceVisibility as InstanceVisibility
from .detector import depth_coefficient as depth_coefficient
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
from .robot_model import HSRModel as HSRModel
from .robot_model import HSRModelParams as HSRModelParams
from .scenario import ActionSpec as ActionSpec
from .scenario import EventSpec as EventSpec
from .scenario import MixedSpec as MixedSpec
from .scenario import Scenario as Scenario
from .scenario import StartSpec as StartSpec
from .scenario import Trigger as Trigger
from .scenario import load_scenario as load_scenario
from .simulator import SimGroundTruth as SimGroundTruth
from .simulator import SimParams as SimParams
from .simulator import SimulatedHSR as SimulatedHSR
from .simulator import TargetStatus as TargetStatus
from .world import FLOOR_ID as FLOOR_ID
from .world import Instance as Instance
from .world import MovableBox as MovableBox
from .world import NO_HIT_ID as NO_HIT_ID
from .world import PersonSpec as PersonSpec
from .world import SceneState as SceneState
from .world import StaticObject as StaticObject
from .world import TargetSpec as TargetSpec
from .world import World as World
from .world import load_world as load_world
