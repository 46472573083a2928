"""SimulatedHSR: the built-in simulator behind the tracker's Robot protocol.

A fixed-step clock advances physics at the camera rate (``config.camera.frame_rate``, 30 Hz by
default); each :meth:`SimulatedHSR.observe` advances one perception period
(``1 / config.camera.perception_rate``), then renders depth + labels (+ RGB) at
``config.camera.width x height`` from the true configuration and passes the render through the
robot's sensors (:mod:`.sensors`: depth noise, the detector, odometry, head encoders) as the
sensing profile (:mod:`.sensing`; ``"realistic"`` by default) says. From the tracker's
configuration the simulator reads only the robot's physical facts: ``limits``, ``head`` and the
camera's rates and resolution, never its sensor model. It runs as fast as it can, or at
wall-clock pace times :attr:`SimulatedHSR.speed` when ``realtime``. One seed reproduces a run
bit for bit: the scenario, the start state and every noise source draw from their own stream of
``numpy.random.SeedSequence(seed)`` (:data:`.sensing.STREAMS`).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, look_at_angles
from tracker.types import CameraIntrinsics, Command, Frame, RobotConfiguration

from .camera import DepthCamera, RenderResult
from .detector import InstanceVisibility, TruthVisibility, visibility
from .events import Director, hand_position
from .geometry import aabb, ray_nearest
from .odometry import odom_from_map
from .robot_model import HSRModel, HSRModelParams
from .scenario import Scenario, check_scenario_world, load_scenario
from .sensing import SensingParams, resolve_sensing, stream
from .sensors import SensorSuite
from .world import BASE_BLOCK_HEIGHT, SceneState, World, load_world

__all__ = ["TargetStatus", "TargetTruth", "SimGroundTruth", "SimParams", "SimulatedHSR"]

TargetStatus = Literal["visible", "occluded", "out_of_fov", "carried", "hidden"]


@dataclass(frozen=True)
class TargetTruth:
    """What really is of one target, at the time of the last rendered frame.

    Attributes:
        name: the target's name in the world.
        position: (3,) true centre, in ``map``.
        position_odom: (3,) the same point in the frame the robot believes it is in.
        velocity: (3,) velocity (m/s, ``map``) over the last physics step.
        visible: enough unoccluded pixels in the current image.
        status: as :attr:`SimGroundTruth.target_status`.
        carried_by: index of the person carrying it, or None.
        visible_fraction: visible / unoccluded pixels.
    """

    name: str
    position: np.ndarray
    position_odom: np.ndarray
    velocity: np.ndarray
    visible: bool
    status: TargetStatus
    carried_by: int | None
    visible_fraction: float


@dataclass(frozen=True)
class SimGroundTruth:
    """What really is, at the time of the last rendered frame; a :class:`tracker.metrics.GroundTruth`.

    The ``target_*`` fields and ``carried_by`` are the world's first target's; ``targets`` has every
    target's.

    Attributes:
        t: simulation time (s).
        q: the robot's true configuration (as before the sensing profiles; equal to ``q_true``;
            the configuration the robot believes it is in is the frame's ``q``).
        q_true: the robot's true configuration, in ``map``.
        target_position: (3,) true centre of the target, in ``map``.
        target_position_odom: (3,) the same point in the frame the robot believes it is in (its
            odometry frame): the world position mapped through the believed base pose times the
            inverse true one; equal to ``target_position`` with exact odometry.
        target_velocity: (3,) the target's velocity (m/s, ``map``) over the last physics step.
        target_visible: enough unoccluded target pixels in the current image
            (:class:`~hsr_bridge.sim.detector.TruthVisibility`, whatever the sensing profile; no
            random misses).
        target_status: "hidden" (removed by the script) > "carried" (by a person or a hand) >
            "visible" > "out_of_fov" (not in the image / beyond range even unoccluded) > "occluded".
        carried_by: index of the person carrying the target, or None.
        people_positions: (P, 3) positions (x, y, 0) of the people.
        box_centers: (B, 3) centres of the movable boxes.
        target_visible_fraction: visible / unoccluded target pixels.
        targets: every target's truth, in the world's order.
    """

    t: float
    q: RobotConfiguration
    q_true: RobotConfiguration
    target_position: np.ndarray
    target_position_odom: np.ndarray
    target_velocity: np.ndarray
    target_visible: bool
    target_status: TargetStatus
    carried_by: int | None
    people_positions: np.ndarray
    box_centers: np.ndarray
    target_visible_fraction: float = 0.0
    targets: tuple[TargetTruth, ...] = ()

    def of_target(self, name: str) -> "SimGroundTruth":
        """This truth with its ``target_*`` fields and ``carried_by`` those of the target ``name``.

        Raises:
            KeyError: the world has no target of that name.
        """
        for t in self.targets:
            if t.name == name:
                return replace(self, target_position=t.position, target_position_odom=t.position_odom,
                               target_velocity=t.velocity, target_visible=t.visible, target_status=t.status,
                               carried_by=t.carried_by, target_visible_fraction=t.visible_fraction)
        raise KeyError(f"no target {name!r} in the ground truth (has {[t.name for t in self.targets]})")


@dataclass(frozen=True)
class SimParams:
    """Simulator parameters not in :class:`TrackerConfig` and not sensing (see :mod:`.sensing`).

    Attributes:
        scan_beams: beams of the simulated base laser (0 = no scan in frames).
        scan_fov: total angle (rad) of the laser (HSR Hokuyo: +/- 2.1 rad).
        scan_range: maximum laser range (m).
        scan_height: laser height above the floor (m).
        scan_offset_x: laser position ahead of the base centre (m).
        truth_visibility: the ground truth's rule for "the target is visible".
    """

    scan_beams: int = 121
    scan_fov: float = 4.2
    scan_range: float = 10.0
    scan_height: float = 0.2
    scan_offset_x: float = 0.17
    truth_visibility: TruthVisibility = field(default_factory=TruthVisibility)


class SimulatedHSR:
    """The simulated HSR, implementing :class:`tracker.robot.Robot`.

    Args:
        world: a World, a world name/path, or None to use the scenario's world.
        scenario: a Scenario, a scenario name/path, or None for a static world.
        config: the tracker configuration; only the robot's facts are read (``camera`` rates and
            resolution, ``limits``, ``head``), never its sensor model.
        seed: reproduces the run.
        realtime: pace ``observe`` to wall-clock time times :attr:`speed`.
        render_rgb: also render RGB into frames.
        sensing: the sensing profile: None (the scenario's ``[sensing]``, else ``"realistic"``),
            ``"realistic"`` or ``"ideal"`` (that profile; the scenario's overrides apply when it
            names the same profile), or a :class:`~hsr_bridge.sim.sensing.SensingParams`.
        model: base model parameters (timeout, footprint).
        params: laser parameters and the ground truth's visibility rule.

    Attributes:
        sensing: the resolved sensing profile.
        sensors: this run's sensors (odometry, encoders, detector state); rebuilt by :meth:`reset`.
        speed: realtime pace factor (1, 2, 5 or ``inf``); settable.
        paused: while True, ``observe`` returns None without advancing; settable.
        time: simulation time (s).
        events_log: (t, description) of everything the script did.
    """

    def __init__(self, world: World | str | None, scenario: Scenario | str | None, config: TrackerConfig | None = None, *,
                 seed: int, realtime: bool = False, render_rgb: bool = False, sensing: str | SensingParams | None = None,
                 model: HSRModelParams | None = None, params: SimParams | None = None):
        if isinstance(scenario, str):
            scenario = load_scenario(scenario)
        if world is None:
            world = load_world(scenario.world if scenario is not None else "lab")
        elif isinstance(world, str):
            world = load_world(world)
        self.world: World = world
        self.scenario: Scenario = scenario if scenario is not None else Scenario.empty(world.name)
        check_scenario_world(self.scenario, world)
        self.config = config or TrackerConfig()
        self.sensing: SensingParams = resolve_sensing(sensing, self.scenario.sensing)
        cam, optics = self.config.camera, self.sensing.camera
        self.intrinsics = CameraIntrinsics.from_fov(cam.width, cam.height, optics.fov_horizontal_deg, optics.fov_vertical_deg)
        self.camera = DepthCamera(self.intrinsics, d_min=optics.depth_min_m, d_max=optics.image_range_m)
        self.model_params = model or HSRModelParams()
        self.params = params or SimParams()
        self.truth_visibility = self.params.truth_visibility
        self.render_rgb = render_rgb
        self.realtime = realtime
        self.dt = 1.0 / cam.frame_rate
        self.steps_per_observe = max(1, int(round(cam.frame_rate / cam.perception_rate)))
        self._colors = np.array([i.color for i in world.instances], dtype=np.uint8)
        self._static_rects, self._static_circles = world.static_footprints()
        self._static_prims = world.static_primitives()
        self._speed = 1.0
        self._paused = False
        self.seed = seed
        self.reset(seed)

    # -- lifecycle ---------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to the start state; ``seed`` (default: the current one) redraws randomisation."""
        if seed is not None:
            self.seed = int(seed)
        start_rng = stream(self.seed, "start")
        self.scenario_rng = stream(self.seed, "scenario")
        self._steps = 0
        self.time = 0.0
        self.events_log: list[tuple[float, str]] = []
        self.carriers: list[int | None] = [None] * len(self.world.targets)
        self.state: SceneState = self.world.initial_state()
        st = self.scenario.start
        if st.target_jitter_m > 0:
            for center in self.state.target_centers:
                center[:2] += start_rng.uniform(-st.target_jitter_m, st.target_jitter_m, 2)
        if st.people_jitter_m > 0 and len(self.state.people_xy):
            self.state.people_xy += start_rng.uniform(-st.people_jitter_m, st.people_jitter_m, self.state.people_xy.shape)
        q = self.world.robot_start.as_array()
        if st.robot_jitter_m > 0:
            q[:2] += start_rng.uniform(-st.robot_jitter_m, st.robot_jitter_m, 2)
        if st.robot_yaw_jitter_deg > 0:
            q[2] += math.radians(start_rng.uniform(-st.robot_yaw_jitter_deg, st.robot_yaw_jitter_deg))
        if self.world.look_at_target:
            q[3:5] = look_at_angles(q, self.state.target_center, self.config.head)
        self.robot = HSRModel(self.config.limits, RobotConfiguration.from_array(q), self.model_params)
        self.sensors = SensorSuite(self.sensing, self.world, self.intrinsics, self.config.head, seed=self.seed, start=self.robot.q)
        self._target_velocity = np.zeros_like(self.state.target_centers)
        self.director = Director(self.scenario, self)
        self._visible_since: float | None = None
        self._wall_anchor = (_time.monotonic(), self.time)
        self.frames = 0
        self._render_now()

    @property
    def speed(self) -> float:
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        value = float(value)
        if not value > 0:
            raise ValueError(f"speed must be > 0 (or inf), got {value}")
        self._speed = value
        self._wall_anchor = (_time.monotonic(), self.time)

    @property
    def paused(self) -> bool:
        return self._paused

    @paused.setter
    def paused(self, value: bool) -> None:
        self._paused = bool(value)
        self._wall_anchor = (_time.monotonic(), self.time)

    @property
    def done(self) -> bool:
        """True once the scenario's duration has elapsed."""
        return self.time >= self.scenario.duration_s

    @property
    def carrier(self) -> int | None:
        """Who carries the first target: a person's index, :data:`~.events.HAND_CARRIER`, or None."""
        return self.carriers[0]

    # -- SimContext for the scenario's tasks ---------------------------------------------------
    def robot_xy(self) -> np.ndarray:
        return self.robot.q[:2].copy()

    @property
    def robot_radius(self) -> float:
        return self.model_params.footprint_radius

    def log(self, message: str) -> None:
        self.events_log.append((round(self.time, 6), message))

    # -- Robot protocol ------------------------------------------------------------------------
    def command(self, command: Command) -> None:
        """Store a command; the model applies limits and the 0.5 s base timeout.

        Head goals are joint readings: the head settles where its encoders read the goal.
        """
        pan, tilt = self.sensors.joint_goal(command.pan, command.tilt)
        if (pan, tilt) != (command.pan, command.tilt):
            command = replace(command, pan=pan, tilt=tilt)
        self.robot.set_command(command, self.time)

    def observe(self) -> Frame | None:
        """Advance one perception period, render and detect. None while paused."""
        if self._paused:
            return None
        for _ in range(self.steps_per_observe):
            self.step_physics()
        frame = self._render_now(detect_objects=True)
        if self.realtime and math.isfinite(self._speed):
            wall0, sim0 = self._wall_anchor
            wait = wall0 + (self.time - sim0) / self._speed - _time.monotonic()
            if wait > 0:
                _time.sleep(wait)
            elif wait < -0.5:  # fell behind (slow machine): do not try to catch up in a burst
                self._wall_anchor = (_time.monotonic(), self.time)
        return frame

    # -- simulation ----------------------------------------------------------------------------
    def tracking_duration(self) -> float:
        """How long the target has been truly visible without a break (0 if not visible now)."""
        return 0.0 if self._visible_since is None else self.time - self._visible_since

    def step_physics(self) -> None:
        """One fixed physics step of dt = 1 / frame_rate."""
        targets_before = self.state.target_centers.copy()
        self.director.step(self.tracking_duration())
        for i, carrier in enumerate(self.carriers):
            if carrier is not None and carrier >= 0:
                self.state.target_centers[i] = hand_position(self.world, self.state, carrier)
        self._target_velocity = (self.state.target_centers - targets_before) / self.dt
        rects, circles = self._obstacles()
        base_before = self.robot.q[:3].copy()
        self.robot.step(self.dt, self.time, rects, circles)
        self.sensors.base_moved(base_before, self.robot.q[:3])
        self._steps += 1
        self.time = self._steps / self.config.camera.frame_rate

    def _obstacles(self) -> tuple[np.ndarray, np.ndarray]:
        rects = [self._static_rects]
        circles = [self._static_circles]
        for i, m in enumerate(self.world.movables):
            c = self.state.box_centers[i]
            if c[2] - 0.5 * m.size[2] < BASE_BLOCK_HEIGHT:
                rects.append(np.array([[c[0] - m.size[0] / 2, c[0] + m.size[0] / 2, c[1] - m.size[1] / 2, c[1] + m.size[1] / 2]]))
        if len(self.world.people):
            radii = np.array([p.radius for p in self.world.people])
            circles.append(np.column_stack([self.state.people_xy, radii]))
        return np.vstack(rects), np.vstack(circles)

    def primitives(self) -> list:
        """(instance id, primitive) of the current scene (what the camera sees)."""
        return self._static_prims + self.world.dynamic_primitives(self.state)

    def meshes(self):
        """Display meshes of the current scene (see :meth:`World.meshes`)."""
        return self.world.meshes(self.state)

    def render_result(self, q: RobotConfiguration | np.ndarray | None = None, *, rgb: bool = False) -> RenderResult:
        """Render the current scene from configuration q (default: the robot's)."""
        qa = self.robot.q if q is None else (q.as_array() if isinstance(q, RobotConfiguration) else np.asarray(q, dtype=np.float64))
        pose = camera_pose(qa, self.config.head)
        return self.camera.render(pose, self.primitives(), self.world.num_ids, colors=self._colors, rgb=rgb)

    def render(self, q: RobotConfiguration | np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(depth, labels) of the current scene seen from q; does not advance anything."""
        r = self.render_result(q)
        return r.depth, r.labels

    def _render_now(self, detect_objects: bool = False) -> Frame:
        q = self.robot.q.copy()
        pose = camera_pose(q, self.config.head)
        r = self.camera.render(pose, self.primitives(), self.world.num_ids, colors=self._colors, rgb=self.render_rgb)
        self._last_render = r
        self._target_vis = [visibility(r, self.world.target_id + i) if present else InstanceVisibility(0, 0)
                            for i, present in enumerate(self.state.target_present)]
        visible = self._target_vis[0].is_visible(self.truth_visibility)  # the scenario's triggers watch the first
        if visible:
            if self._visible_since is None:
                self._visible_since = self.time
        else:
            self._visible_since = None
        m = self.sensors.measure(r, q, detect_objects=detect_objects)
        if detect_objects:
            self.frames += 1
        frame = Frame(t=self.time, q=RobotConfiguration.from_array(m.q), intrinsics=self.intrinsics, detections=m.detections,
                      depth=m.depth, rgb=r.rgb, scan=self.scan() if self.params.scan_beams > 0 else None)
        self.last_frame = frame
        return frame

    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        """Laser scan (angles, ranges) in the base frame; ranges are inf where nothing is hit."""
        p = self.params
        x, y, th = self.robot.q[:3]
        angles = np.linspace(-0.5 * p.scan_fov, 0.5 * p.scan_fov, p.scan_beams)
        o = np.array([x + p.scan_offset_x * math.cos(th), y + p.scan_offset_x * math.sin(th), p.scan_height])
        dx, dy = np.cos(angles + th), np.sin(angles + th)
        dz = np.zeros_like(dx)
        cut = []
        for _, prim in self.primitives():
            lo, hi = aabb(prim)
            if lo[2] <= p.scan_height <= hi[2]:
                cut.append(prim)
        best = ray_nearest(o, dx, dy, dz, cut)
        best[best > p.scan_range] = np.inf
        return angles, best

    # -- ground truth --------------------------------------------------------------------------
    def ground_truth(self) -> SimGroundTruth:
        """The true state at the last rendered frame (see :class:`SimGroundTruth`)."""
        people = np.column_stack([self.state.people_xy, np.zeros(len(self.state.people_xy))]) if len(self.state.people_xy) else np.zeros((0, 3))
        to_odom = odom_from_map(self.robot.q[:3], self.sensors.believed_base)
        targets = tuple(self._target_truth(i, to_odom) for i in range(len(self.world.targets)))
        first = targets[0]
        return SimGroundTruth(
            t=self.time,
            q=self.robot.configuration,
            q_true=self.robot.configuration,
            target_position=first.position,
            target_position_odom=first.position_odom,
            target_velocity=first.velocity,
            target_visible=first.visible,
            target_status=first.status,
            carried_by=first.carried_by,
            people_positions=people,
            box_centers=self.state.box_centers.copy(),
            target_visible_fraction=first.visible_fraction,
            targets=targets,
        )

    def _target_truth(self, i: int, to_odom: np.ndarray) -> TargetTruth:
        vis = self._target_vis[i]
        visible = vis.is_visible(self.truth_visibility)
        carrier = self.carriers[i]
        status: TargetStatus
        if not self.state.target_present[i]:
            status = "hidden"
        elif carrier is not None:
            status = "carried"
        elif visible:
            status = "visible"
        elif vis.projected_pixels < self.truth_visibility.min_visible_pixels:
            status = "out_of_fov"
        else:
            status = "occluded"
        position = self.state.target_centers[i].copy()
        return TargetTruth(
            name=self.world.targets[i].name,
            position=position,
            position_odom=to_odom[:3, :3] @ position + to_odom[:3, 3],
            velocity=self._target_velocity[i].copy(),
            visible=bool(visible),
            status=status,
            carried_by=carrier if (carrier is not None and carrier >= 0) else None,
            visible_fraction=vis.fraction,
        )
