"""Context belief (eq. 22-23, 27, 31-32): likelihood, Bayes update, transitions, scenarios, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from tracker.config import ContextConfig, SensorConfig
from tracker.context import ContextEstimator, ContextObservationModel, ContextTransitionModel
from tracker.sensor import depth_coefficient
from tracker.features import FeatureExtractor
from tracker.types import Action, CameraIntrinsics, Context, Detection, Frame, InvalidInputError, RobotConfiguration

ALL_THETAS = np.array(list(itertools.product([0.0, 1.0], repeat=4)))  # 16 x 4


def hand_likelihood(table, theta, visible_target_scale=1.0):
    out = []
    for s in range(4):
        p = 1.0
        for i in range(4):
            p1 = table[i][s] * (visible_target_scale if (i == 0 and s == 0) else 1.0)
            p *= p1 if theta[i] == 1.0 else 1.0 - p1
        out.append(p)
    return np.array(out)


def test_observation_likelihood_is_the_product_for_all_16_combinations():
    cfg = ContextConfig()
    model = ContextObservationModel(cfg, SensorConfig())
    batch = model.likelihood(ALL_THETAS)
    assert batch.shape == (16, 4)
    for theta, row in zip(ALL_THETAS, batch):
        expected = hand_likelihood(cfg.observation_table, theta)
        np.testing.assert_allclose(model.likelihood(theta), expected, rtol=1e-12)
        np.testing.assert_allclose(row, expected, rtol=1e-12)
    # a proper distribution over the 16 observations for each state
    np.testing.assert_allclose(batch.sum(axis=0), np.ones(4), rtol=1e-12)


def test_depth_coefficient_scales_visible_target_entry():
    sensor = SensorConfig(d_max=10.0, depth_slope=2.0)
    cfg = ContextConfig()
    model = ContextObservationModel(cfg, sensor)
    # xi(d_max) = 1/2; xi(d_max + ln 3 / beta) = 1/4
    assert float(depth_coefficient(10.0, sensor)) == pytest.approx(0.5)
    assert float(depth_coefficient(10.0 + math.log(3.0) / 2.0, sensor)) == pytest.approx(0.25)
    for theta in ALL_THETAS:
        got = model.likelihood(theta, target_distance=10.0)
        np.testing.assert_allclose(got, hand_likelihood(cfg.observation_table, theta, 0.5), rtol=1e-12)


def test_update_equals_brute_force_bayes():
    cfg = ContextConfig(belief_floor=0.0)
    model = ContextEstimator(cfg, SensorConfig())
    rng = np.random.default_rng(3)
    for _ in range(20):
        prior = rng.dirichlet(np.ones(4))
        for theta in ALL_THETAS:
            lik = hand_likelihood(cfg.observation_table, theta)
            joint = [lik[s] * prior[s] for s in range(4)]
            expected = np.array(joint) / sum(joint)
            np.testing.assert_allclose(model.correct(prior, theta), expected, rtol=1e-10)


def test_update_floor_keeps_ratios_of_the_rest():
    cfg = ContextConfig(belief_floor=1e-3)
    model = ContextEstimator(cfg, SensorConfig())
    prior = np.array([0.9, 0.05, 0.04, 0.01])
    theta = [1.0, 0.0, 0.0, 0.0]
    lik = hand_likelihood(cfg.observation_table, theta)
    raw = lik * prior / np.sum(lik * prior)
    post = model.correct(prior, theta)
    assert post.sum() == pytest.approx(1.0)
    floor = np.array([1e-3, 1e-3, 1e-3, 0.0])  # Irrecoverable has no floor
    assert np.all(post >= floor - 1e-15)
    low = raw < floor
    assert low.any()
    np.testing.assert_allclose(post[low], 1e-3)
    high = ~low
    np.testing.assert_allclose(post[high] / post[high].sum(), raw[high] / raw[high].sum(), rtol=1e-12)


def test_transition_matrices_are_stochastic_and_predict_follows_eq_22_27():
    cfg = ContextConfig(per_frame_transition_scale=0.05)
    model = ContextEstimator(cfg, SensorConfig())
    np.testing.assert_array_equal(model.transitions.matrix(None), np.eye(4))
    b = np.array([0.6, 0.2, 0.15, 0.05])
    for action, table in [(Action.TRACK, cfg.transition_track), (Action.SEARCH, cfg.transition_search),
                          (Action.ACTIVE_MOVE, cfg.transition_active_move)]:
        t = model.transitions.matrix(action)
        assert t.shape == (4, 4) and np.all(t >= 0.0)
        np.testing.assert_allclose(t.sum(axis=1), np.ones(4), atol=1e-12)
        # completed: b'(s') = sum_s T(s, a, s') b(s), written out
        expected = [sum(table[s][s2] * b[s] for s in range(4)) for s2 in range(4)]
        np.testing.assert_allclose(model.predict(b, action, completed=True), expected, rtol=1e-12)
        running = [0.95 * b[s2] + 0.05 * expected[s2] for s2 in range(4)]
        np.testing.assert_allclose(model.predict(b, action, completed=False), running, rtol=1e-12)
    np.testing.assert_allclose(model.predict(b, None, completed=True), b)
    paper = ContextEstimator(ContextConfig(per_frame_transition_scale=0.0), SensorConfig())
    np.testing.assert_allclose(paper.predict(b, Action.SEARCH, completed=False), b)  # eq. 27: I while active


INTR = CameraIntrinsics.from_fov(160, 120)
Q = RobotConfiguration(0.0, 0.0, 0.0, 0.0, 0.0)
TARGET_BOX = (70.0, 50.0, 90.0, 70.0)


def run_frames(est, ex, frames, action=Action.TRACK):
    beliefs = []
    for t, dets in frames:
        f = ex.extract(Frame(t=t, q=Q, intrinsics=INTR, detections=tuple(dets)))
        beliefs.append(est.step(f.as_array(), action, completed=False))
    return beliefs


def tracked(n, t0=0.0, extra=()):
    return [(t0 + 0.1 * k, [Detection("target", TARGET_BOX), *extra]) for k in range(n)]


def test_steady_detections_keep_visible_above_0_9():
    cfg = ContextConfig()
    est, ex = ContextEstimator(cfg, SensorConfig()), FeatureExtractor(cfg)
    person = Detection("person", (0.0, 0.0, 30.0, 110.0), point=(2.0, 1.0, 0.9))
    beliefs = run_frames(est, ex, tracked(50) + tracked(50, 5.0, [person]))
    assert min(b[Context.VISIBLE] for b in beliefs) > 0.9
    # completed actions too (the full transition each frame)
    for _ in range(30):
        b = est.step([1.0, 0.0, 0.0, 0.0], Action.ACTIVE_MOVE, completed=True)
        assert b[Context.VISIBLE] > 0.9


def test_target_under_growing_box_becomes_occluded_within_a_few_frames():
    cfg = ContextConfig()
    est, ex = ContextEstimator(cfg, SensorConfig()), FeatureExtractor(cfg)
    frames = tracked(20)
    for k in range(5):  # a box slides over the target while it is still detected
        frames.append((2.0 + 0.1 * k, [Detection("target", TARGET_BOX), Detection("object", (40.0, 45.0, 72.0 + 3 * k, 75.0))]))
    run_frames(est, ex, frames)
    assert est.belief[Context.VISIBLE] > 0.9
    lost = [(2.5 + 0.1 * k, [Detection("object", (40.0, 45.0, 86.0, 75.0))]) for k in range(4)]
    beliefs = run_frames(est, ex, lost)
    first = next(i for i, b in enumerate(beliefs) if b[Context.OCCLUDED] > 0.5)
    assert first <= 2  # third frame at the latest
    assert Context(int(np.argmax(beliefs[-1]))) is Context.OCCLUDED
    assert beliefs[-1][Context.DISAPPEARANCE] < 0.05


def test_vanishing_target_with_a_person_in_view_becomes_disappearance():
    cfg = ContextConfig()
    est, ex = ContextEstimator(cfg, SensorConfig()), FeatureExtractor(cfg)
    run_frames(est, ex, tracked(20))
    person = Detection("person", (120.0, 0.0, 150.0, 110.0), point=(3.0, -1.0, 0.9))  # no overlap with the box
    beliefs = run_frames(est, ex, [(2.0 + 0.1 * k, [person]) for k in range(5)])
    first = next(i for i, b in enumerate(beliefs) if b[Context.DISAPPEARANCE] > 0.5)
    assert first <= 3
    assert Context(int(np.argmax(beliefs[-1]))) is Context.DISAPPEARANCE
    assert beliefs[-1][Context.OCCLUDED] < 0.05


@pytest.mark.parametrize(
    "belief, theta, message",
    [
        ([0.5, 0.5, np.nan, 0.0], [1, 0, 0, 0], "non-finite"),
        ([0.5, 0.7, -0.2, 0.0], [1, 0, 0, 0], "negative"),
        ([0.0, 0.0, 0.0, 0.0], [1, 0, 0, 0], "all probabilities are zero"),
        ([0.5, 0.5], [1, 0, 0, 0], "expected shape (4,)"),
        ([0.7, 0.1, 0.1, 0.1], [1, np.inf, 0, 0], "non-finite value in theta"),
        ([0.7, 0.1, 0.1, 0.1], [1, 0, 2, 0], "must lie in [0, 1]"),
        ([0.7, 0.1, 0.1, 0.1], [1, 0, 0], "expected (..., 4)"),
    ],
)
def test_bad_inputs_raise_with_clear_messages(belief, theta, message):
    model = ContextEstimator(ContextConfig(), SensorConfig())
    with pytest.raises(InvalidInputError) as err:
        model.correct(belief, theta)
    assert message in str(err.value)


def test_estimator_belief_unchanged_after_bad_input():
    est = ContextEstimator(ContextConfig(), SensorConfig())
    np.testing.assert_allclose(est.belief, ContextConfig().initial_belief)
    est.step([0, 1, 1, 0], Action.TRACK, False)
    before = est.belief
    for theta, dist in [([np.nan, 0, 0, 0], None), ([1, 0, 0, 0], float("nan")), ([1, 0, 0, 0], -1.0)]:
        with pytest.raises(InvalidInputError):
            est.step(theta, Action.TRACK, False, target_distance=dist)
        np.testing.assert_array_equal(est.belief, before)
    with pytest.raises(InvalidInputError, match="unknown action"):
        est.step([1, 0, 0, 0], 7, True)
    np.testing.assert_array_equal(est.belief, before)
    with pytest.raises(InvalidInputError, match="negative"):
        est.belief = [1.0, -0.5, 0.0, 0.5]
    np.testing.assert_array_equal(est.belief, before)
    est.belief = [2.0, 1.0, 0.5, 0.5]  # set directly (the agent forces Irrecoverable this way): normalised
    np.testing.assert_allclose(est.belief, [0.5, 0.25, 0.125, 0.125])
    est.reset()
    np.testing.assert_allclose(est.belief, ContextConfig().initial_belief)
    assert Context(int(np.argmax(est.belief))) is Context.VISIBLE
