"""Benchmark of the online POMDP solvers on Tag and RockSample, and the context planner's latency.

For each domain it prints the mean discounted return +/- standard error over seeded runs, trials
per step, and beside it the reference C++ DESPOT figure measured at the same time per step, the
difference with its combined standard error sqrt(se_ours^2 + se_ref^2) and a verdict: **win**
(at least the reference's mean), **parity** (short of it by at most one combined s.e.) or
**shortfall** (more than one combined s.e. short). Trials per step are printed to explain a
result, not to decide it: they depend on the machine's load and on how deep a trial goes.

The time per step is **process CPU time of the tree search alone** (sampling the scenarios, the
root's bounds and the belief update are outside it), as in the reference's figures. The machine is
shared, so wall times and trial counts are noisy; the CPU-time budget keeps the search's share.

Reference figures (``REFERENCE_CPP``; from ``shared/reference/anchors.md``): the reference C++
AdaCompNUS/despot with its own Tag and RockSample examples, run on this kind of machine (2 cores,
one run at a time), K = 500 scenarios, depth D = 90, discount 0.95, lambda (pruning constant) 0.01
for Tag and 0 for RockSample, xi = 0.95, 90 steps per run, 0.1 s of tree-search CPU time per step
(about 0.13 s of wall time per step), with the examples' default bounds (for Tag, per the
reference's ``base_tag.cpp``: the mode-state MDP action as default policy, the shortest-path
upper bound). The reference's numbers of runs and batch wall times:

====================  ====  =====================  =============================================
domain                runs  mean +/- s.e.          notes
====================  ====  =====================  =============================================
Tag                   100   -6.85 +/- 0.56         batch 190 s, about 26 trials per step
RockSample(7,8)       100   19.94 +/- 0.66         fixed layout; batch 361 s, about 49 trials/step
RockSample(11,11)     50    20.64 +/- 0.93         fixed layout; batch 283 s
RockSample(15,15)     50    17.14 +/- 0.93         rocks placed at random from the seed: pooled
                                                   over three maps (15.1 to 17.7 per map; one map
                                                   alone, 30 runs: 17.70 +/- 1.25); about 25
                                                   trials per step
====================  ====  =====================  =============================================

At 1 s per step the reference gave Tag -5.10 +/- 1.13 (30 runs) and RockSample(7,8) 19.51 +/- 1.38
(40 runs over two seeds). The published AR-DESPOT figures (NIPS 2013 table, 1 s per step) are Tag
-6.26 +/- 0.28 and RockSample(15,15) 18.57 +/- 0.30 (POMCP: -7.14 +/- 0.28 and 12.23 +/- 0.32).

Our models: Tag's upper bound is the exact MDP value (the reference's Tag default is the weaker
shortest-path bound) and its default policy the reference's mode-state MDP action; RockSample's
upper bound is the exact MDP value and its default policy has a closed-form value.
Our RockSample(15,15) places its rocks from ``seed + run``, one map per run, and is compared with
the pooled reference; RockSample's MDP upper bound is computed once per map, outside the per-step
figure (printed apart). Default-policy rollouts go to the full depth D, as the reference's;
``--rollout-depth N`` truncates them after N steps with the model's blind tail value instead.

Examples::

    python bench/despot.py --domain all                                  # the four, the issue's run counts
    python bench/despot.py --domain all --runs 10                        # fewer runs, for development
    python bench/despot.py --domain tag --runs 30 --time-per-step 0.1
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

PUBLISHED = {"tag": (-6.26, 0.28), "rocksample(15,15)": (18.57, 0.30)}
PUBLISHED_POMCP = {"tag": (-7.14, 0.28), "rocksample(15,15)": (12.23, 0.32)}
REFERENCE_CPP = {
    0.1: {"tag": (-6.85, 0.56), "rocksample(7,8)": (19.94, 0.66), "rocksample(11,11)": (20.64, 0.93),
          "rocksample(15,15)": (17.14, 0.93)},
    1.0: {"tag": (-5.10, 1.13), "rocksample(7,8)": (19.51, 1.38)},
}
"""(mean, standard error) of the reference C++ DESPOT per time per step; provenance in the module docstring."""

ISSUE_RUNS = {"tag": 100, "rocksample(7,8)": 100, "rocksample(11,11)": 50, "rocksample(15,15)": 50}
"""Runs per domain of the comparison (``--domain all`` without ``--runs``)."""

ALL_DOMAINS = (("tag", 0, 0), ("rocksample", 7, 8), ("rocksample", 11, 11), ("rocksample", 15, 15))


def verdict(mean: float, se: float, ref_mean: float, ref_se: float) -> tuple[float, float, str]:
    """(difference, combined s.e., verdict): win if at least the reference, parity if short by at most one combined s.e."""
    diff = mean - ref_mean
    combined = float(np.hypot(se, ref_se))
    if diff >= 0:
        return diff, combined, "win"
    return diff, combined, "parity" if -diff <= combined else "shortfall"


def _fmt(figure: tuple[float, float] | None) -> str:
    return "-" if figure is None else f"{figure[0]:.2f} +/- {figure[1]:.2f}"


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


def bench_domain(args) -> dict:
    """Run one domain (``args.domain``, ``args.n``, ``args.k``); print and return its figures."""
    rng = np.random.default_rng(args.seed)
    returns, trials, walls, setup = [], [], [], []
    t_batch = time.perf_counter()
    tag = Tag() if args.domain == "tag" else None
    name = "tag" if tag is not None else f"rocksample({args.n},{args.k})"
    runs = args.runs if args.runs is not None else ISSUE_RUNS.get(name, 20)
    rollout_depth = args.rollout_depth or None
    fixed_rs = None
    for run in range(runs):
        if tag is not None:
            model = tag
            s0 = int(tag.sample_initial(1, rng)[0])
            belief = StateParticles(tag.initial_belief_states(s0 // 29, args.particles, rng), np.full(args.particles, 1.0 / args.particles))
        else:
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
                                 time_budget_s=args.time_per_step, rollout_depth=rollout_depth, clock="cpu")
            solver = Despot(model, opts, np.random.default_rng(args.seed * 1000 + run))
        else:
            opts = PomcpOptions(max_depth=args.depth, exploration=args.exploration, time_budget_s=args.time_per_step,
                                rollout="random", rollout_depth=rollout_depth, clock="cpu")
            solver = Pomcp(model, opts, np.random.default_rng(args.seed * 1000 + run))
        ret, tr, wl = run_episode(model, s0, belief, solver, args.steps, rng)
        returns.append(ret)
        trials += tr
        walls += wl
        if args.verbose:
            print(f"  run {run:3d}: return {ret:8.3f}  steps {len(tr):3d}  trials/step {np.mean(tr):6.1f}", flush=True)
    batch = time.perf_counter() - t_batch
    r = np.array(returns)
    se = float(r.std(ddof=1) / np.sqrt(len(r))) if len(r) > 1 else float("nan")
    closed_form = type(model).default_policy_value is not ModelDefaults.default_policy_value
    if closed_form and args.solver == "despot":
        lower = "closed-form default-policy value"
    else:
        lower = "full-depth rollouts" if rollout_depth is None else f"rollout_depth={rollout_depth} + blind tail"
    knobs = f"K={args.num_scenarios} D={args.depth} lambda={lam} {lower}" if args.solver == "despot" else \
        f"D={args.depth} c={args.exploration} random rollouts, {lower}"
    print(f"domain {name}  solver {args.solver}  {knobs}  time/step={args.time_per_step}s (CPU time of the tree search)")
    print(f"  runs {len(r)}  mean discounted return {r.mean():.2f} +/- {se:.2f} (s.e.)")
    print(f"  trials/step mean {np.mean(trials):.1f}  median {np.median(trials):.0f}   search wall/step {np.mean(walls):.3f} s   "
          f"batch wall {batch:.0f} s   load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if setup:
        print(f"  MDP upper-bound precomputation {np.mean(setup):.2f} s per map (outside the per-step figure)")
    pub = (PUBLISHED if args.solver == "despot" else PUBLISHED_POMCP).get(name)
    ref = REFERENCE_CPP.get(args.time_per_step, {}).get(name) if args.solver == "despot" else None
    print(f"  published ({'AR-DESPOT' if args.solver == 'despot' else 'POMCP'}, 1 s/step): {_fmt(pub)}")
    out = {"domain": name, "runs": len(r), "mean": float(r.mean()), "se": se, "trials": float(np.mean(trials)), "ref": ref}
    if ref is None:
        print(f"  reference C++ DESPOT at {args.time_per_step} s/step: none recorded")
    else:
        diff, combined, word = verdict(float(r.mean()), se, *ref)
        out.update(diff=diff, combined=combined, verdict=word)
        print(f"  reference C++ DESPOT at {args.time_per_step} s/step: {_fmt(ref)}   difference {diff:+.2f} "
              f"(combined s.e. {combined:.2f})   verdict: {word}")
    sys.stdout.flush()
    return out


def bench_all(args) -> None:
    """The four domains in turn, then one summary table."""
    rows = []
    for domain, n, k in ALL_DOMAINS:
        rows.append(bench_domain(argparse.Namespace(**{**vars(args), "domain": domain, "n": n, "k": k})))
        print()
    print(f"{'domain':<20} {'runs':>4} {'ours':>16} {'trials/step':>11} {'reference':>16} {'diff':>7} {'comb. s.e.':>10}  verdict")
    for row in rows:
        ref = row["ref"]
        tail = f"{_fmt(ref):>16} {row['diff']:+7.2f} {row['combined']:10.2f}  {row['verdict']}" if ref else f"{'-':>16}"
        print(f"{row['domain']:<20} {row['runs']:>4} {_fmt((row['mean'], row['se'])):>16} {row['trials']:11.1f} {tail}")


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
    p.add_argument("--domain", choices=["all", "tag", "rocksample", "context"], default="tag",
                   help="all: Tag, RockSample(7,8), (11,11), (15,15) with the issue's run counts")
    p.add_argument("--n", type=int, default=7, help="RockSample grid size")
    p.add_argument("--k", type=int, default=8, help="RockSample rock count")
    p.add_argument("--solver", choices=["despot", "pomcp"], default="despot")
    p.add_argument("--runs", type=int, default=None, help="runs per domain (default: 100 Tag and RS(7,8), 50 RS(11,11) and RS(15,15); 200 context)")
    p.add_argument("--time-per-step", type=float, default=0.1, help="CPU seconds of tree search per step")
    p.add_argument("--steps", type=int, default=90)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-scenarios", type=int, default=500, help="K (reference: 500)")
    p.add_argument("--depth", type=int, default=90, help="D (reference: 90)")
    p.add_argument("--regularization", type=float, default=None, help="lambda (default 0.01 Tag, 0 RockSample)")
    p.add_argument("--rollout-depth", type=int, default=0,
                   help="default-policy steps before the blind tail value (0: to the full depth D, as the reference)")
    p.add_argument("--particles", type=int, default=2000, help="particles of the belief between steps")
    p.add_argument("--exploration", type=float, default=10.0, help="POMCP UCB constant")
    p.add_argument("--num-scenarios-context", type=int, default=0, help="override K of the context planner (0 = config)")
    p.add_argument("--verbose", action="store_true")
    args = p.parse_args(argv)
    if args.domain == "context":
        args.runs = 200 if args.runs is None else args.runs
        bench_context(args)
    elif args.domain == "all":
        bench_all(args)
    else:
        bench_domain(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
