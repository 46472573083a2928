"""Benchmark of the agent's cycle without planning, on frames recorded from the simulator.

First a closed-loop episode is recorded: the simulator (realistic sensing, depth images at the
configured resolution, 160x120 by default) and a ``despot`` agent at the default 2,000
particles, every frame kept together with the arguments the agent gave the particle filter
(context mixture, time step, motion context, camera pose, detection, occluders, depth image).
Then the timed runs, in this one process:

* **cycle**: a fresh agent with the same seed steps through the recorded frames (it makes the
  same decisions, so it sees the same cycles); each cycle's time minus the time spent inside
  the decision (``TrackerAgent._decide``: view selection and the planner) is the cycle without
  planning; cycles that planned count with their planning taken out. Printed as median, mean
  and 90th percentile against the goal (1.5 ms) and the 33.3 ms frame period of a 30 fps camera.
* **predict+update**: the particle filter alone (``predict``, ``keep_in_world``, ``update``) at
  2,000 and 100,000 particles on the recorded cycle inputs, against the goal (20 ms at 100,000).

CPU time of this process (numpy threads pinned to 1) and wall time. The machine is shared, so
figures are noisy; repeat with --repeat and compare ratios printed by the same run.

    python bench/cycle.py [--scenario occlusion] [--seconds 40] [--repeat 3]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

import tracker  # noqa: E402
from hsr_bridge.sim import SimulatedHSR, load_scenario, load_world  # noqa: E402
from hsr_bridge.evaluation import with_budget  # noqa: E402
from tracker.agent import TrackerAgent  # noqa: E402
from tracker.config import TrackerConfig  # noqa: E402
from tracker.motion import keep_in_world  # noqa: E402
from tracker.particles import ParticleFilter  # noqa: E402

FRAME_S = 1.0 / 30.0
GOAL_CYCLE_S = 1.5e-3
GOAL_PF_100K_S = 20e-3


def _config() -> TrackerConfig:
    """The default configuration with the evaluation's fixed trial count per decision, so that the
    replay makes the recorded run's decisions whatever the machine's speed."""
    return with_budget(TrackerConfig(), "trials")


@dataclass
class FilterCall:
    """The arguments of one cycle's predict and update."""

    context_belief: np.ndarray
    dt: float
    mctx: object
    pose: np.ndarray
    intrinsics: object
    target_point: object
    occluders: tuple
    depth: np.ndarray | None


def record(scenario: str, seconds: float, seed: int, method: str):
    """Frames of a closed-loop episode and the filter's arguments in each cycle."""
    cfg = _config()
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, cfg, seed=seed)
    agent = TrackerAgent(cfg, world=world.world_map(), seed=seed, method=method)
    calls: list[FilterCall] = []
    pending: dict = {}
    predict, update = ParticleFilter.predict, ParticleFilter.update

    def rec_predict(self, context_belief, dt, mctx):
        pending.update(context_belief=np.array(context_belief, dtype=np.float64), dt=dt, mctx=mctx)
        return predict(self, context_belief, dt, mctx)

    def rec_update(self, pose, intrinsics, *, target_point=None, occluders=(), depth=None):
        calls.append(FilterCall(pose=np.array(pose), intrinsics=intrinsics, target_point=target_point,
                                occluders=tuple(occluders), depth=depth, **pending))
        return update(self, pose, intrinsics, target_point=target_point, occluders=occluders, depth=depth)

    frames = []
    ParticleFilter.predict, ParticleFilter.update = rec_predict, rec_update
    try:
        while sim.time < seconds:
            frame = sim.observe()
            frames.append(frame)
            sim.command(agent.step(frame).command)
    finally:
        ParticleFilter.predict, ParticleFilter.update = predict, update
    return frames, calls, world.world_map()


def time_cycles(frames, world_map, seed: int, method: str) -> tuple[np.ndarray, np.ndarray, int]:
    """(cpu, wall) seconds per cycle without planning, and how many cycles planned."""
    agent = TrackerAgent(_config(), world=world_map, seed=seed, method=method)
    decide = agent._decide
    spent = [0.0, 0.0]

    def timed_decide(*args, **kwargs):
        c0, w0 = time.process_time(), time.perf_counter()
        try:
            return decide(*args, **kwargs)
        finally:
            spent[0] += time.process_time() - c0
            spent[1] += time.perf_counter() - w0

    agent._decide = timed_decide
    cpu, wall, planned = [], [], 0
    for frame in frames:
        spent[0] = spent[1] = 0.0
        c0, w0 = time.process_time(), time.perf_counter()
        agent.step(frame)
        c1, w1 = time.process_time(), time.perf_counter()
        planned += spent[1] > 0.0
        cpu.append(c1 - c0 - spent[0])
        wall.append(w1 - w0 - spent[1])
    return np.array(cpu), np.array(wall), planned


def time_filter(calls: list[FilterCall], world_map, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(cpu, wall) seconds of predict + keep_in_world + update per recorded cycle at n particles."""
    cfg = TrackerConfig().replace(particles__num_particles=n, particles__ess_threshold=n / 2)
    first = calls[0]
    start = first.target_point if first.target_point is not None else first.mctx.last_estimate
    pf = ParticleFilter(cfg, np.random.default_rng(seed), initial_mean=start, initial_cov=cfg.sensor.detection_variance)
    cpu, wall = [], []
    for c in calls:
        c0, w0 = time.process_time(), time.perf_counter()
        pf.predict(c.context_belief, c.dt, c.mctx)
        keep_in_world(pf.belief.positions, world_map, cfg.motion)
        pf.update(c.pose, c.intrinsics, target_point=c.target_point, occluders=c.occluders, depth=c.depth)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return np.array(cpu), np.array(wall)


def _ms(x: np.ndarray) -> str:
    return f"median {np.median(x) * 1e3:7.3f}  mean {np.mean(x) * 1e3:7.3f}  p90 {np.percentile(x, 90) * 1e3:7.3f} ms"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="occlusion")
    ap.add_argument("--method", default="despot")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds recorded")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--sizes", type=int, nargs="*", default=[2000, 100000], help="particle counts of predict+update")
    args = ap.parse_args(argv)
    frames, calls, world_map = record(args.scenario, args.seconds, args.seed, args.method)
    n_depth = sum(f.depth is not None for f in frames)
    n_occ = sum(bool(c.occluders) for c in calls)
    w, h = frames[0].intrinsics.width, frames[0].intrinsics.height
    print(f"code: {os.path.dirname(tracker.__file__)}")
    print(f"recorded '{args.scenario}' / {args.method} / seed {args.seed}: {len(frames)} frames {w}x{h} "
          f"({n_depth} with depth, {n_occ} with occluders in the update); one core, CPU time (wall time)")
    for _ in range(args.repeat):
        cpu, wall, planned = time_cycles(frames, world_map, args.seed, args.method)
        med = float(np.median(cpu))
        print(f"  agent cycle without planning, 2,000 particles: CPU {_ms(cpu)} | wall median {np.median(wall) * 1e3:.3f} ms"
              f"   [{planned} cycles planned, their planning left out]")
        print(f"    median / goal {GOAL_CYCLE_S * 1e3:.1f} ms = {med / GOAL_CYCLE_S:5.2f};  "
              f"median / frame period {FRAME_S * 1e3:.1f} ms = {med / FRAME_S:6.3f}")
        for n in args.sizes:
            cpu, wall = time_filter(calls, world_map, n, args.seed)
            med = float(np.median(cpu))
            goal = f";  median / goal {GOAL_PF_100K_S * 1e3:.0f} ms = {med / GOAL_PF_100K_S:5.2f}" if n == 100000 else ""
            print(f"  predict+update, {n:>7,} particles: CPU {_ms(cpu)} | wall median {np.median(wall) * 1e3:.3f} ms{goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
