"""POMCP (Silver & Veness, NIPS 2010): the Monte-Carlo tree search baseline to DESPOT.

Each simulation draws one start state from the belief, descends the history tree choosing actions
by UCB1 (Q(h, a) + c sqrt(log N(h) / N(h, a)), untried actions first), steps the model's
determinised simulator with a fresh random number, and, at the first new history node, estimates
the value by a rollout. Values are running means of discounted returns. POMCP is sequential by
nature (one state per simulation), so unlike :mod:`tracker.despot` it calls the model with batches
of one; it serves as the ``pomcp`` baseline of the evaluation, over the same models.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .despot import SearchResult
from .pomdp import POMDPModel, StateParticles, search_budget

__all__ = ["PomcpOptions", "Pomcp"]


@dataclass(frozen=True)
class PomcpOptions:
    """Options of POMCP.

    Attributes:
        max_depth: depth of the search (simulations stop there).
        exploration: c of UCB1 (config.planner.pomcp_exploration).
        time_budget_s: budget of one search in seconds of ``clock``; None = simulations only.
        max_simulations: stop after this many simulations (0 = no limit); deterministic when > 0.
        rollout: ``"random"`` uniform actions, or ``"default"`` the model's default policy applied to
            the simulated state alone.
        rollout_depth: if set, rollouts stop after this many steps and add the model's ``tail_value``.
        clock: ``"cpu"`` process time or ``"wall"``.
    """

    max_depth: int = 90
    exploration: float = 10.0
    time_budget_s: float | None = 1.0
    max_simulations: int = 0
    rollout: Literal["random", "default"] = "random"
    rollout_depth: int | None = None
    clock: Literal["cpu", "wall"] = "cpu"

    def __post_init__(self) -> None:
        if self.time_budget_s is None and self.max_simulations <= 0:
            raise ValueError("pomcp: give a time budget or a simulation budget (max_simulations > 0)")

    @classmethod
    def from_planner_config(cls, planner, *, seconds: float | None = None, **overrides) -> "PomcpOptions":
        """Options from :class:`tracker.config.PlannerConfig`; the budget as in
        :meth:`tracker.despot.DespotOptions.from_planner_config` (a trial is a simulation)."""
        time_budget_s, max_simulations = search_budget(planner, planner.time_budget_s if seconds is None else seconds)
        kwargs = dict(
            max_depth=planner.max_depth,
            exploration=planner.pomcp_exploration,
            time_budget_s=time_budget_s,
            max_simulations=max_simulations,
            rollout="default",
            clock="wall",
        )
        kwargs.update(overrides)
        return cls(**kwargs)


class _Node:
    __slots__ = ("n", "n_a", "q", "kids")

    def __init__(self, num_actions: int):
        self.n = 0
        self.n_a = np.zeros(num_actions)
        self.q = np.zeros(num_actions)
        self.kids: dict[tuple[int, int], _Node] = {}


class Pomcp:
    """POMCP over a :class:`tracker.pomdp.POMDPModel` (same interface as :class:`tracker.despot.Despot`)."""

    def __init__(self, model: POMDPModel, options: PomcpOptions, rng: np.random.Generator):
        self.model = model
        self.options = options
        self.rng = rng
        self._step_discount = np.asarray(model.step_discounts(), dtype=np.float64)

    def search(self, belief: StateParticles | np.ndarray) -> SearchResult:
        """Run simulations from the belief; the result's trials count simulations, bounds are max/min Q."""
        opt = self.options
        states = belief.states if isinstance(belief, StateParticles) else np.asarray(belief)
        weights = belief.weights if isinstance(belief, StateParticles) else None
        cum = None if weights is None else np.cumsum(weights)
        na = self.model.num_actions
        root = _Node(na)
        self._nodes = 1
        clock = time.process_time if opt.clock == "cpu" else time.perf_counter
        t_wall, t_cpu, t0 = time.perf_counter(), time.process_time(), clock()
        sims = 0
        while True:
            if opt.max_simulations > 0 and sims >= opt.max_simulations:
                break
            if opt.time_budget_s is not None and clock() - t0 >= opt.time_budget_s:
                break
            i = min(int(np.searchsorted(cum, self.rng.random(), side="right")), len(states) - 1) if cum is not None else int(self.rng.integers(len(states)))
            self._simulate(states[i : i + 1], root, 0)
            sims += 1
        tried = root.n_a > 0
        q = np.where(tried, root.q, -np.inf)
        action = int(np.argmax(q)) if tried.any() else 0
        return SearchResult(
            action=action,
            lower_bound=float(q[action]) if tried.any() else float("nan"),
            upper_bound=float(np.max(q)) if tried.any() else float("nan"),
            regularized_upper_bound=float(np.max(q)) if tried.any() else float("nan"),
            trials=sims,
            nodes=self._nodes,
            elapsed_s=time.perf_counter() - t_wall,
            cpu_s=time.process_time() - t_cpu,
            action_lower_bounds=np.where(tried, root.q, np.nan),
            action_upper_bounds=np.where(tried, root.q, np.nan),
        )

    def _ucb(self, node: _Node) -> int:
        untried = np.flatnonzero(node.n_a == 0)
        if len(untried):
            return int(untried[self.rng.integers(len(untried))])
        score = node.q + self.options.exploration * np.sqrt(math.log(node.n) / node.n_a)
        return int(np.argmax(score))

    def _simulate(self, s: np.ndarray, node: _Node, depth: int) -> float:
        model = self.model
        if depth >= self.options.max_depth:
            return 0.0
        if model.has_terminal_states and bool(model.is_terminal(s)[0]):
            return 0.0
        a = self._ucb(node)
        s2, r, o = model.step(s, self.rng.random(1), a)
        key = (a, int(o[0]))
        child = node.kids.get(key)
        if child is None:
            child = node.kids[key] = _Node(model.num_actions)
            self._nodes += 1
            future = self._rollout(s2, depth + 1)
        else:
            future = self._simulate(s2, child, depth + 1)
        ret = float(r[0]) + self._step_discount[a] * future
        node.n += 1
        node.n_a[a] += 1
        node.q[a] += (ret - node.q[a]) / node.n_a[a]
        return ret

    def _rollout(self, s: np.ndarray, depth: int) -> float:
        model, opt = self.model, self.options
        end = opt.max_depth
        tail = opt.rollout_depth is not None and depth + opt.rollout_depth < end
        if tail:
            end = depth + opt.rollout_depth
        total, scale = 0.0, 1.0
        zero = np.zeros(1, np.int64)
        for _ in range(depth, end):
            if model.has_terminal_states and bool(model.is_terminal(s)[0]):
                return total
            if opt.rollout == "random":
                a = int(self.rng.integers(model.num_actions))
            else:
                a = int(np.asarray(model.default_policy(s, zero, 1))[0])
            s, r, _ = model.step(s, self.rng.random(1), a)
            total += scale * float(r[0])
            scale *= self._step_discount[a]
        if tail:
            total += scale * float(np.asarray(model.tail_value(s))[0])
        return total
