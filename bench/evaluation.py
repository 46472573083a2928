"""Headless evaluation speed: simulated seconds per CPU second of a trial, with and without the search.

Runs seeded trials of one scenario and method with the evaluation's frozen trial count per
decision (``--budget trials``, as ``activetrack eval`` runs them: the rows do not depend on the
machine's speed, so two commits run the same trials) and prints, per trial and over all of them,
the real-time factor (simulated s / CPU s of this process), the share of the CPU time spent in the
planner's search (``ContextPlanner.decide``) and the factor the trial would reach without it. Run it
on two commits back to back to compare the same trials (the script needs only the public API):

    python bench/evaluation.py                                  # despot on mixed, seeds 0-3
    PYTHONPATH=/path/to/other/checkout python bench/evaluation.py --seeds 0 1

One core (numpy's threads pinned to 1); the machine is shared, so figures are noisy: compare the
two commits' figures from the same minute.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import tracker  # noqa: E402
import tracker.context_pomdp as context_pomdp  # noqa: E402
from hsr_bridge.evaluation import run_trial, with_budget  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402

GOAL_FACTOR = 40.0
"""Issue #16: headless evaluation at 40x real time per process (despot on mixed)."""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="mixed")
    p.add_argument("--method", default="despot")
    p.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3])
    p.add_argument("--seconds", type=float, default=None, help="cap on each trial's simulated seconds (default: the scenario's)")
    args = p.parse_args(argv)

    search = [0.0]
    decide = context_pomdp.ContextPlanner.decide

    def timed_decide(self, inp, **k):
        c0 = time.process_time()
        try:
            return decide(self, inp, **k)
        finally:
            search[0] += time.process_time() - c0

    context_pomdp.ContextPlanner.decide = timed_decide
    cfg = with_budget(TrackerConfig(), "trials")
    print(f"code: {os.path.dirname(tracker.__file__)}; {args.method} on {args.scenario}, "
          f"{cfg.planner.max_trials} search trials per decision (the evaluation's frozen count); one core, CPU time")
    total_sim = total_cpu = total_search = 0.0
    for seed in args.seeds:
        search[0] = 0.0
        c0 = time.process_time()
        r = run_trial(args.scenario, args.method, seed, config=cfg, duration_s=args.seconds)
        cpu = time.process_time() - c0
        total_sim, total_cpu, total_search = total_sim + r.sim_s, total_cpu + cpu, total_search + search[0]
        print(f"  seed {seed}: {r.sim_s:6.1f} simulated s in {cpu:6.2f} CPU s: {r.sim_s / cpu:5.1f}x real time; "
              f"search {search[0] / cpu:4.0%} of it; without the search {r.sim_s / max(cpu - search[0], 1e-9):5.1f}x "
              f"(tracking ratio {r.metrics.get('tracking_ratio')})")
    rest = max(total_cpu - total_search, 1e-9)
    print(f"all {len(args.seeds)} trials: {total_sim:.1f} simulated s in {total_cpu:.2f} CPU s: {total_sim / total_cpu:.1f}x real time "
          f"(ratio to the goal of {GOAL_FACTOR:.0f}x: {total_sim / total_cpu / GOAL_FACTOR:.2f}); search {total_search / total_cpu:.0%} "
          f"of the CPU time; without the search {total_sim / rest:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
