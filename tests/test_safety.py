"""Safety layer: limits, acceleration ramp, latched stop, obstacle refusal, watchdog."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest

from tracker.config import RobotLimits, SafetyConfig, TrackerConfig
from tracker.safety import SafetyLayer, Watchdog, clamp_command, is_limit_note, refuse_obstacle_motion
from tracker.types import Command, InvalidInputError

LIMITS = RobotLimits()  # pan [-3.84, 1.75], tilt [-1.57, 0.52], 0.22 m/s, 0.5 rad/s, 0.5 m/s^2, 1.0 rad/s^2
Q0 = np.zeros(5)


# ------------------------------------------------------------------------ clamp_command
def test_velocity_and_joint_limits_hand_computed():
    # dt large enough that the acceleration limit does not bind.
    out = clamp_command(Command(vx=0.3, vy=0.4, wz=-0.9, pan=0.5, tilt=-2.0), Command(vx=0.1), 10.0, LIMITS)
    # |(0.3, 0.4)| = 0.5 -> scaled by 0.22 / 0.5, direction kept.
    assert out.vx == pytest.approx(0.132) and out.vy == pytest.approx(0.176)
    # One scaling by 0.22 / 0.5 rounds this speed to 0.22000000000000003: the limit holds exactly.
    assert math.hypot(out.vx, out.vy) <= LIMITS.base_linear_velocity
    assert out.wz == pytest.approx(-0.5)
    assert out.pan == 0.5  # inside the limits: untouched
    assert out.tilt == pytest.approx(-1.57)


@pytest.mark.parametrize("pan, clipped", [
    (2.5, 1.75),  # 2.5 - 2 pi = -3.78 lies inside the range, but a goal is never wrapped
    (2.0, 1.75),
    (-5.0, -3.84),
    (2.97e16, 1.75),  # an operator override that the old wrap left at -4.0 (fuzz test)
    (1.9536976594381768e279, 1.75),  # ... and at -2.5e263
    (-1e300, -3.84),
])
def test_pan_goal_outside_the_range_is_clipped_never_wrapped(pan, clipped):
    reasons: list[str] = []
    out = clamp_command(Command(pan=pan), Command(), 0.1, LIMITS, reasons=reasons)
    assert out.pan == clipped
    assert len(reasons) == 1 and "pan goal" in reasons[0] and is_limit_note(reasons[0])


def test_goals_inside_the_range_pass_bit_for_bit():
    for pan in (-3.84, -3.0, -1e-300, 0.0, 1.2345678901234567, 1.75):
        for tilt in (-1.57, -0.3, 0.52):
            reasons: list[str] = []
            out = clamp_command(Command(pan=pan, tilt=tilt), Command(), 0.1, LIMITS, reasons=reasons)
            assert (out.pan, out.tilt, reasons) == (pan, tilt, [])


def test_non_finite_values_become_zero_with_a_reason():
    reasons: list[str] = []
    out = clamp_command(Command(vx=math.nan, vy=0.1, wz=0.2, pan=math.inf, tilt=0.1), Command(), 0.1, LIMITS, reasons=reasons)
    assert (out.vx, out.vy, out.wz) == (0.0, 0.0, 0.0)
    assert out.pan is None and out.tilt == pytest.approx(0.1)
    assert any("non-finite base velocity" in r for r in reasons)
    assert any("non-finite pan" in r for r in reasons)
    with pytest.raises(InvalidInputError, match="dt"):
        clamp_command(Command(), Command(), -1.0, LIMITS)


def test_layer_stops_a_command_computed_from_a_malformed_configuration():
    out, reasons = SafetyLayer(TrackerConfig()).filter(Command(vx=0.1, pan=0.2), t=0.0, q=np.zeros(3))
    assert out == Command()  # refused whole: no twist, no head goal
    assert any("q must have 5 values" in r and "stopping the base" in r for r in reasons)


def test_acceleration_limit_over_successive_commands():
    layer = SafetyLayer(TrackerConfig())
    # 0.5 m/s^2 * 0.1 s = 0.05 m/s per cycle; 1.0 rad/s^2 * 0.1 s = 0.1 rad/s per cycle.
    got = [layer.filter(Command(vx=1.0, wz=1.0), t=0.1 * k, q=Q0)[0] for k in range(6)]
    assert [c.vx for c in got] == pytest.approx([0.05, 0.10, 0.15, 0.20, 0.22, 0.22])
    assert [c.wz for c in got] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.5])
    # Reversing direction is limited too: 0.22 -> at most 0.05 m/s less per 0.1 s.
    rev = layer.filter(Command(vx=-0.2), t=0.6, q=Q0)[0]
    assert rev.vx == pytest.approx(0.17) and rev.wz == 0.0  # yaw rate 0 is a stop: passes at once
    # A full stop of the base is never delayed.
    stop = layer.filter(Command(), t=0.7, q=Q0)[0]
    assert stop.is_base_zero
    # A planar change is limited in norm: from rest to (0.1, 0.1) with dt 0.2 s -> |dv| <= 0.1.
    nxt = layer.filter(Command(vx=0.1, vy=0.1), t=0.9, q=Q0)[0]
    assert nxt.vx == pytest.approx(0.1 / math.sqrt(2)) and nxt.vy == pytest.approx(0.1 / math.sqrt(2))


def test_stop_latch_holds_until_resume():
    sent: list[float] = []
    layer = SafetyLayer(TrackerConfig(), send_stop=lambda: sent.append(time.monotonic()))
    layer.filter(Command(vx=0.05), t=0.0, q=Q0)
    layer.stop("operator pressed Stop")
    assert len(sent) == 1  # the zero command goes out at once, not at the next cycle
    assert layer.stopped and layer.stop_reason == "operator pressed Stop"
    for k in range(1, 20):
        out, reasons = layer.filter(Command(vx=0.2, wz=0.4, pan=0.3), t=0.1 * k, q=Q0)
        assert out.is_base_zero and out.pan is None
        assert any("stopped" in r for r in reasons)
    layer.resume()
    assert not layer.stopped
    out, _ = layer.filter(Command(vx=0.2), t=2.0, q=Q0)
    assert out.vx == pytest.approx(0.05)  # restarts from rest, acceleration-limited


# ------------------------------------------------------------------------ obstacle refusal
def _unit(a):
    return np.array([math.cos(a), math.sin(a)])


def test_obstacle_refusal_zeroes_exactly_the_component_towards_it():
    stop_d = TrackerConfig().safety.obstacle_stop_distance  # 0.3 m
    # Obstacle straight ahead at 0.2 m: forward part removed, sideways kept.
    v = refuse_obstacle_motion((0.1, 0.08), np.array([0.0]), np.array([0.2]), stop_d)
    assert v == pytest.approx([0.0, 0.08])
    # Obstacle at 45 deg: v - (v.u) u with v = (0.2, 0), v.u = 0.2/sqrt(2) -> (0.1, -0.1).
    v = refuse_obstacle_motion((0.2, 0.0), np.array([math.pi / 4]), np.array([0.25]), stop_d)
    assert v == pytest.approx([0.1, -0.1])
    # Moving away from it, or an obstacle beyond the distance, or no return (inf / NaN): unchanged.
    assert refuse_obstacle_motion((-0.1, 0.05), np.array([0.0]), np.array([0.2]), stop_d) == pytest.approx([-0.1, 0.05])
    assert refuse_obstacle_motion((0.1, 0.0), np.array([0.0]), np.array([0.5]), stop_d) == pytest.approx([0.1, 0.0])
    assert refuse_obstacle_motion((0.1, 0.0), np.array([0.0, 0.0]), np.array([np.inf, np.nan]), stop_d) == pytest.approx([0.1, 0.0])
    # Two obstacles at +-45 deg ahead: forward motion fully blocked; leftward motion keeps only the
    # part along the +45 deg obstacle's boundary: (0, 0.2) - (0.2/sqrt 2) u(45) = (-0.1, 0.1).
    a2, r2 = np.array([math.pi / 4, -math.pi / 4]), np.array([0.2, 0.2])
    assert refuse_obstacle_motion((0.2, 0.0), a2, r2, stop_d) == pytest.approx([0.0, 0.0])
    assert refuse_obstacle_motion((0.0, 0.2), a2, r2, stop_d) == pytest.approx([-0.1, 0.1])


def test_obstacle_refusal_is_the_closest_safe_velocity_brute_force():
    rng = np.random.default_rng(3)
    grid = np.linspace(-0.3, 0.3, 301)
    gx, gy = np.meshgrid(grid, grid)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    for _ in range(20):
        k = rng.integers(1, 4)
        angles = rng.uniform(-math.pi, math.pi, k)
        v = rng.uniform(-0.2, 0.2, 2)
        got = refuse_obstacle_motion(v, angles, np.full(k, 0.1), 0.3)
        u = np.stack([np.cos(angles), np.sin(angles)], axis=1)
        assert np.all(u @ got <= 1e-9)  # approaches no obstacle
        feasible = pts[np.all(pts @ u.T <= 0.0, axis=1)]
        best = np.min(np.linalg.norm(feasible - v, axis=1))
        assert np.linalg.norm(got - v) <= best + 1e-9  # no feasible grid velocity is closer


def test_safety_layer_applies_the_scan():
    layer = SafetyLayer(TrackerConfig().replace(safety__scan_origin_xy=(0.0, 0.0)))  # rays from the base centre
    angles = np.linspace(-2.1, 2.1, 421)
    ranges = np.full(421, np.inf)
    ranges[np.argmin(np.abs(angles - math.pi / 2))] = 0.2  # something 0.2 m to the left
    # |(0.03, 0.03)| = 0.042 < 0.05 m/s: the acceleration limit from rest does not bind.
    out, reasons = layer.filter(Command(vx=0.03, vy=0.03), t=0.0, q=Q0, scan=(angles, ranges))
    beam = angles[np.argmin(np.abs(angles - math.pi / 2))]
    v = np.array([0.03, 0.03]) - max(0.0, float(np.array([0.03, 0.03]) @ _unit(beam))) * _unit(beam)
    assert (out.vx, out.vy) == pytest.approx(tuple(v))
    assert any("obstacle" in r for r in reasons)
    # A malformed scan stops the base with a reason instead of raising.
    out, reasons = layer.filter(Command(vx=0.05), t=0.2, q=Q0, scan=(np.zeros(3), np.zeros(4)))
    assert out.is_base_zero and any("scan" in r for r in reasons)


# ------------------------------------------------------------------------------ watchdog
class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def _cfg(stall=0.3, stale=0.5):
    return TrackerConfig().replace(safety__cycle_stall_s=stall, safety__input_stale_s=stale)


def test_watchdog_conditions_with_a_fake_clock():
    clock, sent = FakeClock(), []
    opts = SafetyConfig(watchdog_period_s=3600.0, watchdog_repeat_s=0.1)  # the thread never checks
    with Watchdog(_cfg(), lambda: sent.append(clock.now), options=opts, clock=clock) as wd:
        clock.now = 0.29
        assert wd.check() is None and not sent
        clock.now = 0.31
        assert "stalled" in wd.check() and sent == [0.31]
        clock.now = 0.35
        wd.check()
        assert sent == [0.31]  # repeated only every 0.1 s
        clock.now = 0.42
        wd.check()
        assert sent == [0.31, 0.42]
        wd.cycle_done()  # the cycle resumes: the watchdog clears (it does not latch)
        assert wd.check() is None and not wd.tripped
        wd.input_seen("camera")
        wd.input_seen("odometry")
        for k in range(1, 6):  # cycles go on, odometry fresh, camera silent
            clock.now = 0.42 + 0.1 * k
            wd.cycle_done()
            wd.input_seen("odometry")
            reason = wd.check()
        # 0.5 s after the camera's last frame: 0.5 is not > 0.5, so not yet stale.
        assert reason is None
        clock.now += 0.02
        wd.cycle_done()
        wd.input_seen("odometry")
        assert "camera stale" in wd.check()
        assert [r for _, r in wd.trips][-1].startswith("camera stale")


def _wait_for(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def test_watchdog_thread_stops_a_stalled_cycle_within_threshold():
    stall = 0.15
    fired = threading.Event()
    first: list[float] = []

    def send_stop():
        if not first:
            first.append(time.monotonic())
        fired.set()

    with Watchdog(_cfg(stall=stall, stale=10.0), send_stop) as wd:
        wd.cycle_done()
        last = time.monotonic()
        assert fired.wait(2.0), "watchdog never sent a stop"
        delay = first[0] - last
        assert delay >= stall  # never early
        assert delay <= stall + 0.15  # within the threshold plus a scheduling tolerance
        assert "stalled" in wd.reason


def test_watchdog_thread_stops_on_stale_camera_and_holds_the_safety_layer():
    cfg = _cfg(stall=10.0, stale=0.15)
    sent: list[float] = []
    wd = Watchdog(cfg, lambda: sent.append(time.monotonic()))
    layer = SafetyLayer(cfg, watchdog=wd)
    try:
        wd.input_seen("camera")
        seen = time.monotonic()
        assert _wait_for(lambda: bool(sent), 2.0), "watchdog never sent a stop"
        assert sent[0] - seen >= 0.15 and sent[0] - seen <= 0.30
        assert "camera stale" in wd.reason
        out, reasons = layer.filter(Command(vx=0.1), t=0.0, q=Q0)
        assert out.is_base_zero and layer.stopped and any("watchdog" in r for r in reasons)
        # Repeated while it holds (>= 10 Hz).
        n = len(sent)
        assert _wait_for(lambda: len(sent) >= n + 2, 1.0)
        wd.input_seen("camera")
        assert _wait_for(lambda: not wd.tripped, 1.0)
        out, _ = layer.filter(Command(vx=0.1), t=0.1, q=Q0)
        assert out.vx == pytest.approx(0.05)
    finally:
        wd.close()


# ------------------------------------------------------------------- end to end, in the simulator
def test_operator_stop_reaches_the_robot_at_once_and_holds_until_resume():
    from hsr_bridge.sim import SimulatedHSR
    from tracker.agent import TrackerAgent

    cfg = TrackerConfig().replace(particles__num_particles=300, particles__ess_threshold=150.0,
                                  planner__time_budget_s=0.02, view_selection__num_candidates=64)
    sim = SimulatedHSR("lab", None, cfg, seed=2)
    sent: list[Command] = []

    def command(c: Command) -> None:
        sent.append(c)
        sim.command(c)

    agent = TrackerAgent(cfg, world=sim.world.world_map(), seed=2)
    agent.safety.send_stop = lambda: command(Command.stop())  # how the runner wires the layer to the robot
    # Teleop drives the base forward so that there is motion to stop.
    agent.set_command_override(Command(vx=0.2))
    for _ in range(8):
        command(agent.step(sim.observe()).command)
    assert sent[-1].vx == pytest.approx(0.2)  # ramped up at 0.5 m/s^2 within 0.4 s, then held
    n = len(sent)
    agent.request_stop("operator pressed Stop")
    assert len(sent) == n + 1 and sent[-1].is_base_zero  # sent synchronously, before any further cycle
    for _ in range(15):
        snap = agent.step(sim.observe())
        command(snap.command)
        assert snap.stopped and snap.command.is_base_zero
    x_stopped = float(sim.ground_truth().q.x)
    for _ in range(5):
        command(agent.step(sim.observe()).command)
    assert float(sim.ground_truth().q.x) == pytest.approx(x_stopped, abs=1e-9)  # the base does not move
    agent.resume()
    resumed = [agent.step(sim.observe()) for _ in range(3)]
    assert not resumed[-1].stopped
    assert [s.command.vx for s in resumed] == pytest.approx([0.05, 0.10, 0.15])  # from rest, acceleration-limited


def test_obstacle_refusal_moves_returns_from_the_laser_origin_to_the_base_centre():
    # Laser 0.17 m ahead of the base centre. A return 0.1 m straight ahead of the laser is 0.27 m
    # ahead of the base (< 0.3 m): blocked. A return 0.1 m to the laser's left is at (0.17, 0.1):
    # 0.197 m from the centre, in direction u = (0.17, 0.1) / 0.197.
    o = (0.17, 0.0)
    assert refuse_obstacle_motion((0.1, 0.0), np.array([0.0]), np.array([0.1]), 0.3, origin_xy=o) == pytest.approx([0.0, 0.0])
    assert refuse_obstacle_motion((0.1, 0.0), np.array([0.0]), np.array([0.2]), 0.3, origin_xy=o) == pytest.approx([0.1, 0.0])
    u = np.array([0.17, 0.1]) / math.hypot(0.17, 0.1)
    v = np.array([0.0, 0.1])
    expect = v - (v @ u) * u
    got = refuse_obstacle_motion(v, np.array([math.pi / 2]), np.array([0.1]), 0.3, origin_xy=o)
    assert got == pytest.approx(expect)
    layer = SafetyLayer(TrackerConfig(), options=SafetyConfig(scan_origin_xy=o))
    out, _ = layer.filter(Command(vx=0.04), t=0.0, q=Q0, scan=(np.array([0.0]), np.array([0.1])))
    assert out.is_base_zero
