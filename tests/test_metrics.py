"""Metrics on hand-made logs whose answers are known by construction."""

import math

import pytest

from tracker.metrics import CycleRecord, compute_metrics
from tracker.types import Action, Context

V, O, D = int(Context.VISIBLE), int(Context.OCCLUDED), int(Context.DISAPPEARANCE)
TRACK, SEARCH, MOVE = int(Action.TRACK), int(Action.SEARCH), int(Action.ACTIVE_MOVE)
TRUTH = (2.0, 0.0, 0.8)


def run(spec, dt=0.1, truth=TRUTH):
    """spec: list of (seconds, detected, believed, action, estimate, failed)."""
    out, t = [], 0.0
    for seconds, detected, believed, action, estimate, failed in spec:
        for _ in range(int(round(seconds / dt))):
            out.append(CycleRecord(t=round(t, 9), believed_context=believed, action=action, target_detected=detected,
                                   estimate=estimate, failed=failed, truth_position=truth, truth_visible=detected))
            t += dt
    return out


def test_one_loss_restored_after_3s_by_active_move():
    recs = run([(5, True, V, TRACK, TRUTH, False), (3, False, O, MOVE, TRUTH, False), (2, True, V, MOVE, TRUTH, False)])
    m = compute_metrics(recs, relocation_distance=0.5)
    assert len(m.loss_events) == 1
    e = m.loss_events[0]
    assert e.relocated and e.action == "active_move"
    assert e.duration_s == pytest.approx(3.0)
    assert m.success_ratio == 1.0 and m.success_by_action == {"active_move": 1.0}
    assert m.art_s == pytest.approx(3.0) and m.art_by_action == {"active_move": pytest.approx(3.0)}
    assert m.duration_s == pytest.approx(10.0)
    assert m.tracking_ratio == pytest.approx(0.7)
    assert m.true_visible_ratio == pytest.approx(0.7)
    assert m.failure_time_s is None


def test_failure_counts_as_unrestored_and_sets_failure_time():
    recs = run([(4, True, V, TRACK, TRUTH, False), (6, False, D, SEARCH, TRUTH, False), (1, False, 3, SEARCH, TRUTH, True)])
    m = compute_metrics(recs, relocation_distance=0.5)
    assert m.failure_time_s == pytest.approx(10.0)
    assert [(e.relocated, e.action) for e in m.loss_events] == [(False, "search")]
    assert m.loss_events[0].duration_s == pytest.approx(6.0)
    assert m.success_ratio == 0.0 and m.art_s is None


def test_redetection_far_from_truth_is_not_a_relocation():
    wrong = (5.0, 5.0, 0.8)
    recs = run([(2, True, V, TRACK, TRUTH, False), (2, False, O, MOVE, TRUTH, False),
                (1, True, V, MOVE, wrong, False), (1, True, V, MOVE, TRUTH, False)])
    m = compute_metrics(recs, relocation_distance=0.5)
    assert len(m.loss_events) == 1
    assert m.loss_events[0].duration_s == pytest.approx(3.0)  # ends when the estimate is right


def test_short_gaps_are_not_losses_and_mixed_actions_average():
    recs = run([(2, True, V, TRACK, TRUTH, False), (0.2, False, V, TRACK, TRUTH, False),  # flicker: ignored
                (2, True, V, TRACK, TRUTH, False), (1, False, V, TRACK, TRUTH, False),   # Track restores in 1 s
                (2, True, V, TRACK, TRUTH, False), (4, False, O, MOVE, TRUTH, False),    # ActiveMove in 4 s
                (2, True, V, MOVE, TRUTH, False), (3, False, D, SEARCH, TRUTH, False)])  # unrestored at the end
    m = compute_metrics(recs, relocation_distance=0.5, min_loss_s=0.5)
    assert [round(e.duration_s, 6) for e in m.loss_events] == [1.0, 4.0, pytest.approx(2.9)]
    assert m.success_ratio == pytest.approx(2 / 3)
    assert m.success_by_action == {"active_move": 1.0, "search": 0.0, "track": 1.0}
    assert m.art_s == pytest.approx(2.5)
    assert m.art_by_action == {"active_move": pytest.approx(4.0), "track": pytest.approx(1.0)}


def test_empty_and_unordered_logs():
    m = compute_metrics([], relocation_distance=0.5)
    assert m.success_ratio is None and m.duration_s == 0.0
    recs = run([(1, True, V, TRACK, TRUTH, False)])
    with pytest.raises(ValueError, match="time order"):
        compute_metrics(list(reversed(recs)), relocation_distance=0.5)
    assert math.isclose(compute_metrics(recs, relocation_distance=0.5).tracking_ratio, 1.0)
