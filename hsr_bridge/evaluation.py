"""``activetrack eval``: seeded trials of scenarios x methods in the simulator, and their report.

Each trial runs one scenario with one decision method and one seed, headless and as fast as the
CPU allows, and scores it with :mod:`tracker.metrics` from the agent's own cycles plus the
simulator's ground truth. The report folder holds ``report.md`` (mean, standard deviation and 95%
interval of every criterion per scenario and method, the paper's table beside it), ``trials.csv`` and
``trials.json`` (every trial), ``time_analysis.png`` (the paper's fig. 6 for one trial) and
``success_by_action.png`` (box plots like fig. 8).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import numpy as np

from tracker.agent import TrackerAgent
from tracker.config import TrackerConfig
from tracker.decision import METHODS
from tracker.metrics import CycleRecord, compute_metrics

from .sim import SimulatedHSR, load_scenario, load_world

__all__ = ["TrialResult", "run_trial", "run_evaluation", "write_report", "compare_reports", "with_budget", "Budget",
           "PRESETS", "main"]

SCENARIOS = ("occlusion", "disappearance", "out_of_fov", "mixed")

# Real HSR, 20 trials (paper table "Four Criteria results" and section 4.3).
PAPER = {
    "success_ratio": (0.82, 0.097),
    "tracking_ratio": (0.71, 0.096),
    "art_s": (10.22, 7.9),
    "failure_time_s": (232.0, 44.2),
    "art_track_s": (2.0, None),
    "art_active_move_s": (12.15, 3.95),
    "art_search_s": (16.5, 7.8),
    "sr_track": (0.88, None),
    "sr_search": (0.74, None),
}


Budget = Literal["trials", "wall"]
"""How the planner's decisions are bounded in an evaluation: ``trials``, the frozen count
``planner.evaluation_trials`` per decision (reproducible rows, the default); ``wall``, the robot's
real-time budget ``planner.time_budget_s`` (for latency studies; rows then depend on the machine)."""

TIMING_COLUMNS = ("wall_s", "real_time_factor")
"""Columns of a trial row that measure the machine, not the tracker; every other column is a
function of the code, the configuration, the scenario and the seed."""


def with_budget(config: TrackerConfig, budget: Budget) -> TrackerConfig:
    """The configuration an evaluation runs: a fixed trial count per decision, or the wall budget.

    A ``planner.max_trials`` already set in the configuration is kept under ``trials``.
    """
    if budget == "wall":
        return config.replace(planner__max_trials=0)
    if budget == "trials":
        return config if config.planner.max_trials > 0 else config.replace(planner__max_trials=config.planner.evaluation_trials)
    raise ValueError(f"evaluation budget must be 'trials' or 'wall', got {budget!r}")


@dataclass(frozen=True)
class Preset:
    """How many trials of what, and for how long."""

    trials: int
    scenarios: tuple[str, ...] = SCENARIOS
    methods: tuple[str, ...] = METHODS
    duration_s: float | None = None
    """Override of the scenarios' durations (None keeps each file's)."""
    mixed_duration_s: float | None = None
    """Override of the mixed scenario's duration (failure-time runs are long)."""
    mixed_trials: int | None = None
    """Trials of the mixed scenario (None: ``trials``)."""


PRESETS = {
    "quick": Preset(trials=1, methods=("despot", "passive"), duration_s=20.0, mixed_duration_s=20.0),
    "default": Preset(trials=8, mixed_duration_s=300.0, mixed_trials=3),
    "full": Preset(trials=100, mixed_trials=20),
}


@dataclass
class TrialResult:
    """One trial: its identity, its metrics and (optionally) its time series for plotting."""

    scenario: str
    method: str
    seed: int
    metrics: dict
    wall_s: float
    sim_s: float
    events: list[dict] = field(default_factory=list)
    timeline: dict | None = None

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


def run_trial(
    scenario: str,
    method: str,
    seed: int,
    *,
    config: TrackerConfig | None = None,
    duration_s: float | None = None,
    keep_timeline: bool = False,
) -> TrialResult:
    """Run one seeded trial headless and score it.

    The trial ends at the scenario's duration or when the agent declares failure (Irrecoverable).
    """
    config = config or TrackerConfig()
    scen = load_scenario(scenario)
    world = load_world(scen.world)
    sim = SimulatedHSR(world, scen, config, seed=seed)
    agent = TrackerAgent(config, world=world.world_map(), seed=seed, method=method)  # type: ignore[arg-type]
    duration = duration_s if duration_s is not None else scen.duration_s
    records: list[CycleRecord] = []
    timeline: dict[str, list] = {"t": [], "distance": [], "true_distance": [], "belief": [], "action": [], "detected": []}
    wall0 = time.perf_counter()
    t0 = None
    while True:
        frame = sim.observe()
        snap = agent.step(frame)
        sim.command(snap.command)
        gt = sim.ground_truth()
        t0 = frame.t if t0 is None else t0
        record = CycleRecord.from_snapshot(snap, gt)
        records.append(record)
        if keep_timeline:
            cam = np.array([frame.q.x, frame.q.y])
            timeline["t"].append(frame.t - t0)
            timeline["distance"].append(float(np.hypot(*(snap.estimate[:2] - cam))))
            timeline["true_distance"].append(float(np.hypot(*(np.asarray(gt.target_position)[:2] - cam))))
            timeline["belief"].append(snap.context_belief.tolist())
            timeline["action"].append(-1 if snap.action is None else int(snap.action))
            timeline["detected"].append(record.target_detected)
        if snap.failed or frame.t - t0 >= duration:
            break
    wall = time.perf_counter() - wall0
    m = compute_metrics(records, relocation_distance=config.agent.relocation_distance)
    return TrialResult(
        scenario=scenario,
        method=method,
        seed=seed,
        metrics=m.as_dict(),
        wall_s=wall,
        sim_s=records[-1].t - records[0].t if records else 0.0,
        events=[{"start_t": e.start_t, "end_t": e.end_t, "relocated": e.relocated, "action": e.action} for e in m.loss_events],
        timeline=timeline if keep_timeline else None,
    )


def _trial_job(args: tuple) -> TrialResult:
    scenario, method, seed, config_dict, duration, keep = args
    config = TrackerConfig.from_dict(config_dict)
    return run_trial(scenario, method, seed, config=config, duration_s=duration, keep_timeline=keep)


def run_evaluation(
    preset: Preset,
    *,
    config: TrackerConfig | None = None,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    budget: Budget = "trials",
) -> list[TrialResult]:
    """All trials of a preset; in ``workers`` processes when > 1.

    With ``budget="trials"`` (see :data:`Budget`) the same seeds give the same rows, timing
    columns aside, whatever the number of workers and the machine's load.
    """
    config = with_budget(config or TrackerConfig(), budget)
    jobs = []
    for scenario in preset.scenarios:
        duration = preset.mixed_duration_s if scenario == "mixed" and preset.mixed_duration_s else preset.duration_s
        trials = preset.mixed_trials if scenario == "mixed" and preset.mixed_trials else preset.trials
        for method in preset.methods:
            for k in range(trials):
                keep = k == 0 and method == preset.methods[0]
                jobs.append((scenario, method, seed + k, config.to_dict(), duration, keep))
    results: list[TrialResult] = []
    t0 = time.perf_counter()

    def tick(r: TrialResult) -> None:
        results.append(r)
        if progress:
            n, total = len(results), len(jobs)
            bar = "#" * int(30 * n / total)
            el = time.perf_counter() - t0
            eta = el / n * (total - n)
            print(f"\r[{bar:<30}] {n}/{total}  {r.scenario}/{r.method} seed {r.seed}  elapsed {el:.0f}s eta {eta:.0f}s",
                  end="", file=sys.stderr, flush=True)

    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_trial_job, j) for j in jobs]
            for f in as_completed(futures):
                tick(f.result())
    else:
        for j in jobs:
            tick(_trial_job(j))
    if progress:
        print(file=sys.stderr)
    order = {(j[0], j[1], j[2]): i for i, j in enumerate(jobs)}
    results.sort(key=lambda r: order[(r.scenario, r.method, r.seed)])
    return results


def _summary(values: Sequence[float | None]) -> tuple[float, float, float, float, int] | None:
    """mean, sd, 95% interval (normal approximation of the mean) and the count, ignoring None."""
    v = np.array([x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))], dtype=float)
    if len(v) == 0:
        return None
    mean = float(v.mean())
    sd = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    half = 1.96 * sd / math.sqrt(len(v)) if len(v) > 1 else 0.0
    return mean, sd, mean - half, mean + half, len(v)


REPORT_METRICS = (
    ("success_ratio", "SR"),
    ("tracking_ratio", "TR (believed)"),
    ("true_visible_ratio", "true-visible ratio"),
    ("art_s", "ART (s)"),
    ("failure_time_s", "FT (s)"),
    ("sr_track", "SR Track"),
    ("sr_active_move", "SR ActiveMove"),
    ("sr_search", "SR Search"),
    ("art_track_s", "ART Track (s)"),
    ("art_active_move_s", "ART ActiveMove (s)"),
    ("art_search_s", "ART Search (s)"),
)


def _fmt(s) -> str:
    if s is None:
        return "–"
    mean, sd, lo, hi, n = s
    return f"{mean:.2f} ± {sd:.2f} [{lo:.2f}, {hi:.2f}] (n={n})"


def write_report(results: list[TrialResult], out: Path, *, command: str, preset_name: str,
                 config: TrackerConfig | None = None, budget: Budget = "trials") -> Path:
    """Write report.md, trials.csv, trials.json and the plots into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    scenarios = list(dict.fromkeys(r.scenario for r in results))
    methods = list(dict.fromkeys(r.method for r in results))
    rows = [{"scenario": r.scenario, "method": r.method, "seed": r.seed, "wall_s": round(r.wall_s, 3),
             "sim_s": round(r.sim_s, 3), "real_time_factor": round(r.real_time_factor, 2), **r.metrics} for r in results]
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (out / "trials.json").write_text(json.dumps([{**row, "loss_events": r.events} for row, r in zip(rows, results)], indent=1))

    lines = [
        "# activetrack evaluation report",
        "",
        f"Produced by `{command}` (preset `{preset_name}`), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        "Simulated HSR (built-in simulator), one seed per trial; criteria as defined in the README "
        "(Evaluation). Cells: mean ± standard deviation [95% interval of the mean] (number of trials with a value).",
        "",
        _budget_line(with_budget(config or TrackerConfig(), budget), budget),
        "",
    ]
    total_wall = sum(r.wall_s for r in results)
    total_sim = sum(r.sim_s for r in results)
    lines += [f"Trials: {len(results)}; simulated {total_sim:.0f} s in {total_wall:.0f} s of CPU-bound wall time "
              f"(headless real-time factor {total_sim / max(total_wall, 1e-9):.1f}x per process).", ""]
    for scenario in scenarios:
        lines += [f"## {scenario}", "", "| criterion | " + " | ".join(methods) + " | paper (real HSR) |",
                  "|---|" + "---|" * len(methods) + "---|"]
        for key, label in REPORT_METRICS:
            cells = [_fmt(_summary([r.metrics.get(key) for r in results if r.scenario == scenario and r.method == m])) for m in methods]
            if all(c == "–" for c in cells):
                continue
            paper = PAPER.get(key)
            ptxt = "–" if paper is None else (f"{paper[0]:g}" + (f" ± {paper[1]:g}" if paper[1] is not None else ""))
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {ptxt} |")
        lines.append("")
    lines += _comparison_lines(results, scenarios)
    lines += ["", "![time analysis](time_analysis.png)", "", "![success ratio by action](success_by_action.png)", ""]
    (out / "report.md").write_text("\n".join(lines))
    _plot_time_analysis(results, out / "time_analysis.png")
    _plot_success_by_action(results, out / "success_by_action.png")
    return out / "report.md"


def compare_reports(a: Path, b: Path) -> list[str]:
    """Row-by-row differences between two report folders' ``trials.json``, timing columns aside.

    Rows are matched by (scenario, method, seed); a row in one folder only is a difference too.
    Returns one line per difference (empty when the folders agree exactly).
    """

    def rows(folder: Path) -> dict[tuple, dict]:
        data = json.loads((Path(folder) / "trials.json").read_text())
        return {(r["scenario"], r["method"], r["seed"]): {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in data}

    ra, rb = rows(a), rows(b)
    out = [f"{'/'.join(map(str, key))}: only in {a if key in ra else b}" for key in sorted(set(ra) ^ set(rb))]
    for key in sorted(set(ra) & set(rb)):
        x, y = ra[key], rb[key]
        for col in sorted(set(x) | set(y), key=str):
            if x.get(col, "missing") != y.get(col, "missing"):
                out.append(f"{'/'.join(map(str, key))}: {col} {x.get(col, 'missing')!r} != {y.get(col, 'missing')!r}")
    return out


def _budget_line(config: TrackerConfig, budget: Budget) -> str:
    pc = config.planner
    if budget == "wall":
        return (f"Planner budget: {pc.time_budget_s:g} s of wall time per decision (`--budget wall`): "
                "rows depend on this machine and its load.")
    return (f"Planner budget: {pc.max_trials} trials per decision (`--budget trials`): the same seeds give "
            "the same rows on any machine, timing columns aside.")


def _comparison_lines(results: list[TrialResult], scenarios: list[str]) -> list[str]:
    """The paper's method against the passive baseline on SR and ART."""
    lines = ["## despot against passive", ""]
    for scenario in scenarios:
        d = [r for r in results if r.scenario == scenario and r.method == "despot"]
        p = [r for r in results if r.scenario == scenario and r.method == "passive"]
        if not d or not p:
            continue
        parts = []
        for key, label in (("success_ratio", "SR"), ("art_s", "ART")):
            sd, sp = _summary([r.metrics.get(key) for r in d]), _summary([r.metrics.get(key) for r in p])
            if sd is None or sp is None:
                parts.append(f"{label}: despot {_fmt(sd)}, passive {_fmt(sp)}")
            else:
                parts.append(f"{label}: despot {sd[0]:.2f} vs passive {sp[0]:.2f} (difference {sd[0] - sp[0]:+.2f})")
        lines.append(f"- {scenario}: " + "; ".join(parts))
    return lines


def _plot_time_analysis(results: list[TrialResult], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = next((r for r in results if r.timeline and r.scenario != "mixed"), None) or next((r for r in results if r.timeline), None)
    if chosen is None:
        return
    tl = chosen.timeline
    t = np.array(tl["t"])
    fig, ax = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    ax[0].plot(t, tl["distance"], label="estimated")
    ax[0].plot(t, tl["true_distance"], "--", label="true", alpha=0.7)
    ax[0].set_ylabel("distance to target (m)")
    ax[0].legend(loc="upper right")
    b = np.array(tl["belief"])
    for i, (name, col) in enumerate(zip(("Visible", "Occluded", "Disappearance", "Irrecoverable"), ("tab:red", "tab:blue", "tab:green", "tab:gray"))):
        ax[1].plot(t, b[:, i], color=col, label=name)
    ax[1].set_ylabel("b(context)")
    ax[1].legend(loc="upper right", fontsize=8, ncol=4)
    ax[2].step(t, tl["action"], where="post")
    ax[2].set_yticks([-1, 0, 1, 2], ["none", "Track", "Search", "ActiveMove"])
    ax[2].set_xlabel("time (s)")
    fig.suptitle(f"time analysis: {chosen.scenario}, {chosen.method}, seed {chosen.seed}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_success_by_action(results: list[TrialResult], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(r.method for r in results))
    actions = ("track", "active_move", "search")
    fig, axes = plt.subplots(1, len(methods), figsize=(3.2 * len(methods), 3.2), sharey=True, squeeze=False)
    for ax, m in zip(axes[0], methods):
        data = [[r.metrics[f"sr_{a}"] for r in results if r.method == m and r.metrics.get(f"sr_{a}") is not None] for a in actions]
        ax.boxplot([d if d else [np.nan] for d in data], tick_labels=["Track", "ActiveMove", "Search"])
        ax.set_title(m)
        ax.set_ylim(-0.05, 1.05)
    axes[0][0].set_ylabel("success ratio per trial")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="activetrack eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="default")
    parser.add_argument("--quick", action="store_true", help="the CI preset (under a minute)")
    parser.add_argument("--scenarios", nargs="+", help=f"subset of {SCENARIOS}")
    parser.add_argument("--methods", nargs="+", choices=METHODS)
    parser.add_argument("--trials", type=int, help="trials per scenario and method")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first trial; trial k uses seed + k")
    parser.add_argument("--workers", type=int, default=1, help="parallel processes")
    parser.add_argument("--budget", choices=("trials", "wall"), default="trials",
                        help="planner budget per decision: 'trials' (planner.evaluation_trials, reproducible; default) "
                             "or 'wall' (planner.time_budget_s of wall time, as on the robot)")
    parser.add_argument("--config", help="TOML configuration file")
    parser.add_argument("--out", default="reports/eval", help="report folder")
    args = parser.parse_args(argv)
    name = "quick" if args.quick else args.preset
    preset = PRESETS[name]
    if args.scenarios or args.methods or args.trials:
        preset = Preset(
            trials=args.trials or preset.trials,
            scenarios=tuple(args.scenarios or preset.scenarios),
            methods=tuple(args.methods or preset.methods),
            duration_s=preset.duration_s,
            mixed_duration_s=preset.mixed_duration_s,
            mixed_trials=args.trials or preset.mixed_trials,
        )
    config = TrackerConfig.load(args.config) if args.config else TrackerConfig()
    results = run_evaluation(preset, config=config, seed=args.seed, workers=max(1, args.workers), budget=args.budget)
    command = "activetrack eval " + " ".join(argv if argv is not None else sys.argv[2:])
    report = write_report(results, Path(args.out), command=command.strip(), preset_name=name, config=config,
                          budget=args.budget)
    print(report.read_text())
    print(f"report written to {report.parent}{os.sep}")
    return 0
