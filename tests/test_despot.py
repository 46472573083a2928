"""AR-DESPOT: optimal action on a toy POMDP (against brute-force expectimax), the blocker pruning of
the trial (FindBlocker / ExploitBlockers on a hand-built tree, and on a search whose bounds are
known), rollouts split by observation, anytime monotonicity, reproducibility, the tree freed when
the search returns, and the Tag CI check against a random policy."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from tracker.despot import Despot, DespotOptions, _Node
from tracker.domains import Tag
from tracker.pomdp import StateParticles, rollout_values

from toy_pomdp import LISTEN, OPEN0, OPEN1, GAMMA, DONE, ToyTiger, expectimax, _belief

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


def test_the_tree_is_freed_when_the_search_returns_not_left_to_the_cyclic_collector():
    # Parent and child nodes refer to each other; left as cycles, each search's tree waits for
    # the collector's oldest generation, and a long run holds several dead trees at once.
    tag = Tag()
    belief = tag.initial_belief_states(3, 500, np.random.default_rng(1))
    opts = DespotOptions(num_scenarios=100, max_depth=30, time_budget_s=None, max_trials=25, rollout_depth=10)
    gc.collect()
    was_enabled = gc.isenabled()
    gc.disable()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        res = Despot(tag, opts, np.random.default_rng(5)).search(belief)
        gc.collect()
        stranded = sum(isinstance(o, _Node) for o in gc.garbage)
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        if was_enabled:
            gc.enable()
    assert res.nodes > 100  # a real tree was built
    assert stranded == 0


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


# -- blockers ---------------------------------------------------------------------------------
LAM = 1.0


def _node(depth, l0, l, mu, u, parent=None, action=-1):
    node = _Node(depth, np.arange(1), np.zeros(1, np.int64), 0.5, l0, u, mu, parent, action=action)
    node.l = l
    return node


def _expanded(node, kids, q_step):
    """Give ``node`` its children per action and QNode bounds consistent with them."""
    node.kids = kids
    node.q_step = np.array(q_step, float)
    node.q_l = node.q_step + np.array([sum(c.l for c in ks) for ks in kids])
    node.q_mu = node.q_step + np.array([sum(c.mu for c in ks) for ks in kids])
    node.q_U = node.q_step + LAM + np.array([sum(c.U for c in ks) for ks in kids])


def _hand_built_tree():
    """root -a0-> {b1, b1s}, root -a1-> {b3}; b1 -a0-> {b2}, b1 -a1-> {b2s}; lambda = 1.

    b1 blocks b2 through the path's count: U(b1) - 2 lambda = 3 <= l0(b1) = 3.5, while at b1 alone
    U(b1) - lambda = 4 > 3.5. b2 is not its own blocker by its utility bound U (4 - 1 > 0), though it
    would be by its regularised mu (0.5 - 1 <= 0); the root is blocked by nothing (20 - 3 > 0).
    """
    root = _node(0, 0.0, 1.0, 19.0, 20.0)
    b1 = _node(1, 3.5, 3.5, 4.8, 5.0, root, 0)
    b1s = _node(1, 1.0, 1.5, 1.8, 2.0, root, 0)
    b3 = _node(1, 2.0, 2.0, 2.5, 3.0, root, 1)
    b2 = _node(2, 0.0, 0.2, 0.5, 4.0, b1, 0)
    b2s = _node(2, 1.0, 1.0, 2.0, 3.0, b1, 1)
    _expanded(b1, [[b2], [b2s]], [-1.0, -1.0])
    _expanded(root, [[b1, b1s], [b3]], [-1.0, -1.0])
    return root, b1, b1s, b3, b2, b2s


def _solver(lam=LAM):
    return Despot(ToyTiger(), DespotOptions(regularization=lam, time_budget_s=None, max_trials=1), np.random.default_rng(0))


def test_find_blocker_is_the_nearest_ancestor_that_cannot_pay_for_the_path():
    root, b1, b1s, b3, b2, b2s = _hand_built_tree()
    solver = _solver()
    assert solver._find_blocker(b2) is b1  # count 2 at b1: 5 - 2 <= 3.5
    assert solver._find_blocker(b1) is None  # count 1 at b1: 5 - 1 > 3.5; root: 20 - 2 > 0
    assert solver._find_blocker(b2s) is b1
    assert solver._find_blocker(root) is None
    b1.U = 4.4  # now 4.4 - 1 <= 3.5: b1 blocks itself, and is still the nearest blocker of b2
    assert solver._find_blocker(b1) is b1
    assert solver._find_blocker(b2) is b1
    b2.U = 0.9  # 0.9 - 1 <= 0: b2 is its own (nearest) blocker
    assert solver._find_blocker(b2) is b2


def test_exploit_blockers_prunes_the_blocked_action_then_moves_up():
    root, b1, b1s, b3, b2, b2s = _hand_built_tree()
    before = {id(n): (n.l, n.mu, n.U) for n in (b1s, b3, b2s)}
    _solver()._exploit_blockers(b2)
    # blocked from above: b2 and its siblings under the same action of b1 (only b2) go to l0
    assert (b2.l, b2.mu, b2.U) == (b2.l0, b2.l0, b2.l0)
    assert (b2s.l, b2s.mu, b2s.U) == before[id(b2s)]  # the other action's child is kept
    # backed up: b1's QNode a0 = rho + l0(b2) = -1, its utility -1 + lambda + 0 = 0, so
    # U(b1) = max(0, U of a1 = -1 + 1 + 3) = 3; then b1 is its own blocker (3 - 1 <= 3.5) and is
    # pruned to its default value, so its gap is closed
    assert b1.q_U[0] == pytest.approx(0.0) and b1.q_mu[0] == pytest.approx(-1.0)
    assert b1.l == pytest.approx(3.5) and b1.mu == pytest.approx(3.5)
    # b1's sibling under a0 and the child under a1 are not pruned (b1 blocked itself), nor is the root
    assert (b1s.l, b1s.mu, b1s.U) == before[id(b1s)]
    assert (b3.l, b3.mu, b3.U) == before[id(b3)]
    # the root's QNode a0 now sums the pruned b1 (mu 3.5) and b1s (mu 1.8): -1 + 5.3
    assert root.q_mu[0] == pytest.approx(-1.0 + 3.5 + 1.8)
    assert root.mu == pytest.approx(max(root.q_mu[0], root.q_mu[1])) and root.mu > root.l


def test_without_regularisation_there_is_no_blocker_step():
    root, b1, b1s, b3, b2, b2s = _hand_built_tree()
    _solver(lam=0.0)._exploit_blockers(b2)
    assert (b2.l, b2.mu, b2.U) == (0.2, 0.5, 4.0) and (b1.l, b1.mu, b1.U) == (3.5, 4.8, 5.0)


def test_a_root_that_blocks_itself_keeps_the_default_policy():
    # U0(root) = 10 (every live state), lambda = 14: U - lambda < l0 = -3.71 (listening for D = 4
    # steps), so the first trial's ExploitBlockers prunes the root: its lower, regularised upper and
    # utility bounds all become l0, and nothing is expanded
    depth = 4
    opts = DespotOptions(num_scenarios=200, max_depth=depth, regularization=14.0, time_budget_s=None, max_trials=5)
    res = Despot(ToyTiger(), opts, np.random.default_rng(0)).search(_belief(0.5))
    l0 = -sum(GAMMA**t for t in range(depth))
    assert res.lower_bound == pytest.approx(l0)
    assert res.upper_bound == pytest.approx(l0)  # the utility bound is pruned too, not left at 10
    assert res.nodes == 1 and res.trials == 1 and res.action == LISTEN


def test_the_regularised_search_returns_the_regularised_value():
    # lambda = 3 on the toy with P(state 1) = 0.97: opening door 1 now (rho = 10 p1 - 20 (1 - p1) - 3,
    # about 6.1: one node whose scenarios all end) beats any tree with a listening node, which pays
    # lambda per node; the search must return exactly that regularised value and close the gap
    opts = DespotOptions(num_scenarios=2000, max_depth=4, regularization=3.0, time_budget_s=None, max_trials=200)
    belief = _belief(0.03)  # P(state 0) = 0.03: door 1 hides the prize
    res = Despot(ToyTiger(), opts, np.random.default_rng(3)).search(belief)
    assert res.action == OPEN1
    p1 = np.mean(np.asarray(belief)[np.random.default_rng(3).integers(0, len(belief), 2000)] == 1)
    assert res.lower_bound == pytest.approx(10 * p1 - 20 * (1 - p1) - 3.0, abs=1e-9)
    assert res.regularized_upper_bound == pytest.approx(res.lower_bound, abs=1e-9)


def test_rollouts_split_by_observation_act_on_what_they_observed():
    # the toy listens while its scenarios disagree: split by what it hears, a group that heard the same
    # thing twice opens; unsplit, the node's group keeps both states and listens to the end
    class Decisive(ToyTiger):
        def default_policy(self, s, groups, num_groups):
            share0 = np.bincount(groups, weights=(s == 0), minlength=num_groups)
            n = np.maximum(np.bincount(groups, minlength=num_groups), 1)
            return np.where(share0 == n, OPEN0, np.where(share0 == 0, OPEN1, LISTEN)).astype(np.int64)

    toy = Decisive()
    states = np.array([0, 1])
    streams = np.array([[0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])  # both hear their true state
    split = rollout_values(toy, states, np.zeros(2, np.int64), 1, streams, split_by_observation=True)
    whole = rollout_values(toy, states, np.zeros(2, np.int64), 1, streams)
    assert split == pytest.approx([-1 + GAMMA * 10] * 2)
    assert whole == pytest.approx([-(1 + GAMMA + GAMMA**2)] * 2)


def test_tag_default_policy_is_the_mdp_action_in_the_mode_state():
    # the reference's MODE-MDP: group 0 (robot at cell 0, opponent mostly at 9) heads east, group 1
    # (robot and most opponents at cell 24) tags; each action is the argmax of the MDP's Q in the mode
    tag = Tag()
    nc = tag.num_cells
    states = np.array([0 * nc + 9, 0 * nc + 9, 0 * nc + 20, 24 * nc + 24, 24 * nc + 24, 24 * nc + 3])
    groups = np.array([0, 0, 0, 1, 1, 1])
    actions = tag.default_policy(states, groups, 2)
    assert actions.tolist() == [2, 4]  # EAST, TAG
    v = tag.upper_bound(np.arange(tag.terminal + 1))  # the exact MDP value
    for s, a in ((0 * nc + 9, actions[0]), (24 * nc + 24, actions[1])):
        q = [tag.step(np.full(tag.LUT_BINS, s), (np.arange(tag.LUT_BINS) + 0.5) / tag.LUT_BINS, b) for b in range(5)]
        q = [float(r.mean() + tag.discount * np.mean(np.where(nxt == tag.terminal, 0.0, v[nxt]))) for nxt, r, _ in q]
        assert int(np.argmax(q)) == a
