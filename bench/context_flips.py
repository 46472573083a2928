"""How often the believed context flips between Occluded and Disappearance during a trial.

A target that left the view fast should neither read as occluded nor flip between Occluded and
Disappearance. This runs seeded trials (the evaluation's frozen trial budget) and counts, per
trial, the switches of the most likely context between those two, with the ground-truth TR.

    python bench/context_flips.py --scenario out_of_fov --method despot --seeds 0 1 2 3 4 --seconds 30
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from hsr_bridge.evaluation import run_trial
from hsr_bridge.evaluation._trial import with_budget
from tracker.config import TrackerConfig
from tracker.types import Context


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="out_of_fov")
    p.add_argument("--method", default="despot")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--seconds", type=float, default=30.0)
    args = p.parse_args(argv)
    cfg = with_budget(TrackerConfig(), "trials")
    total = 0
    tr = []
    for seed in args.seeds:
        r = run_trial(args.scenario, args.method, seed, config=cfg, duration_s=args.seconds, keep_timeline=True)
        likely = np.asarray(r.timeline["belief"]).argmax(axis=1)
        lost = likely[(likely == Context.OCCLUDED) | (likely == Context.DISAPPEARANCE)]
        switches = int(np.sum(lost[1:] != lost[:-1]))
        total += switches
        tr.append(r.metrics["tracking_ratio"])
        print(f"seed {seed}: Occluded<->Disappearance switches {switches}  TR {r.metrics['tracking_ratio']:.2f}")
    print(f"{args.scenario} {args.method}: {total} switches over {len(args.seeds)} trials, mean TR {np.mean(tr):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
