"""Compare two evaluation report folders row by row (timing columns aside).

A pure refactor or speed-up must give the same rows for the same seeds. Run the same evaluation
before and after the change (the default ``--budget trials`` makes rows reproducible) and compare::

    git stash && activetrack eval --workers 2 --out reports/before && git stash pop
    activetrack eval --workers 2 --out reports/after
    python bench/compare_reports.py reports/before reports/after

Prints each differing cell (scenario/method/seed: column a != b) and exits 1 if any differ,
0 if every row is identical.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hsr_bridge.evaluation import compare_reports


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("before", type=Path, help="report folder (holds trials.json)")
    parser.add_argument("after", type=Path, help="report folder to compare with it")
    args = parser.parse_args(argv)
    for folder in (args.before, args.after):
        if not (folder / "trials.json").is_file():
            print(f"compare_reports: {folder} holds no trials.json (not an evaluation report folder)", file=sys.stderr)
            return 2
    diffs = compare_reports(args.before, args.after)
    for line in diffs:
        print(line)
    n = len({line.split(":")[0] for line in diffs})
    print(f"{n} rows differ" if diffs else "all rows identical (timing columns aside)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
