"""The evaluation harness: reproducible rows under the trial budget, and the row comparison."""

from __future__ import annotations

import json

from hsr_bridge.evaluation import PRESETS, compare_reports, run_evaluation, with_budget, write_report
from tracker.config import TrackerConfig


def test_budget_sets_the_frozen_trial_count_or_the_wall_clock():
    cfg = TrackerConfig()
    assert with_budget(cfg, "trials").planner.max_trials == cfg.planner.evaluation_trials
    assert with_budget(cfg.replace(planner__max_trials=7), "trials").planner.max_trials == 7
    assert with_budget(cfg.replace(planner__max_trials=7), "wall").planner.max_trials == 0


def test_quick_preset_gives_the_same_rows_in_one_process_and_in_two(tmp_path):
    one = run_evaluation(PRESETS["quick"], workers=1, progress=False)
    two = run_evaluation(PRESETS["quick"], workers=2, progress=False)
    write_report(one, tmp_path / "one", command="test", preset_name="quick")
    write_report(two, tmp_path / "two", command="test", preset_name="quick")
    assert compare_reports(tmp_path / "one", tmp_path / "two") == []
    assert {r.method for r in one} == {"despot", "passive"}
    assert "Planner budget: 50 trials per decision" in (tmp_path / "one" / "report.md").read_text()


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
