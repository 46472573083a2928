"""Benchmark of the online POMDP solvers on Tag and RockSample, and the context planner's latency.

Prints the mean discounted return +/- standard error over seeded runs, trials per step, and beside
it the published AR-DESPOT figure (1 s per step, NIPS 2013 / JAIR 2017) and the reference C++
DESPOT figure measured at the same time per step (the reference C++ AdaCompNUS/despot run on this kind of 2-core machine), where one exists.

The time per step is **process CPU time of the tree search alone** (sampling the scenarios, the
root's bounds and the belief update are outside it), as in the reference's figures. The machine is
shared, so wall times and trial counts are noisy.

Examples::

    python bench/despot.py --domain tag --runs 30 --time-per-step 0.1
    python bench/despot.py --domain rocksample --n 7 --k 8 --runs 20 --time-per-step 0.1
    python bench/despot.py --domain rocksample --n 15 --k 15 --runs 10   # one map per run (seed + run)
    python bench/despot.py --domain context --runs 200                   # decision latency at default K
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from tracker.action_models import build_action_models
from tracker.config import TrackerConfig
from tracker.context_pomdp import ContextPlanner, PlanningInput
from tracker.despot import Despot, DespotOptions
from tracker.domains import RockSample, Tag
from tracker.pomcp import Pomcp, PomcpOptions
from tracker.pomdp import ModelDefaults, StateParticles
from tracker.types import CameraIntrinsics, WorldMap

PUBLISHED = {"tag": "-6.26 +/- 0.28", "rocksample(15,15)": "18.57 +/- 0.30"}
PUBLISHED_POMCP = {"tag": "-7.14 +/- 0.28", "rocksample(15,15)": "12.23 +/- 0.32"}
REFERENCE_CPP = {
    0.1: {"tag": "-6.85 +/- 0.56", "rocksample(7,8)": "19.94 +/- 0.66", "rocksample(11,11)": "20.64 +/- 0.93", "rocksample(15,15)": "17.70 +/- 1.25"},
    1.0: {"tag": "-5.10 +/- 1.13", "rocksample(7,8)": "19.51 +/- 1.38"},
}


def run_episode(model, true_state, belief: StateParticles, solver, steps: int, rng: np.random.Generator):
    s = np.array([true_state])
    total, disc, trials, wall = 0.0, 1.0, [], []
    for _ in range(steps):
        res = solver.search(belief)
        trials.append(res.trials)
        wall.append(res.elapsed_s)
        s, r, o = model.step(s, rng.random(1), res.action)
        total += disc * float(r[0])
        disc *= model.discount
        if model.is_terminal(s)[0]:
            break
        belief = belief.update(model, res.action, int(o[0]), rng)
    return total, trials, wall


def bench_domain(args) -> None:
    rng = np.random.default_rng(args.seed)
    returns, trials, walls, setup = [], [], [], []
    t_batch = time.perf_counter()
    tag = Tag() if args.domain == "tag" else None
    fixed_rs = None
    for run in range(args.runs):
        if tag is not None:
            model, name = tag, "tag"
            s0 = int(tag.sample_initial(1, rng)[0])
            belief = StateParticles(tag.initial_belief_states(s0 // 29, args.particles, rng), np.full(args.particles, 1.0 / args.particles))
        else:
            name = f"rocksample({args.n},{args.k})"
            if fixed_rs is None or (args.n, args.k) not in ((7, 8), (11, 11)):
                t0 = time.perf_counter()
                fixed_rs = RockSample(args.n, args.k, seed=args.seed + run)
                setup.append(time.perf_counter() - t0)
            model = fixed_rs
            s0 = int(model.sample_initial(1, rng)[0])
            belief = StateParticles.from_model(model, args.particles, rng)
        lam = args.regularization if args.regularization is not None else (0.01 if tag is not None else 0.0)
        if args.solver == "despot":
            opts = DespotOptions(num_scenarios=args.num_scenarios, max_depth=args.depth, regularization=lam,
                                 time_budget_s=args.time_per_step, rollout_depth=args.rollout_depth, clock="cpu")
            solver = Despot(model, opts, np.random.default_rng(args.seed * 1000 + run))
        else:
            opts = PomcpOptions(max_depth=args.depth, exploration=args.exploration, time_budget_s=args.time_per_step,
                                rollout="random", rollout_depth=args.rollout_depth, clock="cpu")
            solver = Pomcp(model, opts, np.random.default_rng(args.seed * 1000 + run))
        ret, tr, wl = run_episode(model, s0, belief, solver, args.steps, rng)
        returns.append(ret)
        trials += tr
        walls += wl
        if args.verbose:
            print(f"  run {run:3d}: return {ret:8.3f}  steps {len(tr):3d}  trials/step {np.mean(tr):6.1f}", flush=True)
    batch = time.perf_counter() - t_batch
    r = np.array(returns)
    se = r.std(ddof=1) / np.sqrt(len(r)) if len(r) > 1 else float("nan")
    closed_form = type(model).default_policy_value is not ModelDefaults.default_policy_value
    lower = "closed-form default-policy value" if closed_form and args.solver == "despot" else f"rollout_depth={args.rollout_depth}"
    knobs = f"K={args.num_scenarios} D={args.depth} lambda={lam} {lower}" if args.solver == "despot" else \
        f"D={args.depth} c={args.exploration} random rollouts, rollout_depth={args.rollout_depth}"
    print(f"domain {name}  solver {args.solver}  {knobs}  time/step={args.time_per_step}s (CPU time of the tree search)")
    print(f"  runs {len(r)}  mean discounted return {r.mean():.2f} +/- {se:.2f} (s.e.)")
    print(f"  trials/step mean {np.mean(trials):.1f}  median {np.median(trials):.0f}   search wall/step {np.mean(walls):.3f} s   batch wall {batch:.0f} s")
    if setup:
        print(f"  MDP upper-bound precomputation {np.mean(setup):.2f} s per map (outside the per-step figure)")
    pub = (PUBLISHED if args.solver == "despot" else PUBLISHED_POMCP).get(name, "-")
    ref = REFERENCE_CPP.get(args.time_per_step, {}).get(name, "-") if args.solver == "despot" else "-"
    print(f"  published ({'AR-DESPOT' if args.solver == 'despot' else 'POMCP'}, 1 s/step): {pub}   "
          f"reference C++ DESPOT at {args.time_per_step} s/step: {ref}")


def bench_context(args) -> None:
    cfg = TrackerConfig()
    if args.num_scenarios_context:
        cfg = cfg.replace(planner__num_scenarios=args.num_scenarios_context)
    rng = np.random.default_rng(args.seed)
    planner = ContextPlanner(cfg, np.random.default_rng(args.seed + 1), method=args.solver)
    world = WorldMap()
    intrinsics = CameraIntrinsics.from_fov(cfg.camera.width, cfg.camera.height)
    lat, cpu, trials, actions = [], [], [], []
    for _ in range(args.runs):
        b = rng.dirichlet(np.full(4, 0.5))
        centre = rng.uniform(-3, 3, size=3) * [1, 1, 0] + [0, 0, 0.8]
        parts = centre + rng.normal(0, 0.5, size=(cfg.particles.num_particles, 3))
        w = rng.random(len(parts))
        q, q_star = np.r_[rng.uniform(-3, 3, 2), 0, 0, 0], np.r_[rng.uniform(-3, 3, 2), 0, 0, 0]
        people = rng.uniform(-4, 4, size=(rng.integers(0, 2), 3))
        models = build_action_models(parts, w / w.sum(), q, parts.mean(axis=0), q_star=q_star, taker=people,
                                     people=np.zeros((0, 6)), static_occluders=(), intrinsics=intrinsics, config=cfg)
        inp = PlanningInput(b, parts, w, q, q_star, people, rng.random(3), world, models)
        c0 = time.process_time()
        d = planner.decide(inp)
        cpu.append(time.process_time() - c0)
        lat.append(d.elapsed_s)
        trials.append(d.trials)
        actions.append(int(d.action))
    lat = np.array(lat)
    budget = cfg.planner.time_budget_s
    print(f"context POMDP  solver {args.solver}  K={cfg.planner.num_scenarios} D={cfg.planner.max_depth} "
          f"budget {budget} s (wall clock, whole decide() call)")
    print(f"  decisions {len(lat)}  latency median {np.median(lat) * 1e3:.1f} ms  p95 {np.percentile(lat, 95) * 1e3:.1f} ms  "
          f"max {lat.max() * 1e3:.1f} ms  within budget {np.mean(lat <= budget) * 100:.1f}%")
    print(f"  CPU time per decision median {np.median(cpu) * 1e3:.1f} ms  p95 {np.percentile(cpu, 95) * 1e3:.1f} ms "
          f"(wall above minus time this process waited for a core; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"  trials/decision mean {np.mean(trials):.1f}   actions chosen (Track, Search, ActiveMove) {np.bincount(actions, minlength=3).tolist()}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--domain", choices=["tag", "rocksample", "context"], default="tag")
    p.add_argument("--n", type=int, default=7, help="RockSample grid size")
    p.add_argument("--k", type=int, default=8, help="RockSample rock count")
    p.add_argument("--solver", choices=["despot", "pomcp"], default="despot")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--time-per-step", type=float, default=0.1, help="CPU seconds of tree search per step")
    p.add_argument("--steps", type=int, default=90)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-scenarios", type=int, default=500, help="K (reference: 500)")
    p.add_argument("--depth", type=int, default=90, help="D (reference: 90)")
    p.add_argument("--regularization", type=float, default=None, help="lambda (default 0.01 Tag, 0 RockSample)")
    p.add_argument("--rollout-depth", type=int, default=10, help="default-policy steps before the blind tail value")
    p.add_argument("--particles", type=int, default=2000, help="particles of the belief between steps")
    p.add_argument("--exploration", type=float, default=10.0, help="POMCP UCB constant")
    p.add_argument("--num-scenarios-context", type=int, default=0, help="override K of the context planner (0 = config)")
    p.add_argument("--verbose", action="store_true")
    args = p.parse_args(argv)
    if args.domain == "context":
        bench_context(args)
    else:
        bench_domain(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
