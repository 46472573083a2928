"""Faults survived: camera frames dropped for 2 s, an exception inside a planner cycle, a failing cycle.

The watchdog runs on the simulator's clock here (``clock=lambda: sim.time``) so that its 0.3 s /
0.5 s thresholds mean simulated seconds while the simulator runs faster than real time; its check
is called once per simulated frame instead of from its thread.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np
import pytest

from hsr_bridge.sim import SimulatedHSR
from tracker.agent import TrackerAgent
from tracker.config import SafetyConfig, TrackerConfig
from tracker.metrics import RELOCATION_DISTANCE_M
from tracker.runner import AgentRunner
from tracker.safety import Watchdog
from tracker.types import Action, Command, Context, Frame

CFG = TrackerConfig().replace(particles__num_particles=500, particles__ess_threshold=250.0,
                              planner__time_budget_s=0.02, view_selection__num_candidates=64)
V = int(Context.VISIBLE)


class RecordingSim:
    """The simulator with every command it received recorded (time, command)."""

    def __init__(self, sim: SimulatedHSR):
        self.sim = sim
        self.commands: list[tuple[float, Command]] = []
        self.lock = threading.Lock()

    def observe(self):
        return self.sim.observe()

    def command(self, c: Command) -> None:
        with self.lock:
            self.commands.append((self.sim.time, c))
        self.sim.command(c)


def _setup(seed: int = 3):
    sim = SimulatedHSR("lab", None, CFG, seed=seed)  # static lab: the bottle on the table, in view
    robot = RecordingSim(sim)
    agent = TrackerAgent(CFG, world=sim.world.world_map(), seed=seed)
    wd = Watchdog(CFG, lambda: robot.command(Command.stop()), options=SafetyConfig(watchdog_period_s=3600.0), clock=lambda: sim.time)
    agent.safety.watchdog = wd
    return sim, robot, agent, wd


def _near_truth(snap, sim) -> bool:
    return float(np.linalg.norm(snap.estimate - sim.ground_truth().target_position_odom)) <= RELOCATION_DISTANCE_M


@pytest.mark.parametrize("mode", ["blind", "no_frames"])
def test_camera_dropped_for_two_seconds(mode):
    """blind: frames keep coming with odometry but without detections or depth (the camera topic
    is silent); no_frames: no frame reaches the agent at all."""
    sim, robot, agent, wd = _setup()
    try:
        def cycle(camera_ok: bool):
            frame = robot.observe()
            wd.input_seen("odometry")
            if camera_ok:
                wd.input_seen("camera")
            snap = None
            if camera_ok or mode == "blind":
                if not camera_ok:
                    frame = Frame(t=frame.t, q=frame.q, intrinsics=frame.intrinsics, scan=frame.scan)
                snap = agent.step(frame)
                robot.command(snap.command)
                wd.cycle_done()
            wd.check()
            return snap

        # 3 s of normal tracking.
        snaps = [cycle(True) for _ in range(30)]
        assert snaps[-1].context_belief[V] > 0.9 and _near_truth(snaps[-1], sim)
        # 2 s without the camera.
        t_drop = sim.time
        n_cmd = len(robot.commands)
        dropped = [cycle(False) for _ in range(20)]
        t_back = sim.time
        assert wd.trips, "the watchdog did not notice the missing camera"
        t_trip, reason = wd.trips[0]
        assert ("camera stale" in reason or "stalled" in reason)
        assert t_trip - t_drop <= CFG.safety.input_stale_s + 0.11  # within its threshold (+ one frame)
        # After the trip, every base command that reached the robot is zero.
        late = [c for t, c in robot.commands[n_cmd:] if t > t_trip]
        assert late and all(c.is_base_zero for c in late)
        if mode == "blind":
            b_v = [s.context_belief[V] for s in dropped]
            assert min(b_v) < 0.5, "the context stayed certain of Visible without any camera data"
            assert all(np.all(np.isfinite(s.context_belief)) for s in dropped)
        # The camera comes back: tracking recovers within 2 s (Visible believed, estimate near the truth).
        recovered_at = None
        for _ in range(20):
            s = cycle(True)
            if s.context_belief[V] > 0.9 and bool(s.theta[0]) and _near_truth(s, sim):
                recovered_at = sim.time
                break
        assert recovered_at is not None, "tracking did not recover within 2 s"
        assert not wd.tripped and not agent.safety.stopped
        assert recovered_at - t_back <= 2.0
    finally:
        wd.close()


def test_exception_inside_a_planner_cycle_is_logged_and_a_safe_action_follows():
    sim, robot, agent, wd = _setup(seed=4)
    wd.close()
    agent.safety.watchdog = None
    planner = getattr(agent.policy, "planner", None)
    if planner is None:
        pytest.fail("the default method should plan with a POMDP planner")
    for _ in range(10):
        robot.command(agent.step(robot.observe()).command)
    real_decide = planner.decide
    calls = {"n": 0}

    def failing_decide(*a, **k):
        calls["n"] += 1
        raise RuntimeError("injected planner fault")

    planner.decide = failing_decide
    agent.set_override("auto")  # forces a replan at the next cycle
    snap = agent.step(robot.observe())
    robot.command(snap.command)
    assert calls["n"] == 1
    assert any("planner error" in e and "injected planner fault" in e for e in snap.events)  # logged
    assert snap.action == Action.TRACK  # the safe action
    c = snap.command
    assert np.isfinite([c.vx, c.vy, c.wz]).all() and np.hypot(c.vx, c.vy) <= CFG.limits.base_linear_velocity
    # The planner recovers; the agent goes on planning and tracking.
    planner.decide = real_decide
    later = []
    for _ in range(15):
        s = agent.step(robot.observe())
        robot.command(s.command)
        later.append(s)
    assert not any("planner error" in e for s in later for e in s.events)
    assert later[-1].context_belief[V] > 0.9 and _near_truth(later[-1], sim)


def test_exception_escaping_a_cycle_stops_the_robot_and_the_loop_goes_on(caplog):
    sim = SimulatedHSR("lab", None, CFG, seed=5)
    robot = RecordingSim(sim)
    agent = TrackerAgent(CFG, world=sim.world.world_map(), seed=5)
    real_step = agent.step
    state = {"n": 0, "fault_cycle": 8}

    def step(frame):
        state["n"] += 1
        if state["n"] == state["fault_cycle"]:
            raise RuntimeError("injected fault inside the cycle")
        return real_step(frame)

    agent.step = step
    runner = AgentRunner(robot, agent)
    with caplog.at_level(logging.ERROR, logger="tracker.runner"):
        runner.start()
        try:
            deadline = time.monotonic() + 30.0
            while runner.cycles < 20 and time.monotonic() < deadline:
                time.sleep(0.01)
        finally:
            runner.stop()
    assert runner.cycles >= 20, "the loop did not go on after the fault"
    assert "injected fault" in (runner.last_error or "")
    assert any("agent cycle failed" in r.getMessage() for r in caplog.records)  # logged
    # The command sent right after the fault is a stop.
    with robot.lock:
        cmds = list(robot.commands)
    fault_index = state["fault_cycle"] - 1  # commands before the fault: one per successful cycle
    assert cmds[fault_index][1].is_base_zero and cmds[fault_index][1].pan is None
