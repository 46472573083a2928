"""A toy two-state POMDP (a small tiger problem) with its exact expectimax value, shared by the
solver tests."""

from __future__ import annotations

import numpy as np

from tracker.pomdp import ModelDefaults

LISTEN, OPEN0, OPEN1 = 0, 1, 2
ACC = 0.85  # listening accuracy
GAMMA = 0.95
DONE = 2


class ToyTiger(ModelDefaults):
    """Two hidden states (0, 1) plus a terminal state 2; listen (-1, hears the state with p = ACC),
    open 0 / open 1 (+10 if it matches the state, -20 otherwise, then terminal)."""

    num_actions = 3
    discount = GAMMA

    has_terminal_states = True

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
