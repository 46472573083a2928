"""The simulated HSR's base and head: limits, timeout, collisions, camera chain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hsr_bridge.sim import SimulatedHSR, load_world
from tracker.config import TrackerConfig
from tracker.kinematics import camera_pose, look_at_angles, project, world_to_camera
from tracker.types import Command, RobotConfiguration

CFG = TrackerConfig()
LIM = CFG.limits


def lab_sim(start=None, **kw) -> SimulatedHSR:
    """The static lab; ideal sensing (exact joint readings) unless told otherwise: these tests are of the mechanics."""
    world = load_world("lab")
    if start is not None:
        world = world.with_robot_start(RobotConfiguration(*start))
    kw.setdefault("sensing", "ideal")
    return SimulatedHSR(world, None, CFG, seed=0, **kw)


def drive(sim: SimulatedHSR, cmd: Command, seconds: float) -> list[np.ndarray]:
    """Send cmd every perception period (10 Hz, within the 0.5 s timeout) for `seconds`."""
    qs = []
    while sim.time < seconds - 1e-9:
        sim.command(cmd)
        sim.observe()
        qs.append(sim.robot.q.copy())
    return qs


def test_base_stops_at_the_wall_and_never_drives_through():
    sim = lab_sim(start=(-2.0, 0.0, 0.0, 0.0, 0.0))
    qs = np.array(drive(sim, Command(vx=-0.3), 15.0))  # backwards towards the west wall at x = -4
    r = sim.model_params.footprint_radius
    assert qs[:, 0].min() >= -4.0 + r - 1e-9
    assert qs[-1, 0] == pytest.approx(-4.0 + r, abs=LIM.base_linear_velocity * sim.dt + 1e-6)
    assert np.allclose(qs[-10:, 0], qs[-1, 0])  # stopped, not creeping
    assert sim.robot.collided


def test_base_stops_at_furniture():
    sim = lab_sim()  # facing the table whose near edge is x = 1.1
    qs = np.array(drive(sim, Command(vx=0.22), 8.0))
    r = sim.model_params.footprint_radius
    assert qs[:, 0].max() <= 1.1 - r + 1e-9
    assert qs[-1, 0] > 1.1 - r - 0.01


def test_velocity_and_acceleration_limits():
    sim = lab_sim(start=(-2.0, -1.0, 0.0, 0.0, 0.0))
    sim.command(Command(vx=-3.0, vy=3.0, wz=5.0))
    sim.step_physics()
    # one step from rest: the acceleration limits bound the speed
    assert np.hypot(*sim.robot.v[:2]) == pytest.approx(LIM.base_linear_acceleration * sim.dt)
    assert sim.robot.v[2] == pytest.approx(LIM.base_angular_acceleration * sim.dt)
    qs = np.array(drive(sim, Command(vx=-3.0, vy=3.0, wz=5.0), 3.0))
    # after the ramp the speed is at the limits, along the commanded direction
    v = sim.robot.v
    assert np.hypot(v[0], v[1]) == pytest.approx(LIM.base_linear_velocity)
    assert v[0] == pytest.approx(-v[1])
    assert v[2] == pytest.approx(LIM.base_angular_velocity)
    # without rotation the base covers exactly the limit speed per second
    qs = np.array(drive(sim, Command(vx=0.0, vy=-3.0), sim.time + 3.0))
    step = np.hypot(*(qs[-1, :2] - qs[-2, :2])) / (sim.steps_per_observe * sim.dt)
    assert step == pytest.approx(LIM.base_linear_velocity, rel=1e-9)


def test_base_stops_after_the_command_timeout():
    sim = lab_sim(start=(-2.0, -1.0, 0.0, 0.0, 0.0))
    sim.command(Command(vy=0.2))
    x0 = sim.robot.q[:2].copy()
    for _ in range(20):  # 2 s without any new command
        sim.observe()
    assert np.all(sim.robot.v == 0.0)
    moved = float(np.hypot(*(sim.robot.q[:2] - x0)))
    # 0.4 s ramp to 0.2 m/s at 0.5 m/s^2, 0.1 s cruise until the 0.5 s timeout, 0.4 s ramp down:
    # 0.04 + 0.02 + 0.04 = 0.1 m (to within one physics step at 0.2 m/s)
    a = LIM.base_linear_acceleration
    ramp = 0.2 / a
    expected = 0.2 * ramp + 0.2 * (sim.model_params.command_timeout_s - ramp)
    assert moved == pytest.approx(expected, abs=0.2 * sim.dt * 1.5)
    q = sim.robot.q.copy()
    sim.observe()
    assert np.array_equal(q, sim.robot.q)


def test_head_commands_beyond_the_joint_limits_are_clamped():
    sim = lab_sim(start=(0.3, 0.0, 0.0, 0.0, 0.0))
    drive(sim, Command(pan=5.0, tilt=-3.0), 8.0)
    assert sim.robot.q[3] == pytest.approx(LIM.pan_max)
    assert sim.robot.q[4] == pytest.approx(LIM.tilt_min)
    drive_from = sim.time
    drive(sim, Command(pan=-10.0, tilt=2.0), drive_from + 8.0)
    assert sim.robot.q[3] == pytest.approx(LIM.pan_min)
    assert sim.robot.q[4] == pytest.approx(LIM.tilt_max)


def test_head_moves_at_the_velocity_limit():
    sim = lab_sim(start=(0.3, 0.0, 0.0, 0.0, 0.0))
    sim.robot.q[3:5] = 0.0
    sim.robot.head_goal[:] = 0.0
    sim.command(Command(pan=1.5, tilt=None))
    for _ in range(5):  # 0.5 s
        sim.observe()
    assert sim.robot.q[3] == pytest.approx(LIM.head_velocity * 0.5, abs=1e-9)
    assert sim.robot.q[4] == pytest.approx(0.0)
    for _ in range(15):  # a None tilt keeps the tilt goal, the pan goal stays in force
        sim.observe()
    assert sim.robot.q[3] == pytest.approx(1.5)


def test_camera_follows_the_tracker_head_chain():
    """Looking at the target with tracker.kinematics puts it at the image centre of the render."""
    sim = lab_sim(start=(0.0, 0.5, 0.3, 0.0, 0.0))
    target = sim.state.target_center.copy()
    pan, tilt = look_at_angles(sim.robot.q, target, CFG.head)
    sim.robot.q[3:5] = (pan, tilt)
    sim.robot.head_goal[:] = (pan, tilt)
    frame = sim.observe()
    (det,) = frame.detections_of("target")
    u_c, v_c = 0.5 * (det.bbox[0] + det.bbox[2]), 0.5 * (det.bbox[1] + det.bbox[3])
    assert abs(u_c - frame.intrinsics.cx) <= 1.0 and abs(v_c - frame.intrinsics.cy) <= 1.5
    # and the depth there is the camera-frame z of the target's front surface
    pc = world_to_camera(target[None], camera_pose(frame.q, CFG.head))[0]
    u, v, z = project(pc, frame.intrinsics)
    assert frame.depth[int(v), int(u)] == pytest.approx(z - sim.world.target.radius, abs=0.01)


def test_laser_scan_sees_the_wall_behind():
    sim = lab_sim(start=(0.3, 0.0, math.pi, 0.0, 0.0))  # facing the west wall at x = -4
    angles, ranges = sim.scan()
    i = int(np.argmin(np.abs(angles)))
    assert ranges[i] == pytest.approx(0.3 - sim.params.scan_offset_x + 4.0, abs=1e-6)
