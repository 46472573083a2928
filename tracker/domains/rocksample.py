"""RockSample(n, k) (Smith & Simmons, UAI 2004), the DESPOT benchmark domain.

A rover on an n x n grid knows its position and the rocks' positions but not which rocks are
good. Actions: North, South, East, West (0-3), Sample (4), Check_i (5 + i). Sampling the rock
under the rover gives +10 if it is good (it then turns bad) and -10 if bad; sampling where there
is no rock gives -10 too. Moving East off the grid gives +10 and ends the episode; other moves into
the border leave the rover in place. Check_i returns the rock's true quality with probability
(1 + eta) / 2, eta = 2^(-d / 20) the sensor efficiency at Euclidean distance d. Discount 0.95.

A state is one int64: cell * 2^k + rock bits (bit i set = rock i good), with cell = x * n + y and
cell = n^2 meaning terminal. Observations: 0 none, 1 good, 2 bad. The upper bound is the exact
value of the fully observable MDP, computed once by a dynamic programme over (rock, set of good
rocks); the default policy goes to the nearest rock that most of a node's scenarios believe good,
samples it, and exits east when none is left.
"""

from __future__ import annotations

import numpy as np

from ..pomdp import ModelDefaults

__all__ = ["RockSample", "ROCKSAMPLE_LAYOUTS"]

NORTH, SOUTH, EAST, WEST, SAMPLE = range(5)

ROCKSAMPLE_LAYOUTS: dict[tuple[int, int], tuple[tuple[int, int], list[tuple[int, int]]]] = {
    (7, 8): ((0, 3), [(2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6)]),
    (11, 11): ((0, 5), [(0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8), (6, 1), (9, 3), (9, 9)]),
}
"""Fixed benchmark layouts (start, rock positions as (x, y)) of the standard RockSample maps."""


class RockSample(ModelDefaults):
    """RockSample(n, k); fixed layouts for (7, 8) and (11, 11), random rocks from ``seed`` otherwise."""

    num_observations = 3

    def __init__(self, n: int, k: int, *, seed: int = 0, discount: float = 0.95, half_efficiency_distance: float = 20.0):
        if n < 1 or k < 1 or k > 20:
            raise ValueError(f"rocksample: need n >= 1 and 1 <= k <= 20, got n={n}, k={k}")
        self.n, self.k = n, k
        self.discount = discount
        self.num_actions = 5 + k
        self.half_efficiency_distance = half_efficiency_distance
        if (n, k) in ROCKSAMPLE_LAYOUTS:
            start, rocks = ROCKSAMPLE_LAYOUTS[(n, k)]
        else:
            rng = np.random.default_rng(seed)
            cells = rng.choice(n * n, size=k, replace=False)
            rocks = [(int(c // n), int(c % n)) for c in cells]
            start = (0, n // 2)
        self.start = start
        self.rocks = np.array(rocks, np.int64)
        self.terminal_cell = n * n
        self._nb = 1 << k
        # rock index under each cell (-1 none)
        self._rock_at = np.full(n * n + 1, -1, np.int64)
        for i, (x, y) in enumerate(rocks):
            self._rock_at[x * n + y] = i
        self._tables()
        self._mdp_w = self._rock_dp()

    # -- encoding -------------------------------------------------------------------------------
    def encode(self, x, y, bits) -> np.ndarray:
        return (np.asarray(x) * self.n + np.asarray(y)) * self._nb + np.asarray(bits)

    def decode(self, states: np.ndarray):
        cell, bits = np.divmod(states, self._nb)
        return cell, bits

    has_terminal_states = True

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        return states // self._nb == self.terminal_cell

    # -- model interface ------------------------------------------------------------------------
    def _tables(self) -> None:
        """Per (cell, action) tables: next cell, move reward, and per (cell, rock) check accuracy."""
        n, na = self.n, self.num_actions
        nc = n * n + 1
        nxt = np.zeros((nc, na), np.int64)
        rew = np.zeros((nc, na))
        for c in range(n * n):
            x, y = divmod(c, n)
            nxt[c] = c
            nxt[c, NORTH] = x * n + min(y + 1, n - 1)
            nxt[c, SOUTH] = x * n + max(y - 1, 0)
            nxt[c, WEST] = max(x - 1, 0) * n + y
            if x == n - 1:
                nxt[c, EAST] = self.terminal_cell
                rew[c, EAST] = 10.0
            else:
                nxt[c, EAST] = (x + 1) * n + y
        nxt[self.terminal_cell] = self.terminal_cell
        self._next_cell = nxt.reshape(-1)
        self._move_reward = rew.reshape(-1)
        xs, ys = np.divmod(np.arange(nc), n)
        d = np.hypot(xs[:, None] - self.rocks[None, :, 0], ys[:, None] - self.rocks[None, :, 1])
        self._p_correct = (1.0 + np.power(2.0, -d / self.half_efficiency_distance)) / 2.0  # (cells, k)

    def step(self, states, random_numbers, action):
        a = np.broadcast_to(np.asarray(action, np.int64), states.shape)
        cell, bits = np.divmod(states, self._nb)
        sa = cell * self.num_actions + a
        new_cell = self._next_cell[sa]
        rew = self._move_reward[sa]
        # Sample: the rock under the rover (none on the terminal cell, where every action is a no-op)
        rock = self._rock_at[cell]
        sampling = (a == SAMPLE) & (cell != self.terminal_cell)
        good = (rock >= 0) & (((bits >> np.maximum(rock, 0)) & 1) == 1)
        rew = rew + np.where(sampling, np.where(good, 10.0, -10.0), 0.0)
        new_bits = np.where(sampling & good, bits & ~(1 << np.maximum(rock, 0)), bits)
        # Check_i: the true quality with probability (1 + eta) / 2
        checking = (a >= 5) & (cell != self.terminal_cell)
        ci = np.clip(a - 5, 0, self.k - 1)
        truth_good = ((bits >> ci) & 1) == 1
        correct = random_numbers < self._p_correct[cell, ci]
        obs = np.where(checking, np.where(correct == truth_good, 1, 2), 0)
        return new_cell * self._nb + new_bits, rew, obs.astype(np.int64)

    def observation_probability(self, observations, states, action):
        a = np.broadcast_to(np.asarray(action, np.int64), states.shape)
        cell, bits = self.decode(states)
        term = cell == self.terminal_cell
        x, y = np.divmod(np.where(term, 0, cell), self.n)
        checking = (a >= 5) & ~term
        ci = np.clip(a - 5, 0, self.k - 1)
        d = np.hypot(x - self.rocks[ci, 0], y - self.rocks[ci, 1])
        eta = np.power(2.0, -d / self.half_efficiency_distance)
        truth = np.where(((bits >> ci) & 1) == 1, 1, 2)
        p_check = np.where(observations == truth, (1.0 + eta) / 2.0, np.where(observations == 0, 0.0, (1.0 - eta) / 2.0))
        return np.where(checking, p_check, (observations == 0).astype(np.float64))

    def sample_initial(self, n, rng):
        bits = rng.integers(0, self._nb, size=n)
        return self.encode(np.full(n, self.start[0]), np.full(n, self.start[1]), bits).astype(np.int64)

    def tail_value(self, states):
        """Value of driving East until the exit: the blind tail of a truncated rollout."""
        cell, _ = self.decode(states)
        term = cell == self.terminal_cell
        return np.where(term, 0.0, self._exit_value(np.where(term, 0, cell) // self.n))

    def upper_bound(self, states):
        cell, bits = self.decode(states)
        term = cell == self.terminal_cell
        x, y = np.divmod(np.where(term, 0, cell), self.n)
        return np.where(term, 0.0, self._value_from(x, y, bits))

    def default_policy(self, states, groups, num_groups):
        n, k = self.n, self.k
        cell, bits = self.decode(states)
        live = cell != self.terminal_cell
        cnt = np.bincount(groups[live], minlength=num_groups).astype(np.float64)
        good = np.unpackbits(np.where(live, bits, 0).astype("<u4").view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")[:, :k]
        if len(groups) and np.all(groups[1:] >= groups[:-1]):  # contiguous groups: one reduceat
            starts = np.searchsorted(groups, np.arange(num_groups))
            present = np.bincount(groups, minlength=num_groups) > 0
            share = np.zeros((num_groups, k))
            share[present] = np.add.reduceat(good.astype(np.int32), starts[present], axis=0)
        else:
            flat = (groups[:, None] * k + np.arange(k)).ravel()
            share = np.bincount(flat, weights=good.ravel(), minlength=num_groups * k).reshape(num_groups, k)
        believed = share > 0.5 * np.maximum(cnt, 1)[:, None]
        pos = np.zeros(num_groups, np.int64)
        pos[groups[live]] = cell[live]  # a group shares its position (moves are deterministic)
        gx, gy = np.divmod(pos, n)
        dist = np.abs(gx[:, None] - self.rocks[None, :, 0]) + np.abs(gy[:, None] - self.rocks[None, :, 1])
        dist = np.where(believed, dist, 10**6)
        target = dist.argmin(axis=1)
        any_good = believed.any(axis=1)
        tx, ty = self.rocks[target, 0], self.rocks[target, 1]
        act = np.where(tx > gx, EAST, np.where(tx < gx, WEST, np.where(ty > gy, NORTH, np.where(ty < gy, SOUTH, SAMPLE))))
        return np.where(any_good, act, EAST).astype(np.int64)

    def default_policy_value(self, states, groups, num_groups):
        """Exact discounted return of :meth:`default_policy` from each row, without stepping.

        The policy's path is the same for all rows of a group: it visits the group's believed-good
        rocks greedily by Manhattan distance (sampling a rock removes it from the set, and no other
        share changes), then drives east. A row earns +10 or -10 at each visit by its own rock bit.
        """
        n, k, g = self.n, self.k, self.discount
        cell, bits = self.decode(states)
        live = cell != self.terminal_cell
        good = np.unpackbits(np.where(live, bits, 0).astype("<u4").view(np.uint8).reshape(-1, 4), axis=1, bitorder="little")[:, :k]
        flat = (groups[:, None] * k + np.arange(k)).ravel()
        share = np.bincount(flat, weights=good.ravel(), minlength=num_groups * k).reshape(num_groups, k)
        cnt = np.bincount(groups[live], minlength=num_groups)
        remaining = share > 0.5 * np.maximum(cnt, 1)[:, None]
        pos = np.zeros(num_groups, np.int64)
        pos[groups[live]] = cell[live]
        gx, gy = np.divmod(pos, n)
        t = np.zeros(num_groups)
        value = np.zeros(len(states))
        ar = np.arange(num_groups)
        for _ in range(k):
            active = remaining.any(axis=1)
            if not active.any():
                break
            d = np.abs(gx[:, None] - self.rocks[None, :, 0]) + np.abs(gy[:, None] - self.rocks[None, :, 1])
            j = np.where(remaining, d, 10**6).argmin(axis=1)
            t = np.where(active, t + d[ar, j], t)
            sign = np.where(good[np.arange(len(states)), j[groups]] == 1, 10.0, -10.0)
            value += np.where(active[groups], g ** t[groups] * sign, 0.0)
            t = np.where(active, t + 1, t)
            gx = np.where(active, self.rocks[j, 0], gx)
            gy = np.where(active, self.rocks[j, 1], gy)
            remaining[ar[active], j[active]] = False
        value += 10.0 * g ** (t + n - 1 - gx)[groups]
        return np.where(live, value, 0.0)

    # -- exact MDP value ------------------------------------------------------------------------
    def _exit_value(self, x):
        return 10.0 * self.discount ** (self.n - 1 - np.asarray(x))

    def _rock_dp(self) -> np.ndarray:
        """W[r, S] = optimal MDP value standing on rock r with set S of good rocks (r not in S)."""
        k, g = self.k, self.discount
        subsets = np.arange(self._nb)
        dist = np.abs(self.rocks[:, None, 0] - self.rocks[None, :, 0]) + np.abs(self.rocks[:, None, 1] - self.rocks[None, :, 1])
        w = np.repeat(self._exit_value(self.rocks[:, 0])[:, None], self._nb, axis=1)
        for _ in range(k):
            nw = np.repeat(self._exit_value(self.rocks[:, 0])[:, None], self._nb, axis=1)
            for j in range(k):
                has = (subsets >> j) & 1 == 1
                rest = subsets & ~(1 << j)
                gain = np.where(has, 10.0 + g * w[j, rest], -np.inf)  # sample j, continue from j
                np.maximum(nw, (g ** dist[:, j])[:, None] * gain[None, :], out=nw)
            if np.array_equal(nw, w):
                break
            w = nw
        return w

    def _value_from(self, x, y, bits):
        best = self._exit_value(x).astype(np.float64)
        for j in range(self.k):
            has = ((bits >> j) & 1) == 1
            d = np.abs(x - self.rocks[j, 0]) + np.abs(y - self.rocks[j, 1])
            cand = self.discount**d * (10.0 + self.discount * self._mdp_w[j, bits & ~(1 << j)])
            best = np.where(has, np.maximum(best, cand), best)
        return best
