"""The built-in HSR simulator: worlds, people who move things, an RGB-D camera, scripted scenarios.

Public surface::

    from hsr_bridge.sim import load_world, load_scenario, SimulatedHSR
    sim = SimulatedHSR(None, load_scenario("occlusion"), TrackerConfig(), seed=1)
    frame = sim.observe(); sim.command(Command(vx=0.1)); truth = sim.ground_truth()

File formats: ``hsr_bridge/sim/README.md``.
"""

from .camera import DepthCamera, RenderResult
from .detector import DetectorParams, InstanceVisibility, depth_coefficient, detect, visibility
from .files import RandomValue, SimulationFileError
from .geometry import Box, Cylinder, Primitive, Sphere, ray_box, ray_cylinder, ray_sphere
from .robot_model import HSRModel, HSRModelParams
from .scenario import ActionSpec, EventSpec, MixedSpec, Scenario, StartSpec, Trigger, load_scenario
from .simulator import GroundTruth, SimParams, SimulatedHSR, TargetStatus
from .world import FLOOR_ID, NO_HIT_ID, Instance, MovableBox, PersonSpec, SceneState, StaticObject, TargetSpec, World, load_world

__all__ = [
    "load_world", "load_scenario", "World", "Scenario", "SimulatedHSR", "GroundTruth", "TargetStatus",
    "SimulationFileError", "SimParams", "DetectorParams", "HSRModelParams", "DepthCamera", "RenderResult",
    "InstanceVisibility", "depth_coefficient", "detect", "visibility", "RandomValue",
    "Box", "Cylinder", "Sphere", "Primitive", "ray_box", "ray_cylinder", "ray_sphere", "HSRModel",
    "ActionSpec", "EventSpec", "MixedSpec", "StartSpec", "Trigger",
    "Instance", "MovableBox", "PersonSpec", "SceneState", "StaticObject", "TargetSpec", "FLOOR_ID", "NO_HIT_ID",
]
