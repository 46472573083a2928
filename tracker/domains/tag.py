"""Tag (Pineau, Gordon & Thrun, IJCAI 2003), the DESPOT benchmark domain.

A robot and an opponent move on the classic 29-cell map: a 2 x 10 corridor with a 3 x 3 room on
top of columns 5-7::

              [20 21 22]
              [23 24 25]
              [26 27 28]
    [10 11 12 13 14 15 16 17 18 19]
    [ 0  1  2  3  4  5  6  7  8  9]

The robot knows its own cell and sees the opponent only when they share a cell. Actions North,
South, East, West cost -1; Tag gives +10 when the two share a cell (and ends the episode), -10
otherwise. After the robot acts, the opponent moves away from the robot's cell with probability
0.8 (half of it along x, half along y, either way when aligned) and stays otherwise; a move into a
wall leaves it in place. Discount 0.95.

A state is one int64: robot_cell * 29 + opponent_cell, or TERMINAL = 841. All dynamics are tables
indexed by (state, action), so :meth:`Tag.step` is a few gathers over the batch. The upper bound is
the exact value of the fully observable MDP (value iteration once at construction); the default
policy is the reference DESPOT's default for Tag (``MODE-MDP``): the MDP's optimal action in the
mode state of a node's scenarios (the robot cell, which they share, and the most frequent opponent
cell), which tags when the two meet. (Before, it moved along a shortest path to the mode cell; the
MDP action also accounts for the opponent's moves away, and its rollouts are worth more: mean value
-8.6 against -10.8 from 20 initial beliefs, split by observation, to depth 90.)
"""

from __future__ import annotations

import numpy as np

from ..pomdp import ModelDefaults


__all__ = ["Tag", "TAG_CELLS"]

NORTH, SOUTH, EAST, WEST, TAG = range(5)


def _cells() -> list[tuple[int, int]]:
    corridor = [(x, y) for y in (0, 1) for x in range(10)]
    room = [(x, y) for y in (4, 3, 2) for x in (5, 6, 7)]  # drawn top row first, as above
    return corridor + room


TAG_CELLS: list[tuple[int, int]] = _cells()
"""(x, y) of each cell index."""

_MOVES = {NORTH: (0, 1), SOUTH: (0, -1), EAST: (1, 0), WEST: (-1, 0)}


class Tag(ModelDefaults):
    """The Tag POMDP (see module docstring). Observations: 0 opponent not seen, 1 seen, 2 terminal."""

    num_cells = 29
    num_actions = 5
    num_observations = 3
    LUT_BINS = 20

    def __init__(self, *, discount: float = 0.95, tag_reward: float = 10.0, tag_penalty: float = -10.0,
                 move_cost: float = -1.0, move_away_probability: float = 0.8):
        self.discount = discount
        nc = self.num_cells
        self.terminal = nc * nc
        index = {c: i for i, c in enumerate(TAG_CELLS)}
        # robot moves
        move = np.zeros((nc, 5), np.int64)
        for i, (x, y) in enumerate(TAG_CELLS):
            for a in range(5):
                dx, dy = _MOVES.get(a, (0, 0))
                move[i, a] = index.get((x + dx, y + dy), i)
        self._move = move
        # opponent outcomes: for (robot cell, opponent cell) 5 outcomes (+x, -x, +y, -y, stay)
        opp_next = np.zeros((nc, nc, 5), np.int64)
        opp_prob = np.zeros((nc, nc, 5))
        half = move_away_probability / 2.0
        for r, (rx, ry) in enumerate(TAG_CELLS):
            for o, (ox, oy) in enumerate(TAG_CELLS):
                outs = [(index.get((ox + 1, oy), o)), index.get((ox - 1, oy), o), index.get((ox, oy + 1), o), index.get((ox, oy - 1), o), o]
                p = np.zeros(5)
                if ox > rx:
                    p[0] += half
                elif ox < rx:
                    p[1] += half
                else:
                    p[0] += half / 2
                    p[1] += half / 2
                if oy > ry:
                    p[2] += half
                elif oy < ry:
                    p[3] += half
                else:
                    p[2] += half / 2
                    p[3] += half / 2
                p[4] = 1.0 - p[:4].sum()
                opp_next[r, o] = outs
                opp_prob[r, o] = p
        ns = nc * nc + 1
        # tables over (state, action, outcome)
        nxt = np.full((ns, 5, 5), self.terminal, np.int64)
        cum = np.ones((ns, 5, 5))
        rew = np.zeros((ns, 5))
        for s in range(nc * nc):
            r, o = divmod(s, nc)
            for a in range(5):
                if a == TAG:
                    if r == o:
                        rew[s, a] = tag_reward
                        continue  # -> terminal
                    rew[s, a] = tag_penalty
                    r2 = r
                else:
                    rew[s, a] = move_cost
                    r2 = move[r, a]
                nxt[s, a] = r2 * nc + opp_next[r, o]
                cum[s, a] = np.cumsum(opp_prob[r, o])
        cum[:, :, -1] = 1.0
        self._next, self._cum, self._rew = nxt, cum, rew
        self._rew_flat = rew.reshape(-1)
        # the outcome probabilities are multiples of 1/LUT_BINS, so the outcome of a random number u is
        # a table lookup at floor(u * LUT_BINS): next state = _next_lut[state * 5 + action, bin]
        bins = self.LUT_BINS
        edges = np.rint(cum.reshape(-1, 5) * bins)
        if not np.allclose(edges, cum.reshape(-1, 5) * bins, atol=1e-9):
            raise ValueError(f"tag: move_away_probability must make the outcome probabilities multiples of 1/{bins}")
        k = np.minimum((np.arange(bins)[None, None, :] >= edges[:, :, None]).sum(axis=1), 4)  # (ns*5, bins)
        self._next_lut = np.take_along_axis(nxt.reshape(-1, 5), k, axis=1)
        states_all = np.arange(ns)
        self._opp_of = np.where(states_all == self.terminal, nc, states_all % nc)
        self._rob_of = np.where(states_all == self.terminal, 0, states_all // nc)
        self._obs_of = np.where(states_all == self.terminal, 2, (states_all // nc == states_all % nc).astype(np.int64))
        # shortest-path distances between cells (BFS)
        dist = np.full((nc, nc), 10**6, np.int64)
        for t in range(nc):
            dist[t, t] = 0
            frontier = [t]
            while frontier:
                nf = []
                for c in frontier:
                    for a in range(4):
                        m = move[c, a]
                        if dist[t, m] > dist[t, c] + 1:
                            dist[t, m] = dist[t, c] + 1
                            nf.append(m)
                frontier = nf
        self.distance = dist  # symmetric
        self._mdp_value = self._value_iteration()
        self._mdp_action = self._mdp_q().argmax(axis=1)  # (states,) the MDP's optimal action (first of ties)

    # -- model interface ------------------------------------------------------------------------
    has_terminal_states = True

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        return states == self.terminal

    def step(self, states, random_numbers, action):
        sa = states * 5 + np.asarray(action, np.int64)
        nxt = self._next_lut[sa, (random_numbers * self.LUT_BINS).astype(np.int64)]
        return nxt, self._rew_flat[sa], self._obs_of[nxt]

    def observation_probability(self, observations, states, action):
        terminal = states == self.terminal
        seen = (states // self.num_cells == states % self.num_cells) & ~terminal
        expected = np.where(terminal, 2, seen.astype(np.int64))
        return (expected == observations).astype(np.float64)

    def sample_initial(self, n, rng):
        r = rng.integers(0, self.num_cells, size=n)
        o = rng.integers(0, self.num_cells, size=n)
        return r * self.num_cells + o

    def initial_belief_states(self, robot_cell: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """Particles of b0 given the (known) robot cell: opponent uniform over the cells."""
        return robot_cell * self.num_cells + rng.integers(0, self.num_cells, size=n)

    def tail_value(self, states):
        """Value of moving North forever (-1 a step): the blind tail of a truncated rollout."""
        return np.where(states == self.terminal, 0.0, -1.0 / (1.0 - self.discount))

    def upper_bound(self, states):
        return self._mdp_value[states]

    def default_policy(self, states, groups, num_groups):
        """Per node: the MDP's optimal action in the mode state (robot cell, most frequent opponent cell)."""
        nc = self.num_cells
        counts = np.bincount(groups * (nc + 1) + self._opp_of[states], minlength=num_groups * (nc + 1)).reshape(num_groups, nc + 1)[:, :nc]
        mode = counts.argmax(axis=1)
        live = (states != self.terminal).astype(np.float64)
        n_live = np.bincount(groups, weights=live, minlength=num_groups)
        # a node's scenarios share the robot cell (it is observed), so their mean is that cell
        robot = np.rint(np.bincount(groups, weights=live * self._rob_of[states], minlength=num_groups) / np.maximum(n_live, 1)).astype(np.int64)
        return np.where(n_live > 0, self._mdp_action[robot * nc + mode], TAG)

    # -- helpers --------------------------------------------------------------------------------
    def _mdp_q(self) -> np.ndarray:
        """Q(s, a) of the fully observable MDP from its value function, (states, 5)."""
        prob = np.diff(np.concatenate([np.zeros((self.terminal + 1, 5, 1)), self._cum], axis=2), axis=2)
        q = self._rew + self.discount * np.sum(prob * self._mdp_value[self._next], axis=2)
        q[self.terminal] = 0.0
        return q

    def _value_iteration(self, tol: float = 1e-9) -> np.ndarray:
        ns = self.terminal + 1
        v = np.zeros(ns)
        prob = np.diff(np.concatenate([np.zeros((ns, 5, 1)), self._cum], axis=2), axis=2)
        for _ in range(2000):
            q = self._rew + self.discount * np.sum(prob * v[self._next], axis=2)
            q[self.terminal] = 0.0
            nv = q.max(axis=1)
            if np.max(np.abs(nv - v)) < tol:
                v = nv
                break
            v = nv
        return v
