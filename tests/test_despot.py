"""AR-DESPOT: optimal action on a toy POMDP (against brute-force expectimax), anytime monotonicity,
reproducibility, and the Tag CI check against a random policy."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.despot import Despot, DespotOptions
from tracker.domains import Tag
from tracker.pomdp import StateParticles, rollout_values

from toy_pomdp import LISTEN, GAMMA, DONE, ToyTiger, expectimax, _belief

@pytest.mark.parametrize("p0", [0.5, 0.8, 0.97, 0.02])
def test_toy_pomdp_finds_the_expectimax_action(p0):
    depth = 4
    exact = expectimax(p0, depth)
    opts = DespotOptions(num_scenarios=2000, max_depth=depth, regularization=0.0, time_budget_s=None, max_trials=400)
    res = Despot(ToyTiger(), opts, np.random.default_rng(3)).search(_belief(p0))
    assert res.action == int(np.argmax(exact))
    # with the tree fully explored the root's bounds meet at the sample-average optimum
    assert res.lower_bound == pytest.approx(exact.max(), abs=0.6)
    assert res.upper_bound == pytest.approx(res.lower_bound, abs=1e-6)


def test_expectimax_reference_is_right():
    # listening pays at an even belief, opening pays once sure (independent hand computation)
    q = expectimax(0.5, 1)
    assert q == pytest.approx([-1.0, -5.0, -5.0])
    q2 = expectimax(0.5, 2)
    assert q2[LISTEN] == pytest.approx(-1 + GAMMA * (0.85 * 10 - 0.15 * 20))


def test_more_trials_never_lower_the_root_lower_bound():
    tag = Tag()
    rng = np.random.default_rng(0)
    belief = tag.initial_belief_states(5, 500, rng)
    lowers, uppers = [], []
    for trials in (1, 2, 4, 8, 16, 32):
        opts = DespotOptions(num_scenarios=200, max_depth=40, time_budget_s=None, max_trials=trials, rollout_depth=10)
        res = Despot(tag, opts, np.random.default_rng(11)).search(belief)
        lowers.append(res.lower_bound)
        uppers.append(res.upper_bound)
    assert all(b >= a - 1e-12 for a, b in zip(lowers, lowers[1:]))
    assert all(b <= a + 1e-9 for a, b in zip(uppers, uppers[1:]))  # the gap closes from above too
    assert lowers[-1] > lowers[0]
    assert all(lo <= up + 1e-9 for lo, up in zip(lowers, uppers))


def test_same_seed_same_tree():
    tag = Tag()
    belief = tag.initial_belief_states(3, 500, np.random.default_rng(1))
    opts = DespotOptions(num_scenarios=100, max_depth=30, time_budget_s=None, max_trials=25, rollout_depth=10)
    a = Despot(tag, opts, np.random.default_rng(5)).search(belief)
    b = Despot(tag, opts, np.random.default_rng(5)).search(belief)
    c = Despot(tag, opts, np.random.default_rng(6)).search(belief)
    assert (a.action, a.lower_bound, a.upper_bound, a.nodes, a.trials) == (b.action, b.lower_bound, b.upper_bound, b.nodes, b.trials)
    assert np.array_equal(a.action_lower_bounds, b.action_lower_bounds)
    assert (a.lower_bound, a.nodes) != (c.lower_bound, c.nodes)


def test_rollout_value_matches_a_hand_computed_return():
    toy = ToyTiger()
    # always listen from a live state for 3 steps: -1 - g - g^2; from the terminal state: 0
    v = rollout_values(toy, np.array([0, 1, DONE]), np.array([0, 0, 1]), 2, np.full((3, 3), 0.5))
    assert v == pytest.approx([-(1 + GAMMA + GAMMA**2)] * 2 + [0.0])


def _run_tag(policy, episodes: int, rng: np.random.Generator, steps: int = 60) -> float:
    tag = Tag()
    returns = []
    for _ in range(episodes):
        s = tag.sample_initial(1, rng)
        belief = StateParticles(tag.initial_belief_states(int(s[0] // 29), 1000, rng), np.full(1000, 1e-3))
        total, disc = 0.0, 1.0
        for _ in range(steps):
            a = policy(tag, belief)
            s, r, o = tag.step(s, rng.random(1), a)
            total += disc * r[0]
            disc *= tag.discount
            if tag.is_terminal(s)[0]:
                break
            belief = belief.update(tag, a, int(o[0]), rng)
        returns.append(total)
    return float(np.mean(returns))


def test_tag_despot_beats_a_random_policy():
    rng = np.random.default_rng(2024)
    opts = DespotOptions(num_scenarios=64, max_depth=30, time_budget_s=None, max_trials=8, rollout_depth=5)
    despot = Despot(Tag(), opts, np.random.default_rng(7))
    ret_despot = _run_tag(lambda m, b: despot.search(b).action, 6, rng)
    ret_random = _run_tag(lambda m, b: int(rng.integers(5)), 6, rng)
    # random play keeps failing tags (-10) and wandering (-1); planned play tags within a few moves
    assert ret_random < -25.0
    assert ret_despot > ret_random + 15.0
    assert ret_despot > -15.0
