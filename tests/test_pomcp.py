"""POMCP baseline: the expectimax action on the toy POMDP, value convergence, reproducibility."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.pomcp import Pomcp, PomcpOptions

from toy_pomdp import ToyTiger, expectimax, _belief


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
