"""``activetrack demo``: the built-in simulator, the agent and the live dashboard in one process.

    activetrack demo [--scenario occlusion] [--tour occlusion,disappearance,out_of_fov] [--slot 30]
                     [--world lab] [--seed 0] [--port 8080] [--host 127.0.0.1]
                     [--method despot|pomcp|greedy|passive] [--log run.mcap] [--no-camera-preview]
                     [--stop-on-log-failure]
                     [--token TOKEN | --insecure] [--sensing realistic|ideal]

The demo keeps showing something: it runs the scenarios of ``--tour`` (default :data:`DEMO_TOUR`:
occlusion, disappearance, out of view) in turn from ``--scenario``, each for ``--slot`` simulated
seconds, and starts over (``--tour occlusion``: the occlusion again and again; ``--slot 0``: one
scenario, until Reset). The dashboard's **Next event** line counts down to the next one. Operator
markers, the override and a latched Stop carry over to the next scenario. Every scenario of the
tour is checked at start-up (it exists, it fits ``--world``).

Binding an address other than loopback needs ``--token`` (default: env ``ACTIVETRACK_TOKEN``;
browsers without it watch but cannot operate, STOP excepted) or ``--insecure``; otherwise the
command refuses to start (exit code 2).

Prints the dashboard's URL and runs until Ctrl+C. The simulator runs in real time (speed 1x; the
dashboard switches 2x, 5x, max, pause, single step, reset, world and scenario).

``--log RUN.mcap`` records the run for ``activetrack replay``, with a small camera preview
(:class:`hsr_bridge.runlog.RunLogOptions`: a few JPEG frames a second) unless
``--no-camera-preview``; a reset or the next scenario continues the log's clock, so that the log
stays in time order. A long run is written in parts (``run.mcap``, ``run.001.mcap``...: rotation,
``RunLogOptions``), which ``replay`` and ``metrics`` read as one run. When the log cannot be written
(disk full, file removed), the demo goes on unlogged and says so once, in the terminal (an error
line with the path and the reason) and on the dashboard (a line under the title and a pop-up);
with ``--stop-on-log-failure`` it stops the robot instead and exits with status 1 and one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

from tracker._cli import CommandParser, seconds, seed
from tracker.assets import asset_path
from tracker.config import TrackerConfig
from tracker.context_learned import add_context_option, apply_context_option
from tracker.decision import METHODS

from ._serve import add_log_options, check_log_options, on_log_failure, open_server

__all__ = ["DemoApp", "DemoSimulation", "DEMO_TOUR", "DEMO_SLOT_S", "build_demo", "available", "main"]

log = logging.getLogger(__name__)

DEMO_TOUR: tuple[str, ...] = ("occlusion", "disappearance", "out_of_fov")
"""The scenarios the demo runs in turn by default (each one's event comes after 4-6 s of tracking)."""

SERVE_POLL_S = 0.2
"""How often (s) :meth:`DemoApp.serve` looks for the end of the run."""

DEMO_SLOT_S = 30.0
"""Simulated seconds each scenario of the demo runs before the next one starts (its event and the
re-location fit well inside)."""


def available(kind: str) -> list[str]:
    """Names of the shipped worlds (``kind="worlds"``) or scenarios (``"scenarios"``)."""
    folder = asset_path(kind)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


class DemoSimulation:
    """The dashboard's run controls for the simulator (implements ``webui._controls.SimulationControl``).

    A reset or a world/scenario switch builds a fresh simulator and agent and swaps them into the
    runner between two cycles (``AgentRunner.replace``); operator markers, the override and a
    latched Stop carry over to the new agent and the old agent's operator log is kept.

    The tour: every ``slot_s`` simulated seconds (:meth:`on_cycle`, a runner listener) the next
    scenario of ``tour`` is loaded, after the last the first again; :meth:`schedule` is the
    dashboard's next-event clock.

    Args:
        tour: the scenarios to run in turn (default: ``scenario`` alone, again every slot).
        slot_s: simulated seconds per scenario; 0: no tour (a scenario runs until Reset).
    """

    def __init__(self, runner: Any, config: TrackerConfig, *, world: str | None, scenario: str, seed: int,
                 method: str | None, realtime: bool = True, sensing: str = "realistic",
                 tour: Sequence[str] = (), slot_s: float = DEMO_SLOT_S) -> None:
        if not slot_s >= 0:
            raise ValueError(f"demo: the slot must be >= 0 s, got {slot_s}")
        self.tour = tuple(tour) or (scenario,)
        self.slot_s = float(slot_s)
        self._tour_world = world
        self._position = self.tour.index(scenario) if scenario in self.tour else 0
        self.runner = runner
        self.sensing = sensing
        self.config = config
        self.world_name = world
        self.scenario_name = scenario
        self.seed = seed
        self.method = method
        self.realtime = realtime
        self.worlds = available("worlds")
        self.scenarios = available("scenarios")
        self.dashboard: Any = None
        self._speed = 1.0
        self._lock = threading.Lock()

    def make(self, world: str | None, scenario: str) -> tuple[Any, Any]:
        """A new (simulator, agent) pair."""
        from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world, track_world_targets
        from tracker.agent import TrackerAgent

        scen = load_scenario(scenario)
        w = load_world(world or scen.world)
        sim = SimulatedHSR(w, scen, self.config, seed=self.seed, realtime=self.realtime, render_rgb=True, sensing=self.sensing)
        sim.speed = self._speed
        agent = TrackerAgent(track_world_targets(self.config, w), world=w.world_map(), seed=self.seed,
                             method=self.method)  # type: ignore[arg-type]
        return sim, agent

    # SimulationControl --------------------------------------------------------------------
    def set_paused(self, paused: bool) -> None:
        self.runner.paused = bool(paused)
        if not paused:
            # Re-anchor the simulator's wall clock so it does not race to catch up.
            self.runner.robot.speed = self._speed

    def step_once(self) -> None:
        self.runner.paused = True
        self.runner.step_once()

    def set_speed(self, speed: float) -> None:
        self._speed = float(speed)
        self.runner.robot.speed = self._speed

    def reset(self) -> None:
        self.load(self.world_name, self.scenario_name)

    def load(self, world: str | None, scenario: str) -> None:
        with self._lock:
            sim, agent = self.make(world, scenario)
            old = self.runner.agent
            for occ in getattr(old, "occluders", ()):
                try:
                    agent.add_occluder(occ)
                except Exception as err:  # noqa: BLE001 - a marker that no longer fits is dropped
                    log.info("marker %s not carried over: %s", occ.name, err)
            if old.override != "auto":
                agent.set_override(old.override)
            if old.safety.stop_reason is not None:   # a new scenario never releases the operator's Stop
                agent.request_stop(old.safety.stop_reason)
            if self.dashboard is not None and self.dashboard.controls is not None:
                self.dashboard.controls.operator_log.extend(
                    (e.wall_time, e.kind, e.detail) for e in getattr(old, "operator_log", ()))
            self.runner.replace(sim, agent)
            self.world_name, self.scenario_name = world, scenario
            if scenario in self.tour:
                self._position = self.tour.index(scenario)
            if self.dashboard is not None:
                self.dashboard.set_world(sim.world.world_map(), sim.world.meshes())

    # the tour -----------------------------------------------------------------------------
    @property
    def next_scenario(self) -> str | None:
        """The scenario the tour loads next (None without a tour)."""
        return self.tour[(self._position + 1) % len(self.tour)] if self.slot_s > 0 else None

    def on_cycle(self, snapshot: Any, frame: Any) -> None:
        """Runner listener (registered last, after the dashboard's): at the end of the slot, the next scenario."""
        if self.slot_s > 0 and snapshot is self.runner.agent.last_snapshot and snapshot.t >= self.slot_s:
            nxt = self.next_scenario
            log.info("demo: %s done after %.0f s; next: %s", self.scenario_name, snapshot.t, nxt)
            self.load(self._tour_world, nxt)
            self.runner.agent.log_operator_event("tour", f"next scenario: {nxt}")   # in the run log too

    def schedule(self, t: float) -> str:
        """The dashboard's next-event clock at simulated time ``t``: this scenario, the next, and when."""
        description = getattr(getattr(self.runner.robot, "scenario", None), "description", "")
        head = f"**Now: {self.scenario_name}**"
        if len(self.tour) > 1:
            head += f" ({self._position + 1}/{len(self.tour)})"
        head += f": {description}" if description else ""
        if self.slot_s <= 0:
            return f"{head}  \n**Next event:** none (the scenario runs until Reset)"
        remaining = max(0.0, self.slot_s - float(t))
        nxt = self.next_scenario
        what = f"{nxt} again" if nxt == self.scenario_name else nxt
        return f"{head}  \n**Next event: {what} in {math.ceil(remaining):.0f} s**"


@dataclass
class DemoApp:
    """A running demo: server, runner, dashboard (tests drive it in-process)."""

    server: Any
    runner: Any
    dashboard: Any
    simulation: DemoSimulation
    url: str

    @property
    def sim(self) -> Any:
        return self.runner.robot

    @property
    def agent(self) -> Any:
        return self.runner.agent

    log: Any = None
    """The run log writer (``--log``), or None."""
    stop_on_log_failure: bool = False
    """A run log failure stops the robot (a latched stop) and ends :meth:`serve` (``--stop-on-log-failure``)."""
    log_stopped: threading.Event = field(default_factory=threading.Event)
    """Set when a run log failure stopped the run (with ``stop_on_log_failure``)."""

    def on_log_failure(self, line: str) -> None:
        """The run log's failure callback (:func:`webui._serve.on_log_failure`): a notice on the dashboard;
        with ``stop_on_log_failure``, the robot stopped and :meth:`serve` ended."""
        on_log_failure(line, agent=self.runner.agent, dashboard=self.dashboard, stop=self.stop_on_log_failure,
                       stopped=self.log_stopped)

    def serve(self, exit_after: float | None = None) -> None:
        """Block until Ctrl+C, ``exit_after`` seconds, or a run log failure that stops the run."""
        t0 = time.monotonic()
        try:
            while exit_after is None or time.monotonic() - t0 < exit_after:
                if self.log_stopped.wait(SERVE_POLL_S):
                    return
        except KeyboardInterrupt:
            pass

    def start(self) -> None:
        self.dashboard.attach()
        self.runner.add_listener(self.simulation.on_cycle)   # last: the dashboard has seen the cycle first
        self.runner.start()

    def close(self) -> None:
        self.runner.stop()
        self.dashboard.close()
        self.server.stop()
        if self.log is not None:
            self.log.close()


def build_demo(*, scenario: str = "occlusion", world: str | None = None, seed: int = 0, host: str = "127.0.0.1",
               port: int | None = None, method: str | None = None, config: TrackerConfig | None = None,
               realtime: bool = True, start: bool = True, options: Any = None,
               log_path: str | None = None, operator_token: str | None = None, insecure: bool = False,
               sensing: str = "realistic", tour: Sequence[str] = DEMO_TOUR, slot_s: float = DEMO_SLOT_S,
               camera_preview: bool = True, log_options: Any = None) -> DemoApp:
    """Build (and by default start) the simulator, agent, runner and dashboard.

    ``scenario`` runs first, then the others of ``tour`` in turn (``scenario`` is put first when the
    tour lacks it), each for ``slot_s`` simulated seconds (0: no tour, ``scenario`` runs until Reset).
    ``camera_preview``: with ``log_path``, the log keeps a small camera preview
    (:class:`hsr_bridge.runlog.RunLogOptions`).
    ``port``: see :func:`webui._serve.open_server` (None: 8080 or the next free port; 0: any free port).
    ``options`` is a :class:`webui.dashboard.DashboardOptions` (display rates); defaults if None.
    ``log_path`` records the run (every cycle, ground truth, operator events) for ``activetrack replay``;
    ``log_options`` (a :class:`hsr_bridge.runlog.RunLogOptions`) sets its rotation and, with
    ``stop_on_failure``, makes a log failure stop the run (:meth:`DemoApp.on_log_failure`). The log is
    created before the dashboard's server: one that cannot be created raises
    :class:`hsr_bridge.runlog.RunLogError` (an OSError) before anything runs.
    ``operator_token``: only browsers that enter it operate (STOP excepted); a non-loopback ``host``
    without a token raises ValueError unless ``insecure``.
    ``sensing``: the simulator's sensing profile, ``"realistic"`` or ``"ideal"`` (``hsr_bridge.sim.sensing``).
    """
    from tracker.runner import AgentRunner

    from .dashboard import Dashboard, DashboardOptions, bind_error

    refusal = bind_error(host, operator_token, insecure)
    if refusal is not None:
        raise ValueError(refusal)

    config = config or TrackerConfig()
    tour = tuple(tour) or (scenario,)
    tour = tour[tour.index(scenario):] + tour[:tour.index(scenario)] if scenario in tour else (scenario, *tour)
    if slot_s > 0:
        _check_tour(tour, world)
    simulation = DemoSimulation(None, config, world=world, scenario=scenario, seed=seed, method=method,
                                realtime=realtime, sensing=sensing, tour=tour, slot_s=slot_s)
    sim, agent = simulation.make(world, scenario)
    simulation.world_name = sim.world.name
    runner = AgentRunner(sim, agent)
    simulation.runner = runner

    def truth() -> Any:
        gt = getattr(runner.robot, "ground_truth", None)
        return gt() if gt is not None else None

    writer = None
    if log_path:
        writer = _attach_run_log(runner, log_path, config, truth, {
            "world": sim.world.name, "scenario": sim.scenario.name, "seed": str(seed), "method": str(agent.method)},
            camera_preview=camera_preview, options=log_options)
    try:
        server = open_server(host, port)
    except BaseException:
        if writer is not None:
            writer.close()
        raise

    dashboard = Dashboard(server, runner, config=config, world_map=sim.world.world_map(), meshes=sim.world.meshes(),
                          mode="demo", sim=simulation, truth_fn=truth,
                          title=f"activetrack demo · {sim.world.name} / {sim.scenario.name}",
                          options=options or DashboardOptions(), operator_token=operator_token or None)
    simulation.dashboard = dashboard
    app = DemoApp(server=server, runner=runner, dashboard=dashboard, simulation=simulation,
                  url=f"http://{host}:{server.get_port()}", log=writer,
                  stop_on_log_failure=bool(writer is not None and writer.options.stop_on_failure))
    if writer is not None:
        writer.add_failure_callback(app.on_log_failure)
    if start:
        app.start()
    return app


def _check_tour(tour: Sequence[str], world: str | None) -> None:
    """Refuse at start-up a tour with a scenario that does not load or does not fit its world (``world``, or
    the scenario's own), rather than at its switch, minutes later.

    Raises:
        FileNotFoundError: no such scenario or world.
        hsr_bridge.sim.files.SimulationFileError: a malformed file, or a scenario that needs what the world lacks.
    """
    from hsr_bridge.sim import load_scenario, load_world
    from hsr_bridge.sim.scenario import check_scenario_world

    for name in tour:
        scen = load_scenario(name)
        check_scenario_world(scen, load_world(world or scen.world))


def _attach_run_log(runner: Any, path: str, config: TrackerConfig, truth: Any, metadata: dict[str, str], *,
                    camera_preview: bool = True, options: Any = None) -> Any:
    """Log every cycle (and each agent's new operator events) to an MCAP run log.

    A new simulator (a reset, the tour's next scenario) starts its clock at 0 again; the log's clock
    goes on from where it was (each time is shifted by the end of the previous simulator's), so that
    the log stays in time order for ``replay`` and ``metrics``.
    """
    from hsr_bridge.runlog import RunLogWriter

    writer = RunLogWriter(path, config=config, metadata=metadata, camera_preview=camera_preview, options=options)
    seen: dict[int, int] = {}
    clock = {"offset": 0.0, "last": -math.inf}

    def listener(snapshot: Any, frame: Any) -> None:
        if snapshot.t + clock["offset"] < clock["last"]:   # a new simulator: continue the clock
            clock["offset"] = clock["last"]
        shift = clock["offset"]
        clock["last"] = snapshot.t + shift
        if shift:
            snapshot = dataclasses.replace(snapshot, t=snapshot.t + shift)
            frame = None if frame is None else dataclasses.replace(frame, t=frame.t + shift)
        writer.write_cycle(snapshot, frame, truth())
        agent = runner.agent
        events = list(getattr(agent, "operator_log", ()))
        for ev in events[seen.get(id(agent), 0):]:
            writer.write_operator_event(ev.t + shift, ev.kind, ev.detail, wall_time=ev.wall_time)
        seen[id(agent)] = len(events)

    runner.add_listener(listener)
    return writer


def _names(text: str) -> tuple[str, ...]:
    """``--tour``: comma-separated scenario names or files, at least one."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"must name at least one scenario, got {text!r}")
    return names


def build_parser() -> argparse.ArgumentParser:
    from hsr_bridge.sim import PROFILE_NAMES

    p = CommandParser(prog="activetrack demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="occlusion", help="scenario name or file to start with")
    p.add_argument("--tour", type=_names, default=DEMO_TOUR, metavar="A,B,...",
                   help=f"scenarios run in turn, each for --slot (default: {','.join(DEMO_TOUR)})")
    p.add_argument("--slot", type=seconds, default=DEMO_SLOT_S, metavar="S",
                   help="simulated seconds per scenario before the next starts (0: only --scenario, until Reset)")
    p.add_argument("--world", default=None, help="world name or file (default: the scenario's world)")
    p.add_argument("--seed", type=seed, default=0, help="random seed (reproduces the run)")
    p.add_argument("--port", type=int, default=None,
                   help="HTTP port; refused when busy; 0: any free port (default: 8080, or the next free one)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (0.0.0.0 to share)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="decision method (default: the config's, despot)")
    p.add_argument("--config", default=None, help="TOML configuration file (default: paper defaults)")
    add_context_option(p, compare=True)
    p.add_argument("--sensing", choices=PROFILE_NAMES, default=PROFILE_NAMES[0],
                   help="simulated sensing: realistic or ideal (the filter's own sensor model)")
    add_log_options(p, log_help="record the run for `activetrack replay`")
    p.add_argument("--token", default=os.environ.get("ACTIVETRACK_TOKEN") or None,
                   help="operator token: browsers must enter it to operate (STOP excepted); default: $ACTIVETRACK_TOKEN")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback --host without a token (every browser operates)")
    p.add_argument("--exit-after", type=seconds, default=None, metavar="S",
                   help="quit after S seconds (smoke tests; default: run until Ctrl+C)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    check_log_options(parser, args)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    config = apply_context_option(TrackerConfig.load(args.config) if args.config else TrackerConfig(), args.context,
                                  compare=args.compare_context)
    from hsr_bridge.runlog import RunLogError, RunLogOptions

    try:
        app = build_demo(scenario=args.scenario, world=args.world, seed=args.seed, host=args.host, port=args.port,
                         method=args.method, config=config, log_path=args.log, operator_token=args.token,
                         insecure=args.insecure, sensing=args.sensing, tour=args.tour, slot_s=args.slot,
                         camera_preview=not args.no_camera_preview,
                         log_options=RunLogOptions(stop_on_failure=args.stop_on_log_failure))
    except (ValueError, FileNotFoundError, RunLogError) as err:
        print(f"activetrack demo: {err}", file=sys.stderr)
        return 2
    tour = app.simulation.tour
    what = (f"scenario {args.scenario}" if args.slot == 0 else f"scenarios {', '.join(tour)} in turn, "
            f"{args.slot:g} s each" if len(tour) > 1 else f"scenario {args.scenario} again every {args.slot:g} s")
    print(f"activetrack demo: dashboard at {app.url}  ({what}, seed {args.seed}; Ctrl+C to quit)", flush=True)
    if args.log:
        print(f"activetrack demo: recording to {args.log} (play back with `activetrack replay {args.log}`)", flush=True)
    try:
        app.serve(args.exit_after)
    finally:
        app.close()
    if app.log_stopped.is_set():
        print(f"activetrack demo: robot stopped, demo ended (--stop-on-log-failure): {app.log.failed}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
