"""Per-cycle scores of a context belief against the true context, with intervals over episodes.

Cycles within an episode are not independent, so an interval resamples whole episodes (a
percentile bootstrap of the pooled statistic).
"""

from __future__ import annotations

import numpy as np

__all__ = ["accuracy", "macro_f1", "expected_calibration_error", "context_scores"]


def accuracy(p: np.ndarray, y: np.ndarray) -> float:
    return float(np.mean(np.argmax(p, axis=1) == y))


def macro_f1(p: np.ndarray, y: np.ndarray, classes=None) -> float:
    """Mean F1 over the classes present in ``y`` (or ``classes``)."""
    pred = np.argmax(p, axis=1)
    classes = np.unique(y) if classes is None else classes
    f1 = []
    for c in classes:
        tp = np.sum((pred == c) & (y == c))
        fp = np.sum((pred == c) & (y != c))
        fn = np.sum((pred != c) & (y == c))
        f1.append(0.0 if tp == 0 else 2 * tp / (2 * tp + fp + fn))
    return float(np.mean(f1))


def expected_calibration_error(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    """ECE of the top label: sum over confidence bins of |accuracy - confidence| weighted by the bin's share."""
    conf = np.max(p, axis=1)
    hit = np.argmax(p, axis=1) == y
    edges = np.linspace(0.0, 1.0, bins + 1)
    idx = np.clip(np.digitize(conf, edges[1:-1]), 0, bins - 1)
    ece = 0.0
    for b in range(bins):
        m = idx == b
        if m.any():
            ece += m.mean() * abs(hit[m].mean() - conf[m].mean())
    return float(ece)


def context_scores(probs: list[np.ndarray], labels: list[np.ndarray], *, resamples: int = 1000, seed: int = 0) -> dict:
    """Accuracy, macro F1 (over the contexts present) and ECE, pooled over episodes, each with a 95 %
    percentile-bootstrap interval over episodes: ``{"accuracy": (value, low, high), ..., "episodes", "cycles"}``."""
    classes = np.unique(np.concatenate(labels))
    stats = {"accuracy": accuracy, "macro_f1": lambda p, y: macro_f1(p, y, classes), "ece": expected_calibration_error}
    pooled_p, pooled_y = np.concatenate(probs), np.concatenate(labels)
    rng = np.random.default_rng(seed)
    draws = {k: [] for k in stats}
    n = len(probs)
    for _ in range(resamples):
        pick = rng.integers(0, n, n)
        pp, yy = np.concatenate([probs[i] for i in pick]), np.concatenate([labels[i] for i in pick])
        for k, f in stats.items():
            draws[k].append(f(pp, yy))
    out: dict = {"episodes": n, "cycles": int(len(pooled_y))}
    for k, f in stats.items():
        lo, hi = np.percentile(draws[k], [2.5, 97.5])
        out[k] = (f(pooled_p, pooled_y), float(lo), float(hi))
    return out
