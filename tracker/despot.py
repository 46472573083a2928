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
* U(b)  = max_a (rho(b, a) + lambda) + sum_z U(tau(b, a, z))           (unregularised utility bound).

A search runs trials (the reference's ``ConstructTree``; at least one, then until the mean trial
time says the next would overrun the budget, a trial budget is met, or mu(b0) - l(b0) <= epsilon),
and acts by the largest lower bound of an action, or the default policy's action if l0(b0) beats
them all (``OptimalAction``). A trial has the paper's and the reference's steps (the methods
``_explore``, the reference's ``Trial``; ``_find_blocker``; ``_exploit_blockers``; ``_backup``):

* **explore**: from the root, repeatedly: prune by blockers (below), stop where the node has no
  gap left, expand a leaf (``Expand``: all its scenarios under all actions stepped in one batched
  model call, grouped by (action, observation) with ``np.unique``, every child's bounds from one
  batched rollout and upper bound), take the action of largest mu(b, a) and its observation child
  of largest weighted excess uncertainty E(b) = mu(b) - l(b) - |Phi_b|/K xi (mu(b0) - l(b0)),
  while the depth is below D and E(b) > 0;
* **find_blocker / exploit_blockers** (the paper's PRUNE): b' on the path from b to the root is a
  blocker of b when U(b') - n lambda <= l0(b'), n the number of belief nodes from b' down to b:
  any policy that reaches b through b' pays lambda at each of them, so with that cost its utility
  bound is no better than b''s default policy and exploring b cannot pay. If b blocks itself (or is
  the root) its bounds become l0(b) (l = mu = U = l0); if an ancestor blocks it, b and its
  siblings under the same action do; then the path is backed up and the check repeats from b's
  parent, until no blocker is left. With lambda = 0 (RockSample) there is no blocker step;
* **backup** from where the trial stopped to the root (``Backup``/``Update``): a QNode's bounds are
  rho plus its children's, a belief node's the best QNode's against l0; as in the reference, a
  lower bound only rises and the upper bounds only fall (a QNode's initial utility bound is its
  regularised upper bound plus lambda).

Default-policy values come from :func:`tracker.pomdp.rollout_values` with the scenarios of a node
split by the observation of each rollout step (the reference's ``DefaultPolicy::RecursiveValue``
partitions particles so), to depth D, or from the model's closed form where it has one
(RockSample). Scenarios that reach a terminal state count their reward and join no child, as in
the reference.

Departures from the reference (AdaCompNUS/despot ``src/solver/despot.cpp``), all small:

* depth: the tree and the rollouts end at depth D with value 0 (a node at depth D is a leaf); the
  reference closes the gap of a node at depth D - 1 and ends a rollout at depth D with the model's
  particle lower bound (a blind value), a difference of order gamma^D (0.95^90 = 0.01) of a
  reward's worth;
* ``rollout_depth`` (off by default) truncates rollouts with the model's blind tail value, for
  models whose full rollouts are too slow (the context planner uses it);
* ``predictive_stop`` (off by default; the context planner's latency bound) also counts building
  the root in the budget and stops a trial from expanding once the budget is spent;
* ties: the first action of largest mu(b, a), the last child of largest E(b), as the reference.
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
            ``tail_value`` (the exact value of a blind policy); None rolls out to depth D, as the
            reference does.
        predictive_stop: for a hard latency bound: the budget also covers building the root, and a
            running trial stops expanding at the budget (its path is still backed up). Either way,
            as in the reference, no trial starts that the mean trial time says would overrun.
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
    """A belief node b (the reference's VNode) with its action children (its QNodes) as arrays.

    ``l0`` is the default move's value (``default_move().value``), ``l``/``mu``/``U`` the
    regularised lower, regularised upper and unregularised (utility) upper bounds; ``q_step``,
    ``q_l``, ``q_mu``, ``q_U`` hold, per action a, rho(b, a) (discounted mean reward minus lambda)
    and the QNode's three bounds. ``action`` is the edge from ``parent`` to this node.
    """

    __slots__ = ("depth", "disc", "idx", "states", "weight", "l0", "l", "mu", "U", "parent", "action", "kids",
                 "q_step", "q_l", "q_mu", "q_U")

    def __init__(self, depth: int, idx: np.ndarray, states: np.ndarray, weight: float, l0: float, u0: float, mu0: float, parent,
                 disc: float = 1.0, action: int = -1):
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
        self.action = action
        self.kids: list[list[_Node]] | None = None
        self.q_step = self.q_l = self.q_mu = self.q_U = None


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
        self._tree: list[_Node] = []
        """Every node of the tree being built, so that :meth:`_release` can cut its parent links."""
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
        clock = time.process_time if opt.clock == "cpu" else time.perf_counter
        t_root = clock() if opt.predictive_stop else None
        self._streams = self.rng.random((k, opt.max_depth))
        self._nodes = 0
        try:
            root = self._make_root(starts)

            t_wall, t_cpu = time.perf_counter(), time.process_time()
            t0 = t_root if t_root is not None else clock()
            self._clock = clock
            self._deadline = t0 + opt.time_budget_s if (opt.predictive_stop and opt.time_budget_s is not None) else None
            trials = 0
            while True:  # ConstructTree: at least one trial, then the reference's stopping rules
                leaf = self._explore(root)
                self._backup(leaf)
                trials += 1
                if opt.max_trials > 0 and trials >= opt.max_trials:
                    break
                # the time budget: stop when the mean trial time says the next trial would overrun
                if opt.time_budget_s is not None and (clock() - t0) * (trials + 1) / trials >= opt.time_budget_s:
                    break
                if root.mu - root.l <= opt.gap_epsilon:
                    break
            elapsed, cpu = time.perf_counter() - t_wall, time.process_time() - t_cpu

            a_lower, a_upper = self._action_values(root)
            if root.kids is None or root.l0 > np.max(a_lower):  # OptimalAction: the default move unless beaten
                action = int(np.asarray(self.model.default_policy(root.states, np.zeros(len(root.states), np.int64), 1))[0])
            else:
                action = int(np.argmax(a_lower))
        finally:
            self._release()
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

    # -- trial: explore (the reference's DESPOT::Trial), then backup ----------------------------
    def _explore(self, root: _Node) -> _Node:
        """EXPLORE: descend from the root, expanding leaves, until the excess uncertainty runs out.

        Each step first prunes by blockers (:meth:`_exploit_blockers`) and stops where the node
        has no gap left; then it expands a leaf, takes the action of largest mu(b, a) and its
        observation child of largest E(b). Returns the node where the trial ends (the caller backs
        up from there).
        """
        d_max = self.options.max_depth
        cur = root
        while True:
            self._exploit_blockers(cur)
            if cur.mu - cur.l <= 0:
                break
            if cur.kids is None:
                if self._deadline is not None and self._clock() >= self._deadline:
                    break  # anytime: stop mid-trial at the budget, back up what was expanded
                self._expand(cur)
            a_star = int(np.argmax(cur.q_mu))  # SelectBestUpperBoundNode (first of ties)
            nxt = self._best_weu_child(cur.kids[a_star], root)
            if nxt is None:  # every scenario of b ended under a*
                break
            cur = nxt
            if cur.depth >= d_max or self._excess(cur, root) <= 0:
                break
        return cur

    def _excess(self, node: _Node, root: _Node) -> float:
        """WEU, E(b) = mu(b) - l(b) - |Phi_b|/K xi (mu(b0) - l(b0)), with the root's current gap."""
        return (node.mu - node.l) - node.weight * self.options.xi * (root.mu - root.l)

    def _best_weu_child(self, kids: list[_Node], root: _Node) -> _Node | None:
        """SelectBestWEUNode: the child of largest E(b); the last of ties, as the reference."""
        best, best_e = None, -np.inf
        for c in kids:
            e = self._excess(c, root)
            if e >= best_e:
                best, best_e = c, e
        return best

    def _find_blocker(self, b: _Node) -> _Node | None:
        """FindBlocker: the nearest node b' on the path from b up to the root (b itself first) with
        U(b') - n lambda <= l0(b'), n the number of belief nodes from b' down to b (1 at b).

        Each of those nodes costs lambda in any policy that reaches b through b', so once the
        utility bound of b' minus that cost is no better than b''s default policy, nothing below b'
        along this path can pay for itself: b' blocks b. None when no node blocks b.
        """
        lam = self.options.regularization
        cur, count = b, 1
        while cur is not None:
            if cur.U - count * lam <= cur.l0:
                return cur
            count += 1
            cur = cur.parent
        return None

    def _exploit_blockers(self, b: _Node) -> None:
        """ExploitBlockers: while b has a blocker, prune b (or, below the root and blocked from
        above, b and its siblings under the same action) to the default policy, l = mu = U = l0,
        back up, and go on from b's parent belief node. A no-op without regularisation (lambda = 0).
        """
        if self.options.regularization <= 0:
            return
        cur = b
        while cur is not None:
            blocker = self._find_blocker(cur)
            if blocker is None:
                break
            pruned = [cur] if (cur.parent is None or blocker is cur) else cur.parent.kids[cur.action]
            for node in pruned:
                node.l = node.mu = node.U = node.l0
            self._backup(cur)
            cur = cur.parent

    # -- tree ---------------------------------------------------------------------------------
    def _release(self) -> None:
        """Drop the tree: cut every node's link to its parent, so that reference counting frees the
        tree as soon as the search returns.

        Parent and children refer to each other, so without this each tree would wait for Python's
        cyclic garbage collector. The collector's oldest generation runs seldom, and a run of hours
        then holds several dead trees at once: the process's memory steps up by tens of MiB in the
        first minutes (the allocator keeps the pages), and the collector's pass over them lengthens a
        cycle (``bench/soak.py``).
        """
        for node in self._tree:
            node.parent = None
        self._tree = []

    def _make_root(self, starts: np.ndarray) -> _Node:
        k = self.options.num_scenarios
        idx = np.arange(k)
        values = self._rollout(starts, np.zeros(k, np.int64), 1, idx, 0)
        l0 = float(values.sum() / k)
        u0 = float(np.asarray(self.model.upper_bound(starts), dtype=np.float64).sum() / k)
        self._nodes = 1
        root = _Node(0, idx, starts, 1.0, l0, u0, max(l0, u0 - self.options.regularization), None)
        self._tree = [root]
        return root

    def _rollout(self, states, groups, num_groups, idx, depth) -> np.ndarray:
        closed_form = self.model.default_policy_value(states, groups, num_groups)
        if closed_form is not None:  # the model evaluates its policy without stepping
            return np.asarray(closed_form, dtype=np.float64)
        end = self.options.max_depth
        tail = False
        if self.options.rollout_depth is not None and depth + self.options.rollout_depth < end:
            end, tail = depth + self.options.rollout_depth, True
        return rollout_values(self.model, states, groups, num_groups, self._streams[idx, depth:end], tail=tail,
                              split_by_observation=True)

    def _expand(self, b: _Node) -> None:
        """Expand (VNode and QNodes): step all of b's scenarios under every action in one call and
        make one child per (action, observation) with its initial bounds (InitBounds).

        Scenarios that reach a terminal state count their reward and join no child, as in the
        reference. A child at depth D is a leaf with value 0.
        """
        model, opt = self.model, self.options
        k, n, na, lam = opt.num_scenarios, len(b.idx), model.num_actions, opt.regularization
        step_discount = np.asarray(model.step_discounts(), dtype=np.float64)
        rows = np.tile(np.arange(n), na)
        acts = np.repeat(np.arange(na, dtype=np.int64), n)
        u = self._streams[b.idx, b.depth][rows]
        nxt, rew, obs = model.step(b.states[rows], u, acts)
        obs = np.asarray(obs, dtype=np.int64)
        if np.any(obs < 0) or np.any(obs >= _OBS_LIMIT):
            raise ValueError("despot: observations must be integers in [0, 2**40)")
        b.q_step = b.disc * np.bincount(acts, weights=rew, minlength=na) / k - lam  # rho(b, a)
        if model.has_terminal_states:
            live = ~np.asarray(model.is_terminal(nxt), dtype=bool)
            if not live.all():
                nxt, obs, rows, acts = nxt[live], obs[live], rows[live], acts[live]

        keys, inv = np.unique(acts * _OBS_LIMIT + obs, return_inverse=True)
        inv = inv.reshape(-1)
        g = len(keys)
        depth = b.depth + 1
        # rows sorted by child, so each child's scenarios are contiguous (models may exploit it)
        order = np.argsort(inv, kind="stable")
        inv, nxt, rows = inv[order], nxt[order], rows[order]
        child_idx = b.idx[rows]
        child_act = keys // _OBS_LIMIT
        child_disc = b.disc * step_discount[child_act]  # (g,) gamma^Delta of each child
        if depth < opt.max_depth and g:
            values = self._rollout(nxt, inv, g, child_idx, depth)
            lsum = child_disc * np.bincount(inv, weights=values, minlength=g) / k
            ub = np.asarray(model.upper_bound(nxt), dtype=np.float64)
            usum = child_disc * np.bincount(inv, weights=ub, minlength=g) / k
            musum = np.maximum(lsum, usum - lam)
        else:
            lsum = usum = musum = np.zeros(g)
        b.q_l = b.q_step + np.bincount(child_act, weights=lsum, minlength=na)
        b.q_mu = b.q_step + np.bincount(child_act, weights=musum, minlength=na)
        b.q_U = b.q_mu + lam  # the reference's initial utility bound of a QNode
        bounds = np.concatenate([[0], np.cumsum(np.bincount(inv, minlength=g))])
        kids: list[list[_Node]] = [[] for _ in range(na)]
        for j in range(g):
            a = int(child_act[j])
            kids[a].append(_Node(depth, child_idx[bounds[j]:bounds[j + 1]], nxt[bounds[j]:bounds[j + 1]], (bounds[j + 1] - bounds[j]) / k,
                                 float(lsum[j]), float(usum[j]), float(musum[j]), b, disc=float(child_disc[j]), action=a))
        self._nodes += g
        for a_kids in kids:
            self._tree.extend(a_kids)
        b.kids = kids

    def _action_values(self, b: _Node) -> tuple[np.ndarray, np.ndarray]:
        """(lower, regularised upper) bound of each action's QNode at b (NaN if b is unexpanded)."""
        if b.kids is None:
            na = self.model.num_actions
            return np.full(na, np.nan), np.full(na, np.nan)
        return b.q_l.copy(), b.q_mu.copy()

    def _update_qnode(self, b: _Node, a: int) -> None:
        """Update(QNode): rho(b, a) plus the children's bounds; l only rises, mu and U only fall."""
        kids = b.kids[a]
        step = b.q_step[a]
        b.q_l[a] = max(b.q_l[a], step + sum(c.l for c in kids))
        b.q_mu[a] = min(b.q_mu[a], step + sum(c.mu for c in kids))
        b.q_U[a] = min(b.q_U[a], step + self.options.regularization + sum(c.U for c in kids))

    def _update_vnode(self, b: _Node) -> None:
        """Update(VNode): the best QNode against the default move; l only rises, mu and U only fall."""
        if b.kids is None:
            return
        b.l = max(b.l, b.l0, float(b.q_l.max()))
        b.mu = min(b.mu, max(b.l0, float(b.q_mu.max())))
        b.U = min(b.U, float(b.q_U.max()))

    def _backup(self, b: _Node) -> None:
        """BACKUP: update b and every QNode and belief node on its path to the root."""
        while True:
            self._update_vnode(b)
            parent = b.parent
            if parent is None:
                break
            self._update_qnode(parent, b.action)
            b = parent
