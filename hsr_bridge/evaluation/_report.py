"""The evaluation report: every criterion with its interval, and the pre-registered comparisons.

``report.md`` gives, per scenario and method, each criterion of :mod:`tracker.metrics` as a mean with
its 95% bootstrap interval over trials, and the failure time as the Kaplan-Meier median, the
restricted mean up to the cap (RMST) and the share of trials that never failed. Then the primary
comparisons, fixed before any trial ran (:data:`PRIMARY_COMPARISONS`): despot against table, greedy
and passive on ``mixed`` and ``occlusion``, on the ground-truth TR and the FT restricted mean, each
a paired difference over the shared seeds with its 95% interval, Holm-corrected over the family,
with the smallest difference it could detect, and a verdict in words. Everything else is
exploratory. ``trials.csv`` and ``trials.json`` hold every trial; two figures follow the paper's
fig. 6 (one trial's time analysis) and fig. 8 (success ratio by action).
"""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from ._stats import (
    CONFIDENCE,
    Interval,
    bootstrap_interval,
    holm,
    km_median,
    minimum_detectable_difference,
    paired_difference,
    restricted_mean,
)
from ._sweep import PRIMARY_METHODS, PRIMARY_SCENARIOS, SweepHeader
from ._trial import TIMING_COLUMNS, TrialResult

__all__ = ["PAPER", "PRIMARY_COMPARISONS", "FAMILY_ALPHA", "write_report", "compare_reports"]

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
"""The paper's figures on the real HSR (20 trials; its table "Four Criteria results", section 4.3):
(mean, standard deviation)."""

PRIMARY_COMPARISONS = tuple(
    (scenario, "despot", other, criterion)
    for scenario in PRIMARY_SCENARIOS for other in PRIMARY_METHODS if other != "despot"
    for criterion in ("tracking_ratio", "ft_rmst")
)
"""The pre-registered family: (scenario, method, baseline, criterion), despot minus each baseline."""

FAMILY_ALPHA = 1.0 - CONFIDENCE
"""Family-wise error rate of the primary comparisons (Holm)."""

MEAN_CRITERIA = (
    ("tracking_ratio", "TR (ground truth)"),
    ("believed_visible_ratio", "believed-Visible ratio"),
    ("true_visible_ratio", "true-visible ratio"),
    ("success_ratio", "SR per loss"),
    ("success_ratio_per_trial", "SR per trial"),
    ("art_s", "ART (s)"),
    ("num_loss_events", "loss events"),
    ("num_glimpses", "glimpses"),
    ("sr_track", "SR Track"),
    ("sr_active_move", "SR ActiveMove"),
    ("sr_search", "SR Search"),
    ("art_track_s", "ART Track (s)"),
    ("art_active_move_s", "ART ActiveMove (s)"),
    ("art_search_s", "ART Search (s)"),
)
"""Criteria reported as a mean over trials with a bootstrap interval (trials without a value are left out)."""


def _ft(results: list[TrialResult]) -> tuple[np.ndarray, np.ndarray]:
    durations = np.array([r.metrics["duration_s"] for r in results], dtype=np.float64)
    failures = np.array([np.nan if r.metrics["failure_time_s"] is None else r.metrics["failure_time_s"] for r in results])
    return durations, failures


def _cap(results: list[TrialResult]) -> float:
    """The restricted mean's horizon for these trials (one method's, or two methods' together): the
    shortest observed duration of a trial that never failed (the cap), or, when every trial failed,
    the longest failure time (the restricted mean is then the mean failure time)."""
    d, f = _ft(results)
    censored = d[~np.isfinite(f)]
    return float(censored.min()) if len(censored) else float(np.nanmax(f))


def _rmst_rows(rows: np.ndarray, cap: float) -> float:
    return restricted_mean(rows[:, 0], rows[:, 1], cap)


def _fmt(iv: Interval | None, digits: int = 2) -> str:
    if iv is None:
        return "–"
    return f"{iv.estimate:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}] (n={iv.n})"


def _ft_cells(results: list[TrialResult]) -> tuple[str, str, str]:
    if not results:
        return "–", "–", "–"
    d, f = _ft(results)
    cap = _cap(results)
    rows = np.column_stack([d, f])
    rmst = bootstrap_interval(np.arange(len(rows)), statistic=lambda i: _rmst_rows(rows[i.astype(int)], cap))
    median = km_median(d, f)
    never = float(np.mean(~np.isfinite(f)))
    horizon = f"up to {cap:.0f} s" if never > 0 else "(every trial failed: the mean failure time)"
    return (f"{median:.0f}" if math.isfinite(median) else f"> {cap:.0f} (not reached)",
            f"{_fmt(rmst, 0)} {horizon}", f"{never:.2f} ({int(np.sum(~np.isfinite(f)))}/{len(f)})")


def _paired(results: list[TrialResult], scenario: str, a: str, b: str, criterion: str, seed: int) -> tuple[Interval, float] | None:
    """despot-minus-baseline on the shared seeds, with the standard deviation of the per-seed differences."""
    ra = {r.seed: r for r in results if r.scenario == scenario and r.method == a}
    rb = {r.seed: r for r in results if r.scenario == scenario and r.method == b}
    seeds = sorted(set(ra) & set(rb))
    if criterion == "ft_rmst":
        if len(seeds) < 2:
            return None
        pa, pb = (np.column_stack(_ft([r[s] for s in seeds])) for r in (ra, rb))
        cap = _cap([ra[s] for s in seeds] + [rb[s] for s in seeds])  # one horizon for both methods
        iv = paired_difference(pa, pb, statistic=lambda x, y: _rmst_rows(x, cap) - _rmst_rows(y, cap), seed=seed)
        per_seed = np.minimum(np.nan_to_num(pa[:, 1], nan=cap), cap) - np.minimum(np.nan_to_num(pb[:, 1], nan=cap), cap)
        return iv, float(np.std(per_seed, ddof=1))
    seeds = [s for s in seeds if ra[s].metrics.get(criterion) is not None and rb[s].metrics.get(criterion) is not None]
    if len(seeds) < 2:
        return None
    xa = np.array([ra[s].metrics[criterion] for s in seeds], dtype=np.float64)
    xb = np.array([rb[s].metrics[criterion] for s in seeds], dtype=np.float64)
    return paired_difference(xa, xb, seed=seed), float(np.std(xa - xb, ddof=1))


_LABEL = {"tracking_ratio": "TR", "ft_rmst": "FT restricted mean (s)"}


def _primary_lines(results: list[TrialResult]) -> list[str]:
    found = []
    for k, (scenario, a, b, criterion) in enumerate(PRIMARY_COMPARISONS):
        res = _paired(results, scenario, a, b, criterion, seed=k)
        if res is not None:
            found.append(((scenario, a, b, criterion), res))
    lines = ["## Primary comparisons (pre-registered)", "",
             f"Despot minus each baseline on the same seeds: paired bootstrap, {CONFIDENCE:.0%} intervals; p-values "
             f"Holm-corrected over the {len(PRIMARY_COMPARISONS)} comparisons of the family (alpha {FAMILY_ALPHA:g}); "
             f"'detectable' is the smallest true difference the comparison would find with 80% power at "
             f"alpha / {len(PRIMARY_COMPARISONS)}.", ""]
    if not found:
        return lines + ["No comparison has paired trials yet.", ""]
    adjusted = holm([iv.p_value for _, (iv, _) in found])
    lines += ["| scenario | comparison | criterion | difference [95% interval] | pairs | Holm p | detectable | verdict |",
              "|---|---|---|---|---|---|---|---|"]
    digits = {"tracking_ratio": 3, "ft_rmst": 0}
    for ((scenario, a, b, criterion), (iv, sd)), p in zip(found, adjusted):
        dg = digits[criterion]
        if sd == 0.0:  # every pair alike (e.g. no trial of either method failed before the cap)
            detectable, verdict = "–", "uninformative: no pair differs"
        else:
            mdd = minimum_detectable_difference(sd, iv.n, alpha=FAMILY_ALPHA / len(PRIMARY_COMPARISONS))
            detectable = f"{mdd:.{dg}f}"
            verdict = f"{a} {'better' if iv.estimate > 0 else 'worse'}" if p < FAMILY_ALPHA else "no difference shown"
        lines.append(f"| {scenario} | {a} - {b} | {_LABEL[criterion]} | {_fmt(iv, dg).rsplit(' (n=', 1)[0]} | {iv.n} | "
                     f"{p:.3g} | {detectable} | {verdict} |")
    lines.append("")
    held = [f"{a} {'beats' if iv.estimate > 0 else 'is worse than'} {b} on {_LABEL[c]} in {s} by {abs(iv.estimate):.3g}"
            for ((s, a, b, c), (iv, _)), p in zip(found, adjusted) if p < FAMILY_ALPHA]
    lines.append("In words: " + ("; ".join(held) + "." if held else
                                 "no primary difference holds after the correction.") +
                 " Every other comparison is not shown to differ at this sample size; see 'detectable' for how large a "
                 "difference could have been missed.")
    return lines + [""]


def _exploratory_lines(results: list[TrialResult], scenarios: list[str], methods: list[str]) -> list[str]:
    lines = ["## Exploratory comparisons", "",
             "Paired differences with 95% intervals, not corrected for multiplicity: hypotheses for the next "
             "experiment, not conclusions.", "",
             "| scenario | comparison | TR difference | FT restricted-mean difference (s) | pairs |", "|---|---|---|---|---|"]
    pairs = [("oracle-context", "despot"), ("despot", "pomcp")]
    pairs += [("despot", m) for m in ("table", "greedy", "passive", "despot-turns")]
    k = 100
    for scenario in scenarios:
        for a, b in pairs:
            if a not in methods or b not in methods or (scenario in PRIMARY_SCENARIOS and a == "despot" and b in PRIMARY_METHODS):
                continue
            tr = _paired(results, scenario, a, b, "tracking_ratio", seed=k)
            ft = _paired(results, scenario, a, b, "ft_rmst", seed=k + 1)
            k += 2
            if tr is None and ft is None:
                continue
            n = (tr or ft)[0].n
            lines.append(f"| {scenario} | {a} - {b} | {_fmt(tr[0] if tr else None, 3).rsplit(' (n=', 1)[0]} | "
                         f"{_fmt(ft[0] if ft else None, 0).rsplit(' (n=', 1)[0]} | {n} |")
    lines.append("")
    lines.append("oracle-context - despot is what imperfect context estimation costs (positive: the oracle does better).")
    return lines + [""]


def _multi_target_lines(results: list[TrialResult], scenarios: list[str], methods: list[str]) -> list[str]:
    """Per-target TR and SR of the scenarios with several targets (their overall rows are above)."""
    multi = [sc for sc in scenarios if any(r.targets for r in results if r.scenario == sc)]
    if not multi:
        return []
    lines = ["## Several targets", "",
             "Each target scored on its own (the same criteria); the scenario tables above give the trial's figures over "
             "its targets (FT: the first target lost for good; TR, SR per loss and ART: the mean over the targets; see the "
             "README). Cells: mean [95% bootstrap interval] (trials).", ""]
    for scenario in multi:
        cell = {m: [r for r in results if r.scenario == scenario and r.method == m and r.targets] for m in methods}
        present = [m for m in methods if cell[m]]
        names = list(dict.fromkeys(n for m in present for r in cell[m] for n in r.targets))
        lines += [f"### {scenario}", "", "| target | criterion | " + " | ".join(present) + " |", "|---|---|" + "---|" * len(present)]
        for name in names:
            for key, label in (("tracking_ratio", "TR"), ("success_ratio", "SR per loss"), ("failure_time_s", "FT (s, failed trials)")):
                cells = [_fmt(bootstrap_interval([r.targets.get(name, {}).get(key) for r in cell[m]])) for m in present]
                lines.append(f"| {name} | {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _paper_lines() -> list[str]:
    lines = ["## The paper's figures (real HSR, 20 trials, section 4.3)", "", "| criterion | mean ± sd |", "|---|---|"]
    for key, (mean, sd) in PAPER.items():
        lines.append(f"| {key} | {mean:g}" + (f" ± {sd:g}" if sd is not None else "") + " |")
    return lines + ["", "The paper's TR is the believed-Visible ratio and its FT a mean; the criteria here are stricter "
                    "(see the README), so the two are not the same measurement.", ""]


def write_report(results: list[TrialResult], out: Path, *, command: str, preset_name: str,
                 headers: list[SweepHeader], wall_s: float | None = None, sections: Sequence[list[str]] = ()) -> Path:
    """Write report.md, trials.csv, trials.json and the figures into ``out``; ``sections`` (markdown lines
    each) go after the comparisons."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scenarios = list(dict.fromkeys(r.scenario for r in results))
    methods = list(dict.fromkeys(r.method for r in results))
    rows = [r.row() for r in results]
    keys = list(dict.fromkeys(k for row in rows for k in row))
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    (out / "trials.json").write_text(json.dumps([{**row, "loss_events": r.events} for row, r in zip(rows, results)], indent=1))

    commits = sorted({h.commit for h in headers})
    h = headers[0] if headers else None
    total_sim = sum(r.sim_s for r in results)
    total_wall = sum(r.wall_s for r in results)
    lines = [
        "# activetrack evaluation report",
        "",
        f"Produced by `{command}` (preset `{preset_name}`), {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        "",
        f"- code: commit {', '.join(commits) if commits else 'unknown'}" + (" (built over several commits)" if len(commits) > 1 else ""),
        f"- configuration hash: {', '.join(dict.fromkeys(x.config_hash for x in headers)) if h else 'unknown'}; sensing profile: {h.sensing if h else 'unknown'}; "
        f"planner budget: {h.budget if h else 'unknown'}" + (" (a fixed trial count per decision: rows do not depend on the machine)"
                                                              if h and h.budget == 'trials' else ""),
        f"- trials: {len(results)}; simulated {total_sim:.0f} s in {total_wall:.0f} s of trial wall time "
        f"(real-time factor {total_sim / max(total_wall, 1e-9):.1f}x per process)"
        + (f"; sweep wall time {wall_s / 3600:.2f} h" if wall_s else ""),
        "",
        "Criteria as defined in the README (Evaluation). Cells: mean [95% bootstrap interval] (trials with a value). "
        "FT: Kaplan-Meier median, restricted mean up to the cap with its interval, share of trials that never failed.",
        "",
    ]
    for scenario in scenarios:
        cell = {m: [r for r in results if r.scenario == scenario and r.method == m] for m in methods}
        present = [m for m in methods if cell[m]]
        lines += [f"## {scenario}", "", "| criterion | " + " | ".join(present) + " |", "|---|" + "---|" * len(present)]
        for key, label in MEAN_CRITERIA:
            cells = [_fmt(bootstrap_interval([r.metrics.get(key) for r in cell[m]])) for m in present]
            if any(c != "–" for c in cells):
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
        ft = [_ft_cells(cell[m]) for m in present]
        for i, label in enumerate(("FT median (s)", "FT restricted mean (s)", "never failed")):
            lines.append(f"| {label} | " + " | ".join(c[i] for c in ft) + " |")
        lines.append("")
    lines += _primary_lines(results)
    lines += _exploratory_lines(results, scenarios, methods)
    lines += _multi_target_lines(results, scenarios, methods)
    for section in sections:
        lines += section
    lines += _paper_lines()
    lines += ["![time analysis](time_analysis.png)", "", "![success ratio by action](success_by_action.png)", ""]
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
    from ..palette import CONTEXT_COLORS, CONTEXT_NAMES  # the dashboard's colours of the contexts
    for i, (name, col) in enumerate(zip(CONTEXT_NAMES, CONTEXT_COLORS)):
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
