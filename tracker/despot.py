"""Anytime regularised DESPOT (Ye, Somani, Hsu & Lee, JAIR 2017), vectorised over scenarios.

The paper (section 3.2, "we utilize an on-line POMDP solver, DESPOT") plans over the context
POMDP with it; the same solver runs the Tag and RockSample validation domains.

A *scenario* phi is a start state drawn from the belief plus a fixed stream of uniform random
numbers, one per depth; with the model's determinised step g(s, a, phi_d) the K scenarios define a
sparse belief tree (a DESPOT). Each belief node b holds the scenarios Phi_b that reach it, and

* l0(b)  = 1/K sum_{phi in Phi_b} gamma^Delta(b) L0(s_phi)            (default policy rollout),
  where gamma^Delta(b) is the product of the step discounts on the path to b (gamma per step for
  a plain POMDP; per action duration for a semi-MDP, ``model.step_discounts``),
* mu0(b) = max(l0(b), 1/K sum gamma^Delta(b) U0(s_phi) - lambda)        (regularised upper bound),
* rho(b, a) = 1/K sum_phi gamma^Delta(b) r(s_phi, a) - lambda,
* l(b)  = max(l0(b),  max_a rho(b, a) + sum_z l(tau(b, a, z))),
* mu(b) = max(l0(b),  max_a rho(b, a) + sum_z mu(tau(b, a, z))),
* U(b)  = max_a (rho(b, a) + lambda) + sum_z U(tau(b, a, z))           (unregularised),

Trials descend by the action of largest mu(b, a) and the observation child of largest weighted
excess uncertainty E(b) = mu(b) - l(b) - |Phi_b|/K xi (mu(b0) - l(b0)); a leaf is expanded by
stepping all its scenarios under all actions in one batched model call and grouping the results by
(action, observation) with ``np.unique``. The search stops at a time budget, a trial budget (which
makes it deterministic for a seeded generator) or when mu(b0) - l(b0) <= epsilon, and acts by the
largest lower bound.

Simplification against the paper's Algorithm 4: there is no separate PRUNE pass; with
mu(b) = max(l0(b), ...) a node whose regularised upper bound drops to its default-policy value has
no gap left, so E(b) <= 0 and trials stop there, which is where PRUNE would cut.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .pomdp import POMDPModel, StateParticles, rollout_values, search_budget

__all__ = ["DespotOptions", "SearchResult", "Despot"]

_OBS_LIMIT = 1 << 40


@dataclass(frozen=True)
class DespotOptions:
    """Solver options; the defaults are the reference implementation's for Tag and RockSample.

    Attributes:
        num_scenarios: K, sampled scenarios (reference: 500).
        max_depth: D, depth of the tree and of the default-policy rollouts (reference: 90).
        regularization: lambda, the pruning constant (reference: 0.01 for Tag, 0 for RockSample).
        xi: target gap reduction factor of the weighted excess uncertainty (reference: 0.95).
        time_budget_s: budget of one search, in seconds of ``clock``; None means trials only.
        max_trials: stop after this many trials (0 = no trial limit); a trial budget is deterministic.
        gap_epsilon: stop when mu(b0) - l(b0) falls below this.
        rollout_depth: if set, default-policy rollouts run this many steps and then add the model's
            ``tail_value`` (the exact value of a blind policy); None rolls out to depth D.
        predictive_stop: for a hard latency bound: the budget also covers building the root, no
            trial starts that the mean trial time says would overrun, and a running trial stops
            expanding at the budget (its path is still backed up). Off, the budget is checked
            before each trial only, as in the reference implementation.
        clock: ``"cpu"`` counts process CPU time of the tree search (as the reference C++ does),
            ``"wall"`` counts wall-clock time (decision latency).
    """

    num_scenarios: int = 500
    max_depth: int = 90
    regularization: float = 0.01
    xi: float = 0.95
    time_budget_s: float | None = 1.0
    max_trials: int = 0
    gap_epsilon: float = 1e-6
    rollout_depth: int | None = None
    predictive_stop: bool = False
    clock: Literal["cpu", "wall"] = "cpu"

    def __post_init__(self) -> None:
        if self.num_scenarios < 1:
            raise ValueError(f"despot: num_scenarios must be >= 1, got {self.num_scenarios}")
        if self.max_depth < 1:
            raise ValueError(f"despot: max_depth must be >= 1, got {self.max_depth}")
        if self.regularization < 0 or not 0 <= self.xi <= 1:
            raise ValueError("despot: regularization must be >= 0 and xi in [0, 1]")
        if self.time_budget_s is None and self.max_trials <= 0:
            raise ValueError("despot: give a time budget or a trial budget (max_trials > 0)")

    @classmethod
    def from_planner_config(cls, planner, *, seconds: float | None = None, **overrides) -> "DespotOptions":
        """Options from :class:`tracker.config.PlannerConfig` (K, D, lambda, xi, budgets).

        The budget follows :func:`tracker.pomdp.search_budget`: the planner's trial budget if
        set, else ``seconds`` (default ``planner.time_budget_s``) of wall time.
        """
        time_budget_s, max_trials = search_budget(planner, planner.time_budget_s if seconds is None else seconds)
        kwargs = dict(
            num_scenarios=planner.num_scenarios,
            max_depth=planner.max_depth,
            regularization=planner.regularization,
            xi=planner.xi,
            time_budget_s=time_budget_s,
            max_trials=max_trials,
            clock="wall",
        )
        kwargs.update(overrides)
        return cls(**kwargs)


@dataclass
class SearchResult:
    """Outcome of one search.

    Attributes:
        action: the chosen action (largest lower bound at the root).
        lower_bound: l(b0), regularised lower bound of the root's value.
        upper_bound: U(b0), unregularised upper bound of the root's value.
        regularized_upper_bound: mu(b0).
        trials: trials run.
        nodes: belief nodes in the tree.
        elapsed_s: wall time of the tree search (after the root is built).
        cpu_s: process CPU time of the tree search.
        action_lower_bounds: rho(b0, a) + sum l(children) per action (NaN if the root is unexpanded).
        action_upper_bounds: rho(b0, a) + sum mu(children) per action.
    """

    action: int
    lower_bound: float
    upper_bound: float
    regularized_upper_bound: float
    trials: int
    nodes: int
    elapsed_s: float
    cpu_s: float
    action_lower_bounds: np.ndarray = field(repr=False)
    action_upper_bounds: np.ndarray = field(repr=False)


class _Node:
    __slots__ = ("depth", "disc", "idx", "states", "weight", "l0", "l", "mu", "U", "parent", "rsum", "kids")

    def __init__(self, depth: int, idx: np.ndarray, states: np.ndarray, weight: float, l0: float, u0: float, mu0: float, parent,
                 disc: float = 1.0):
        self.depth = depth
        self.disc = disc  # gamma^Delta(b): the product of the step discounts on the path from the root
        self.idx = idx
        self.states = states
        self.weight = weight
        self.l0 = l0
        self.l = l0
        self.mu = mu0
        self.U = u0
        self.parent = parent
        self.rsum: np.ndarray | None = None  # (A,) 1/K sum gamma^Delta(b) r, unregularised
        self.kids: list[list[_Node]] | None = None


class Despot:
    """Anytime regularised DESPOT over a :class:`tracker.pomdp.POMDPModel`.

    Args:
        model: the POMDP (batched, determinised).
        options: solver options.
        rng: the generator that draws scenarios; a seed and a trial budget reproduce the tree.
    """

    def __init__(self, model: POMDPModel, options: DespotOptions, rng: np.random.Generator):
        self.model = model
        self.options = options
        self.rng = rng
        self._nodes = 0
        self._deadline: float | None = None
        self._clock = time.perf_counter

    # -- public -------------------------------------------------------------------------------
    def search(self, belief: StateParticles | np.ndarray) -> SearchResult:
        """Build a DESPOT from the belief (a StateParticles or an (N, ...) array of equally weighted states)."""
        opt = self.options
        k = opt.num_scenarios
        if isinstance(belief, StateParticles):
            starts = belief.sample(k, self.rng)
        else:
            belief = np.asarray(belief)
            if len(belief) == 0:
                raise ValueError("despot: the belief has no particles")
            starts = belief[self.rng.integers(0, len(belief), size=k)] if len(belief) != k else belief
        self._t_start = (time.process_time if opt.clock == "cpu" else time.perf_counter)() if opt.predictive_stop else None
        self._streams = self.rng.random((k, opt.max_depth))
        self._nodes = 0
        root = self._make_root(starts)

        clock = time.process_time if opt.clock == "cpu" else time.perf_counter
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        t0 = self._t_start if self._t_start is not None else clock()
        self._clock = clock
        self._deadline = t0 + opt.time_budget_s if (opt.predictive_stop and opt.time_budget_s is not None) else None
        trials = 0
        while True:
            if opt.max_trials > 0 and trials >= opt.max_trials:
                break
            if opt.time_budget_s is not None:
                spent = clock() - t0
                ahead = spent / trials if (opt.predictive_stop and trials) else 0.0
                if spent + ahead >= opt.time_budget_s:
                    break
            if root.mu - root.l <= opt.gap_epsilon:
                break
            leaf = self._explore(root)
            self._backup(leaf)
            trials += 1
        elapsed, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu

        a_lower, a_upper = self._action_values(root)
        if root.kids is None or root.l0 > np.max(a_lower):
            action = int(np.asarray(self.model.default_policy(root.states, np.zeros(k, np.int64), 1))[0])
        else:
            action = int(np.argmax(a_lower))
        return SearchResult(
            action=action,
            lower_bound=float(root.l),
            upper_bound=float(root.U),
            regularized_upper_bound=float(root.mu),
            trials=trials,
            nodes=self._nodes,
            elapsed_s=elapsed,
            cpu_s=cpu,
            action_lower_bounds=a_lower,
            action_upper_bounds=a_upper,
        )

    # -- tree ---------------------------------------------------------------------------------
    def _make_root(self, starts: np.ndarray) -> _Node:
        k = self.options.num_scenarios
        idx = np.arange(k)
        values = self._rollout(starts, np.zeros(k, np.int64), 1, idx, 0)
        l0 = float(values.sum() / k)
        u0 = float(np.asarray(self.model.upper_bound(starts), dtype=np.float64).sum() / k)
        u0 = max(u0, l0)
        self._nodes = 1
        return _Node(0, idx, starts, 1.0, l0, u0, max(l0, u0 - self.options.regularization), None)

    def _rollout(self, states, groups, num_groups, idx, depth) -> np.ndarray:
        closed_form = self.model.default_policy_value(states, groups, num_groups)
        if closed_form is not None:  # the model evaluates its policy without stepping
            return np.asarray(closed_form, dtype=np.float64)
        end = self.options.max_depth
        tail = False
        if self.options.rollout_depth is not None and depth + self.options.rollout_depth < end:
            end, tail = depth + self.options.rollout_depth, True
        return rollout_values(self.model, states, groups, num_groups, self._streams[idx, depth:end], tail=tail)

    def _excess(self, node: _Node, root_gap: float) -> float:
        """E(b) = mu(b) - l(b) - |Phi_b|/K xi (mu(b0) - l(b0))."""
        return (node.mu - node.l) - node.weight * self.options.xi * root_gap

    def _explore(self, root: _Node) -> _Node:
        d_max = self.options.max_depth
        root_gap = root.mu - root.l
        b = root
        while b.depth < d_max and self._excess(b, root_gap) > 0:
            if b.kids is None:
                if self._deadline is not None and self._clock() >= self._deadline:
                    break  # anytime: stop mid-trial at the budget, back up what was expanded
                self._expand(b)
            _, a_mu = self._action_values(b)
            a_star = int(np.argmax(a_mu))
            kids = b.kids[a_star]
            b = max(kids, key=lambda c: self._excess(c, root_gap))
        return b

    def _expand(self, b: _Node) -> None:
        """Step all of b's scenarios under every action in one call; one child per (action, observation)."""
        model, opt = self.model, self.options
        k, n, na = opt.num_scenarios, len(b.idx), model.num_actions
        step_discount = np.asarray(model.step_discounts(), dtype=np.float64)
        rows = np.tile(np.arange(n), na)
        acts = np.repeat(np.arange(na, dtype=np.int64), n)
        u = self._streams[b.idx, b.depth][rows]
        nxt, rew, obs = model.step(b.states[rows], u, acts)
        obs = np.asarray(obs, dtype=np.int64)
        if np.any(obs < 0) or np.any(obs >= _OBS_LIMIT):
            raise ValueError("despot: observations must be integers in [0, 2**40)")
        b.rsum = b.disc * np.bincount(acts, weights=rew, minlength=na) / k

        keys, inv = np.unique(acts * _OBS_LIMIT + obs, return_inverse=True)
        inv = inv.reshape(-1)
        g = len(keys)
        depth = b.depth + 1
        # rows sorted by child, so each child's scenarios are contiguous (models may exploit it)
        order = np.argsort(inv, kind="stable")
        inv, nxt, rows = inv[order], nxt[order], rows[order]
        child_idx = b.idx[rows]
        child_disc = b.disc * step_discount[keys // _OBS_LIMIT]  # (g,) gamma^Delta of each child
        if depth < opt.max_depth:
            values = self._rollout(nxt, inv, g, child_idx, depth)
            lsum = child_disc * np.bincount(inv, weights=values, minlength=g) / k
            ub = np.asarray(model.upper_bound(nxt), dtype=np.float64)
            usum = child_disc * np.bincount(inv, weights=ub, minlength=g) / k
        else:
            lsum = np.zeros(g)
            usum = np.zeros(g)
        bounds = np.concatenate([[0], np.cumsum(np.bincount(inv, minlength=g))])
        kids: list[list[_Node]] = [[] for _ in range(na)]
        lam = opt.regularization
        for j in range(g):
            sel = slice(bounds[j], bounds[j + 1])
            l0 = float(lsum[j])
            u0 = max(float(usum[j]), l0)
            mu0 = max(l0, u0 - lam) if depth < opt.max_depth else l0
            child = _Node(depth, child_idx[sel], nxt[sel], (bounds[j + 1] - bounds[j]) / k, l0, u0 if depth < opt.max_depth else l0, mu0, b,
                          disc=float(child_disc[j]))
            kids[int(keys[j] // _OBS_LIMIT)].append(child)
        self._nodes += g
        b.kids = kids
        self._update(b)

    def _action_values(self, b: _Node) -> tuple[np.ndarray, np.ndarray]:
        """(rho(b, a) + sum l(children), rho(b, a) + sum mu(children)) per action."""
        na = self.model.num_actions
        if b.kids is None:
            return np.full(na, np.nan), np.full(na, np.nan)
        lam = self.options.regularization
        lo = np.array([b.rsum[a] - lam + sum(c.l for c in b.kids[a]) for a in range(na)])
        hi = np.array([b.rsum[a] - lam + sum(c.mu for c in b.kids[a]) for a in range(na)])
        return lo, hi

    def _update(self, b: _Node) -> None:
        lo, hi = self._action_values(b)
        up = np.array([b.rsum[a] + sum(c.U for c in b.kids[a]) for a in range(self.model.num_actions)])
        b.l = max(b.l0, float(lo.max()), b.l)
        b.mu = max(b.l0, float(hi.max()))
        b.U = max(float(up.max()), b.l)

    def _backup(self, b: _Node) -> None:
        node = b if b.kids is not None else b.parent
        while node is not None:
            self._update(node)
            node = node.parent
