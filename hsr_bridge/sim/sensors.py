"""The robot's sensors in the simulator: everything between the true scene and a :class:`tracker.types.Frame`.

One :class:`SensorSuite` per run holds the state of the sensing profile
(:class:`hsr_bridge.sim.sensing.SensingParams`): the depth noise, the detector (ideal or
realistic), the detector's latency queue, the wheel odometry and the head encoders. Per physics
step it integrates odometry (:meth:`SensorSuite.base_moved`); per rendered frame it returns what the
robot measures (:meth:`SensorSuite.measure`): the configuration it believes it is in, the measured
depth image, and the detections, whose 3D points are the measured camera-frame points transformed
with the *believed* camera pose, so everything the tracker receives is in the frame the robot
believes it is in, as on a real robot.
"""

from __future__ import annotations

from collections import deque
from dataclasses import replace
from typing import NamedTuple

import numpy as np

from tracker.config import HeadChain
from tracker.kinematics import camera_pose
from tracker.types import CameraIntrinsics, Detection

from .camera import RenderResult
from .depth_noise import DepthNoise
from .detector import detect
from .odometry import HeadEncoders, WheelOdometry
from .realistic_detector import RealisticDetector
from .sensing import IdealDetectorParams, SensingParams, stream
from .world import World

__all__ = ["Measurement", "SensorSuite"]


class Measurement(NamedTuple):
    """What the robot measures at one frame.

    Attributes:
        q: (5,) the configuration it believes it is in (odometry pose, joint readings).
        depth: (H, W) float32 measured depth.
        detections: the detections delivered now (of the image ``latency_frames`` frames ago).
    """

    q: np.ndarray
    depth: np.ndarray
    detections: tuple[Detection, ...]


class SensorSuite:
    """The sensors of one run.

    Args:
        sensing: the sensing profile.
        world: the world (instances, surfaces, the target's size).
        intrinsics: the camera's intrinsics.
        head: the head's kinematic chain (camera pose from a configuration).
        seed: the run's seed; every source draws from its own stream (``sensing.STREAMS``).
        start: (5,) the true start configuration.
    """

    def __init__(self, sensing: SensingParams, world: World, intrinsics: CameraIntrinsics, head: HeadChain, *,
                 seed: int, start: np.ndarray):
        self.sensing = sensing
        self.world = world
        self.intrinsics = intrinsics
        self.head = head
        self.depth_noise = DepthNoise(sensing.depth, sensing.camera, world.instances,
                                      noise_rng=stream(seed, "depth_noise"), dropout_rng=stream(seed, "depth_dropout"))
        self.detector_rng = stream(seed, "detector")
        det = sensing.detector
        self.realistic: RealisticDetector | None = None
        if not isinstance(det, IdealDetectorParams):
            self.realistic = RealisticDetector(world, intrinsics, det, detect_rng=self.detector_rng,
                                               channel_rng=stream(seed, "detector_channel"),
                                               box_rng=stream(seed, "detector_boxes"),
                                               clutter_rng=stream(seed, "detector_clutter"))
        self.latency_frames = det.latency_frames
        self._queue: deque[tuple[Detection, ...]] = deque(maxlen=det.latency_frames + 1)
        self.odometry = WheelOdometry(sensing.odometry, np.asarray(start, dtype=np.float64), stream(seed, "odometry"))
        self.encoders = HeadEncoders(sensing.encoders, stream(seed, "encoders"))

    # -- per physics step ----------------------------------------------------------------------
    def base_moved(self, before: np.ndarray, after: np.ndarray) -> None:
        """The true base pose went from ``before`` to ``after`` ((3,) each) in one physics step."""
        self.odometry.step(before, after)

    def joint_goal(self, pan: float | None, tilt: float | None) -> tuple[float | None, float | None]:
        """The true head joint goals for commanded (reading) goals (the encoders' offsets)."""
        return self.encoders.joint_goal(pan, tilt)

    @property
    def believed_base(self) -> np.ndarray:
        """(3,) the believed base pose (x, y, theta) now; draws nothing."""
        return self.odometry.pose.copy()

    # -- per frame -------------------------------------------------------------------------------
    def measure(self, render: RenderResult, q_true: np.ndarray, *, detect_objects: bool = True) -> Measurement:
        """What the robot measures of a render taken from the true configuration ``q_true``.

        Args:
            render: the true render of the frame.
            q_true: (5,) the true configuration it was taken from.
            detect_objects: run the detector (False for the start render, which no one observes).
        """
        q = np.concatenate([self.odometry.pose, self.encoders.read(q_true[3:5])])
        depth = self.depth_noise.apply(render)
        if not detect_objects:
            return Measurement(q, depth, ())
        pose = camera_pose(q, self.head)
        if self.realistic is not None:
            found = tuple(self.realistic.detect(render, depth, pose))
        else:
            measured = render if depth is render.depth else replace(render, depth=depth)
            found = tuple(detect(measured, self.world.instances, pose, self.intrinsics, self.sensing.detector, self.detector_rng))
        self._queue.append(found)
        delivered = self._queue[0] if len(self._queue) > self.latency_frames else ()
        return Measurement(q, depth, delivered)
