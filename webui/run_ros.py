"""``activetrack run --ros``: the agent (and the dashboard) against whatever speaks the HSR's ROS 2 interfaces.

The real HSR, Gazebo or ``activetrack fake-hsr``: the robot side is :class:`hsr_bridge.ros.ros_robot.RosRobot`
configured by a ROS-style parameter file (default ``assets/hsr_params.yaml``). At start-up it lists the
topics that are live and, after ``liveness.startup_wait_s``, warns about the silent ones. The tracker's
state goes out on ROS 2 topics for rviz2 and Foxglove (:mod:`hsr_bridge.ros.state_topics`, parameter
section ``state_topics``).

The base starts stopped (the safety layer's latched stop) until an operator resumes: the
dashboard's Resume, or ``False`` on the std_msgs/Bool topic ``topics.stop`` (default
``/activetrack/stop``; ``True`` there is a Stop, for runs with ``--no-dashboard``). A run restarted
after a crash therefore never drives on before someone looked. ``--autostart`` skips the wait
(runs against the fake HSR, tests).

Usage::

    activetrack run --ros [--params FILE] [--world W] [--config TOML] [--no-dashboard]
                          [--log RUN.mcap [--no-camera-preview] [--stop-on-log-failure]] [--duration S] [--seed N]
                          [--method M] [--port P]
                          [--host H] [--token TOKEN | --insecure] [--autostart]

A dashboard on a non-loopback ``--host`` needs ``--token`` (default: env ``ACTIVETRACK_TOKEN``;
browsers without it watch but cannot operate, STOP excepted) or ``--insecure``; otherwise the
command refuses to start (exit code 2) before it touches the robot.

The run log (``--log``) is written in parts (rotation, ``hsr_bridge.runlog.RunLogOptions``). When it
cannot be written (disk full, file removed, permission lost), the agent and the robot go on and the
failure is said once, in the terminal (an error line with the path and the reason) and on the
dashboard; with ``--stop-on-log-failure`` the robot is stopped instead (the latched stop) and the
command exits with status 1 and one line. A log that cannot be created is refused at start-up
(exit code 2), before the robot is touched.

rclpy is imported only when this command runs (never by ``activetrack --help``).
"""

from __future__ import annotations

import argparse
import faulthandler
import logging
import os
import sys
import threading
import time
from typing import Any, Sequence

from tracker._cli import CommandParser, seconds, seed
from tracker.context_learned import add_context_option, apply_context_option
from tracker.decision import METHODS
from webui._serve import add_log_options, check_log_options, on_log_failure

__all__ = ["main", "build_parser", "RosSession", "start_session"]


def build_parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="activetrack run", description="Agent + dashboard against a robot over ROS 2 (real or fake HSR).")
    p.add_argument("--ros", action="store_true", help="talk to the robot over ROS 2 (the only backend of `run`)")
    p.add_argument("--params", default=None, help="ROS parameter YAML (default: assets/hsr_params.yaml)")
    p.add_argument("--world", default=None, help="world the agent knows (name or file); default: the parameter file's")
    p.add_argument("--config", default=None, help="tracker config TOML (default: paper defaults)")
    add_context_option(p, compare=True)
    p.add_argument("--no-dashboard", action="store_true", help="run headless")
    add_log_options(p, log_help="write the run log here")
    p.add_argument("--duration", type=seconds, default=None, metavar="S", help="stop after S seconds (default: run until Ctrl+C)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the agent's random generator")
    p.add_argument("--method", choices=METHODS, default=None, help="decision method (default: the config's, despot)")
    p.add_argument("--host", default="127.0.0.1", help="dashboard bind address")
    p.add_argument("--port", type=int, default=None,
                   help="dashboard port; refused when busy; 0: any free port (default: 8080, or the next free one)")
    p.add_argument("--token", default=os.environ.get("ACTIVETRACK_TOKEN") or None,
                   help="operator token: browsers must enter it to operate (STOP excepted); default: $ACTIVETRACK_TOKEN")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback --host without a token (every browser operates)")
    p.add_argument("--autostart", action="store_true",
                   help="drive at once; by default the base stays stopped until an operator resumes "
                        "(dashboard Resume, or False on the params' topics.stop, /activetrack/stop)")
    return p


SWITCH_INTERVAL_S = 0.0005
"""The interpreter's thread switch interval while ``run`` runs (Python's default: 5 ms). The
dashboard's event loop, which receives STOP from the browser, waits up to one interval for the
interpreter each time it wakes while the agent's cycle computes, and it wakes several times per
message; measured with ``bench/stop_latency.py`` (README, Reliability)."""

STARTUP_STOP_REASON = "start-up: waiting for an operator's Resume"
"""The latched stop a run starts with (without ``--autostart``)."""

SHUTDOWN_REPORT_S = 8.0
"""A shutdown (loop, robot, log, dashboard) still running after this many seconds prints every
thread's stack on stderr, so that a stuck one is named (it goes on waiting)."""


class RosSession:
    """A running ``activetrack run --ros``: robot, agent, runner, optional log, dashboard and state topics."""

    def __init__(self, robot: Any, agent: Any, runner: Any, writer: Any = None, dashboard: Any = None, url: str | None = None,
                 state: Any = None) -> None:
        self.robot, self.agent, self.runner, self.writer, self.dashboard, self.url = robot, agent, runner, writer, dashboard, url
        self.state = state
        self.log_stopped = threading.Event()
        """Set when a run log failure stopped the run (``--stop-on-log-failure``)."""

    def on_log_failure(self, line: str) -> None:
        """The run log's failure callback (:func:`webui._serve.on_log_failure`): with ``stop_on_failure``, the
        latched stop and the end of the run; a notice on the dashboard either way."""
        on_log_failure(line, agent=self.runner.agent, dashboard=self.dashboard,
                       stop=self.writer is not None and self.writer.options.stop_on_failure, stopped=self.log_stopped)

    def close(self) -> None:
        """Stop the loop, stop the base, close the log and the dashboard."""
        try:
            self.runner.stop()
        finally:
            try:
                self.robot.close()
            finally:
                if self.writer is not None:
                    self.writer.close()
                if self.dashboard is not None:
                    self.dashboard.close()


def _world(name: str, params: Any) -> tuple[Any, Any]:
    from tracker.types import WorldMap

    if not name:
        return WorldMap(bounds=tuple(params.world_bounds)), None
    from hsr_bridge.sim import load_world

    world = load_world(name)
    return world.world_map(), world


def start_session(args: argparse.Namespace) -> RosSession:
    """Build and start everything ``main`` runs (tests use it in-process).

    Raises ValueError (before anything starts) for a dashboard on a non-loopback host without a
    token or ``insecure``, or on an address it cannot listen on (``webui._serve.check_address``).
    """
    token = getattr(args, "token", None) or None
    if not args.no_dashboard:
        from webui._serve import check_address
        from webui.dashboard import bind_error

        refusal = bind_error(args.host, token, bool(getattr(args, "insecure", False)))
        if refusal is not None:
            raise ValueError(refusal)
        check_address(args.host, args.port)
    from hsr_bridge.detectors import track_detector_targets
    from hsr_bridge.ros.params import load_params
    from hsr_bridge.ros.ros_robot import RosRobot
    from tracker.agent import TrackerAgent
    from tracker.assets import asset_path
    from tracker.config import TrackerConfig
    from tracker.runner import AgentRunner

    params = load_params(args.params or asset_path("hsr_params.yaml"))
    autostart = bool(getattr(args, "autostart", False))
    if args.no_dashboard and not autostart and not params.topics.stop:
        raise ValueError("--no-dashboard with topics.stop disabled leaves no way to resume the base; "
                         "pass --autostart or set topics.stop")
    config = apply_context_option(TrackerConfig.load(args.config) if args.config else TrackerConfig(), args.context,
                                  compare=args.compare_context)
    config = track_detector_targets(config, params.detector)
    world_map, world = _world(args.world if args.world is not None else params.world, params)
    writer = None
    if args.log:  # before the robot: a log that cannot be created refuses the run (RunLogError) untouched
        from hsr_bridge.runlog import RunLogOptions, RunLogWriter

        writer = RunLogWriter(args.log, config=config, metadata={
            "backend": "ros", "params": str(args.params or "hsr_params.yaml"), "world": world.name if world else "",
            "seed": str(args.seed), "method": args.method or config.planner.method},
            camera_preview=not args.no_camera_preview,
            options=RunLogOptions(stop_on_failure=bool(getattr(args, "stop_on_log_failure", False))))
    robot = RosRobot(params, config)
    agent = TrackerAgent(config, world=world_map, seed=args.seed, method=args.method)
    runner = AgentRunner(robot, agent)
    # The robot zeroes every twist while the operator's stop is latched (the watchdog's trips are
    # not latched and already zero the agent's command), so a cycle in flight when Stop came cannot
    # drive the base again; the stop topic reaches the agent the dashboard's buttons reach.
    robot.base_hold = lambda: runner.agent.safety.stop_reason is not None
    robot.on_stop_request = lambda stop: _stop_request(runner, params.topics.stop, stop)
    if not autostart:
        agent.request_stop(STARTUP_STOP_REASON)
    state = None
    if params.state_topics.enabled:
        from hsr_bridge.ros.state_topics import StatePublisher

        state = StatePublisher(robot, config, world_map, operator_markers=lambda: runner.agent.occluders)
        runner.add_listener(state.offer)
    truth_fn = robot.ground_truth if params.topics.ground_truth else None
    if writer is not None:
        from hsr_bridge.runlog import make_listener

        runner.add_listener(make_listener(writer, agent=agent, ground_truth=truth_fn))
    dashboard = url = None
    if not args.no_dashboard:
        from webui._serve import open_server
        from webui.dashboard import Dashboard

        server = open_server(args.host, args.port)
        dashboard = Dashboard(server, runner, config=config, world_map=world_map, meshes=world.meshes() if world else None,
                              mode="ros", truth_fn=truth_fn, title="activetrack · ROS 2", operator_token=token)
        dashboard.attach()
        url = f"http://{args.host}:{server.get_port()}"
    session = RosSession(robot, agent, runner, writer, dashboard, url, state)
    if writer is not None:
        writer.add_failure_callback(session.on_log_failure)
    runner.start()
    return session


def _stop_request(runner: Any, topic: str, stop: bool) -> None:
    """A message on the stop topic: True latches the operator stop, False resumes."""
    if stop:
        runner.agent.request_stop(f"operator stop ({topic})")
    else:
        runner.agent.resume()
    print(f"activetrack run: {'stop' if stop else 'resume'} from {topic}", flush=True)


def _report_topics(session: RosSession, wait_s: float) -> None:
    """Print the live inputs as soon as the essential ones deliver; after ``wait_s``, warn about silent ones."""
    robot = session.robot
    t0 = time.monotonic()
    robot.wait_for_topics(wait_s)
    status = robot.topic_status()
    live = [f"{s.topic} ({s.messages})" for s in status.values() if s.messages > 0]
    print(f"activetrack run: live topics: {', '.join(live) or 'none'}", flush=True)
    time.sleep(max(0.0, wait_s - (time.monotonic() - t0)))
    silent = robot.silent_topics()
    if silent:
        print(f"activetrack run: WARNING: no messages after {wait_s:.0f} s on: {', '.join(silent)}", file=sys.stderr, flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    check_log_options(parser, args)
    if not args.ros:
        print("activetrack run: only the ROS 2 backend exists; pass --ros (the simulator runs with `activetrack demo`)", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    from hsr_bridge.detectors import DetectorConfigError
    from hsr_bridge.ros.params import ParamsError
    from hsr_bridge.runlog import RunLogError
    from tracker.config import ConfigError

    try:
        session = start_session(args)
    except (DetectorConfigError, ParamsError, ConfigError, FileNotFoundError, ValueError, RunLogError) as err:
        print(f"activetrack run: {err}", file=sys.stderr)
        return 2
    import signal

    def _terminate(*_: Any) -> None:
        raise KeyboardInterrupt

    # Ctrl+C and SIGTERM end the run here, in the main thread, whatever handlers rclpy's init put
    # in place before; the shutdown below stops the base and shuts rclpy down.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _terminate)
    if session.url:
        print(f"activetrack run: dashboard at {session.url}", flush=True)
    stop_topic = session.robot.params.topics.stop
    if session.agent.safety.stop_reason == STARTUP_STOP_REASON:
        ways = [w for w in ("Resume on the dashboard" if session.url else "",
                            f"ros2 topic pub --once {stop_topic} std_msgs/msg/Bool '{{data: false}}'" if stop_topic else "") if w]
        print(f"activetrack run: base stopped until an operator resumes ({' or '.join(ways)}); --autostart skips this",
              flush=True)
    if stop_topic:
        print(f"activetrack run: Stop / Resume without a browser: std_msgs/Bool on {stop_topic} (true = stop, false = resume)",
              flush=True)
    if session.state is not None:
        rate = session.robot.params.state_topics.rate_hz
        print(f"activetrack run: tracker state on {', '.join(session.state.topics.values())} "
              f"(frame {session.state.frame_id}, at most {rate:g} Hz)", flush=True)
    t0 = time.monotonic()
    try:
        _report_topics(session, session.robot.params.liveness.startup_wait_s)
        while args.duration is None or time.monotonic() - t0 < args.duration:
            if session.log_stopped.wait(0.1):
                break
    except KeyboardInterrupt:
        pass
    finally:
        robot = session.robot
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S)
        try:
            session.close()
        finally:
            faulthandler.cancel_dump_traceback_later()
        cycles = session.runner.cycles  # read once the loop has stopped: the count of every cycle it ran
        drops = ", ".join(f"{k} {v}" for k, v in sorted(robot.drops.items())) or "none"
        print(f"activetrack run: {cycles} cycles, {robot.twists_sent} twists and {robot.head_goals_sent} head goals sent; "
              f"dropped messages: {drops}", flush=True)
    if session.log_stopped.is_set():
        print(f"activetrack run: robot stopped, run ended (--stop-on-log-failure): {session.writer.failed}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
