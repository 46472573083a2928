"""The ``activetrack`` command line: one subcommand per job, each implemented in its own module.

Subcommands parse their own options (``activetrack demo --help``), so that ``activetrack --help``
stays fast and imports nothing heavy.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# The tracker's matrices are small; on a few cores a threaded BLAS costs more than it gains
# (measured up to 5x more CPU time on 2 cores). Users can still override this.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("webui.demo", "simulator + agent + live dashboard in one process (the quick start)"),
    "sim": ("hsr_bridge.headless", "run one simulated episode headless and print its metrics"),
    "eval": ("hsr_bridge.evaluation", "seeded trials of scenarios x methods; writes a report folder"),
    "run": ("webui.run_ros", "agent + dashboard against a robot over ROS 2 (real or fake HSR)"),
    "fake-hsr": ("hsr_bridge.ros.fake_hsr", "a ROS 2 node that wraps the simulator behind the HSR's topics"),
    "replay": ("webui.replay", "play a run log (MCAP) back into the dashboard"),
    "metrics": ("hsr_bridge.runlog", "recompute SR/TR/ART/FT from a run log (MCAP)"),
    "config": ("tracker.config_cli", "print or check a configuration file"),
    "dataset": ("hsr_bridge.learning.dataset", "simulated episodes -> a dataset for the learned context belief"),
    "train-context": ("hsr_bridge.learning.train", "train the learned (GRU) context belief on a dataset; needs .[learn]"),
}


ROS_MODULES = ("rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "nav_msgs", "trajectory_msgs", "visualization_msgs",
               "builtin_interfaces")
"""The top-level modules that come with the ``ros`` extra (or a sourced ROS 2 install)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="activetrack",
                                     description="Active object tracking with context estimation for the Toyota HSR.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``activetrack COMMAND ...``; bad input and a missing extra end in one line and exit code 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:  # one line, as the subcommands' parsers (tracker._cli) say it; no tracker import here
        print(f"activetrack: unknown command {name!r}; choose from {', '.join(SUBCOMMANDS)} (see activetrack --help)",
              file=sys.stderr)
        return 2
    module_name, _ = SUBCOMMANDS[name]
    try:
        return int(importlib.import_module(module_name).main(rest) or 0)
    except ModuleNotFoundError as err:  # on import, or when the command imports rclpy
        missing = err.name or ""
        if missing and module_name.startswith(missing):
            print(f"activetrack {name}: not built yet ({module_name} is missing)", file=sys.stderr)
        elif missing.split(".")[0] in ROS_MODULES:
            print(f"activetrack {name}: needs ROS 2 ({err}): pip install -e '.[ros]' in the activetrack folder, "
                  "or source a ROS 2 Jazzy install", file=sys.stderr)
        else:
            raise
        return 2
    except _input_errors() as err:  # bad input: one line naming what is wrong, no traceback
        print(f"activetrack {name}: {err}", file=sys.stderr)
        return 2


def _input_errors() -> tuple[type[Exception], ...]:
    """The errors that mean the user's input (a file, an option, a value) is wrong."""
    from hsr_bridge.runlog import RunLogError
    from hsr_bridge.sim.files import SimulationFileError
    from tracker.config import ConfigError
    from tracker.types import InvalidInputError

    return ConfigError, SimulationFileError, InvalidInputError, RunLogError


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
