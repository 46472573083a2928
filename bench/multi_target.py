"""Benchmark of several targets: the agent's cycle with three targets against one, and search trials per decision.

A closed-loop episode of ``three_targets`` (realistic sensing, 160x120 depth, 2,000 particles per
target, the evaluation's fixed trial count per decision) is recorded; then, in this one process,
the same frames are stepped by

* a three-target agent (bottle, mug, can: every frame updates three filters and three context
  beliefs, and the choice of the target to serve builds each target's action models at the
  replanning points), and
* a one-target agent that tracks the bottle only (the other targets' detections are objects to it),

each cycle timed without the decision (``TrackerAgent._decide``: view selection and the planner;
the target choice stays in). The goal of #17: the three-target cycle within 3x the one-target one.
Then the planner at the robot's wall-clock budget (``planner.time_budget_s``, 0.2 s): the search
trials per decision in a three-target and a one-target episode of the same seed, against the goal
of at least 80% of the one-target figure. Ratios are printed from one run; the machine is shared,
so repeat with --repeat and read the ratios.

    python bench/multi_target.py [--seconds 30] [--repeat 2]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hsr_bridge.evaluation import with_budget  # noqa: E402
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world, track_world_targets  # noqa: E402
from tracker import context_pomdp  # noqa: E402
from tracker.agent import TrackerAgent  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402

SCENARIO = "three_targets"
GOAL_CYCLE_RATIO = 3.0
GOAL_TRIALS_SHARE = 0.8


def _configs(budget: str) -> tuple[TrackerConfig, TrackerConfig, list]:
    world = load_world(load_scenario(SCENARIO).world)
    base = with_budget(TrackerConfig(), budget) if budget == "trials" else TrackerConfig()
    three = track_world_targets(base, world)
    return three, three.replace(targets__names=[three.targets.names[0]]), world


def record(seconds: float, seed: int) -> tuple[list, object]:
    three, _, world = _configs("trials")
    sim = SimulatedHSR(world, load_scenario(SCENARIO), three, seed=seed)
    agent = TrackerAgent(three, world=world.world_map(), seed=seed)
    frames = []
    while sim.time < seconds:
        frame = sim.observe()
        frames.append(frame)
        sim.command(agent.step(frame).command)
    return frames, world.world_map()


def time_cycles(config: TrackerConfig, frames: list, world_map, seed: int) -> np.ndarray:
    """CPU seconds per cycle, the decision's time left out."""
    agent = TrackerAgent(config, world=world_map, seed=seed)
    decide, spent = agent._decide, [0.0]

    def timed_decide(*args, **kwargs):
        c0 = time.process_time()
        try:
            return decide(*args, **kwargs)
        finally:
            spent[0] += time.process_time() - c0

    agent._decide = timed_decide
    cpu = []
    for frame in frames:
        spent[0] = 0.0
        c0 = time.process_time()
        agent.step(frame)
        cpu.append(time.process_time() - c0 - spent[0])
    return np.array(cpu)


def trials_per_decision(config: TrackerConfig, seconds: float, seed: int) -> np.ndarray:
    """Search trials of each decision in a closed-loop episode at the wall-clock budget."""
    _, _, world = _configs("wall")
    trials: list[int] = []
    decide = context_pomdp.ContextPlanner.decide

    def counted(self, inp, **kwargs):
        out = decide(self, inp, **kwargs)
        trials.append(out.trials)
        return out

    context_pomdp.ContextPlanner.decide = counted
    try:
        sim = SimulatedHSR(world, load_scenario(SCENARIO), config, seed=seed)
        agent = TrackerAgent(config, world=world.world_map(), seed=seed)
        while sim.time < seconds:
            sim.command(agent.step(sim.observe()).command)
    finally:
        context_pomdp.ContextPlanner.decide = decide
    return np.array(trials)


def _ms(x: np.ndarray) -> str:
    return f"median {np.median(x) * 1e3:6.2f}  mean {np.mean(x) * 1e3:6.2f}  p90 {np.percentile(x, 90) * 1e3:6.2f} ms"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds recorded")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    frames, world_map = record(args.seconds, args.seed)
    three, one, _ = _configs("trials")
    print(f"recorded '{SCENARIO}' / despot / seed {args.seed}: {len(frames)} frames; one core, CPU time; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for _ in range(args.repeat):
        c3 = time_cycles(three, frames, world_map, args.seed)
        c1 = time_cycles(one, frames, world_map, args.seed)
        ratio = float(np.median(c3) / np.median(c1))
        print(f"  cycle without the decision, 3 targets: {_ms(c3)}")
        print(f"  cycle without the decision, 1 target:  {_ms(c1)}")
        print(f"    median ratio 3 / 1 = {ratio:.2f} (goal <= {GOAL_CYCLE_RATIO:g})")
    w3, w1, _ = _configs("wall")
    for _ in range(args.repeat):
        t3 = trials_per_decision(w3, args.seconds, args.seed)
        t1 = trials_per_decision(w1, args.seconds, args.seed)
        share = float(np.mean(t3) / np.mean(t1)) if len(t1) and len(t3) else float("nan")
        print(f"  search trials per decision at {w3.planner.time_budget_s * 1e3:.0f} ms: 3 targets mean {np.mean(t3):.1f} "
              f"({len(t3)} decisions), 1 target mean {np.mean(t1):.1f} ({len(t1)} decisions); "
              f"share {share:.2f} (goal >= {GOAL_TRIALS_SHARE:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
