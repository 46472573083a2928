"""``activetrack metrics RUN.mcap``: the four criteria of a run, from its log alone."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Sequence

from tracker._cli import CommandParser
from tracker.metrics import Metrics, overall_metrics

from ._format import to_json
from ._reader import metrics_of_run, read_run, target_names

__all__ = ["main"]


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}{unit}"


def main(argv: Sequence[str] | None = None) -> int:
    """``activetrack metrics RUN.mcap``: recompute SR/TR/ART/FT from a run log alone (all its parts, when rotated).

    Exit status 2, with one line on stderr, for a missing file, one that is not a run log, or one with no
    cycles; a truncated log (its writer was killed) is measured up to the tear, with one warning line on
    stderr and ``"truncated": true`` in ``--json``.
    """
    parser = CommandParser(prog="activetrack metrics", description=main.__doc__)
    parser.add_argument("run", type=Path, help="run log (.mcap) written by the agent")
    parser.add_argument("--relocation-distance", type=float, default=None,
                        help="metres; default: tracker.metrics.RELOCATION_DISTANCE_M")
    parser.add_argument("--min-loss-s", type=float, default=None,
                        help="seconds; shorter losses are not loss events; default: tracker.metrics.MIN_LOSS_S")
    parser.add_argument("--json", action="store_true", help="print the metrics as JSON")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        run = read_run(args.run)
    except FileNotFoundError:
        print(f"activetrack metrics: {args.run}: no such file", file=sys.stderr)
        return 2
    except (ValueError, OSError) as err:
        print(f"activetrack metrics: {err}", file=sys.stderr)
        return 2
    if not run.snapshots:
        torn = " and truncated" if run.truncated else ""
        print(f"activetrack metrics: {args.run}: no cycles were logged (an empty{torn} run log); nothing to measure",
              file=sys.stderr)
        return 2
    if run.truncated:
        print(f"activetrack metrics: warning: {args.run} is truncated (its writer did not finish: {run.error}); "
              f"these are the metrics of the {len(run.snapshots)} cycles before the tear", file=sys.stderr)
    options = dict(relocation_distance=args.relocation_distance, min_loss_s=args.min_loss_s)
    m = metrics_of_run(run, **options)
    # Several targets: each one's criteria, and the run's over them (tracker.metrics.overall_metrics).
    per_target = {name: metrics_of_run(run, target=name, **options) for name in target_names(run)}
    if args.json:
        figures = overall_metrics({n: pm.as_dict() for n, pm in per_target.items()}) if per_target else m.as_dict()
        out = {**to_json(figures), "cycles": len(run.snapshots), "truncated": run.truncated,
               "parts": [str(p) for p in run.parts],
               **({"targets": {n: to_json(pm.as_dict()) for n, pm in per_target.items()}} if per_target else {})}
        print(json.dumps(out, indent=2, sort_keys=True))
        return 0
    for note in run.notes:
        print(f"activetrack metrics: note: {note}", file=sys.stderr)
    parts = f", {len(run.parts)} parts" if len(run.parts) > 1 else ""
    print(f"run: {args.run} ({len(run.snapshots)} cycles, {m.duration_s:.1f} s{parts}"
          f"{', truncated' if run.truncated else ''})")
    if not per_target:
        _print_criteria(m)
        return 0
    for name, pm in per_target.items():
        print(f"target {name}:")
        _print_criteria(pm)
    overall = overall_metrics({n: pm.as_dict() for n, pm in per_target.items()})
    print(f"over the {len(per_target)} targets: TR {_fmt(overall['tracking_ratio'])}, SR {_fmt(overall['success_ratio'])}, "
          f"ART {_fmt(overall['art_s'], ' s', 2)}, FT (first lost for good) {_fmt(overall['failure_time_s'], ' s', 1)}")
    return 0


def _print_criteria(m: Metrics) -> None:
    relocated = sum(e.relocated for e in m.loss_events)
    print(f"SR  success ratio     {_fmt(m.success_ratio)}  ({relocated}/{len(m.loss_events)} losses re-located)")
    for k, v in m.success_by_action.items():
        print(f"      {k:<12} {v:.3f}")
    tv = "" if m.true_visible_ratio is None else f"  (target truly visible {m.true_visible_ratio:.3f})"
    print(f"TR  tracking ratio    {_fmt(m.tracking_ratio)}{tv}")
    print(f"    believed Visible  {_fmt(m.believed_visible_ratio)}")
    print(f"ART restoring time    {_fmt(m.art_s, ' s', 2)}")
    for k, v in m.art_by_action.items():
        print(f"      {k:<12} {v:.2f} s")
    print(f"FT  failure time      {_fmt(m.failure_time_s, ' s', 1)}")
