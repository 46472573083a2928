"""Action executors: head aiming, base commands in the base frame, status rules; their intended
commands beyond the robot's limits are clipped by the safety layer alone."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.config import TrackerConfig
from tracker.executors import (
    ActiveMoveExecutor,
    ExecutorInput,
    SearchExecutor,
    TrackExecutor,
    make_executor,
)
from tracker.features import Features
from tracker.kinematics import camera_pose, project, world_to_camera
from tracker.safety import SafetyLayer, clamp_command
from tracker.types import Action, CameraIntrinsics, Command, InvalidInputError, WorldMap

CFG = TrackerConfig()
SEEN = Features(target=True)
UNSEEN = Features(target=False)


def inp(t, q, estimate=(2.0, 0.0, 0.8), features=UNSEEN, q_star=None, people=None):
    return ExecutorInput(t=t, q=np.asarray(q, float), features=features, estimate=np.asarray(estimate, float),
                         q_star=None if q_star is None else np.asarray(q_star, float),
                         people=np.zeros((0, 3)) if people is None else np.asarray(people, float), world=WorldMap())


def rot(theta, v):
    """Map-frame vector expressed in a base frame with heading theta (rotation by -theta), by hand."""
    return np.array([math.cos(theta) * v[0] + math.sin(theta) * v[1], -math.sin(theta) * v[0] + math.cos(theta) * v[1]])


def clamped(cmd):
    """``cmd`` through the one clamp, from rest with dt long enough that no acceleration limit binds."""
    return clamp_command(cmd, Command(), 10.0, CFG.limits)


def test_track_head_goal_centres_the_estimate_in_the_image():
    q = np.array([0.5, -0.3, 0.4, 0.0, 0.0])
    bearing = 0.7
    est = np.array([0.5 + 1.3 * math.cos(0.4 + bearing), -0.3 + 1.3 * math.sin(0.4 + bearing), 0.6])  # at track distance
    ex = TrackExecutor(CFG)
    cmd, status = ex.step(inp(0.0, q, est, SEEN))
    assert status == "running"
    assert (cmd.vx, cmd.vy, cmd.wz) == (0.0, 0.0, 0.0)  # head alone suffices
    intr = CameraIntrinsics.from_fov(640, 480)
    q2 = np.array([*q[:3], cmd.pan, cmd.tilt])
    u, v, z = project(world_to_camera(est[None], camera_pose(q2, CFG.head)), intr)
    assert z[0] == pytest.approx(np.linalg.norm(est - camera_pose(q2, CFG.head)[:3, 3]), rel=1e-9)
    assert abs(u[0] - intr.cx) < 0.05 and abs(v[0] - intr.cy) < 0.05


def test_track_turns_base_only_when_pan_cannot_reach_and_drives_to_working_distance():
    lim, ec = CFG.limits, CFG.executor
    q = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    # bearing 2.0 rad lies in the HSR's unreachable pan wedge (1.75, 2*pi - 3.84 = 2.44): the executor
    # asks for the look-at angle itself and turns the base; the safety layer clips both
    est = 1.3 * np.array([math.cos(2.0), math.sin(2.0), 0.0]) + [0, 0, 0.6]
    cmd, _ = TrackExecutor(CFG).step(inp(0.0, q, est, SEEN))
    assert lim.pan_max < cmd.pan < 2 * math.pi + lim.pan_min
    assert cmd.wz == pytest.approx(ec.yaw_gain * 2.0)
    assert (clamped(cmd).pan, clamped(cmd).wz) == (lim.pan_max, lim.base_angular_velocity)
    # bearing 3.0 rad: reachable as pan 3.0 - 2 pi = -3.28 -> no base motion
    est = 1.3 * np.array([math.cos(3.0), math.sin(3.0), 0.0]) + [0, 0, 0.6]
    cmd, _ = TrackExecutor(CFG).step(inp(0.0, q, est, SEEN))
    assert cmd.pan == pytest.approx(3.0 - 2 * math.pi, abs=0.05) and cmd.wz == 0.0
    # too far: 2.0 m at bearing 0.5 in a base rotated by 1.0 -> radial drive within the speed limit
    theta = 1.0
    q = np.array([1.0, 2.0, theta, 0.0, 0.0])
    est = np.array([1.0 + 2.0 * math.cos(theta + 0.5), 2.0 + 2.0 * math.sin(theta + 0.5), 0.6])
    cfg = TrackerConfig().replace(executor__base_gain=0.2)  # 0.2 * (2.0 - 1.3) = 0.14 m/s < 0.22
    cmd, _ = TrackExecutor(cfg).step(inp(0.0, q, est, SEEN))
    np.testing.assert_allclose([cmd.vx, cmd.vy], 0.14 * np.array([math.cos(0.5), math.sin(0.5)]), atol=1e-12)
    cmd, _ = TrackExecutor(CFG).step(inp(0.0, q, est, SEEN))  # gain 1.0: 0.7 m/s intended, 0.22 sent
    np.testing.assert_allclose([cmd.vx, cmd.vy], 0.7 * np.array([math.cos(0.5), math.sin(0.5)]), atol=1e-12)
    np.testing.assert_allclose([clamped(cmd).vx, clamped(cmd).vy],
                               lim.base_linear_velocity * np.array([math.cos(0.5), math.sin(0.5)]), atol=1e-12)
    # within tolerance (1.3 + 0.4): no drive
    est = np.array([1.0 + 1.7 * math.cos(theta), 2.0 + 1.7 * math.sin(theta), 0.6])
    cmd, _ = TrackExecutor(CFG).step(inp(0.0, q, est, SEEN))
    assert (cmd.vx, cmd.vy) == (0.0, 0.0)


def test_track_status_running_while_seen_failed_after_look_duration():
    cfg = TrackerConfig().replace(executor__look_duration_s=2.0)
    ex = make_executor(Action.TRACK, cfg)
    assert isinstance(ex, TrackExecutor)
    q = np.zeros(5)
    ex.start(0.0, inp(0.0, q, features=SEEN))
    statuses = {}
    for k in range(40):
        t = 0.1 * k
        statuses[round(t, 1)] = ex.step(inp(t, q, features=SEEN if t <= 1.0 else UNSEEN))[1]
    assert all(statuses[t] == "running" for t in statuses if t <= 2.9)  # missing for up to 1.9 s
    assert statuses[3.1] == "failed" and statuses[3.9] == "failed"  # sticky once failed
    ex.start(4.0, inp(4.0, q))
    assert ex.step(inp(4.5, q, features=SEEN))[1] == "running"


def test_active_move_base_command_points_at_goal_in_base_frame():
    lim, ec = CFG.limits, CFG.executor
    theta = math.pi / 3
    q = np.array([1.0, 1.0, theta, 0.0, 0.0])
    # near goal: unsaturated proportional command
    q_star = np.array([1.15, 1.1, theta + 0.1, 0.2, -0.3])  # 0.18 m away: beyond goal_tolerance, below 0.22 m/s
    ex = ActiveMoveExecutor(CFG)
    cmd, status = ex.step(inp(0.0, q, q_star=q_star))
    np.testing.assert_allclose([cmd.vx, cmd.vy], ec.base_gain * rot(theta, [0.15, 0.1]), atol=1e-12)
    assert cmd.wz == pytest.approx(ec.yaw_gain * 0.1)
    assert status == "running" and ex.phase == "moving"
    # far goal: the executor's proportional command as it is; the safety layer keeps its direction
    # with the speed at the limit, and the yaw rate at the limit
    q_star = np.array([4.0, -2.0, 0.0, 0.0, 0.0])
    cmd, _ = ActiveMoveExecutor(CFG).step(inp(0.0, q, q_star=q_star))
    d = rot(theta, [3.0, -3.0])
    np.testing.assert_allclose([cmd.vx, cmd.vy], ec.base_gain * d, atol=1e-12)
    assert cmd.wz == pytest.approx(-ec.yaw_gain * theta)
    safe = clamped(cmd)
    np.testing.assert_allclose([safe.vx, safe.vy], lim.base_linear_velocity * d / np.linalg.norm(d), atol=1e-12)
    assert safe.wz == -lim.base_angular_velocity


def test_active_move_statuses_on_a_scripted_sequence():
    cfg = TrackerConfig().replace(executor__look_duration_s=2.0, executor__success_frames=3, executor__action_timeout_s=20.0)
    q_star = np.array([2.0, 0.0, 0.0, 0.3, -0.2])
    far, there = np.zeros(5), np.array([2.0, 0.05, 0.05, 0.0, 0.0])
    ex = ActiveMoveExecutor(cfg)
    ex.start(0.0, inp(0.0, far, q_star=q_star))
    assert ex.step(inp(1.0, far, q_star=q_star))[1] == "running"
    cmd, status = ex.step(inp(5.0, there, q_star=q_star))  # arrives: looks with q*'s head angles
    assert status == "running" and ex.phase == "looking"
    assert (cmd.vx, cmd.vy, cmd.wz, cmd.pan, cmd.tilt) == (0.0, 0.0, 0.0, 0.3, -0.2)
    assert ex.step(inp(6.9, there, q_star=q_star))[1] == "running"
    assert ex.step(inp(7.1, there, q_star=q_star))[1] == "failed"
    # success: three consecutive detections, a gap resets the count
    ex.start(10.0, inp(10.0, far, q_star=q_star))
    seq = [SEEN, SEEN, UNSEEN, SEEN, SEEN, SEEN]
    got = [ex.step(inp(10.1 + 0.1 * k, far, features=f, q_star=q_star))[1] for k, f in enumerate(seq)]
    assert got == ["running"] * 5 + ["succeeded"]
    # timeout while still driving
    ex.start(0.0, inp(0.0, far, q_star=q_star))
    assert ex.step(inp(19.9, far, q_star=q_star))[1] == "running"
    assert ex.step(inp(20.1, far, q_star=q_star))[1] == "failed"


def test_search_without_person_turns_at_scan_rate_with_level_sweeping_head():
    cfg = TrackerConfig().replace(executor__search_scan_rate=0.3, executor__search_pan_amplitude=1.2,
                                  executor__search_sweep_period_s=6.0, executor__search_look_first_s=0.0,
                                  executor__search_scan_tilt=0.0)
    ex = SearchExecutor(cfg)
    ex.start(0.0, inp(0.0, np.zeros(5)))
    cmd, status = ex.step(inp(1.5, np.array([0.0, 0.0, 0.7, 0.0, 0.0])))  # a quarter period
    assert (cmd.vx, cmd.vy, cmd.wz) == (0.0, 0.0, 0.3)
    assert cmd.tilt == 0.0 and cmd.pan == pytest.approx(1.2)
    assert status == "running"
    # a scan rate of 0.6 rad/s exceeds the HSR's 0.5 rad/s: asked for, and clipped by the safety layer
    cmd, _ = SearchExecutor(cfg.replace(executor__search_scan_rate=0.6)).step(inp(0.0, np.zeros(5)))
    assert cmd.wz == 0.6 and clamped(cmd).wz == CFG.limits.base_angular_velocity


def test_search_first_looks_at_the_estimate_then_scans_tilted_down():
    ex = SearchExecutor(CFG)
    estimate = np.array([0.5, 1.5, 0.12])  # whisked to the left, on the floor
    q = np.array([0.3, 0.0, 0.0, 0.0, 0.0])
    ex.start(0.0, inp(0.0, q, estimate=estimate))
    cmd, _ = ex.step(inp(0.5, q, estimate=estimate))
    assert (cmd.vx, cmd.vy, cmd.wz) == (0.0, 0.0, 0.0)
    q2 = np.array([*q[:3], cmd.pan, cmd.tilt])
    intr = CameraIntrinsics.from_fov(640, 480)
    u, v, _ = project(world_to_camera(estimate[None], camera_pose(q2, CFG.head)), intr)
    assert abs(u[0] - intr.cx) < 0.05 and abs(v[0] - intr.cy) < 0.05
    cmd, _ = ex.step(inp(CFG.executor.search_look_first_s + 0.01, q, estimate=estimate))
    assert cmd.wz == pytest.approx(CFG.executor.search_scan_rate)
    assert cmd.tilt == pytest.approx(CFG.executor.search_scan_tilt)


def test_search_with_a_person_drives_toward_them_and_looks_down_around_them():
    cfg = TrackerConfig().replace(executor__base_gain=0.05, executor__search_person_distance=1.0,
                                  executor__search_look_first_s=0.0)
    theta = 0.3
    q = np.array([0.0, 0.0, theta, 0.0, 0.0])
    person = np.array([3.0, 0.0, 1.0])
    ex = SearchExecutor(cfg)
    cmd, status = ex.step(inp(0.0, q, people=[person, [-4.0, 3.0, 1.0]]))  # the nearer one is chosen
    # goal at 1 m from the person on the robot's side: (2, 0); 0.05 * |(2, 0)| = 0.1 m/s < 0.22
    np.testing.assert_allclose([cmd.vx, cmd.vy], 0.05 * rot(theta, [2.0, 0.0]), atol=1e-12)
    assert cmd.wz == pytest.approx(-cfg.executor.yaw_gain * theta)  # turns to face the person
    # head at the sweep start: the person's position at table height (0.75 m) -> centred there
    q2 = np.array([*q[:3], cmd.pan, cmd.tilt])
    intr = CameraIntrinsics.from_fov(640, 480)
    u, v, _ = project(world_to_camera(np.array([[3.0, 0.0, 0.75]]), camera_pose(q2, cfg.head)), intr)
    assert abs(u[0] - intr.cx) < 0.05 and abs(v[0] - intr.cy) < 0.05
    assert status == "running"
    # people out of view next cycle: keeps heading for the remembered person
    q = np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    cmd, _ = ex.step(inp(0.5, q))
    np.testing.assert_allclose([cmd.vx, cmd.vy], 0.05 * np.array([1.0, 0.0]), atol=1e-12)
    np.testing.assert_allclose(ex.person, person)
    # at the goal facing the person: base stops
    cmd, _ = ex.step(inp(1.0, np.array([2.0, 0.0, 0.0, 0.0, 0.0])))
    assert (cmd.vx, cmd.vy, cmd.wz) == (0.0, 0.0, 0.0)


def test_search_statuses():
    cfg = TrackerConfig().replace(executor__success_frames=2, executor__action_timeout_s=5.0)
    ex = make_executor(Action.SEARCH, cfg)
    ex.start(0.0, inp(0.0, np.zeros(5)))
    got = [ex.step(inp(0.1 * k, np.zeros(5), features=f))[1] for k, f in enumerate([UNSEEN, SEEN, SEEN])]
    assert got == ["running", "running", "succeeded"]
    ex.start(0.0, inp(0.0, np.zeros(5)))
    assert ex.step(inp(4.9, np.zeros(5)))[1] == "running"
    assert ex.step(inp(5.1, np.zeros(5)))[1] == "failed"


def test_commands_for_random_inputs_are_within_the_limits_after_the_clamp_and_untouched_when_inside():
    rng = np.random.default_rng(0)
    lim = CFG.limits
    outside = 0
    for k in range(200):
        action = Action(k % 3)
        q = np.concatenate([rng.uniform(-4, 4, 2), rng.uniform(-np.pi, np.pi, 1), [0.0, 0.0]])
        est = np.concatenate([rng.uniform(-5, 5, 2), rng.uniform(0.0, 2.0, 1)])
        q_star = np.concatenate([rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 3)])
        people = rng.uniform(-4, 4, (int(rng.integers(0, 3)), 3))
        cmd, _ = make_executor(action, CFG).step(inp(0.0, q, est, q_star=q_star, people=people))
        inside = (math.hypot(cmd.vx, cmd.vy) <= lim.base_linear_velocity and abs(cmd.wz) <= lim.base_angular_velocity
                  and lim.pan_min <= cmd.pan <= lim.pan_max and lim.tilt_min <= cmd.tilt <= lim.tilt_max)
        safe = clamped(cmd)
        if inside:
            assert safe == cmd  # a command within the limits passes bit for bit
        else:
            outside += 1
        assert math.hypot(safe.vx, safe.vy) <= lim.base_linear_velocity and abs(safe.wz) <= lim.base_angular_velocity
        assert lim.pan_min <= safe.pan <= lim.pan_max and lim.tilt_min <= safe.tilt <= lim.tilt_max
    assert outside > 50  # the executors ask for more than the robot can do; only the clamp limits it


def test_executor_intent_beyond_the_limits_is_clipped_by_the_safety_layer_alone():
    lim = CFG.limits
    # Target 3 m away at bearing 2.0 rad (in the pan wedge) and high up: Track wants to drive 1.7 m/s,
    # turn 3 rad/s and look beyond pan_max and above tilt_max.
    est = np.array([3.0 * math.cos(2.0), 3.0 * math.sin(2.0), 6.0])
    ex, layer = TrackExecutor(CFG), SafetyLayer(CFG)
    sent = []
    for k in range(30):
        cmd, _ = ex.step(inp(0.1 * k, np.zeros(5), est, SEEN))
        assert math.hypot(cmd.vx, cmd.vy) > lim.base_linear_velocity and abs(cmd.wz) > lim.base_angular_velocity
        assert cmd.pan > lim.pan_max and cmd.tilt > lim.tilt_max
        sent.append(layer.filter(cmd, t=0.1 * k, q=np.zeros(5))[0])
    # From rest at the acceleration limits, then at the velocity limits, direction kept; head at its limits.
    assert math.hypot(sent[0].vx, sent[0].vy) == pytest.approx(lim.base_linear_acceleration * 0.1)
    assert sent[0].wz == pytest.approx(lim.base_angular_acceleration * 0.1)
    assert math.hypot(sent[-1].vx, sent[-1].vy) == pytest.approx(lim.base_linear_velocity)
    assert math.atan2(sent[-1].vy, sent[-1].vx) == pytest.approx(2.0)
    assert sent[-1].wz == lim.base_angular_velocity
    assert all((c.pan, c.tilt) == (lim.pan_max, lim.tilt_max) for c in sent)


def test_bad_executor_input_raises_clearly():
    with pytest.raises(InvalidInputError, match="estimate has non-finite"):
        inp(0.0, np.zeros(5), estimate=(np.nan, 0.0, 0.0))
    with pytest.raises(InvalidInputError, match=r"q \(x, y, theta, pan, tilt\) must have shape \(5,\)"):
        inp(0.0, np.zeros(4))
    with pytest.raises(InvalidInputError, match=r"people must be \(P, 3\)"):
        inp(0.0, np.zeros(5), people=[[1.0, 2.0]])
    with pytest.raises(InvalidInputError, match="unknown action"):
        make_executor(5, CFG)
