"""The context POMDP of section 3.3: decisions per context, observation model, transitions, rewards."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tracker.config import TrackerConfig
from tracker.context import ContextEstimator, decode_theta, encode_theta
from tracker.action_models import ActionModels
from tracker.context_pomdp import ContextPlanner, ContextPOMDP, PlanningInput
from tracker.sensor import depth_coefficient
from tracker.types import Action, Context, InvalidInputError, WorldMap

CFG = TrackerConfig()


def _input(context: Context, *, people=np.zeros((0, 3)), info_gain=(0.5, 0.5, 0.5), sight=(1.0, 1.0, 1.0)) -> PlanningInput:
    b = np.full(4, 1e-3)
    b[context] = 1.0
    rng = np.random.default_rng(0)
    parts = np.array([2.0, 1.0, 0.8]) + rng.normal(0, 0.3, size=(500, 3))
    models = ActionModels(sight=np.repeat(np.asarray(sight, float)[:, None], 500, axis=1), hit_time=np.ones((3, 500)),
                          fail_time=np.full(3, 2.0), weights=np.full(500, 1 / 500))
    return PlanningInput(context_belief=b, particles=parts, weights=np.ones(500), q=np.array([0.0, 0.0, 0.0, 0.0, 0.0]),
                         q_star=np.array([2.5, 2.0, 0.0, 0.0, 0.0]), people=people, info_gain=np.asarray(info_gain), world=WorldMap(),
                         action_models=models)


def test_planner_is_reproducible_with_a_trial_budget():
    cfg = CFG.replace(planner__max_trials=30)
    a = ContextPlanner(cfg, np.random.default_rng(9)).decide(_input(Context.OCCLUDED, sight=(0, 0, 1)))
    b = ContextPlanner(cfg, np.random.default_rng(9)).decide(_input(Context.OCCLUDED, sight=(0, 0, 1)))
    assert (a.action, a.lower_bound, a.upper_bound) == (b.action, b.lower_bound, b.upper_bound)
    assert a.trials == 30 and a.lower_bound <= a.upper_bound + 1e-9


def test_pomcp_method_agrees_on_a_clear_case():
    cfg = CFG.replace(planner__max_trials=600)
    decision = ContextPlanner(cfg, np.random.default_rng(0), method="pomcp").decide(_input(Context.OCCLUDED, sight=(0, 0, 1)))
    assert decision.action == Action.ACTIVE_MOVE


def _model(sight=None, durations=(2.0, 2.0, 2.0), **kw) -> ContextPOMDP:
    sight = np.ones((3, 20)) if sight is None else np.asarray(sight, float)
    return ContextPOMDP(CFG, grid_shape=(20, 20), resolution=0.5, info_gain=np.array([0.2, 0.4, 0.9]), sight=sight,
                        durations=np.asarray(durations, float), **kw)


def _random_states(n: int, rng) -> np.ndarray:
    return np.column_stack([rng.integers(0, 4, n), rng.integers(0, 20, (n, 4)), rng.integers(0, 20, n),
                            rng.integers(0, 2, n)]).astype(np.int64)


def test_observation_probabilities_sum_to_one_over_the_16_thetas():
    model = _model()
    states = _random_states(200, np.random.default_rng(1))
    states[:5, 1:5] = [0, 0, 19, 19]  # far apart: xi(d) well below one
    total = sum(model.observation_probability(np.full(200, o), states, 0) for o in range(16))
    assert np.allclose(total, 1.0)


def test_observation_model_is_the_product_with_the_depth_coefficient():
    model = _model()
    table = np.array(CFG.context.observation_table)
    s = np.array([[Context.VISIBLE, 0, 0, 16, 12, 0, 1]])  # d = 0.5 * 20 = 10 m = d_max -> xi = 1/2
    theta = encode_theta(1, 0, 1, 1)
    expected = table[0, 0] * 0.5 * (1 - table[1, 0]) * table[2, 0] * table[3, 0]
    assert model.observation_probability(np.array([theta]), s, 0)[0] == pytest.approx(expected)
    assert (CFG.sensor.d_max, CFG.sensor.depth_slope) == (10.0, 2.0)
    assert depth_coefficient(10.0, CFG.sensor) == pytest.approx(0.5)
    assert depth_coefficient(0.0, CFG.sensor) == pytest.approx(1 / (1 + np.exp(-20.0)))
    s_occ = np.array([[Context.OCCLUDED, 0, 0, 16, 12, 0, 0]])  # no xi outside Visible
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
    model = _model(sight=np.zeros((3, 20)))  # nothing seen: Occluded stays likely
    n = 60_000
    s = np.tile([[Context.OCCLUDED, 3, 3, 5, 5, 0, 0]], (n, 1))
    u = np.random.default_rng(2).random(n)
    nxt, _, obs = model.step(s, u, Action.TRACK)
    occ = nxt[:, 0] == Context.OCCLUDED
    counts = np.bincount(obs[occ], minlength=16)
    expected = model.observation_probability(np.arange(16), np.tile(nxt[occ][:1], (16, 1)), 0) * occ.sum()
    keep = expected > 5
    chi2 = np.sum((counts[keep] - expected[keep]) ** 2 / expected[keep])
    assert chi2 < stats.chi2.ppf(0.999, keep.sum() - 1)


@pytest.mark.parametrize("action, matrix", [(Action.TRACK, "transition_track"), (Action.SEARCH, "transition_search"), (Action.ACTIVE_MOVE, "transition_active_move")])
def test_transitions_take_visible_from_the_sight_and_the_rest_from_the_table(action, matrix):
    # Scenario 0: the action's views see the target; scenario 1: they do not. p(Visible) follows
    # the sight, except that Track keeps a Visible target in view with T(V, Track, V) per 2 s step
    # and Irrecoverable keeps its row; the other contexts keep the configured proportions of fig. 4.
    sight = np.zeros((3, 2))
    sight[:, 0] = 1.0
    model = _model(sight=sight, q_star_cell=np.array([4, 4]), person_cells=np.array([[10, 10]]))
    t = np.array(getattr(CFG.context, matrix))
    rng = np.random.default_rng(int(action))
    n = 20_000
    for k in range(2):
        for c, v in [(0, 0), (0, 1), (1, 0), (2, 0), (3, 0)]:
            p_vis = float(sight[action, k])
            if c == Context.IRRECOVERABLE:
                p_vis = t[c, Context.VISIBLE]
            elif c == Context.VISIBLE and v == 1 and action == Action.TRACK:
                p_vis = t[c, Context.VISIBLE]  # durations of 2 s: one discount step
            rest = t[c].copy()
            rest[Context.VISIBLE] = 0.0
            expected = (1 - p_vis) * rest / rest.sum()
            expected[Context.VISIBLE] = p_vis
            s = np.tile([[c, 2, 2, 6, 6, k, v]], (n, 1))
            nxt, _, _ = model.step(s, rng.random(n), int(action))
            counts = np.bincount(nxt[:, 0], minlength=4)
            keep = expected * n > 5
            chi2 = np.sum((counts[keep] - expected[keep] * n) ** 2 / (expected[keep] * n))
            assert chi2 < stats.chi2.ppf(0.999, max(keep.sum() - 1, 1)), (k, c, v, counts, expected * n)
            assert np.all(counts[~keep] <= 5 + 3 * np.sqrt(5))
            np.testing.assert_array_equal(nxt[:, 6], nxt[:, 0] == Context.VISIBLE)  # reached Visible: in view


def test_rewards_are_discounted_by_duration_and_earned_by_keeping_the_target_in_view():
    durations = np.array([1.0, 6.0, 12.0])
    model = _model(durations=durations, q_star_cell=np.array([4, 4]), person_cells=np.array([[10, 10], [1, 18]]))
    s = np.array([[Context.VISIBLE, 2, 2, 12, 2, 0, 1]] * 3)
    u = np.array([0.0, 0.0, 0.0])  # u = 0: next context is the first with nonzero probability: Visible
    nxt, r, _ = model.step(s, u, np.array([Action.TRACK, Action.SEARCH, Action.ACTIVE_MOVE]))
    assert np.all(nxt[:, 0] == Context.VISIBLE)
    gamma_a = 0.9 ** (durations / 2.0)
    np.testing.assert_allclose(model.step_discounts(), gamma_a)
    # Track keeps the target in view for its 1 s: R per 2 s; Search and ActiveMove earn their IG only.
    np.testing.assert_allclose(r, gamma_a * (0.1 * np.array([0.2, 0.4, 0.9]) + np.array([10.0 * 0.5, 0.0, 0.0])))
    # Track stops track_distance (1.3 m = 2.6 cells) short of the target along the line
    assert nxt[0, 1:3].tolist() == [9, 2]
    assert nxt[1, 1:3].tolist() == [10, 10]  # nearest person
    assert nxt[2, 1:3].tolist() == [4, 4]  # q*
    s_occ = np.array([[Context.OCCLUDED, 2, 2, 12, 2, 0, 0]])
    nxt, r, _ = model.step(s_occ, np.array([0.0]), Action.ACTIVE_MOVE)  # re-located: no reward for the re-location itself
    assert nxt[0, 0] == Context.VISIBLE and r[0] == pytest.approx(gamma_a[2] * 0.1 * 0.9)


def test_robot_moves_of_every_action_with_and_without_a_person_or_q_star():
    """Track approaches along the line to track_distance and rounds to the nearest cell, Search goes
    to the nearest known person, ActiveMove to q*; without a person or q* the robot stays."""
    rng = np.random.default_rng(9)
    s = _random_states(400, rng)
    s[:, 1:5] = rng.integers(0, 20, (400, 4))
    people = np.array([[3, 17], [15, 4], [9, 9]])
    with_both = _model(q_star_cell=np.array([6, 13]), person_cells=people)
    bare = _model()
    cells = 1.3 / 0.5  # track_distance in cells
    for action in Action:
        got = with_both.step(s, rng.random(400), int(action))[0][:, 1:3]
        stay = bare.step(s, rng.random(400), int(action))[0][:, 1:3]
        for row, g, b in zip(s, got, stay):
            start, target = row[1:3].astype(float), row[3:5].astype(float)
            if action == Action.TRACK:
                d = np.hypot(*(start - target))
                want = np.rint(target + (start - target) * (cells / d if d > cells else 1.0))
                assert g.tolist() == want.tolist() and b.tolist() == want.tolist()
            elif action == Action.SEARCH:
                assert g.tolist() == people[np.argmin(np.hypot(*(start - people).T))].tolist()
                assert b.tolist() == row[1:3].tolist()
            else:
                assert g.tolist() == [6, 13] and b.tolist() == row[1:3].tolist()


def test_upper_bound_is_each_scenarios_exact_mdp_value():
    # An independent value iteration over the scenario's view-contexts must give the same values.
    rng = np.random.default_rng(4)
    sight = (rng.random((3, 6)) < 0.5).astype(float)
    durations = np.array([1.5, 9.0, 7.0])
    model = _model(sight=sight, durations=durations)
    t = model.transition  # (K, 3, 5, 4) from view-contexts (V out of view, O, D, I, V in view) to contexts
    g = model.step_discounts()
    r = model.rewards.expected(t[..., Context.VISIBLE])  # (K, 3, 5)
    reach = [4, 1, 2, 3]  # Visible is reached in view
    v = np.zeros((6, 5))
    for _ in range(5000):
        v = np.max(r + g[None, :, None] * np.einsum("kasc,kc->kas", t, v[:, reach]), axis=1)
    rows = [(c, vis) for c, vis in [(0, 0), (1, 0), (2, 0), (3, 0), (0, 1)]]
    states = np.array([[c, 0, 0, 0, 0, k, vis] for k in range(6) for c, vis in rows])
    expected = np.array([v[k, j] for k in range(6) for j in range(5)])
    np.testing.assert_allclose(model.upper_bound(states), expected, rtol=1e-8)


def test_bad_input_is_rejected_with_a_clear_error():
    planner = ContextPlanner(CFG, np.random.default_rng(0))
    inp = _input(Context.VISIBLE)
    inp.context_belief = np.array([np.nan, 0, 0, 1])
    with pytest.raises(InvalidInputError, match="context_belief"):
        planner.decide(inp)
    inp = _input(Context.VISIBLE, info_gain=(1.0, 2.0))
    with pytest.raises(InvalidInputError, match="info_gain"):
        planner.decide(inp)


def test_the_compiled_step_rejects_rows_out_of_range_instead_of_reading_past_its_tables():
    model = _model()  # 20 scenarios
    s = _random_states(4, np.random.default_rng(3))
    s[:, 5] = 0
    bad = s.copy()
    bad[2, 5] = 20  # no such scenario
    with pytest.raises(InvalidInputError, match="row 2"):
        model.step(bad, np.full(4, 0.5), int(Action.TRACK))
    with pytest.raises(InvalidInputError, match="row 0"):
        model.step(s, np.full(4, 0.5), 3)  # no such action
    bad = s.copy()
    bad[1, 0] = 4  # no such context
    with pytest.raises(InvalidInputError, match="row 1"):
        model.default_policy(bad, np.zeros(4, np.int64), 1)
