"""The context POMDP of section 3.3: decisions per context, observation model, transitions, rewards."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tracker.config import TrackerConfig
from tracker.context import ContextEstimator, decode_theta, encode_theta
from tracker.context_pomdp import ContextPlanner, ContextPOMDP, PlanningInput
from tracker.sensor import depth_coefficient
from tracker.types import Action, Context, InvalidInputError, WorldMap

CFG = TrackerConfig()


def _input(context: Context, *, people=np.zeros((0, 3)), info_gain=(0.5, 0.5, 0.5)) -> PlanningInput:
    b = np.full(4, 1e-3)
    b[context] = 1.0
    rng = np.random.default_rng(0)
    parts = np.array([2.0, 1.0, 0.8]) + rng.normal(0, 0.3, size=(500, 3))
    return PlanningInput(context_belief=b, particles=parts, weights=np.ones(500), q=np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
                         q_star=np.array([2.5, 2.0, 0.0, 0.0, 0.0]), people=people, info_gain=np.asarray(info_gain), world=WorldMap())


@pytest.mark.parametrize(
    "context, expected",
    [(Context.OCCLUDED, Action.ACTIVE_MOVE), (Context.DISAPPEARANCE, Action.SEARCH), (Context.VISIBLE, Action.TRACK)],
)
def test_planner_chooses_the_action_of_the_context(context, expected):
    cfg = CFG.replace(planner__max_trials=30)
    for seed in (0, 1):
        decision = ContextPlanner(cfg, np.random.default_rng(seed)).decide(_input(context))
        assert decision.action == expected
        assert decision.trials == 30
        assert decision.lower_bound <= decision.upper_bound + 1e-9


def test_planner_is_reproducible_with_a_trial_budget():
    cfg = CFG.replace(planner__max_trials=30)
    a = ContextPlanner(cfg, np.random.default_rng(9)).decide(_input(Context.OCCLUDED))
    b = ContextPlanner(cfg, np.random.default_rng(9)).decide(_input(Context.OCCLUDED))
    assert (a.action, a.lower_bound, a.upper_bound) == (b.action, b.lower_bound, b.upper_bound)


def test_pomcp_method_agrees_on_a_clear_case():
    cfg = CFG.replace(planner__max_trials=600)
    decision = ContextPlanner(cfg, np.random.default_rng(0), method="pomcp").decide(_input(Context.OCCLUDED))
    assert decision.action == Action.ACTIVE_MOVE


def _model(**kw) -> ContextPOMDP:
    return ContextPOMDP(CFG, grid_shape=(20, 20), resolution=0.5, info_gain=np.array([0.2, 0.4, 0.9]), **kw)


def _random_states(n: int, rng) -> np.ndarray:
    return np.column_stack([rng.integers(0, 4, n), rng.integers(0, 20, (n, 4))]).astype(np.int64)


def test_observation_probabilities_sum_to_one_over_the_16_thetas():
    model = _model()
    states = _random_states(200, np.random.default_rng(1))
    states[:5, 1:] = [0, 0, 19, 19]  # far apart: xi(d) well below one
    total = sum(model.observation_probability(np.full(200, o), states, 0) for o in range(16))
    assert np.allclose(total, 1.0)


def test_observation_model_is_the_product_with_the_depth_coefficient():
    model = _model()
    table = np.array(CFG.context.observation_table)
    s = np.array([[Context.VISIBLE, 0, 0, 16, 12]])  # d = 0.5 * 20 = 10 m = d_max -> xi = 1/2
    theta = encode_theta(1, 0, 1, 1)
    expected = table[0, 0] * 0.5 * (1 - table[1, 0]) * table[2, 0] * table[3, 0]
    assert model.observation_probability(np.array([theta]), s, 0)[0] == pytest.approx(expected)
    assert (CFG.sensor.d_max, CFG.sensor.depth_slope) == (10.0, 2.0)
    assert depth_coefficient(10.0, CFG.sensor) == pytest.approx(0.5)
    assert depth_coefficient(0.0, CFG.sensor) == pytest.approx(1 / (1 + np.exp(-20.0)))
    s_occ = np.array([[Context.OCCLUDED, 0, 0, 16, 12]])  # no xi outside Visible
    assert model.observation_probability(np.array([theta]), s_occ, 0)[0] == pytest.approx(
        table[0, 1] * (1 - table[1, 1]) * table[2, 1] * table[3, 1])
    assert decode_theta(theta).tolist() == [1, 0, 1, 1]


def test_the_planner_and_the_filter_share_one_observation_model():
    # p(Theta | s) of a POMDP state is the filter's likelihood of Theta at the state's context,
    # with the robot-target cell distance as the detection distance: the same numbers, exactly.
    model = _model()
    filter_model = ContextEstimator(CFG.context, CFG.sensor).observations
    rng = np.random.default_rng(5)
    states = _random_states(64, rng)
    d = 0.5 * np.hypot(states[:, 1] - states[:, 3], states[:, 2] - states[:, 4])
    for o in range(16):
        planner = model.observation_probability(np.full(64, o), states, 0)
        filt = np.array([filter_model.likelihood(decode_theta(o).astype(float), target_distance=float(di))[c]
                         for c, di in zip(states[:, 0], d)])
        np.testing.assert_array_equal(planner, filt)


def test_sampled_observations_follow_the_observation_model():
    model = _model()
    n = 60_000
    s = np.tile([[Context.OCCLUDED, 3, 3, 5, 5]], (n, 1))
    u = np.random.default_rng(2).random(n)
    nxt, _, obs = model.step(s, u, Action.TRACK)
    occ = nxt[:, 0] == Context.OCCLUDED
    counts = np.bincount(obs[occ], minlength=16)
    expected = model.observation_probability(np.arange(16), np.tile(nxt[occ][:1], (16, 1)), 0) * occ.sum()
    keep = expected > 5
    chi2 = np.sum((counts[keep] - expected[keep]) ** 2 / expected[keep])
    assert chi2 < stats.chi2.ppf(0.999, keep.sum() - 1)


@pytest.mark.parametrize("action, matrix", [(Action.TRACK, "transition_track"), (Action.SEARCH, "transition_search"), (Action.ACTIVE_MOVE, "transition_active_move")])
def test_transition_frequencies_match_the_configured_matrix(action, matrix):
    model = _model(q_star_cell=np.array([4, 4]), person_cells=np.array([[10, 10]]))
    t = np.array(getattr(CFG.context, matrix))
    rng = np.random.default_rng(int(action))
    n = 20_000
    for c in range(4):
        s = np.tile([[c, 2, 2, 6, 6]], (n, 1))
        nxt, _, _ = model.step(s, rng.random(n), int(action))
        counts = np.bincount(nxt[:, 0], minlength=4)
        expected = t[c] * n
        keep = expected > 0
        chi2 = np.sum((counts[keep] - expected[keep]) ** 2 / expected[keep])
        assert chi2 < stats.chi2.ppf(0.999, keep.sum() - 1), (c, counts, expected)
    # the direct Occluded <-> Disappearance transitions are there
    assert t[Context.OCCLUDED, Context.DISAPPEARANCE] > 0 and t[Context.DISAPPEARANCE, Context.OCCLUDED] > 0


def test_rewards_and_robot_moves():
    model = _model(q_star_cell=np.array([4, 4]), person_cells=np.array([[10, 10], [1, 18]]))
    s = np.array([[Context.VISIBLE, 2, 2, 12, 2]] * 3)
    u = np.array([0.0, 0.0, 0.0])  # u = 0: next context is the first with nonzero probability: Visible
    nxt, r, _ = model.step(s, u, np.array([Action.TRACK, Action.SEARCH, Action.ACTIVE_MOVE]))
    assert np.all(nxt[:, 0] == Context.VISIBLE)
    assert r == pytest.approx(0.1 * np.array([0.2, 0.4, 0.9]) + 10.0)
    # Track stops track_distance (1.3 m = 2.6 cells) short of the target along the line
    assert nxt[0, 1:3].tolist() == [9, 2]
    assert nxt[1, 1:3].tolist() == [10, 10]  # nearest person
    assert nxt[2, 1:3].tolist() == [4, 4]  # q*
    u_last = np.array([0.999999])
    nxt, r, _ = model.step(s[:1], u_last, Action.TRACK)
    assert nxt[0, 0] == Context.IRRECOVERABLE and r[0] == pytest.approx(0.02)


def test_bad_input_is_rejected_with_a_clear_error():
    planner = ContextPlanner(CFG, np.random.default_rng(0))
    inp = _input(Context.VISIBLE)
    inp.context_belief = np.array([np.nan, 0, 0, 1])
    with pytest.raises(InvalidInputError, match="context_belief"):
        planner.decide(inp)
    inp = _input(Context.VISIBLE, info_gain=(1.0, 2.0))
    with pytest.raises(InvalidInputError, match="info_gain"):
        planner.decide(inp)
