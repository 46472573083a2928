"""Statistics of the evaluation report: intervals, paired differences, survival, multiple tests.

Every interval is a percentile bootstrap over trials (seeded, so a report is reproducible); paired
comparisons resample the shared seeds, so two methods are compared on the same situations. Failure
times are right-censored at a trial's duration: they are summarised by the Kaplan-Meier median and
the restricted mean survival time (RMST) up to the cap, never by a mean over the failed trials alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import Callable, Sequence

import numpy as np

__all__ = [
    "CONFIDENCE",
    "BOOTSTRAP_RESAMPLES",
    "POWER",
    "Interval",
    "bootstrap_interval",
    "paired_difference",
    "kaplan_meier",
    "km_median",
    "restricted_mean",
    "holm",
    "minimum_detectable_difference",
]

CONFIDENCE = 0.95
"""Level of every interval in the report."""

BOOTSTRAP_RESAMPLES = 4000
"""Bootstrap resamples per interval (percentile method)."""

POWER = 0.8
"""Power at which the smallest detectable difference of a comparison is stated."""


@dataclass(frozen=True)
class Interval:
    """An estimate with its interval.

    Attributes:
        estimate: the statistic on the observed trials.
        low: lower end of the ``CONFIDENCE`` interval.
        high: upper end.
        n: trials (or pairs) it rests on.
        p_value: two-sided bootstrap p-value of "no difference" (paired comparisons only).
    """

    estimate: float
    low: float
    high: float
    n: int
    p_value: float | None = None


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))


def bootstrap_interval(values: Sequence[float], *, statistic: Callable[[np.ndarray], float] = np.mean,
                       seed: int = 0) -> Interval | None:
    """Percentile bootstrap interval of a statistic of independent trials; None without data."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return None
    est = float(statistic(v))
    if len(v) == 1:
        return Interval(est, est, est, 1)
    idx = _rng(seed).integers(0, len(v), size=(BOOTSTRAP_RESAMPLES, len(v)))
    boot = np.array([statistic(v[i]) for i in idx]) if statistic is not np.mean else v[idx].mean(axis=1)
    a = (1.0 - CONFIDENCE) / 2
    return Interval(est, float(np.quantile(boot, a)), float(np.quantile(boot, 1 - a)), len(v))


def paired_difference(a: np.ndarray, b: np.ndarray, *, statistic: Callable[[np.ndarray, np.ndarray], float] | None = None,
                      seed: int = 0) -> Interval:
    """Paired bootstrap of statistic(a) - statistic(b) over shared seeds (rows of ``a`` and ``b`` pair up).

    Args:
        a: (n, ...) per-seed data of the first method (e.g. its TR per seed, or (duration, FT) rows).
        b: (n, ...) of the second, the same seeds in the same order.
        statistic: ``f(a_rows, b_rows) -> difference`` for a resample of the seeds; by default the
            mean of a - b (both 1-d).
        seed: the bootstrap's seed.

    Returns:
        The difference with its interval and a two-sided p-value (twice the smaller share of
        resampled differences on either side of zero, with the +1 correction).
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) != len(b) or len(a) == 0:
        raise ValueError(f"paired difference: need the same seeds for both methods, got {len(a)} and {len(b)}")
    stat = statistic or (lambda x, y: float(np.mean(x - y)))
    est = float(stat(a, b))
    idx = _rng(seed).integers(0, len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))
    boot = np.array([stat(a[i], b[i]) for i in idx])
    q = (1.0 - CONFIDENCE) / 2
    below = (np.count_nonzero(boot <= 0.0) + 1) / (len(boot) + 1)
    above = (np.count_nonzero(boot >= 0.0) + 1) / (len(boot) + 1)
    return Interval(est, float(np.quantile(boot, q)), float(np.quantile(boot, 1 - q)), len(a), min(1.0, 2 * min(below, above)))


def kaplan_meier(durations: np.ndarray, failure_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kaplan-Meier survival curve of right-censored failure times.

    Args:
        durations: (n,) how long each trial was observed (its censoring time when it never failed).
        failure_times: (n,) the failure time, NaN for a trial that never failed.

    Returns:
        (times, survival): the distinct failure times, ascending, and S(t) just after each.
    """
    d = np.asarray(durations, dtype=np.float64)
    f = np.asarray(failure_times, dtype=np.float64)
    failed = np.isfinite(f)
    t_obs = np.sort(np.where(failed, f, d))
    times, events = np.unique(f[failed], return_counts=True)
    at_risk = len(t_obs) - np.searchsorted(t_obs, times, side="left")
    return times, np.cumprod(1.0 - events / at_risk)


def km_median(durations: np.ndarray, failure_times: np.ndarray) -> float:
    """Kaplan-Meier median failure time: the first time S(t) <= 1/2; inf when S never gets there."""
    times, surv = kaplan_meier(durations, failure_times)
    below = np.nonzero(surv <= 0.5)[0]
    return float(times[below[0]]) if len(below) else math.inf


def restricted_mean(durations: np.ndarray, failure_times: np.ndarray, cap: float) -> float:
    """RMST: the area under the Kaplan-Meier curve from 0 to ``cap`` (the mean failure time with
    every trial's failure time truncated at the cap)."""
    times, surv = kaplan_meier(durations, failure_times)
    edges = np.concatenate([[0.0], times[times < cap], [cap]])
    levels = np.concatenate([[1.0], surv[times < cap]])
    return float(np.sum(np.diff(edges) * levels))


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values of a family (compare each to the family's alpha)."""
    p = np.asarray(p_values, dtype=np.float64)
    m = len(p)
    order = np.argsort(p)
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, (m - rank) * p[i])
        adjusted[i] = min(1.0, running)
    return adjusted.tolist()


def minimum_detectable_difference(sd: float, n: int, *, alpha: float) -> float:
    """Smallest true paired difference a two-sided test at ``alpha`` detects with power ``POWER``:
    (z_{1 - alpha/2} + z_POWER) sd / sqrt(n), sd the standard deviation of the paired differences."""
    if n < 2 or not math.isfinite(sd):
        return math.inf
    z = NormalDist()
    return (z.inv_cdf(1 - alpha / 2) + z.inv_cdf(POWER)) * sd / math.sqrt(n)
