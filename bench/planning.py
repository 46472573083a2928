"""Planning cost inside the agent: action models, search trials and decision latency per decision.

Runs a seeded headless trial with the planner's wall-clock budget (``planner.time_budget_s``, as on
the robot) and times the agent's own planning path at every decision: building the action models
(:func:`tracker.action_models.build_action_models`) and the search (:meth:`ContextPlanner.decide`),
with the trials the search fitted into the budget. Run it on two commits on the same machine, in
the same minute, to compare trials per decision.

    python bench/planning.py                       # mixed, 60 s, seed 0
    python bench/planning.py --scenario occlusion --seconds 60 --seed 1
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import tracker.context_pomdp as context_pomdp
import tracker.decision as decision
from hsr_bridge.evaluation import run_trial
from tracker.config import TrackerConfig


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="mixed")
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of the trial")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    models_s: list[float] = []
    models_cpu: list[float] = []
    decide_s: list[float] = []
    trials: list[int] = []
    build = getattr(decision, "build_action_models", None)
    if build is not None:
        def timed_build(*a, **k):
            t0, c0 = time.perf_counter(), time.process_time()
            out = build(*a, **k)
            models_s.append(time.perf_counter() - t0)
            models_cpu.append(time.process_time() - c0)
            return out
        decision.build_action_models = timed_build
    decide = context_pomdp.ContextPlanner.decide

    def timed_decide(self, inp, **k):
        t0 = time.perf_counter()
        out = decide(self, inp, **k)
        decide_s.append(time.perf_counter() - t0)
        trials.append(out.trials)
        return out
    context_pomdp.ContextPlanner.decide = timed_decide

    cfg = TrackerConfig()  # the wall-clock budget, as on the robot
    r = run_trial(args.scenario, "despot", args.seed, config=cfg, duration_s=args.seconds)
    print(f"{args.scenario} seed {args.seed}: {len(decide_s)} decisions in {r.sim_s:.0f} simulated s, "
          f"budget {cfg.planner.time_budget_s * 1e3:.0f} ms per decision (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    if models_s:
        m, c = np.array(models_s) * 1e3, np.array(models_cpu) * 1e3
        print(f"  action models  wall median {np.median(m):.1f} ms  p95 {np.percentile(m, 95):.1f} ms   "
              f"CPU median {np.median(c):.1f} ms  p95 {np.percentile(c, 95):.1f} ms")
    else:
        print("  action models  none at this commit")
    if decide_s:
        d = np.array(decide_s) * 1e3
        t = np.array(trials)
        print(f"  search         median {np.median(d):.1f} ms  p95 {np.percentile(d, 95):.1f} ms   "
              f"trials per decision mean {t.mean():.1f} median {np.median(t):.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
