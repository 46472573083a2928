"""POMCP baseline: the expectimax action on the toy POMDP, value convergence, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.pomcp import Pomcp, PomcpOptions

# the toy POMDP of test_despot.py (repeated so that each test file stands alone)
LISTEN, OPEN0, OPEN1 = 0, 1, 2
ACC = 0.85  # listening accuracy
GAMMA = 0.95
DONE = 2


class ToyTiger:
    """Two hidden states (0, 1) plus a terminal state 2; listen (-1, hears the state with p = ACC),
    open 0 / open 1 (+10 if it matches the state, -20 otherwise, then terminal)."""

    num_actions = 3
    discount = GAMMA

    def is_terminal(self, s):
        return s == DONE

    def step(self, s, u, a):
        a = np.broadcast_to(np.asarray(a), s.shape)
        live = s != DONE
        hear = np.where(u < ACC, s, 1 - s)
        rew = np.where(a == LISTEN, -1.0, np.where(a - 1 == s, 10.0, -20.0))
        nxt = np.where(a == LISTEN, s, DONE)
        obs = np.where(a == LISTEN, hear, 2)
        return np.where(live, nxt, DONE), np.where(live, rew, 0.0), np.where(live, obs, 2).astype(np.int64)

    def observation_probability(self, o, s, a):
        a = np.broadcast_to(np.asarray(a), s.shape)
        p_listen = np.where(o == s, ACC, np.where(o == 2, 0.0, 1 - ACC))
        return np.where((a == LISTEN) & (s != DONE), p_listen, (o == 2).astype(float))

    def sample_initial(self, n, rng):
        return rng.integers(0, 2, size=n)

    def upper_bound(self, s):
        return np.where(s == DONE, 0.0, 10.0)

    def default_policy(self, s, groups, num_groups):
        return np.zeros(num_groups, np.int64)  # always listen


def expectimax(p0: float, depth: int) -> np.ndarray:
    """Exact Q(b, a) of the toy at horizon ``depth``; b = P(state 0)."""

    def value(b, d):
        return 0.0 if d == 0 else q(b, d).max()

    def q(b, d):
        open0 = b * 10 + (1 - b) * -20
        open1 = (1 - b) * 10 + b * -20
        p_hear0 = b * ACC + (1 - b) * (1 - ACC)
        b_after0 = b * ACC / p_hear0
        b_after1 = b * (1 - ACC) / (1 - p_hear0)
        listen = -1 + GAMMA * (p_hear0 * value(b_after0, d - 1) + (1 - p_hear0) * value(b_after1, d - 1))
        return np.array([listen, open0, open1])

    return q(p0, depth)


def _belief(p0: float, n: int = 4000) -> np.ndarray:
    k = int(round(p0 * n))
    return np.concatenate([np.zeros(k, np.int64), np.ones(n - k, np.int64)])




@pytest.mark.parametrize("p0", [0.5, 0.97, 0.02])
def test_pomcp_finds_the_expectimax_action(p0):
    depth = 4
    exact = expectimax(p0, depth)
    opts = PomcpOptions(max_depth=depth, exploration=15.0, time_budget_s=None, max_simulations=3000, rollout="default")
    res = Pomcp(ToyTiger(), opts, np.random.default_rng(1)).search(_belief(p0))
    assert res.action == int(np.argmax(exact))
    assert res.trials == 3000
    # the running mean of the chosen action approaches the optimum from below (exploration costs)
    assert res.lower_bound == pytest.approx(exact.max(), abs=1.5)


def test_pomcp_is_reproducible_and_seed_dependent():
    opts = PomcpOptions(max_depth=4, time_budget_s=None, max_simulations=300)
    a = Pomcp(ToyTiger(), opts, np.random.default_rng(4)).search(_belief(0.5))
    b = Pomcp(ToyTiger(), opts, np.random.default_rng(4)).search(_belief(0.5))
    c = Pomcp(ToyTiger(), opts, np.random.default_rng(5)).search(_belief(0.5))
    assert np.array_equal(a.action_lower_bounds, b.action_lower_bounds) and a.nodes == b.nodes
    assert not np.array_equal(a.action_lower_bounds, c.action_lower_bounds)


def test_pomcp_root_values_are_means_of_simulated_returns():
    # at depth 1 Q(listen) is exactly -1, and Q(open) the mean of +10 / -20 over the sampled states
    opts = PomcpOptions(max_depth=1, exploration=1000.0, time_budget_s=None, max_simulations=900)
    res = Pomcp(ToyTiger(), opts, np.random.default_rng(0)).search(_belief(0.5))
    assert res.action_lower_bounds[0] == pytest.approx(-1.0)
    assert res.action_lower_bounds[1] == pytest.approx(-5.0, abs=3.0)
    assert res.action_lower_bounds[2] == pytest.approx(-5.0, abs=3.0)
    assert res.action == 0
