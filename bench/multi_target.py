"""Benchmark of several targets: the agent's cycle with three targets against one, and search trials per decision.

A closed-loop episode of ``three_targets`` (realistic sensing, 160x120 depth, 2,000 particles per
target, the evaluation's fixed trial count per decision) is recorded; then, in this one process,
the same frames are stepped by

* a three-target agent (bottle, mug, can: every frame updates three filters and three context
  beliefs, and the choice of the target to serve builds each target's action models at the
  replanning points), and
* three one-target agents, each tracking one of the targets alone (the other targets' detections
  are objects to it),

each cycle timed without the decision (``TrackerAgent._decide``: view selection and the planner;
the target choice stays in). The goal of #17: the three-target cycle within 3x the one-target one,
the one-target cycle being the mean over the three targets of the median cycle tracking that target
alone (what a target costs depends on its state: the bottle stays in view, the can is hidden behind
the crate and the mug carried off, so the occluders' work falls on them; the bottle-only ratio is
printed too).
Then the planner at the robot's wall-clock budget (``planner.time_budget_s``, 0.2 s): every
decision of a three-target episode is captured (the planner's input and the time the view
selection before it took, which the budget also covers) and searched again, in this process, by
the three-target agent's planner and by a one-target agent's planner, alternately first, each at
the wall-clock budget; the goal is a three-target mean of search trials per decision at least 80%
of the one-target mean on the same states. (Comparing two closed-loop episodes instead compares
decisions taken in different states: a trial's depth, hence the trials in 0.2 s, depends on the
state.) Ratios are printed from one run; the machine is shared, so repeat with --repeat and read
the ratios.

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


def capture_decisions(config: TrackerConfig, seconds: float, seed: int) -> list[tuple[object, float]]:
    """Each planner input of a closed-loop episode at the wall-clock budget, with the seconds of the
    decision spent before the search (the view selection)."""
    _, _, world = _configs("wall")
    captured: list[tuple[object, float]] = []
    decide = context_pomdp.ContextPlanner.decide

    def capturing(self, inp, *, started_at=None):
        captured.append((inp, 0.0 if started_at is None else time.perf_counter() - started_at))
        return decide(self, inp, started_at=started_at)

    context_pomdp.ContextPlanner.decide = capturing
    try:
        sim = SimulatedHSR(world, load_scenario(SCENARIO), config, seed=seed)
        agent = TrackerAgent(config, world=world.world_map(), seed=seed)
        while sim.time < seconds:
            sim.command(agent.step(sim.observe()).command)
    finally:
        context_pomdp.ContextPlanner.decide = decide
    return captured


def paired_trials(decisions: list[tuple[object, float]], three: TrackerConfig, one: TrackerConfig,
                  seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Search trials of each captured decision by a three-target and a one-target agent's planner,
    each at the wall-clock budget, alternately first."""
    planners = [context_pomdp.ContextPlanner(cfg, np.random.default_rng(seed)) for cfg in (three, one)]
    trials = np.zeros((2, len(decisions)))
    for k, (inp, before_s) in enumerate(decisions):
        for which in ((0, 1) if k % 2 == 0 else (1, 0)):
            trials[which, k] = planners[which].decide(inp, started_at=time.perf_counter() - before_s).trials
    return trials[0], trials[1]


def _ms(x: np.ndarray) -> str:
    return f"median {np.median(x) * 1e3:6.2f}  mean {np.mean(x) * 1e3:6.2f}  p90 {np.percentile(x, 90) * 1e3:6.2f} ms"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated seconds recorded")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args(argv)
    frames, world_map = record(args.seconds, args.seed)
    three, _, _ = _configs("trials")
    print(f"recorded '{SCENARIO}' / despot / seed {args.seed}: {len(frames)} frames; one core, CPU time; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for _ in range(args.repeat):
        c3 = time_cycles(three, frames, world_map, args.seed)
        print(f"  cycle without the decision, 3 targets:    {_ms(c3)}")
        alone = {}
        for name in three.targets.names:
            alone[name] = time_cycles(three.replace(targets__names=[name]), frames, world_map, args.seed)
            print(f"  cycle without the decision, {name + ' alone:':13s} {_ms(alone[name])}")
        mean_one = float(np.mean([np.median(c) for c in alone.values()]))
        first = three.targets.names[0]
        print(f"    median ratio 3 / 1 = {np.median(c3) / mean_one:.2f} against the mean one-target median "
              f"(goal <= {GOAL_CYCLE_RATIO:g}); {np.median(c3) / np.median(alone[first]):.2f} against the {first} alone")
    w3, w1, _ = _configs("wall")
    decisions = capture_decisions(w3, args.seconds, args.seed)
    for _ in range(args.repeat):
        t3, t1 = paired_trials(decisions, w3, w1, args.seed)
        share = float(np.mean(t3) / np.mean(t1)) if len(t1) and np.mean(t1) > 0 else float("nan")
        print(f"  search trials per decision at {w3.planner.time_budget_s * 1e3:.0f} ms, the same {len(t3)} decisions: "
              f"3-target planner mean {np.mean(t3):.1f}, 1-target planner mean {np.mean(t1):.1f}; "
              f"share {share:.2f} (goal >= {GOAL_TRIALS_SHARE:g})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
