"""``activetrack eval``: seeded trials of scenarios x methods in the simulator, and their report.

Examples::

    activetrack eval --quick                           # the CI preset, under a minute
    activetrack eval --workers 2 --out docs/results    # the committed report (hours: stop and resume)
    activetrack eval --workers 2 --out docs/results --resume
    activetrack eval --report-only --out docs/results  # the report of the shards on disk so far
    activetrack eval --backend ray --address auto      # on a running Ray cluster
    activetrack eval --scenarios occlusion my_scene.toml --methods despot table --trials 30
    activetrack eval --scenarios mixed out_of_fov --methods despot table --trials 10 --seed 1000 --duration 120
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from tracker._cli import CommandParser, count, positive_seconds, seed
from tracker.config import ConfigError, TrackerConfig
from tracker.context_learned import add_context_option, apply_context_option
from tracker.decision import METHODS

from ..sim import PROFILE_NAMES, SimulationFileError
from ._report import write_report
from ._sweep import PRESETS, Preset, load_shards, plan_shards, run_sweep

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="activetrack eval", description=__doc__)
    p.add_argument("--preset", choices=sorted(PRESETS), default="default", help="what to run ('default': the committed report's sweep)")
    p.add_argument("--quick", action="store_true", help="the CI preset (under a minute)")
    p.add_argument("--scenarios", nargs="+", metavar="NAME_OR_FILE",
                   help="scenario names (assets/scenarios) or scenario TOML files; default: the preset's")
    p.add_argument("--methods", nargs="+", choices=METHODS, help="decision methods; default: the preset's")
    p.add_argument("--trials", type=count, help="seeds per scenario and method (all cells); default: the preset's")
    p.add_argument("--seed", type=seed, default=0, help="seed of the first trial; trial k uses seed + k")
    p.add_argument("--duration", type=positive_seconds, default=None, metavar="S",
                   help="simulated seconds of every trial, in place of each scenario's own duration and the preset's caps "
                        "(shorter runs for development; a resumed sweep keeps its duration)")
    p.add_argument("--sensing", choices=PROFILE_NAMES, default="realistic", help="the simulator's sensing profile")
    p.add_argument("--budget", choices=("trials", "wall"), default="trials",
                   help="planner budget per decision: 'trials' (planner.evaluation_trials, reproducible) "
                        "or 'wall' (planner.time_budget_s of wall time, as on the robot)")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="'process': the standard library's process pool; 'ray': a Ray cluster")
    p.add_argument("--address", default=None, help="Ray cluster address (with --backend ray; default: start a local Ray)")
    p.add_argument("--workers", type=count, default=1, help="parallel processes of the process backend")
    p.add_argument("--shard-size", type=count, default=10, help="seeds per shard file")
    p.add_argument("--resume", action="store_true", help="continue the sweep whose shards are in --out")
    p.add_argument("--report-only", action="store_true", help="write the report of the shards in --out, run nothing")
    p.add_argument("--config", help="tracker configuration TOML (default: paper defaults)")
    add_context_option(p)
    p.add_argument("--out", default="reports/eval", help="report folder (its shards/ holds the trials)")
    return p


def _preset(args: argparse.Namespace) -> tuple[str, Preset]:
    name = "quick" if args.quick else args.preset
    preset = PRESETS[name]
    if args.scenarios or args.methods or args.trials or args.duration is not None:
        preset = Preset(
            trials=args.trials or preset.trials,
            primary_trials=None if args.trials else preset.primary_trials,
            scenarios=tuple(args.scenarios or preset.scenarios),
            methods=tuple(args.methods or preset.methods),
            duration_s=preset.duration_s if args.duration is None else args.duration,
            caps_s=preset.caps_s if args.duration is None else {},
        )
    return name, preset


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    name, preset = _preset(args)
    out = Path(args.out)
    command = "activetrack eval " + " ".join(argv if argv is not None else sys.argv[2:])
    t0 = time.perf_counter()
    try:
        config = apply_context_option(TrackerConfig.load(args.config) if args.config else TrackerConfig(), args.context)
        shards = plan_shards(preset, seed=args.seed, shard_size=args.shard_size)
        if args.report_only:
            headers, results = load_shards(out)
            wanted = {(Path(s.scenario).stem, s.method) for s in shards}
            results = [r for r in results if (r.scenario, r.method) in wanted]
        else:
            results = run_sweep(shards, out=out, config=config, sensing=args.sensing, budget=args.budget, backend=args.backend,
                                workers=args.workers, address=args.address, resume=args.resume)
            headers, _ = load_shards(out)
    except (ConfigError, SimulationFileError, ValueError, OSError) as err:
        print(f"activetrack eval: {err}", file=sys.stderr)
        return 2
    if not results:
        print(f"activetrack eval: no trials in {out / 'shards'}", file=sys.stderr)
        return 2
    report = write_report(results, out, command=command.strip(), preset_name=name, headers=headers,
                          wall_s=None if args.report_only else time.perf_counter() - t0)
    print(report.read_text())
    print(f"report written to {report.parent}{os.sep}")
    return 0
