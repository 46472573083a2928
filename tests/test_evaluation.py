"""The evaluation harness: reproducible rows on any backend, resumable sweeps, and the report's statistics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hsr_bridge.evaluation import (
    PRESETS,
    Preset,
    bootstrap_interval,
    compare_reports,
    holm,
    km_median,
    load_shards,
    minimum_detectable_difference,
    paired_difference,
    plan_shards,
    restricted_mean,
    run_sweep,
    with_budget,
    write_report,
)
from hsr_bridge.evaluation._command import main as eval_main
from tracker.config import TrackerConfig

TINY = Preset(trials=2, scenarios=("occlusion",), methods=("despot", "table"), duration_s=8.0)


def test_budget_sets_the_frozen_trial_count_or_the_wall_clock():
    cfg = TrackerConfig()
    assert with_budget(cfg, "trials").planner.max_trials == cfg.planner.evaluation_trials
    assert with_budget(cfg.replace(planner__max_trials=7), "trials").planner.max_trials == 7
    assert with_budget(cfg.replace(planner__max_trials=7), "wall").planner.max_trials == 0


def _report(results, folder):
    headers, _ = load_shards(folder)
    write_report(results, folder, command="test", preset_name="test", headers=headers)
    return folder


def test_quick_preset_gives_the_same_rows_in_one_process_and_in_two(tmp_path):
    shards = plan_shards(PRESETS["quick"])
    one = run_sweep(shards, out=tmp_path / "one", config=TrackerConfig(), workers=1, progress=False)
    two = run_sweep(shards, out=tmp_path / "two", config=TrackerConfig(), workers=2, progress=False)
    assert compare_reports(_report(one, tmp_path / "one"), _report(two, tmp_path / "two")) == []
    assert {r.method for r in one} == {"despot", "passive"}
    text = (tmp_path / "one" / "report.md").read_text()
    assert "planner budget: trials (a fixed trial count per decision" in text and "sensing profile: realistic" in text


def test_an_interrupted_sweep_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path):
    shards = plan_shards(TINY, shard_size=1)
    assert len(shards) == 4
    full = run_sweep(shards, out=tmp_path / "full", config=TrackerConfig(), progress=False)
    run_sweep(shards[:2], out=tmp_path / "cut", config=TrackerConfig(), progress=False)  # stopped after two shards
    with pytest.raises(ValueError, match="--resume"):
        run_sweep(shards, out=tmp_path / "cut", config=TrackerConfig(), progress=False)
    with pytest.raises(ValueError, match="another configuration"):
        run_sweep(shards, out=tmp_path / "cut", config=TrackerConfig().replace(planner__max_trials=7), resume=True, progress=False)
    resumed = run_sweep(shards, out=tmp_path / "cut", config=TrackerConfig(), resume=True, progress=False)
    assert [r.to_dict() | {"wall_s": 0} for r in resumed] == [r.to_dict() | {"wall_s": 0} for r in full]


def test_the_ray_backend_gives_the_rows_of_the_process_pool(tmp_path):
    shards = plan_shards(Preset(trials=1, scenarios=("occlusion",), methods=("despot", "passive"), duration_s=5.0))
    local = run_sweep(shards, out=tmp_path / "pool", config=TrackerConfig(), workers=2, progress=False)
    on_ray = run_sweep(shards, out=tmp_path / "ray", config=TrackerConfig(), backend="ray", progress=False)
    assert compare_reports(_report(local, tmp_path / "pool"), _report(on_ray, tmp_path / "ray")) == []


def test_the_command_refuses_a_missing_scenario_in_one_line(tmp_path, capsys):
    assert eval_main(["--scenarios", str(tmp_path / "nowhere.toml"), "--trials", "1", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("activetrack eval:") and "nowhere.toml" in err[0]


def test_duration_caps_every_trial_and_a_resumed_sweep_keeps_its_own(tmp_path, capsys):
    # mixed runs 600 s and occlusion 60 s by their files; --duration 3 makes every trial 3 s of frames
    out = tmp_path / "short"
    args = ["--scenarios", "mixed", "occlusion", "--methods", "passive", "--trials", "1", "--out", str(out)]
    assert eval_main(args + ["--duration", "3"]) == 0
    rows = json.loads((out / "trials.json").read_text())
    assert {r["scenario"] for r in rows} == {"mixed", "occlusion"}
    period = 1.0 / TrackerConfig().camera.perception_rate
    assert all(3.0 <= r["sim_s"] <= 3.0 + 2 * period for r in rows), [r["sim_s"] for r in rows]
    capsys.readouterr()
    # the same folder resumed with another duration (or the files' own) mixes nothing: one line, exit 2
    for other in (["--duration", "4"], []):
        assert eval_main(args + other + ["--resume"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "trial duration 3 s" in err[0], err
    assert eval_main(args + ["--duration", "3", "--resume"]) == 0  # its own duration: nothing left to run
    with pytest.raises(SystemExit) as exit_:
        eval_main(args + ["--duration", "0"])
    assert exit_.value.code == 2 and "seconds > 0" in capsys.readouterr().err


def _folder(path, rows):
    path.mkdir()
    (path / "trials.json").write_text(json.dumps(rows))
    return path


def test_compare_reports_ignores_timing_and_names_every_other_difference(tmp_path):
    row = {"scenario": "occlusion", "method": "despot", "seed": 3, "wall_s": 1.0, "real_time_factor": 20.0,
           "success_ratio": 1.0, "loss_events": [{"start_t": 1.0, "end_t": 2.0}]}
    a = _folder(tmp_path / "a", [row])
    assert compare_reports(a, _folder(tmp_path / "b", [{**row, "wall_s": 9.0, "real_time_factor": 2.0}])) == []
    changed = compare_reports(a, _folder(tmp_path / "c", [{**row, "loss_events": [{"start_t": 1.0, "end_t": 2.5}]}]))
    assert changed == ["occlusion/despot/3: loss_events [{'start_t': 1.0, 'end_t': 2.0}] != [{'start_t': 1.0, 'end_t': 2.5}]"]
    extra = compare_reports(a, _folder(tmp_path / "d", [row, {**row, "seed": 4}]))
    assert extra == [f"occlusion/despot/4: only in {tmp_path / 'd'}"]


# -- statistics, each against an answer worked out by hand ----------------------------------------------
DURATIONS = np.array([2.0, 3.0, 5.0, 7.0, 10.0])
FAILURES = np.array([2.0, np.nan, 5.0, np.nan, 10.0])  # trials 2 and 4 never failed (censored at 3 s and 7 s)


def test_kaplan_meier_median_and_restricted_mean_of_censored_failure_times():
    # S = 1 - 1/5 = 0.8 after 2 s; 0.8 (1 - 1/3) = 0.5333 after 5 s (at risk: 5, 7, 10); 0 after 10 s
    assert km_median(DURATIONS, FAILURES) == 10.0
    assert restricted_mean(DURATIONS, FAILURES, cap=8.0) == pytest.approx(2 * 1.0 + 3 * 0.8 + 3 * 0.8 * 2 / 3)
    assert km_median(DURATIONS, np.full(5, np.nan)) == math.inf  # nobody failed
    assert restricted_mean(DURATIONS, np.full(5, np.nan), cap=8.0) == 8.0


def test_holm_adjusts_by_rank_and_keeps_the_order():
    # sorted 0.005, 0.01, 0.03, 0.04 -> 4 x 0.005, 3 x 0.01, 2 x 0.03, max(0.06, 1 x 0.04)
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])


def test_minimum_detectable_difference_is_the_normal_power_formula():
    # (z_0.975 + z_0.8) sd / sqrt(n) = (1.959964 + 0.841621) / 10
    assert minimum_detectable_difference(1.0, 100, alpha=0.05) == pytest.approx(0.2801585, rel=1e-6)


def test_paired_bootstrap_finds_a_constant_shift_and_matches_the_normal_interval_of_noisy_pairs():
    b = np.linspace(0.0, 1.0, 50)
    shift = paired_difference(b + 0.3, b)
    assert (shift.estimate, shift.low, shift.high) == pytest.approx((0.3, 0.3, 0.3)) and shift.p_value < 1e-3
    rng = np.random.default_rng(0)
    d = rng.normal(0.2, 1.0, 400)
    iv = paired_difference(b.mean() + d, np.full(400, b.mean()))
    half = 1.959964 * d.std(ddof=1) / math.sqrt(400)
    assert iv.estimate == pytest.approx(d.mean())
    assert iv.high - iv.low == pytest.approx(2 * half, rel=0.1)
    mean_only = bootstrap_interval(list(d))
    assert mean_only.high - mean_only.low == pytest.approx(2 * half, rel=0.1)


def test_paired_failure_times_share_one_horizon_so_a_longer_survivor_is_not_truncated():
    from hsr_bridge.evaluation import TrialResult
    from hsr_bridge.evaluation._report import _paired

    def trial(method, seed, ft):
        return TrialResult("mixed", method, seed, {"duration_s": ft, "failure_time_s": ft}, 1.0, ft)

    results = [trial("despot", 0, 100.0), trial("despot", 1, 300.0), trial("table", 0, 100.0), trial("table", 1, 200.0)]
    iv, _ = _paired(results, "mixed", "despot", "table", "ft_rmst", seed=0)
    assert iv.estimate == pytest.approx((100 + 300) / 2 - (100 + 200) / 2)  # every trial failed: the means
