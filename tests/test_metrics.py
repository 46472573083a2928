"""Metrics on hand-made logs whose answers are worked out by hand in each test (10 Hz: cycle k is at t = k / 10)."""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from tracker.metrics import (
    FAILURE_AFTER_S, MIN_LOSS_S, RELOCATION_CYCLES, RELOCATION_DISTANCE_M, CycleRecord, TrialScorer, compute_metrics,
)
from tracker.snapshot import Snapshot
from tracker.types import Action, Command, Context, RobotConfiguration

V, O, D = int(Context.VISIBLE), int(Context.OCCLUDED), int(Context.DISAPPEARANCE)
TRACK, SEARCH, MOVE = int(Action.TRACK), int(Action.SEARCH), int(Action.ACTIVE_MOVE)
TRUTH = (2.0, 0.0, 0.8)


def off(metres):
    """An estimate ``metres`` from the truth."""
    return (TRUTH[0] + metres, TRUTH[1], TRUTH[2])


def seg(cycles, detected=True, *, believed=V, action=TRACK, estimate=TRUTH, failed=False, visible=None):
    """``cycles`` identical cycles; the target is truly visible when detected unless ``visible`` says otherwise."""
    return [dict(believed_context=believed, action=action, target_detected=detected, estimate=estimate, failed=failed,
                 truth_position=TRUTH, truth_visible=detected if visible is None else visible)] * cycles


def log(*segments):
    """The segments' cycles one after the other at 10 Hz from t = 0."""
    cells = [c for s in segments for c in s]
    return [CycleRecord(t=round(0.1 * k, 9), **c) for k, c in enumerate(cells)]


def test_the_constants_are_the_issues():
    assert (RELOCATION_CYCLES, RELOCATION_DISTANCE_M, MIN_LOSS_S, FAILURE_AFTER_S) == (3, 0.5, 0.5, 60.0)


def test_one_loss_restored_after_3s_by_active_move():
    # Tracked 0.0-4.9; lost 5.0-7.9 (cycles 50-79, ActiveMove); detected again from 8.0: re-located at 8.0.
    m = compute_metrics(log(seg(50), seg(30, False, believed=O, action=MOVE), seg(20, action=MOVE)))
    (e,) = m.loss_events
    assert (e.start_t, e.end_t, e.relocated, e.failed, e.action, e.glimpses) == (5.0, 8.0, True, False, "active_move", 0)
    assert m.success_ratio == 1.0 and m.success_ratio_per_trial == 1.0 and m.success_by_action == {"active_move": 1.0}
    assert m.art_s == pytest.approx(3.0) and m.art_by_action == {"active_move": pytest.approx(3.0)}
    assert m.duration_s == pytest.approx(10.0)  # 100 cycles of 0.1 s
    # 70 cycles truly visible with the estimate on the truth; believed Visible in the same 70.
    assert m.tracking_ratio == pytest.approx(0.7) and m.believed_visible_ratio == pytest.approx(0.7)
    assert m.true_visible_ratio == pytest.approx(0.7)
    assert m.failure_time_s is None and m.declared_failure_time_s is None


def test_a_glimpse_of_one_or_two_detections_does_not_end_a_loss():
    # Lost from 2.0 (cycle 20); detected in cycle 30 alone, then in 41-42, then in 53-55 onwards.
    recs = log(seg(20), seg(10, False), seg(1), seg(10, False), seg(2), seg(10, False), seg(3), seg(7))
    (e,) = compute_metrics(recs).loss_events
    assert e.start_t == 2.0 and e.end_t == pytest.approx(5.3)  # not 3.0 (the 1-cycle glimpse), nor 4.1 (the 2-cycle one)
    assert e.relocated and e.glimpses == 2
    m = compute_metrics(recs)
    assert m.num_glimpses == 2 and m.as_dict()["num_glimpses"] == 2 and m.art_s == pytest.approx(3.3)


@pytest.mark.parametrize("error, relocated_at", [(0.6, 4.1), (0.5, 3.8), (0.3, 3.8)])
def test_three_detections_relocate_only_with_the_estimate_within_half_a_metre(error, relocated_at):
    # Lost from 2.0; detected in 30-37 with the estimate 1.0 m off, in 38-40 `error` m off, from 41 on the truth.
    # 0.6 m: 38-40 do not confirm, 41-43 re-locate (at 4.1); 0.5 m (the bound) or 0.3 m: 38-40 re-locate (at 3.8).
    recs = log(seg(20), seg(10, False), seg(8, estimate=off(1.0)), seg(3, estimate=off(error)), seg(5))
    (e,) = compute_metrics(recs).loss_events
    assert e.relocated and e.end_t == pytest.approx(relocated_at)
    assert e.glimpses == 0  # detections far off are not glimpses


def test_a_sensitivity_check_may_loosen_the_relocation_distance():
    """The judge may loosen its own distance (the runlog command's --relocation-distance); the tracker's config plays no part."""
    recs = log(seg(20), seg(10, False), seg(3, estimate=off(1.0)), seg(10))
    assert compute_metrics(recs).loss_events[0].end_t == pytest.approx(3.3)
    assert compute_metrics(recs, relocation_distance=1.5).loss_events[0].end_t == pytest.approx(3.0)


def test_tracking_ratio_counts_only_truly_visible_cycles_with_a_close_estimate():
    recs = log(seg(10),                                    # visible, estimate on the truth, believed Visible: tracked
               seg(10, estimate=off(1.0)),                 # visible, estimate 1 m off (a distractor), believed Visible
               seg(10, False, visible=False),              # hidden, estimate on the truth, believed Visible
               seg(10, believed=O))                        # visible, estimate on the truth, believed Occluded: tracked
    m = compute_metrics(recs)
    assert m.tracking_ratio == pytest.approx(20 / 40)
    assert m.believed_visible_ratio == pytest.approx(30 / 40)
    assert m.true_visible_ratio == pytest.approx(30 / 40)
    # One cycle of unknown truth: the ground-truth ratios are unknown, the believed one is not.
    unknown = recs[:5] + [CycleRecord(t=0.5, believed_context=V, action=TRACK, target_detected=True, estimate=TRUTH,
                                      truth_position=None, truth_visible=True)] + recs[6:]
    m = compute_metrics(unknown)
    assert m.tracking_ratio is None and m.true_visible_ratio == pytest.approx(0.75)
    assert m.believed_visible_ratio == pytest.approx(0.75)


def test_failure_time_is_censored_when_every_loss_is_relocated_within_60_s_whatever_the_agent_declares():
    # Lost from 10.0 (cycle 100) to 69.9 (cycle 699): re-located 59.9 s after the loss began. The agent declares
    # Irrecoverable at 40.0 (cycle 400) and keeps saying so. Lost again from 80.0 (cycle 800), re-located at 130.0
    # (cycle 1300); the trial runs to 150.0 (1500 cycles).
    recs = log(seg(100), seg(300, False), seg(299, False, failed=True), seg(101, failed=True),
               seg(500, False, failed=True), seg(200, failed=True))
    m = compute_metrics(recs)
    assert m.failure_time_s is None and m.duration_s == pytest.approx(150.0)
    assert m.declared_failure_time_s == pytest.approx(40.0)
    assert [(e.relocated, e.failed, round(e.duration_s, 6)) for e in m.loss_events] == [(True, False, 59.9),
                                                                                      (True, False, 50.0)]
    assert m.success_ratio == 1.0 and m.as_dict()["failure_time_s"] is None


def test_failure_time_is_the_loss_start_plus_60_s_whatever_the_agent_declares():
    # Lost from 5.0 (cycle 50), never declared failed, found again at 70.0: too late, the trial failed at 65.0.
    recs = log(seg(50), seg(400, False, action=MOVE), seg(250, False, action=SEARCH), seg(100))
    m = compute_metrics(recs)
    assert m.failure_time_s == pytest.approx(65.0) and m.declared_failure_time_s is None
    assert m.duration_s == pytest.approx(65.0)  # the trial ends at the failure: the late re-location is not in it
    (e,) = m.loss_events
    assert (e.start_t, e.end_t, e.relocated, e.failed, e.action) == (5.0, 65.0, False, True, "search")
    assert m.success_ratio == 0.0 and m.success_ratio_per_trial == 0.0 and m.art_s is None
    # TR over the trial: the 50 tracked cycles of its 650.
    assert m.tracking_ratio == pytest.approx(50 / 650)
    # Online: the scorer fails at the cycle of 65.0, and ignores what comes after.
    scorer = TrialScorer()
    failed_at = None
    for k, r in enumerate(recs):
        scorer.add(r)
        if scorer.failed and failed_at is None:
            failed_at = k
    assert failed_at == 650 and scorer.metrics() == m


@pytest.mark.parametrize("first_confirming, relocated", [(649, True), (650, False)])
def test_a_relocation_must_begin_before_the_deadline(first_confirming, relocated):
    # Lost from 5.0 (cycle 50): the deadline is 65.0 (cycle 650); a re-location whose first detection comes at 64.9
    # is in time, even though it is confirmed only at 65.1; one that begins at 65.0 is not.
    recs = log(seg(50), seg(first_confirming - 50, False), seg(20))
    m = compute_metrics(recs)
    (e,) = m.loss_events
    assert e.relocated is relocated and e.failed is not relocated
    assert m.failure_time_s == (None if relocated else pytest.approx(65.0))


def test_the_credited_action_is_the_one_running_before_the_relocation():
    # Loss 1 (2.0-3.9) under ActiveMove; the confirming cycles from 4.0 have already replanned to Track.
    # Loss 2 (6.0-8.0) under ActiveMove, replanned to Search in its last cycle (8.0): Search ran when 8.1's frame was taken.
    recs = log(seg(20), seg(20, False, action=MOVE), seg(20), seg(20, False, action=MOVE), seg(1, False, action=SEARCH),
               seg(10))
    m = compute_metrics(recs)
    assert [(e.start_t, e.end_t, e.action) for e in m.loss_events] == [(2.0, 4.0, "active_move"), (6.0, 8.1, "search")]
    assert m.success_by_action == {"active_move": 1.0, "search": 1.0}
    assert m.art_by_action == {"active_move": pytest.approx(2.0), "search": pytest.approx(2.1)}


def test_success_ratio_per_trial_and_per_loss_event():
    # Loss 1 (2.0-3.9, ActiveMove) re-located at 4.0; loss 2 from 5.0 under Search, never re-located: fails at 65.0.
    one_each = log(seg(20), seg(20, False, action=MOVE), seg(10), seg(650, False, action=SEARCH))
    m = compute_metrics(one_each)
    assert [(e.relocated, e.failed) for e in m.loss_events] == [(True, False), (False, True)]
    assert m.success_ratio == 0.5 and m.success_ratio_per_trial == 0.0
    assert m.success_by_action == {"active_move": 1.0, "search": 0.0}
    d = m.as_dict()
    assert (d["success_ratio"], d["success_ratio_per_trial"], d["sr_active_move"], d["sr_search"]) == (0.5, 0.0, 1.0, 0.0)
    # Every loss re-located, or none at all: 1 per trial.
    assert compute_metrics(one_each[:50]).success_ratio_per_trial == 1.0
    no_loss = compute_metrics(log(seg(30)))
    assert no_loss.success_ratio is None and no_loss.success_ratio_per_trial == 1.0


def test_short_losses_are_not_events_and_an_open_loss_is_not_relocated():
    recs = log(seg(20), seg(2, False),                       # 2.0-2.1 missed, re-located at 2.2: 0.2 s, no event
               seg(20), seg(10, False),                      # 4.2-5.1 missed: Track re-locates at 5.2 in 1 s
               seg(20), seg(40, False, believed=O, action=MOVE),  # 7.2-11.1: ActiveMove re-locates at 11.2 in 4 s
               seg(20, action=MOVE), seg(30, False, believed=D, action=SEARCH))  # 13.2 until the end, 16.2
    m = compute_metrics(recs)
    assert [(round(e.duration_s, 6), e.relocated, e.failed) for e in m.loss_events] == [
        (1.0, True, False), (4.0, True, False), (3.0, False, False)]
    assert m.success_ratio == pytest.approx(2 / 3) and m.success_ratio_per_trial == 0.0
    assert m.success_by_action == {"active_move": 1.0, "search": 0.0, "track": 1.0}
    assert m.art_s == pytest.approx(2.5)
    assert m.art_by_action == {"active_move": pytest.approx(4.0), "track": pytest.approx(1.0)}
    assert m.failure_time_s is None and m.duration_s == pytest.approx(16.2)


def test_finding_the_target_at_the_start_is_scored_like_a_loss():
    # Not seen in 0.0-0.9 while searching; found at 1.0. Seen from the first cycle: no event.
    m = compute_metrics(log(seg(10, False, action=SEARCH), seg(10)))
    assert [(e.start_t, e.end_t, e.relocated, e.action) for e in m.loss_events] == [(0.0, 1.0, True, "search")]
    assert compute_metrics(log(seg(20))).loss_events == ()
    # Never found: the trial fails 60 s after its start.
    assert compute_metrics(log(seg(700, False))).failure_time_s == pytest.approx(60.0)


def test_as_dict_keys():
    d = compute_metrics(log(seg(20), seg(10, False, action=MOVE), seg(10))).as_dict()
    assert sorted(d) == sorted([
        "duration_s", "success_ratio", "success_ratio_per_trial", "tracking_ratio", "believed_visible_ratio",
        "true_visible_ratio", "art_s", "failure_time_s", "declared_failure_time_s", "num_loss_events", "num_relocated",
        "num_glimpses", "sr_active_move", "art_active_move_s"])


def test_empty_and_unordered_logs():
    m = compute_metrics([])
    assert m.success_ratio is None and m.success_ratio_per_trial is None and m.duration_s == 0.0
    assert m.tracking_ratio is None and m.failure_time_s is None
    recs = log(seg(10))
    with pytest.raises(ValueError, match="time order"):
        compute_metrics(list(reversed(recs)))
    assert math.isclose(compute_metrics(recs).tracking_ratio, 1.0)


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
    from hsr_bridge.sim import SimGroundTruth

    # Odometry has drifted by 0.5 m in x: the record's truth is where the tracker's frame puts the target.
    q = RobotConfiguration(0.0, 0.0, 0.0, 0.0, 0.0)
    truth = SimGroundTruth(t=1.25, q=q, q_true=q, target_position=np.array([2.0, 1.0, 0.8]),
                           target_position_odom=np.array([1.5, 1.0, 0.8]), target_velocity=np.zeros(3),
                           target_visible=False, target_status="occluded", carried_by=None,
                           people_positions=np.zeros((0, 3)), box_centers=np.zeros((0, 3)))
    rec = CycleRecord.from_snapshot(_snapshot(failed=True), truth)
    assert rec == CycleRecord(t=1.25, believed_context=O, action=SEARCH, target_detected=True,
                              estimate=(1.5, -0.25, 0.75), failed=True, truth_position=(1.5, 1.0, 0.8),
                              truth_visible=False)
    assert type(rec.action) is int and all(type(v) is float for v in (*rec.estimate, *rec.truth_position))
    assert type(rec.failed) is bool and type(rec.target_detected) is bool


def test_from_snapshot_judges_against_the_odometry_frame_position():
    @dataclass(frozen=True)
    class Truth:
        target_position: tuple = (2.0, 0.0, 0.8)
        target_position_odom: tuple = (1.5, -0.25, 0.75)
        target_visible: bool = True

    rec = CycleRecord.from_snapshot(_snapshot(), Truth())
    assert rec.truth_position == (1.5, -0.25, 0.75) == rec.estimate


def test_from_snapshot_without_truth_and_before_the_first_decision():
    rec = CycleRecord.from_snapshot(_snapshot(theta=(0.0, 1.0, 0.0, 1.0), action=None))
    assert rec == CycleRecord(t=1.25, believed_context=O, action=None, target_detected=False,
                              estimate=(1.5, -0.25, 0.75), failed=False, truth_position=None, truth_visible=None)


def test_from_snapshot_reads_the_fake_hsrs_truth_and_treats_what_it_leaves_out_as_unknown():
    from hsr_bridge.ros.ros_robot import RosGroundTruth

    known = RosGroundTruth(t=1.25, target_position=(2.0, 1.0, 0.8), target_visible=True, target_status="visible",
                           q=None, data={})
    assert known.target_position_odom == (2.0, 1.0, 0.8)  # the fake HSR's odometry is exact
    rec = CycleRecord.from_snapshot(_snapshot(), known)
    assert rec.truth_position == (2.0, 1.0, 0.8) and rec.truth_visible is True
    unknown = RosGroundTruth(t=1.25, target_position=None, target_visible=None, target_status=None, q=None, data={})
    rec = CycleRecord.from_snapshot(_snapshot(), unknown)
    assert rec.truth_position is None and rec.truth_visible is None


def test_from_snapshot_reads_a_logged_truth_and_an_old_log_falls_back_to_the_map_position():
    from hsr_bridge.runlog import GroundTruthRecord

    new = GroundTruthRecord(cycle=3, t=0.3, target_position=np.array([2.0, 1.0, 0.8]), target_visible=True,
                            data={"target_position_odom": [1.5, 1.0, 0.8], "target_status": "visible"})
    assert CycleRecord.from_snapshot(_snapshot(), new).truth_position == (1.5, 1.0, 0.8)
    old = GroundTruthRecord(cycle=3, t=0.3, target_position=np.array([2.0, 1.0, 0.8]), target_visible=True, data={})
    assert CycleRecord.from_snapshot(_snapshot(), old).truth_position == (2.0, 1.0, 0.8)
    unknown = GroundTruthRecord(cycle=3, t=0.3, target_position=np.array([2.0, 1.0, 0.8]), target_visible=True,
                                data={"target_position_odom": [None, 1.0, 0.8]})
    assert CycleRecord.from_snapshot(_snapshot(), unknown).truth_position is None


@pytest.mark.parametrize("position", [(2.0, math.nan, 0.8), (2.0, 1.0), (math.inf, 1.0, 0.8)])
def test_a_truth_position_that_is_not_three_finite_numbers_is_unknown(position):
    from hsr_bridge.ros.ros_robot import RosGroundTruth

    truth = RosGroundTruth(t=1.25, target_position=position, target_visible=True, target_status=None, q=None, data={})
    rec = CycleRecord.from_snapshot(_snapshot(), truth)
    assert rec.truth_position is None and rec.truth_visible is True
    # Unknown truth: detections alone re-locate (a NaN position would have made every loss a failure).
    recs = [CycleRecord.from_snapshot(_snapshot(t=0.1 * k, theta=(float(k not in range(3, 10)), 0, 0, 0)), truth)
            for k in range(15)]
    assert [(e.start_t, e.end_t, e.relocated) for e in compute_metrics(recs).loss_events] == [
        (pytest.approx(0.3), pytest.approx(1.0), True)]


def test_a_belief_that_is_not_finite_is_no_context():
    assert CycleRecord.from_snapshot(_snapshot(belief=(math.nan, 0.5, 0.25, 0.25))).believed_context == -1
    assert CycleRecord.from_snapshot(_snapshot(belief=())).believed_context == -1
    assert CycleRecord.from_snapshot(_snapshot(theta=())).target_detected is False
