"""Tag and RockSample against their published definitions (independent computations in the tests)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from tracker.domains import RockSample, Tag
from tracker.domains.rocksample import EAST, NORTH, SAMPLE, WEST
from tracker.domains.tag import TAG, TAG_CELLS
from tracker.pomdp import StateParticles

G = 0.95


# ---------------------------------------------------------------- Tag
def test_tag_map_is_the_29_cell_layout():
    assert len(TAG_CELLS) == 29 and len(set(TAG_CELLS)) == 29
    assert sum(1 for _, y in TAG_CELLS if y <= 1) == 20
    assert {x for x, y in TAG_CELLS if y >= 2} == {5, 6, 7}
    tag = Tag()
    # corridor ends are 9 apart; the room's top-left to the corridor's far corner: |9-5| + |0-4| = 8
    c = {xy: i for i, xy in enumerate(TAG_CELLS)}
    assert tag.distance[c[(0, 0)], c[(9, 0)]] == 9
    assert tag.distance[c[(5, 4)], c[(9, 0)]] == 8
    assert tag.distance[c[(0, 1)], c[(6, 4)]] == 6 + 3


def test_tag_rewards_and_termination():
    tag = Tag()
    same = np.array([7 * 29 + 7])
    apart = np.array([7 * 29 + 3])
    s, r, o = tag.step(same, np.array([0.3]), TAG)
    assert r[0] == 10.0 and tag.is_terminal(s)[0] and o[0] == 2
    s, r, _ = tag.step(apart, np.array([0.3]), TAG)
    assert r[0] == -10.0 and not tag.is_terminal(s)[0]
    for a in range(4):
        _, r, _ = tag.step(apart, np.array([0.3]), a)
        assert r[0] == -1.0
    s, r, o = tag.step(np.array([tag.terminal]), np.array([0.3]), 0)
    assert s[0] == tag.terminal and r[0] == 0.0


def test_tag_opponent_moves_away_with_probability_0_8():
    tag = Tag()
    c = {xy: i for i, xy in enumerate(TAG_CELLS)}
    robot, opp = c[(2, 0)], c[(4, 1)]  # opponent north-east of the robot, free to go east, blocked north
    n = 40_000
    u = np.random.default_rng(0).random(n)
    s, _, _ = tag.step(np.full(n, robot * 29 + opp), u, TAG)  # Tag fails; robot stays
    o2 = s % 29
    freq = {xy: np.mean(o2 == c[xy]) for xy in [(5, 1), (4, 1)]}
    # east (away in x) 0.4; north is a wall so that 0.4 stays, plus the 0.2 stay
    assert freq[(5, 1)] == pytest.approx(0.4, abs=0.01)
    assert freq[(4, 1)] == pytest.approx(0.6, abs=0.01)


def test_tag_upper_bound_is_the_mdp_value():
    tag = Tag()
    c = {xy: i for i, xy in enumerate(TAG_CELLS)}
    # on the opponent's cell: tag at once
    assert tag.upper_bound(np.array([5 * 29 + 5]))[0] == pytest.approx(10.0)
    # Bellman residual of the stored values is zero (independent one-step backup over the outcomes)
    rng = np.random.default_rng(1)
    states = rng.integers(0, 29 * 29, size=50)
    for s in states:
        best = -np.inf
        for a in range(5):
            u = (np.arange(2000) + 0.5) / 2000
            nxt, r, _ = tag.step(np.full(2000, s), u, a)
            best = max(best, r[0] + G * tag.upper_bound(nxt).mean())
        assert tag.upper_bound(np.array([s]))[0] == pytest.approx(best, abs=1e-6)
    # a cornered opponent at distance one: one move then the tag, 10 gamma - 1 at most
    s = c[(8, 0)] * 29 + c[(9, 0)]
    assert tag.upper_bound(np.array([s]))[0] <= -1 + G * 10 + 1e-9


def test_tag_observation_probability_is_an_indicator_of_the_shared_cell():
    tag = Tag()
    states = np.array([3 * 29 + 3, 3 * 29 + 4, tag.terminal])
    for o, expected in [(0, [0, 1, 0]), (1, [1, 0, 0]), (2, [0, 0, 1])]:
        assert tag.observation_probability(np.full(3, o), states, 0).tolist() == expected


# ---------------------------------------------------------------- RockSample
def test_rocksample_fixed_layouts_and_random_from_seed():
    rs = RockSample(7, 8)
    assert rs.start == (0, 3) and rs.rocks.tolist()[0] == [2, 0] and len(rs.rocks) == 8
    assert RockSample(11, 11).start == (0, 5)
    a, b, c = RockSample(15, 15, seed=4), RockSample(15, 15, seed=4), RockSample(15, 15, seed=5)
    assert np.array_equal(a.rocks, b.rocks) and not np.array_equal(a.rocks, c.rocks)
    assert len({tuple(r) for r in a.rocks}) == 15


def test_rocksample_sample_exit_and_check_efficiency():
    rs = RockSample(7, 8)
    x, y = rs.rocks[0]
    good = rs.encode(x, y, 0b1)  # rock 0 good
    s, r, _ = rs.step(np.array([good]), np.array([0.5]), SAMPLE)
    assert r[0] == 10.0 and rs.decode(s)[1][0] == 0  # it turns bad
    _, r, _ = rs.step(s, np.array([0.5]), SAMPLE)
    assert r[0] == -10.0
    edge = rs.encode(6, 2, 0)
    s, r, _ = rs.step(np.array([edge]), np.array([0.5]), EAST)
    assert r[0] == 10.0 and rs.is_terminal(s)[0]
    s, r, _ = rs.step(np.array([rs.encode(0, 2, 0)]), np.array([0.5]), WEST)  # border: stays
    assert r[0] == 0.0 and s[0] == rs.encode(0, 2, 0)
    # check accuracy (1 + 2^(-d/20)) / 2 at d = 0 and at the Euclidean distance to a far rock
    n = 40_000
    u = np.random.default_rng(0).random(n)
    _, _, o = rs.step(np.full(n, rs.encode(x, y, 0b1)), u, 5 + 0)
    assert np.all(o == 1)
    far = rs.encode(6, 6, 0b1)
    d = np.hypot(6 - x, 6 - y)
    _, _, o = rs.step(np.full(n, far), u, 5 + 0)
    assert np.mean(o == 1) == pytest.approx((1 + 2 ** (-d / 20)) / 2, abs=0.01)


def test_rocksample_observation_probabilities_sum_to_one():
    rs = RockSample(7, 8)
    states = rs.sample_initial(30, np.random.default_rng(2))
    for a in range(rs.num_actions):
        total = sum(rs.observation_probability(np.full(30, o), states, a) for o in range(3))
        assert np.allclose(total, 1.0)


def _brute_force_mdp(rs: RockSample, x: int, y: int, good: tuple[int, ...]) -> float:
    """Best order of visiting a subset of good rocks then exiting east, by enumeration."""
    best = 10.0 * G ** (rs.n - 1 - x)
    for m in range(1, len(good) + 1):
        for order in itertools.permutations(good, m):
            t, val, px, py = 0, 0.0, x, y
            for j in order:
                rx, ry = rs.rocks[j]
                t += abs(rx - px) + abs(ry - py)
                val += 10.0 * G**t
                t += 1  # the Sample action
                px, py = rx, ry
            val += 10.0 * G ** (t + rs.n - 1 - px)
            best = max(best, val)
    return best


@pytest.mark.parametrize("good", [(), (3,), (0, 5), (1, 2, 6), (0, 3, 4, 7)])
def test_rocksample_upper_bound_is_the_exact_mdp_value(good):
    rs = RockSample(7, 8)
    bits = sum(1 << j for j in good)
    for x, y in [(0, 3), (4, 4), (6, 0)]:
        ub = rs.upper_bound(np.array([rs.encode(x, y, bits)]))[0]
        assert ub == pytest.approx(_brute_force_mdp(rs, x, y, good), rel=1e-9)


def test_particle_belief_update_matches_bayes():
    rs = RockSample(7, 8)
    rng = np.random.default_rng(3)
    belief = StateParticles.from_model(rs, 20_000, rng)
    x, y = rs.rocks[2]
    # a check from distance d: posterior of "rock 2 good" after one "good" reading
    d = np.hypot(x - 0, y - 3)
    acc = (1 + 2 ** (-d / 20)) / 2
    post = belief.update(rs, 5 + 2, 1, rng)
    p_good = np.sum(post.weights * ((rs.decode(post.states)[1] >> 2) & 1))
    assert p_good == pytest.approx(acc, abs=0.015)
    with pytest.raises(ValueError):
        StateParticles(states=np.zeros(3, np.int64), weights=np.zeros(3))


def test_rocksample_default_policy_samples_a_believed_good_rock():
    rs = RockSample(7, 8)
    x, y = rs.rocks[4]
    # all scenarios of the group believe rock 4 good and stand on it -> Sample; none good -> East
    on = np.full(5, rs.encode(x, y, 1 << 4))
    assert rs.default_policy(on, np.zeros(5, np.int64), 1)[0] == SAMPLE
    none = np.full(5, rs.encode(x, y, 0))
    assert rs.default_policy(none, np.zeros(5, np.int64), 1)[0] == EAST
    below = np.full(5, rs.encode(x, y - 1, 1 << 4))
    assert rs.default_policy(below, np.zeros(5, np.int64), 1)[0] == NORTH


def test_rocksample_closed_form_policy_value_equals_the_rollout():
    from tracker.pomdp import rollout_values

    rs = RockSample(7, 8)
    rng = np.random.default_rng(5)
    n = 300
    cells = rng.integers(0, 49, size=n // 3)
    groups = np.repeat(np.arange(n // 3), 3)  # three scenarios per node, same cell, own rocks
    states = cells[groups] * 256 + rng.integers(0, 256, size=n)
    states[:3] = rs.terminal_cell * 256  # a finished node
    closed = rs.default_policy_value(states, groups, n // 3)
    rolled = rollout_values(rs, states, groups, n // 3, rng.random((n, 200)))
    assert np.allclose(closed, rolled, atol=1e-9)
    assert np.any(closed != 0)
