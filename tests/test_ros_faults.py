"""Faults over real rclpy/DDS, two processes (issue 8, item 3).

The fake HSR is killed (SIGKILL, no goodbye on any topic) while ``activetrack run --ros`` tracks
the target, stays away for a few seconds and is started again with the same arguments. The agent
process must stop the base while nothing arrives, then pick the new fake up and track again
without being restarted. Evidence: the agent's run log (readable while it is being written), the
twists the agent publishes (a listener in this process) and the ground truth of each fake.

Every test runs on a test-unique ROS_DOMAIN_ID with discovery limited to this machine.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from processes import activetrack, join_ros_domain, ros_child_env, stop, wait_for  # noqa: E402

from hsr_bridge.ros.spinning import SpinningNode  # noqa: E402

pytestmark = pytest.mark.ros

DOMAIN_ID = str(1 + (os.getpid() + 25) % 100)  # not the domain test_ros_e2e.py uses in the same session
ROS_ENV = {"ROS_DOMAIN_ID": DOMAIN_ID, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "assets" / "fake_hsr_params.yaml"
FAKE_ARGS = ("fake-hsr", "--world", "lab", "--scenario", "occlusion", "--seed", "4", "--wait-for-subscriber")
DETECTED_CYCLES = 10
"""Cycles with the target detected that each phase (before the kill, after the restart) must show."""
ABSENT_S = 2.5
"""How long the fake HSR stays dead."""


def _snapshots(log: Path) -> list:
    from hsr_bridge.runlog import read_run

    if not log.exists() or log.stat().st_size == 0:
        return []
    try:
        return read_run(log).snapshots  # also reads a log that is still being written
    except ValueError:  # not even the header is out yet
        return []


def _detected(snap) -> bool:
    return snap.target_detected and any(d.label == "target" for d in snap.detections)


class _TwistListener(SpinningNode):
    """Records (wall time, vx, vy, wz) of every Twist on the base's cmd_vel topic, spun in a thread."""

    def __init__(self, topic: str) -> None:
        from geometry_msgs.msg import Twist
        from rclpy.qos import qos_profile_sensor_data

        super().__init__("twist_listener", domain_id=int(DOMAIN_ID))
        self.twists: list[tuple[float, float, float, float]] = []
        self._lock = threading.Lock()

        def on_twist(m: Twist) -> None:
            with self._lock:
                self.twists.append((time.time(), m.linear.x, m.linear.y, m.angular.z))

        self.node.create_subscription(Twist, topic, on_twist, qos_profile_sensor_data)  # as the HSR's base does

    def between(self, t0: float, t1: float) -> list[tuple[float, float, float, float]]:
        with self._lock:
            return [tw for tw in self.twists if t0 <= tw[0] < t1]


def test_agent_stops_reconnects_and_resumes_when_the_fake_hsr_is_killed_and_restarted(tmp_path, monkeypatch):
    """Occlusion scenario, seed 4: the agent tracks the target for ~5 s, then the box hides it and the
    agent drives the base (active move). The fake is killed while the base is driven (so a stop is
    needed), stays dead ABSENT_S and is restarted with the same arguments: its scenario starts over
    with the target in view, and the agent must track it again. Ctrl+C ends the agent."""
    from hsr_bridge.ros.params import load_params
    from hsr_bridge.runlog import read_run
    from tracker.config import TrackerConfig

    params = load_params(PARAMS)
    log = tmp_path / "run.mcap"
    env = ros_child_env(ROS_ENV)
    join_ros_domain(monkeypatch, ROS_ENV)  # the in-process listener joins the test's domain too
    listener = _TwistListener(params.topics.cmd_vel)
    fakes = [subprocess.Popen(activetrack(*FAKE_ARGS), cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)]
    agent = subprocess.Popen(activetrack("run", "--ros", "--params", str(PARAMS), "--world", "lab", "--no-dashboard",
                                  "--log", str(log), "--duration", "90", "--seed", "4", "--autostart"),
                             cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    agent_pid = agent.pid

    def driving_after_tracking() -> bool:
        recent = listener.between(time.time() - 0.3, time.time() + 1.0)
        if not recent or recent[-1][1:] == (0.0, 0.0, 0.0):
            return False
        return sum(map(_detected, _snapshots(log))) >= DETECTED_CYCLES

    agent_out = ""
    try:
        moving = wait_for(driving_after_tracking, 35.0, agent, fakes[0])
        kill_wall = time.time()
        assert moving, (f"the agent never drove the base after tracking the first fake: {len(_snapshots(log))} cycles, "
                        f"{sum(map(_detected, _snapshots(log)))} detected, {len(listener.between(0, kill_wall))} twists")
        fakes[0].kill()  # SIGKILL: no shutdown, no last message
        fakes[0].communicate(timeout=10)
        time.sleep(ABSENT_S)
        assert agent.poll() is None, "the agent died while the fake HSR was gone"
        restart_wall = time.time()
        fakes.append(subprocess.Popen(activetrack(*FAKE_ARGS), cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
        resumed = wait_for(lambda: sum(_detected(s) for s in _snapshots(log) if s.wall_time > restart_wall) >= DETECTED_CYCLES,
                            30.0, agent, fakes[1])
        agent_alive = agent.poll() is None
        agent_out = stop(agent)
    finally:
        if agent.poll() is None:
            agent_out += stop(agent, signal.SIGKILL)
        for fake in fakes:
            if fake.poll() is None:
                stop(fake)
        listener.close()
    assert fakes[0].returncode == -signal.SIGKILL
    run = read_run(log)
    snaps = run.snapshots
    assert resumed, (f"no tracking after the restart: {sum(s.wall_time > restart_wall for s in snaps)} cycles logged after it\n"
                     f"{agent_out[-3000:]}")
    # the same agent process throughout: it never exited before our Ctrl+C, and exited cleanly on it
    assert agent_alive and agent.pid == agent_pid
    assert agent.returncode == 0, agent_out[-3000:]
    assert not run.truncated, run.error  # Ctrl+C closed the log properly
    assert f"activetrack run: {len(snaps)} cycles" in agent_out, agent_out[-1000:]  # one process wrote every cycle
    assert [s.cycle for s in snaps] == list(range(len(snaps)))

    before = [s for s in snaps if s.wall_time <= kill_wall]
    gap = [s for s in snaps if kill_wall < s.wall_time <= restart_wall]
    after = [s for s in snaps if s.wall_time > restart_wall]
    # before the kill: tracking, then driving
    assert sum(map(_detected, before)) >= DETECTED_CYCLES
    assert any(not s.command.is_base_zero for s in before)
    # nothing came in while the fake was dead: at most the frame in flight at the kill was consumed
    assert len(gap) <= 1, [(s.cycle, s.wall_time - kill_wall) for s in gap]
    assert all(s.command.is_base_zero for s in gap if s.wall_time > kill_wall + 0.5)
    # the base was driven up to the kill, then stopped: a zero twist went out, the last twist before the
    # restart is a zero, and from 1 s after the kill only zeros (or nothing) went out
    driving = listener.between(kill_wall - 0.5, kill_wall)
    assert any(tw[1:] != (0.0, 0.0, 0.0) for tw in driving), driving
    since_kill = listener.between(kill_wall, restart_wall)
    assert since_kill and since_kill[-1][1:] == (0.0, 0.0, 0.0), since_kill
    first_zero = next(tw[0] for tw in since_kill if tw[1:] == (0.0, 0.0, 0.0))
    assert first_zero - kill_wall <= TrackerConfig().safety.input_stale_s + 0.3, first_zero - kill_wall
    quiet = listener.between(kill_wall + 1.0, restart_wall)
    assert all(tw[1:] == (0.0, 0.0, 0.0) for tw in quiet), quiet
    # frame time (the fake's stamps) has a hole at least as long as the absence, and never runs back
    ts = [s.t for s in snaps]
    assert all(b > a for a, b in zip(ts, ts[1:]))
    assert after[0].t - before[-1].t >= ABSENT_S
    # after the restart: the same agent tracks the new fake's target
    assert sum(map(_detected, after)) >= DETECTED_CYCLES
    # the logged truth always belongs to the cycle's frame (never the dead fake's last truth) ...
    slop = params.sync.state_slop_s
    stale = [(g.cycle, g.t, g.data["t"]) for g in run.ground_truth if abs(g.data["t"] - g.t) > slop]
    assert stale == [], stale
    # ... and shows that the second fake is a new simulator whose scenario clock started over
    sim_t = {g.cycle: g.data["data"]["sim_t"] for g in run.ground_truth}  # the fake's scenario time
    t_before = [sim_t[s.cycle] for s in before if s.cycle in sim_t]
    t_after = [sim_t[s.cycle] for s in after if s.cycle in sim_t]
    assert len(t_after) >= len(after) - 2 and t_after[0] < min(1.0, t_before[-1] - ABSENT_S)
