"""Metrics on hand-made logs whose answers are known by construction."""

import math

import numpy as np
import pytest

from hsr_bridge.sim import SimGroundTruth
from tracker.metrics import CycleRecord, compute_metrics
from tracker.snapshot import Snapshot
from tracker.types import Action, Command, Context, RobotConfiguration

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


# ---------------------------------------------------------------- CycleRecord.from_snapshot
def _snapshot(*, t=1.25, belief=(0.1, 0.6, 0.2, 0.1), theta=(1.0, 0.0, 1.0, 0.0), action=Action.SEARCH,
              estimate=(1.5, -0.25, 0.75), failed=False):
    return Snapshot(
        t=t, q=RobotConfiguration(0.0, 0.0, 0.0, 0.0, 0.0), particles=np.zeros((2, 3), np.float32),
        weights=np.full(2, 0.5), estimate=np.array(estimate, dtype=np.float64),
        context_belief=np.array(belief, dtype=np.float64), theta=np.array(theta, dtype=np.float64), action=action,
        action_status="running", override="auto", q_star=None, candidates=np.zeros((0, 5)),
        candidate_utility=np.zeros(0), command=Command(), failed=failed)


def test_from_snapshot_fills_every_field_from_the_snapshot_and_the_simulators_truth():
    truth = SimGroundTruth(t=1.25, q=RobotConfiguration(0.0, 0.0, 0.0, 0.0, 0.0),
                           target_position=np.array([2.0, 1.0, 0.8]), target_visible=False, target_status="occluded",
                           carried_by=None, people_positions=np.zeros((0, 3)), box_centers=np.zeros((0, 3)))
    rec = CycleRecord.from_snapshot(_snapshot(failed=True), truth)
    assert rec == CycleRecord(t=1.25, believed_context=O, action=SEARCH, target_detected=True,
                              estimate=(1.5, -0.25, 0.75), failed=True, truth_position=(2.0, 1.0, 0.8),
                              truth_visible=False)
    assert type(rec.action) is int and all(type(v) is float for v in (*rec.estimate, *rec.truth_position))
    assert type(rec.failed) is bool and type(rec.target_detected) is bool


def test_from_snapshot_without_truth_and_before_the_first_decision():
    rec = CycleRecord.from_snapshot(_snapshot(theta=(0.0, 1.0, 0.0, 1.0), action=None))
    assert rec == CycleRecord(t=1.25, believed_context=O, action=None, target_detected=False,
                              estimate=(1.5, -0.25, 0.75), failed=False, truth_position=None, truth_visible=None)


def test_from_snapshot_reads_the_fake_hsrs_truth_and_treats_what_it_leaves_out_as_unknown():
    from hsr_bridge.ros.ros_robot import RosGroundTruth

    known = RosGroundTruth(t=1.25, target_position=(2.0, 1.0, 0.8), target_visible=True, target_status="visible",
                           q=None, data={})
    rec = CycleRecord.from_snapshot(_snapshot(), known)
    assert rec.truth_position == (2.0, 1.0, 0.8) and rec.truth_visible is True
    unknown = RosGroundTruth(t=1.25, target_position=None, target_visible=None, target_status=None, q=None, data={})
    rec = CycleRecord.from_snapshot(_snapshot(), unknown)
    assert rec.truth_position is None and rec.truth_visible is None


@pytest.mark.parametrize("position", [(2.0, math.nan, 0.8), (2.0, 1.0), (math.inf, 1.0, 0.8)])
def test_a_truth_position_that_is_not_three_finite_numbers_is_unknown(position):
    from hsr_bridge.ros.ros_robot import RosGroundTruth

    truth = RosGroundTruth(t=1.25, target_position=position, target_visible=True, target_status=None, q=None, data={})
    rec = CycleRecord.from_snapshot(_snapshot(), truth)
    assert rec.truth_position is None and rec.truth_visible is True
    # Unknown truth: a detection re-locates (a NaN position would have made every loss a failure).
    recs = [CycleRecord.from_snapshot(_snapshot(t=0.1 * k, theta=(float(k not in range(3, 10)), 0, 0, 0)), truth)
            for k in range(15)]
    assert [e.relocated for e in compute_metrics(recs, relocation_distance=0.5).loss_events] == [True]


def test_a_belief_that_is_not_finite_is_no_context():
    assert CycleRecord.from_snapshot(_snapshot(belief=(math.nan, 0.5, 0.25, 0.25))).believed_context == -1
    assert CycleRecord.from_snapshot(_snapshot(belief=())).believed_context == -1
    assert CycleRecord.from_snapshot(_snapshot(theta=())).target_detected is False
