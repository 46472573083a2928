"""``activetrack demo``: the built-in simulator, the agent and the live dashboard in one process.

    activetrack demo [--scenario occlusion] [--world lab] [--seed 0] [--port 8080] [--host 127.0.0.1]
                     [--method despot|pomcp|greedy|passive] [--log run.mcap] [--token TOKEN | --insecure]
                     [--sensing realistic|ideal]

Binding an address other than loopback needs ``--token`` (default: env ``ACTIVETRACK_TOKEN``;
browsers without it watch but cannot operate, STOP excepted) or ``--insecure``; otherwise the
command refuses to start (exit code 2).

Prints the dashboard's URL and runs until Ctrl+C. The simulator runs in real time (speed 1x; the
dashboard switches 2x, 5x, max, pause, single step, reset, world and scenario).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from dataclasses import dataclass
from typing import Any, Sequence

from tracker._cli import CommandParser, seconds, seed
from tracker.assets import asset_path
from tracker.config import TrackerConfig
from tracker.decision import METHODS

from ._serve import open_server, serve_until_interrupted

__all__ = ["DemoApp", "DemoSimulation", "build_demo", "available", "main"]

log = logging.getLogger(__name__)


def available(kind: str) -> list[str]:
    """Names of the shipped worlds (``kind="worlds"``) or scenarios (``"scenarios"``)."""
    folder = asset_path(kind)
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


class DemoSimulation:
    """The dashboard's run controls for the simulator (implements ``webui._controls.SimulationControl``).

    A reset or a world/scenario switch builds a fresh simulator and agent and swaps them into the
    runner between two cycles (``AgentRunner.replace``); operator markers carry over to the new
    agent and the old agent's operator log is kept.
    """

    def __init__(self, runner: Any, config: TrackerConfig, *, world: str | None, scenario: str, seed: int,
                 method: str | None, realtime: bool = True, sensing: str = "realistic") -> None:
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
        from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world
        from tracker.agent import TrackerAgent

        scen = load_scenario(scenario)
        w = load_world(world or scen.world)
        sim = SimulatedHSR(w, scen, self.config, seed=self.seed, realtime=self.realtime, render_rgb=True, sensing=self.sensing)
        sim.speed = self._speed
        agent = TrackerAgent(self.config, world=w.world_map(), seed=self.seed, method=self.method)  # type: ignore[arg-type]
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
            if self.dashboard is not None and self.dashboard.controls is not None:
                self.dashboard.controls.operator_log.extend(
                    (e.wall_time, e.kind, e.detail) for e in getattr(old, "operator_log", ()))
            self.runner.replace(sim, agent)
            self.world_name, self.scenario_name = world, scenario
            if self.dashboard is not None:
                self.dashboard.set_world(sim.world.world_map(), sim.world.meshes())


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

    def start(self) -> None:
        self.dashboard.attach()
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
               sensing: str = "realistic") -> DemoApp:
    """Build (and by default start) the simulator, agent, runner and dashboard.

    ``port``: see :func:`webui._serve.open_server` (None: 8080 or the next free port; 0: any free port).
    ``options`` is a :class:`webui.dashboard.DashboardOptions` (display rates); defaults if None.
    ``log_path`` records the run (every cycle, ground truth, operator events) for ``activetrack replay``.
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
    simulation = DemoSimulation(None, config, world=world, scenario=scenario, seed=seed, method=method,
                                realtime=realtime, sensing=sensing)
    sim, agent = simulation.make(world, scenario)
    simulation.world_name = sim.world.name
    runner = AgentRunner(sim, agent)
    simulation.runner = runner
    server = open_server(host, port)

    def truth() -> Any:
        gt = getattr(runner.robot, "ground_truth", None)
        return gt() if gt is not None else None

    dashboard = Dashboard(server, runner, config=config, world_map=sim.world.world_map(), meshes=sim.world.meshes(),
                          mode="demo", sim=simulation, truth_fn=truth,
                          title=f"activetrack demo · {sim.world.name} / {sim.scenario.name}",
                          options=options or DashboardOptions(), operator_token=operator_token or None)
    simulation.dashboard = dashboard
    app = DemoApp(server=server, runner=runner, dashboard=dashboard, simulation=simulation,
                  url=f"http://{host}:{server.get_port()}")
    if log_path:
        app.log = _attach_run_log(runner, log_path, config, truth, {
            "world": sim.world.name, "scenario": sim.scenario.name, "seed": str(seed), "method": str(agent.method)})
    if start:
        app.start()
    return app


def _attach_run_log(runner: Any, path: str, config: TrackerConfig, truth: Any, metadata: dict[str, str]) -> Any:
    """Log every cycle (and each agent's new operator events) to an MCAP run log."""
    from hsr_bridge.runlog import RunLogWriter

    writer = RunLogWriter(path, config=config, metadata=metadata)
    seen: dict[int, int] = {}

    def listener(snapshot: Any, frame: Any) -> None:
        writer.write_cycle(snapshot, frame, truth())
        agent = runner.agent
        events = list(getattr(agent, "operator_log", ()))
        for ev in events[seen.get(id(agent), 0):]:
            writer.write_operator_event(ev.t, ev.kind, ev.detail, wall_time=ev.wall_time)
        seen[id(agent)] = len(events)

    runner.add_listener(listener)
    return writer


def build_parser() -> argparse.ArgumentParser:
    from hsr_bridge.sim import PROFILE_NAMES

    p = CommandParser(prog="activetrack demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="occlusion", help="scenario name or file")
    p.add_argument("--world", default=None, help="world name or file (default: the scenario's world)")
    p.add_argument("--seed", type=seed, default=0, help="random seed (reproduces the run)")
    p.add_argument("--port", type=int, default=None,
                   help="HTTP port; refused when busy; 0: any free port (default: 8080, or the next free one)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (0.0.0.0 to share)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="decision method (default: the config's, despot)")
    p.add_argument("--config", default=None, help="TOML configuration file (default: paper defaults)")
    p.add_argument("--sensing", choices=PROFILE_NAMES, default=PROFILE_NAMES[0],
                   help="simulated sensing: realistic or ideal (the filter's own sensor model)")
    p.add_argument("--log", default=None, metavar="RUN.mcap", help="record the run for `activetrack replay`")
    p.add_argument("--token", default=os.environ.get("ACTIVETRACK_TOKEN") or None,
                   help="operator token: browsers must enter it to operate (STOP excepted); default: $ACTIVETRACK_TOKEN")
    p.add_argument("--insecure", action="store_true",
                   help="allow a non-loopback --host without a token (every browser operates)")
    p.add_argument("--exit-after", type=seconds, default=None, metavar="S",
                   help="quit after S seconds (smoke tests; default: run until Ctrl+C)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)
    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    try:
        app = build_demo(scenario=args.scenario, world=args.world, seed=args.seed, host=args.host, port=args.port,
                         method=args.method, config=config, log_path=args.log, operator_token=args.token,
                         insecure=args.insecure, sensing=args.sensing)
    except (ValueError, FileNotFoundError) as err:
        print(f"activetrack demo: {err}", file=sys.stderr)
        return 2
    print(f"activetrack demo: dashboard at {app.url}  (scenario {args.scenario}, seed {args.seed}; Ctrl+C to quit)",
          flush=True)
    if args.log:
        print(f"activetrack demo: recording to {args.log} (play back with `activetrack replay {args.log}`)", flush=True)
    try:
        serve_until_interrupted(args.exit_after)
    finally:
        app.close()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
