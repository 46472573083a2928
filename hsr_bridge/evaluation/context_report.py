"""Does the learned context belief help end to end? despot with Bayes, learned and oracle context.

The learned belief is a configuration (``context.estimator = "learned"``), not a decision method,
so its trials come from a sweep of their own (``activetrack eval --context learned``) whose
configuration hash differs from the Bayes sweep's. This report pairs the two on their shared
seeds: the learned sweep's ``despot`` rows become ``despot-learned`` beside the Bayes sweep's
``despot`` and ``oracle-context`` rows, and the usual report (criteria with intervals) is written
for the three, followed by:

* learned - bayes and oracle - bayes, paired over seeds, on TR, SR per loss, ART and the FT
  restricted mean, each with its 95% bootstrap interval;
* the share of the oracle's advantage that the learned belief recovers,
  (learned - bayes) / (oracle - bayes), with a paired bootstrap interval over seeds (the seeds
  resampled together for the three methods), reported only where the oracle - bayes interval
  shows the oracle better (elsewhere there is no advantage to recover and the ratio is noise).

Example::

    activetrack eval --scenarios mixed people_open_space --methods despot oracle-context --trials 40 --out /tmp/bayes
    activetrack eval --scenarios mixed people_open_space --methods despot --trials 40 --context learned --out /tmp/learned
    python -m hsr_bridge.evaluation.context_report --bayes /tmp/bayes --learned /tmp/learned --out docs/results/context
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Callable

import numpy as np

from ._report import _cap, _ft, _fmt, _rmst_rows, write_report
from ._stats import BOOTSTRAP_RESAMPLES, CONFIDENCE, Interval, _rng, holm, paired_difference
from ._sweep import load_shards
from ._trial import TrialResult

__all__ = ["LEARNED_METHOD", "context_lines", "main"]

LEARNED_METHOD = "despot-learned"
"""The label of the learned sweep's despot rows in this report."""

BAYES, ORACLE = "despot", "oracle-context"

CRITERIA = (("tracking_ratio", "TR", 3, +1), ("success_ratio", "SR per loss", 2, +1), ("art_s", "ART (s)", 1, -1),
            ("ft_rmst", "FT restricted mean (s)", 0, +1))
"""(metric, label, digits, +1 where higher is better or -1 where lower is) of the paired comparisons;
``ft_rmst`` is the restricted mean of FT up to the cap shared by the methods compared."""


def _per_seed(results: list[TrialResult], scenario: str, method: str) -> dict[int, TrialResult]:
    return {r.seed: r for r in results if r.scenario == scenario and r.method == method}


def _statistic(criterion: str, cap: float) -> Callable[[np.ndarray], float]:
    """The criterion over a set of one method's per-seed rows (the ``_rows`` arrays below)."""
    if criterion == "ft_rmst":
        return lambda rows: _rmst_rows(rows, cap)
    return lambda rows: float(np.mean(rows[:, 0]))


def _rows(cell: dict[int, TrialResult], seeds: list[int], criterion: str) -> np.ndarray:
    """(n, 2) per seed: (duration, failure time) for FT, (value, unused) otherwise."""
    picked = [cell[s] for s in seeds]
    if criterion == "ft_rmst":
        return np.column_stack(_ft(picked))
    return np.array([[r.metrics[criterion], 0.0] for r in picked], dtype=np.float64)


def _shared_seeds(cells: list[dict[int, TrialResult]], criterion: str) -> list[int]:
    seeds = sorted(set.intersection(*(set(c) for c in cells)))
    if criterion == "ft_rmst":
        return seeds
    return [s for s in seeds if all(c[s].metrics.get(criterion) is not None for c in cells)]


def recovered_share(bayes: np.ndarray, learned: np.ndarray, oracle: np.ndarray,
                    statistic: Callable[[np.ndarray], float], *, seed: int = 0) -> Interval:
    """(f(learned) - f(bayes)) / (f(oracle) - f(bayes)) with a percentile bootstrap over seeds.

    The three arrays hold the same seeds in the same rows; a resample draws seeds, so the pairing of
    the three methods is kept. Resamples where the oracle's advantage vanishes (a zero denominator)
    are dropped from the interval.
    """
    def share(i: np.ndarray) -> float:
        gain = statistic(oracle[i]) - statistic(bayes[i])
        return (statistic(learned[i]) - statistic(bayes[i])) / gain if gain != 0.0 else np.nan

    n = len(bayes)
    est = share(np.arange(n))
    idx = _rng(seed).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    boot = np.array([share(i) for i in idx])
    boot = boot[np.isfinite(boot)]
    q = (1.0 - CONFIDENCE) / 2
    if not len(boot):
        return Interval(est, np.nan, np.nan, n)
    return Interval(est, float(np.quantile(boot, q)), float(np.quantile(boot, 1 - q)), n)


def context_lines(results: list[TrialResult]) -> list[str]:
    """The report section: paired differences to despot with Bayes, and the recovered share."""
    lines = ["## Learned context: end to end", "",
             f"despot with the learned belief ({LEARNED_METHOD}) and with the true context ({ORACLE}), each minus despot "
             f"with the Bayes belief ({BAYES}), paired over shared seeds: {CONFIDENCE:.0%} bootstrap intervals; the "
             "learned - bayes p-values Holm-corrected over the rows of this table. Recovered share: (learned - bayes) / "
             "(oracle - bayes), shown where the oracle - bayes interval shows the oracle better.", "",
             "| scenario | criterion | learned - bayes | Holm p | oracle - bayes | recovered share | pairs |",
             "|---|---|---|---|---|---|---|"]
    rows: list[tuple[str, float]] = []
    k = 0
    for scenario in dict.fromkeys(r.scenario for r in results):
        cells = [_per_seed(results, scenario, m) for m in (BAYES, LEARNED_METHOD, ORACLE)]
        if not all(cells):
            continue
        for criterion, label, digits, better in CRITERIA:
            seeds = _shared_seeds(cells, criterion)
            if len(seeds) < 2:
                continue
            bayes, learned, oracle = (_rows(c, seeds, criterion) for c in cells)
            cap = _cap([c[s] for c in cells for s in seeds]) if criterion == "ft_rmst" else 0.0
            f = _statistic(criterion, cap)
            diff = lambda x, y: f(x) - f(y)  # noqa: E731
            lb = paired_difference(learned, bayes, statistic=diff, seed=k)
            ob = paired_difference(oracle, bayes, statistic=diff, seed=k + 1)
            share = "– (no oracle advantage shown)"
            if (ob.low > 0.0) if better > 0 else (ob.high < 0.0):  # the oracle is better: a gain to recover
                share = _fmt(recovered_share(bayes, learned, oracle, f, seed=k + 2), 2).rsplit(" (n=", 1)[0]
            k += 3
            rows.append((f"| {scenario} | {label} | {_fmt(lb, digits).rsplit(' (n=', 1)[0]} | {{p}} | "
                         f"{_fmt(ob, digits).rsplit(' (n=', 1)[0]} | {share} | {len(seeds)} |", lb.p_value))
    adjusted = holm([p for _, p in rows]) if rows else []
    lines += [row.format(p=f"{p:.3g}") for (row, _), p in zip(rows, adjusted)]
    return lines + ["", "Positive differences favour the first method, except ART (s), where lower is better.", ""]


def main(argv: list[str] | None = None) -> int:
    """``python -m hsr_bridge.evaluation.context_report --bayes DIR --learned DIR --out DIR``."""
    parser = argparse.ArgumentParser(prog="python -m hsr_bridge.evaluation.context_report",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--bayes", type=Path, required=True, help="eval folder with despot and oracle-context (Bayes belief)")
    parser.add_argument("--learned", type=Path, required=True, help="eval folder of despot run with --context learned")
    parser.add_argument("--out", type=Path, required=True, help="report folder to write")
    args = parser.parse_args(argv)
    b_headers, b_results = load_shards(args.bayes)
    l_headers, l_results = load_shards(args.learned)
    for folder, results in ((args.bayes, b_results), (args.learned, l_results)):
        if not results:
            print(f"context_report: {folder} holds no shards (an activetrack eval --out folder)", file=sys.stderr)
            return 2
    learned = [dataclasses.replace(r, method=LEARNED_METHOD) for r in l_results if r.method == BAYES]
    results = [r for r in b_results if r.method in (BAYES, ORACLE)] + learned
    command = " ".join(["python -m hsr_bridge.evaluation.context_report", *(argv if argv is not None else sys.argv[1:])])
    path = write_report(results, args.out, command=command, preset_name="context", headers=b_headers + l_headers,
                        sections=[context_lines(results)])
    print(f"report written to {path}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
