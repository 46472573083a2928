"""Operator Stop and restart safety over real rclpy/DDS (issue 18, items 1 and 5).

The fake HSR runs in another process; an independent rclpy node in this process (its own
context) records every Twist on the base's cmd_vel topic and every ground-truth message of the
fake, and publishes on the stop topic (std_msgs/Bool: True = Stop, False = Resume).

- ``test_stop_holds_against_teleop_and_planner_until_resume``: ``activetrack run --ros`` in
  this process (``start_session``, dashboard on port 0). It starts stopped; Stop from the
  dashboard's handler and from the topic, each while teleop is held and while the executor drives
  the base (forced Search turns it), yields a zero twist, then only zeros while the agent keeps
  cycling, until Resume releases it.
- ``test_killed_run_stops_the_base_by_its_timeout_and_a_restart_waits_for_resume``: a run
  SIGKILLed while driving leaves the fake's base stopped by its 0.5 s cmd_vel timeout; a restarted
  run (no ``--autostart``) never moves the base until Resume comes on the topic.

- ``test_a_stop_is_published_from_the_stop_call_and_the_hold_zeroes_every_twist``: in-process,
  the zero twist leaves inside ``RosRobot.command`` (not at the republish timer's tick).

No timing assertions: waits have generous deadlines, and every check is on the order of messages.
"""

from __future__ import annotations

import json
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

DOMAIN_ID = str(1 + (os.getpid() + 75) % 100)  # not test_ros_e2e's (pid, pid + 50) nor test_ros_faults' (pid + 25)
ROS_ENV = {"ROS_DOMAIN_ID": DOMAIN_ID, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "assets" / "fake_hsr_params.yaml"
FAKE_ARGS = ("fake-hsr", "--world", "lab", "--scenario", "occlusion", "--seed", "4", "--wait-for-subscriber")
HELD_S = 1.5
"""How long each stop is held (teleop still pressed, or the executor still driving) before Resume."""

Twist4 = tuple[float, float, float, float]


def _moving(tw: Twist4) -> bool:
    return tw[1:] != (0.0, 0.0, 0.0)


class _Bus(SpinningNode):
    """This process's own rclpy node: records cmd_vel and the fake's truth, publishes Stop / Resume."""

    def __init__(self, params) -> None:
        from geometry_msgs.msg import Twist
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from std_msgs.msg import Bool, String

        super().__init__("stop_test_bus", domain_id=int(DOMAIN_ID))
        self._Bool = Bool
        self._lock = threading.Lock()
        self.twists: list[Twist4] = []
        self.truth: list[tuple[float, dict]] = []

        def on_twist(m: Twist) -> None:
            with self._lock:
                self.twists.append((time.time(), m.linear.x, m.linear.y, m.angular.z))

        def on_truth(m: String) -> None:
            with self._lock:
                self.truth.append((time.time(), json.loads(m.data)))

        self.node.create_subscription(Twist, params.topics.cmd_vel, on_twist, qos_profile_sensor_data)  # as the base does
        self.node.create_subscription(String, params.topics.ground_truth, on_truth, 10)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                         durability=DurabilityPolicy.VOLATILE)
        self._stop_pub = self.node.create_publisher(Bool, params.topics.stop, qos)

    def since(self, t0: float) -> list[Twist4]:
        with self._lock:
            return [tw for tw in self.twists if tw[0] >= t0]

    def truth_since(self, t0: float) -> list[dict]:
        with self._lock:
            return [d for t, d in self.truth if t >= t0]

    def publish_stop(self, value: bool, timeout_s: float = 20.0) -> None:
        """Publish once the run's subscription is matched (a volatile topic keeps nothing for late joiners)."""
        deadline = time.monotonic() + timeout_s
        while self._stop_pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline, "nobody subscribes to the stop topic"
            time.sleep(0.05)
        self._stop_pub.publish(self._Bool(data=bool(value)))


def test_a_stop_is_published_from_the_stop_call_and_the_hold_zeroes_every_twist():
    """In-process, the publisher replaced: the zero twist goes out inside ``command()`` itself (the
    republish timer is never run here), and while ``base_hold`` holds no moving twist goes out,
    whatever the commands and however often the timer runs."""
    from types import SimpleNamespace as NS

    from hsr_bridge.ros.params import params_from_dict
    from hsr_bridge.ros.ros_robot import RosRobot
    from tracker.config import TrackerConfig
    from tracker.types import Command

    robot = RosRobot(params_from_dict({"node_name": f"activetrack_stop_unit_{os.getpid()}", "detector": {"kind": "none"}}),
                     TrackerConfig(), spin=False)
    sent: list[tuple[float, float, float]] = []
    robot._cmd_pub = NS(publish=lambda m: sent.append((m.linear.x, m.linear.y, m.angular.z)))
    try:
        robot._odom_wall = time.monotonic() + 3600.0  # odometry stays fresh for this test
        robot.command(Command(vx=0.2, wz=0.3))
        for _ in range(5):
            robot._publish_twist()
        assert sent and all(tw != (0.0, 0.0, 0.0) for tw in sent)
        n = len(sent)
        robot.command(Command.stop())
        assert sent[n:] == [(0.0, 0.0, 0.0)]  # published by the call, before any timer tick
        robot.command(Command.stop())
        assert len(sent) == n + 1  # already stopped: no repeat from the call (the timer sends the repeats)

        held = [True]
        robot.base_hold = lambda: held[0]
        robot.command(Command(vx=0.2, wz=0.3))  # e.g. a cycle that was computing when Stop came
        for _ in range(10):
            robot._publish_twist()
            robot.command(Command(vx=0.2, wz=0.3))
        assert all(tw == (0.0, 0.0, 0.0) for tw in sent[n:])
        held[0] = False  # Resume
        robot.command(Command(vx=0.2, wz=0.3))
        robot._publish_twist()
        assert sent[-1] != (0.0, 0.0, 0.0)
        m = len(sent)
        held[0] = True  # Stop again: the hold alone zeroes the next command at once
        robot.command(Command(vx=0.2, wz=0.3))
        assert sent[m:] == [(0.0, 0.0, 0.0)]
    finally:
        robot.close()


def _stop_and_hold(bus: _Bus, do_stop, what: str, running, *procs) -> list[Twist4]:
    """Stop, wait for the first zero twist after it, hold HELD_S; returns the twists from that zero on."""
    t_stop = time.time()
    do_stop()
    got_zero = wait_for(lambda: any(not _moving(tw) for tw in bus.since(t_stop)), 20.0, *procs)
    assert got_zero, f"{what}: no zero twist after Stop: {bus.since(t_stop)[-5:]}"
    time.sleep(HELD_S)
    assert running(), f"{what}: the thing that drives the base stopped running during the stop"
    after = bus.since(t_stop)
    first_zero = next(i for i, tw in enumerate(after) if not _moving(tw))
    return after[first_zero:]


def _resume_and_move(bus: _Bus, do_resume, what: str, *procs) -> None:
    t = time.time()
    do_resume()
    assert wait_for(lambda: any(map(_moving, bus.since(t))), 30.0, *procs), f"{what}: Resume did not release the base"


def test_stop_holds_against_teleop_and_planner_until_resume(tmp_path, monkeypatch):
    from hsr_bridge.ros.params import load_params
    from hsr_bridge.runlog import read_run
    from tracker.types import Command
    from webui.run_ros import STARTUP_STOP_REASON, build_parser, start_session

    join_ros_domain(monkeypatch, ROS_ENV)  # the in-process run and the bus join the test's domain too
    params = load_params(PARAMS)
    bus = _Bus(params)
    fake = subprocess.Popen(activetrack(*FAKE_ARGS), cwd=REPO, env=ros_child_env(ROS_ENV), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = tmp_path / "run.mcap"
    args = build_parser().parse_args(["--ros", "--params", str(PARAMS), "--world", "lab", "--port", "0", "--seed", "4",
                                      "--log", str(log)])
    holding = threading.Event()
    try:
        session = start_session(args)
    except BaseException:
        stop(fake)
        bus.close()
        raise
    controls, runner = session.dashboard.controls, session.runner

    def hold_teleop() -> None:  # what a browser does while "Turn left" is held: a hold tick at 10 Hz
        while holding.is_set():
            controls.hold_teleop(Command(wz=0.5))
            time.sleep(0.1)

    def dashboard_stop() -> None:
        controls.stop(None)

    def dashboard_resume() -> None:
        controls._call(None, "resume", lambda a: a.resume())  # the Resume button's handler

    def cycling(n0: list[int]) -> bool:
        ok = runner.cycles > n0[0]
        n0[0] = runner.cycles
        return ok

    holder = threading.Thread(target=hold_teleop, daemon=True)
    try:
        assert wait_for(lambda: runner.cycles >= 10, 60.0, fake), "no cycles against the fake HSR"
        # start-up: stopped until an operator resumes, teleop held or not
        assert session.agent.safety.stop_reason == STARTUP_STOP_REASON
        holding.set()
        holder.start()
        t_hold = time.time()
        time.sleep(HELD_S)
        assert runner.cycles > 10 and controls.teleop_active
        assert not any(map(_moving, bus.twists)), "the base moved before anyone resumed"
        _resume_and_move(bus, dashboard_resume, "start-up", fake)
        assert all(tw[0] > t_hold for tw in bus.twists if _moving(tw))

        n = [runner.cycles]
        # teleop held: Stop from the dashboard, then from the topic
        for what, do_stop, do_resume in (("dashboard stop, teleop held", dashboard_stop, dashboard_resume),
                                         ("topic stop, teleop held", lambda: bus.publish_stop(True), lambda: bus.publish_stop(False))):
            held = _stop_and_hold(bus, do_stop, what, lambda: holding.is_set() and controls.teleop_active and cycling(n), fake)
            assert not any(map(_moving, held)), f"{what}: the base moved while stopped: {[tw for tw in held if _moving(tw)][:5]}"
            assert session.agent.safety.stopped
            _resume_and_move(bus, do_resume, what, fake)
        holding.clear()
        holder.join()
        controls.release_teleop()

        # the executor drives (forced Search turns the base): Stop from the dashboard, then from the topic
        session.agent.set_override("search")
        t_search = time.time()
        assert wait_for(lambda: any(map(_moving, bus.since(t_search + 0.5))), 40.0, fake), "forced Search never turned the base"
        for what, do_stop, do_resume in (("dashboard stop, planner driving", dashboard_stop, dashboard_resume),
                                         ("topic stop, planner driving", lambda: bus.publish_stop(True), lambda: bus.publish_stop(False))):
            held = _stop_and_hold(bus, do_stop, what, lambda: cycling(n), fake)
            assert not any(map(_moving, held)), f"{what}: the base moved while stopped: {[tw for tw in held if _moving(tw)][:5]}"
            assert session.agent.operator.override == "search"  # the executor still wants to drive
            _resume_and_move(bus, do_resume, what, fake)
        assert session.robot.stop_requests == {"stop": 2, "resume": 2}
    finally:
        holding.clear()
        session.close()
        stop(fake)
        bus.close()
    # the run log saw it too: stopped cycles, and the operator's stops and resumes in order
    run = read_run(log)
    assert any(s.stopped for s in run.snapshots) and any(not s.stopped for s in run.snapshots)
    assert all(s.command.is_base_zero for s in run.snapshots if s.stopped)


def test_killed_run_stops_the_base_by_its_timeout_and_a_restart_waits_for_resume(tmp_path, monkeypatch):
    from hsr_bridge.ros.fake_hsr import CMD_VEL_TIMEOUT_S
    from hsr_bridge.ros.params import load_params
    from hsr_bridge.runlog import read_run

    for k, v in ROS_ENV.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    params = load_params(PARAMS)
    bus = _Bus(params)
    env = ros_child_env(ROS_ENV)
    fake = subprocess.Popen(activetrack(*FAKE_ARGS), cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run_args = ("run", "--ros", "--params", str(PARAMS), "--world", "lab", "--no-dashboard", "--seed", "4", "--duration", "120")
    first = subprocess.Popen(activetrack(*run_args, "--autostart"), cwd=REPO, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log2 = tmp_path / "restarted.mcap"
    second = None
    second_out = ""
    try:
        # --autostart: the first run drives on its own (the occlusion makes it move the base)
        driving = wait_for(lambda: bool(bus.since(time.time() - 0.3)) and _moving(bus.since(time.time() - 0.3)[-1]),
                            60.0, first, fake)
        if not driving:
            out = stop(first, signal.SIGKILL)
            pytest.fail(f"the first run never drove the base: {len(bus.twists)} twists, {len(bus.truth)} truths\n{out[-3000:]}")
        first.kill()  # SIGKILL: no goodbye, the last twist it sent was a moving one
        first.communicate(timeout=10)
        kill_wall = time.time() + 0.3  # past anything still in flight from the dead run
        assert _moving(bus.twists[-1]), bus.twists[-3:]
        # the fake's base times out: the truth shows the twist it applied and the age of the last cmd_vel
        assert wait_for(lambda: sum(1 for d in bus.truth_since(kill_wall) if (d["cmd_age_s"] or 0) > CMD_VEL_TIMEOUT_S) >= 15,
                         30.0, fake), "the fake HSR published no truth after the kill"
        truth = bus.truth_since(kill_wall)
        assert all(d["base_twist"] == [0.0, 0.0, 0.0] for d in truth if d["cmd_age_s"] > CMD_VEL_TIMEOUT_S), \
            "the base drove on with a command older than its timeout"
        assert all(d["counts"]["cmd_vel"] == truth[0]["counts"]["cmd_vel"] for d in truth), "a cmd_vel after the kill"
        last_before = [d for t, d in bus.truth if t < kill_wall][-1]
        assert truth[-1]["counts"]["cmd_vel_timeouts"] > last_before["counts"]["cmd_vel_timeouts"]  # the timeout stopped it
        assert truth[-1]["q"][:3] == truth[-2]["q"][:3], "the base is still moving"

        # the restart: no --autostart, so the base stays stopped until an operator resumes
        restart_wall = time.time()
        second = subprocess.Popen(activetrack(*run_args, "--log", str(log2)), cwd=REPO, env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def cycles2() -> list:
            if not log2.exists() or log2.stat().st_size == 0:
                return []
            try:
                return read_run(log2).snapshots
            except ValueError:
                return []

        assert wait_for(lambda: len(cycles2()) >= 30, 60.0, second, fake), "the restarted run never cycled"
        assert all(s.stopped and s.command.is_base_zero for s in cycles2())
        assert not any(map(_moving, bus.since(restart_wall))), "the restarted run drove before Resume"
        assert all(d["base_twist"] == [0.0, 0.0, 0.0] for d in bus.truth_since(restart_wall))
        bus.publish_stop(False)
        assert wait_for(lambda: any(not s.stopped for s in cycles2()), 30.0, second, fake), "Resume on the topic did not release it"
        second_out = stop(second)
    finally:
        for p in (first, second):
            if p is not None and p.poll() is None:
                stop(p, signal.SIGKILL)
        stop(fake)
        bus.close()
    assert second.returncode == 0, second_out[-3000:]
    assert "base stopped until an operator resumes" in second_out and "resume from /activetrack/stop" in second_out, second_out[-3000:]
