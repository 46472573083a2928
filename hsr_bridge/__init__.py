"""activetrack's robot side: the built-in HSR simulator, the ROS 2 bridge and the fake HSR node.

The simulator behind the tracker's Robot protocol, and one scored trial of the paper's evaluation::

    from hsr_bridge import SimulatedHSR, run_trial
    from tracker import TrackerConfig
    robot = SimulatedHSR(None, "occlusion", TrackerConfig(), seed=1)
    result = run_trial("occlusion", "despot", seed=1)

The public surface is the re-exports below. The ROS 2 side (``hsr_bridge.ros``) needs rclpy and
is imported on its own.
"""

from .detectors import Detector as Detector
from .detectors import DetectorConfig as DetectorConfig
from .detectors import make_detector as make_detector
from .evaluation import TrialResult as TrialResult
from .evaluation import compare_reports as compare_reports
from .evaluation import plan_shards as plan_shards
from .evaluation import run_sweep as run_sweep
from .evaluation import run_trial as run_trial
from .evaluation import write_report as write_report
from .runlog import RunLogOptions as RunLogOptions
from .runlog import RunLogWriter as RunLogWriter
from .runlog import RunRecord as RunRecord
from .runlog import make_listener as make_listener
from .runlog import metrics_of_run as metrics_of_run
from .runlog import read_run as read_run
from .sim import Scenario as Scenario
from .sim import SimGroundTruth as SimGroundTruth
from .sim import SimParams as SimParams
from .sim import SimulatedHSR as SimulatedHSR
from .sim import World as World
from .sim import load_scenario as load_scenario
from .sim import load_world as load_world
