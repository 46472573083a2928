"""The end-to-end report of the learned context belief: paired differences and the recovered share."""

from __future__ import annotations

import numpy as np

from hsr_bridge.evaluation import TrialResult
from hsr_bridge.evaluation.context_report import LEARNED_METHOD, context_lines, recovered_share


def _trial(scenario: str, method: str, seed: int, tr: float, ft: float | None) -> TrialResult:
    metrics = {"tracking_ratio": tr, "success_ratio": None, "art_s": None, "duration_s": 600.0, "failure_time_s": ft}
    return TrialResult(scenario, method, seed, metrics, wall_s=1.0, sim_s=600.0)


def test_recovered_share_is_the_ratio_of_mean_gains_and_its_interval_holds_it():
    rng = np.random.default_rng(3)
    bayes = rng.uniform(0.3, 0.5, (40, 2))
    oracle = bayes + 0.2 + rng.normal(0.0, 0.01, (40, 2))
    learned = bayes + 0.05 + rng.normal(0.0, 0.01, (40, 2))
    mean = lambda rows: float(np.mean(rows[:, 0]))  # noqa: E731
    iv = recovered_share(bayes, learned, oracle, mean)
    expected = (learned[:, 0].mean() - bayes[:, 0].mean()) / (oracle[:, 0].mean() - bayes[:, 0].mean())
    assert abs(iv.estimate - expected) < 1e-12
    assert 0.2 < iv.estimate < 0.3 and iv.low < expected < iv.high and iv.high - iv.low < 0.1


def test_the_share_is_shown_only_where_the_oracle_is_shown_better():
    rng = np.random.default_rng(4)
    results = []
    for seed in range(30):
        b = float(rng.uniform(0.3, 0.5))
        # "gain": the oracle sees the target clearly more than Bayes; the learned belief half as much more.
        results += [_trial("gain", "despot", seed, b, 100.0), _trial("gain", "oracle-context", seed, b + 0.2, 100.0),
                    _trial("gain", LEARNED_METHOD, seed, b + 0.1, 100.0)]
        # "tie": all three alike up to noise; no advantage to recover.
        noise = rng.normal(0.0, 0.02, 3)
        results += [_trial("tie", m, seed, b + e, 100.0) for m, e in zip(("despot", "oracle-context", LEARNED_METHOD), noise)]
    rows = {(line.split(" | ")[0].strip("| "), line.split(" | ")[1]): line for line in context_lines(results) if line.startswith("| ")}
    gain_tr = rows[("gain", "TR")].split(" | ")
    assert gain_tr[2].startswith("0.100") and gain_tr[4].startswith("0.200")
    assert float(gain_tr[3]) < 0.01 and gain_tr[5].startswith("0.50")  # Holm p of learned - bayes, then the share
    assert "no oracle advantage" in rows[("tie", "TR")]
    # Every trial failed at 100 s for all methods: no FT difference, so no share either.
    assert rows[("gain", "FT restricted mean (s)")].split(" | ")[4].startswith("0 [0, 0]")
    assert "no oracle advantage" in rows[("gain", "FT restricted mean (s)")]
