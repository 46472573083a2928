"""The context POMDP of paper section 3.3 and the planner facade the agent calls.

States s = (c, robot cell, target cell, k, v): the context c in {Visible, Occluded, Disappearance,
Irrecoverable}, the robot's and the target's cells on a 2D grid of ``config.planner.grid_resolution``
over the world's bounds (section 3.3.1, "positions of the robot and target are represented in 2D
using an occupancy grid"), the scenario k whose target particle the state follows, and v = 1 when a
Visible target is in the current view (the truth of section 4 calls a target that left the field of
view Visible too; Track keeps only the one in view). A state is an int64 row (c, rx, ry, tx, ty, k, v).

Actions are :class:`tracker.types.Action`. One POMDP step is one *completed* action (eq. 27:
contexts change only when an action completes), so an action moves the robot cell all the way:

* Track: toward the target cell until the robot is within ``executor.track_distance`` of it;
* Search: to the person cell nearest the robot, if any person is known; otherwise the robot stays
  and turns its head (the cell does not change);
* ActiveMove: to the cell of q* (the view the view selection chose), or stays when there is none.

The target cell stays put. The transitions are those of fig. 4 (``context.transition_*``, shared
with the filter) with the Visible column computed from the belief and the geometry
(:mod:`tracker.action_models`): whether action a re-locates scenario k's target is whether a's
views see its particle, occlusion aware, with the time a moving occluder needs to clear the line
of sight (:meth:`ContextPOMDP.scenario_transitions`). A Track that fails leaves the scenarios it
could not see, so the tree's next step weighs the other actions on them: the choice follows where
the belief says the target is, not the context label alone.

The observation is the feature vector Theta of eq. 31 encoded as theta_Target + 2 theta_OR +
4 theta_Depth + 8 theta_Human, with p(Theta | s) = prod_i p(theta_i | c) from
``context.observation_table``; in Visible p(theta_Target = 1) is multiplied by the depth
coefficient xi(d) = 1 / (1 + exp(beta (d - d_max))) of eq. 32, d the robot-target cell distance in
metres. The reward keeps the form of eq. 33-34, r = psi IG(a) + R if the next context is Visible,
psi IG(a) otherwise, received when the action completes and discounted by its expected duration.

Departures from the paper, each for a reason:

* the reward is taken on the context reached by the action (s') rather than the current one,
  since an action is what makes the target visible;
* time is a cost: a step of action a discounts by gamma_a = gamma^(tau_a / discount_time_s) with
  tau_a the action's expected duration (a semi-MDP), where the paper discounts every step by
  gamma;
* T(c, a, Visible) comes from the action models rather than a fixed table; the rest of each row
  keeps the table's proportions;
* the action models are laid out from the decision's configuration and reused deeper in the tree;
* the upper bound is each scenario's exact MDP value (context and particle known), the default
  policy the node's one-step argmax of expected reward;
* with no view seeing any particle the planner does not search and returns Search
  (:data:`NO_VIEW_NOTE`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from . import _context_kernels
from .action_models import ActionModels
from .config import TrackerConfig
from .despot import Despot, DespotOptions
from .pomcp import Pomcp, PomcpOptions
from .context import NUM_OBSERVATIONS, ContextObservationModel, ContextTransitionModel, decode_theta
from .pomdp import ModelDefaults
from .sensor import depth_coefficient
from .types import Action, Context, InvalidInputError, WorldMap

__all__ = [
    "ContextRewardModel",
    "ContextPOMDP",
    "PlanningInput",
    "PlanDecision",
    "ContextPlanner",
]

_TRACK, _SEARCH, _ACTIVE_MOVE = int(Action.TRACK), int(Action.SEARCH), int(Action.ACTIVE_MOVE)
_VISIBLE, _OCCLUDED, _DISAPPEARANCE = int(Context.VISIBLE), int(Context.OCCLUDED), int(Context.DISAPPEARANCE)
_IN_VIEW = _context_kernels.IN_VIEW
"""The fifth view-context: Visible and in the current view (Visible alone is out of view)."""
_NUM_VIEW_CONTEXTS = 5
_FROM_CONTEXT = np.array([0, 1, 2, 3, 0])
"""The context of each view-context (the rows of T it starts from)."""
_VIEW_CONTEXT_OF = np.array([_IN_VIEW, 1, 2, 3])
"""The view-context a step reaches for each next context: Visible is reached in view."""


@dataclass(frozen=True)
class ContextRewardModel:
    """The reward of eq. 33-34 on a semi-MDP step: r = gamma_a (psi IG(a) + R (tau_a / T) [a = Track, in view, c' = Visible]).

    gamma_a = gamma^(tau_a / T), T = ``planner.discount_time_s``, discounts the reward by the
    action's expected duration tau_a, and R is earned per T seconds of a Track step that keeps the
    target in view (it starts Visible in the view and ends Visible; Search and ActiveMove turn the
    view away from a visible target). With every action one step of length T this is eq. 34's r = psi IG(a) +
    R [Visible] on a target kept in view; a re-location earns through the steps that follow it, so
    the sooner it comes the more it is worth, and losing the target on purpose to find it again
    earns nothing.

    The reward of one sampled step is computed in the compiled step
    (:func:`tracker._context_kernels.step`), from these attributes; :meth:`expected` is its
    expectation over c'.

    Attributes:
        psi: the information gain's weight (``planner.psi``).
        reward_visible: R (``planner.reward_visible``).
        info_gain: (3,) IG(a) of the view each action leads to, indexed by Action (eq. 17).
        step_discount: (3,) gamma_a per action.
        step_length: (3,) tau_a / T per action.
    """

    psi: float
    reward_visible: float
    info_gain: np.ndarray
    step_discount: np.ndarray
    step_length: np.ndarray

    def expected(self, p_visible: np.ndarray) -> np.ndarray:
        """(K, 3, 5) expected r(s, a) from (K, 3, 5) p(c' = Visible | s, a), s the view-context."""
        kept = np.zeros((3, p_visible.shape[-1]))
        kept[_TRACK, _IN_VIEW] = 1.0
        visible_time = self.reward_visible * self.step_length[:, None] * kept * p_visible
        return self.step_discount[:, None] * (self.psi * self.info_gain[:, None] + visible_time)


def step_lengths(durations: np.ndarray, planner) -> np.ndarray:
    """(3,) tau_a / discount_time_s: each action's expected duration in units of one discount step."""
    return np.maximum(np.asarray(durations, dtype=np.float64).reshape(3), 0.0) / planner.discount_time_s


class ContextPOMDP(ModelDefaults):
    """The context POMDP for one decision (see the module docstring); implements POMDPModel.

    Its transition and observation models are the filter's (:mod:`tracker.context`), with the
    Visible column of T(c, a, .) replaced per scenario by the action models' sight
    (:meth:`scenario_transitions`); its reward model is :class:`ContextRewardModel`.

    Args:
        config: the tracker configuration (context, planner, sensor, executor sections).
        grid_shape: (nx, ny) cells of the grid.
        resolution: cell size (m).
        info_gain: (3,) IG(a) per action, from the particle cloud.
        sight: (3, K) per action and scenario: 1 if the action's views see the scenario's target
            (:attr:`tracker.action_models.ActionModels.sight` at the scenario's particle).
        durations: (3,) the actions' expected durations (s).
        carried_sight: probability that Search finds a target the known person carries, or None.
        spread_sight: (3,) per action, its chance of finding a target taken by someone unknown
            (Disappearance); None uses ``sight``.
        q_star_cell: (2,) cell of q*, or None.
        person_cells: (P, 2) cells of the people known to the agent.
        tail_weights: (4,) context weights that choose the truncated rollouts' tail action.
    """

    num_actions = 3
    num_observations = NUM_OBSERVATIONS

    def __init__(self, config: TrackerConfig, *, grid_shape: tuple[int, int], resolution: float, info_gain: np.ndarray,
                 sight: np.ndarray, durations: np.ndarray, carried_sight: float | None = None,
                 spread_sight: np.ndarray | None = None,
                 q_star_cell: np.ndarray | None = None, person_cells: np.ndarray | None = None,
                 tail_weights: np.ndarray | None = None):
        cc, pc = config.context, config.planner
        self.discount = pc.gamma
        self.grid_shape = tuple(int(v) for v in grid_shape)
        self.resolution = float(resolution)
        self.track_cells = config.executor.track_distance / self.resolution
        self.transitions = ContextTransitionModel(cc)
        self.observations = ContextObservationModel(cc, config.sensor)
        length = step_lengths(durations, pc)
        self._step_discount = pc.gamma**length
        self.rewards = ContextRewardModel(pc.psi, pc.reward_visible, np.asarray(info_gain, dtype=np.float64).reshape(3),
                                          self._step_discount, length)
        self.transition = self.scenario_transitions(self.transitions.matrices, np.asarray(sight, np.float64), carried_sight,
                                                    length[_TRACK], spread_sight)  # (K, 3, 5, 4)
        self._cum_transition = np.cumsum(self.transition, axis=-1)
        self._cum_transition[..., -1] = 1.0
        self.q_star_cell = None if q_star_cell is None else np.asarray(q_star_cell, np.int64).reshape(2)
        self.person_cells = np.zeros((0, 2), np.int64) if person_cells is None else np.asarray(person_cells, np.int64).reshape(-1, 2)
        self._q_star = np.zeros(0, np.int64) if self.q_star_cell is None else self.q_star_cell
        self._lim = np.array(self.grid_shape, np.int64) - 1
        offsets = np.meshgrid(np.arange(self.grid_shape[0]), np.arange(self.grid_shape[1]), indexing="ij")
        self._xi = depth_coefficient(self.resolution * np.hypot(*offsets), config.sensor)
        """(nx, ny) xi(d) of eq. 32 at each robot-target cell offset (the compiled step's table)."""
        # the chain over view-contexts: reaching Visible means the action's view saw the target
        self._chain = np.zeros(self.transition.shape[:3] + (_NUM_VIEW_CONTEXTS,))
        self._chain[..., _VIEW_CONTEXT_OF] = self.transition
        self._r_kas = self.rewards.expected(self.transition[..., _VISIBLE])  # (K, 3, 5) expected r(s, a)
        self._mdp_value = self._scenario_mdp_value()
        # tail of truncated rollouts: one fixed action, its exact Markov-chain value per scenario and view-context
        eye = np.eye(_NUM_VIEW_CONTEXTS)
        self._fixed_value = np.stack([
            np.linalg.solve(eye - self._step_discount[a] * self._chain[:, a], self._r_kas[:, a, :, None])[..., 0]
            for a in range(3)
        ])  # (3, K, 5)
        w = np.full(4, 0.25) if tail_weights is None else np.asarray(tail_weights, np.float64)
        w5 = np.append(w, 0.0)  # the root's Visible share splits by the view below; weigh it as seen
        w5[[_VISIBLE, _IN_VIEW]] = 0.0, w[_VISIBLE]
        self.tail_action = int(np.argmax(self._fixed_value.mean(axis=1) @ w5))

    @staticmethod
    def scenario_transitions(matrices: np.ndarray, sight: np.ndarray, carried_sight: float | None,
                             track_length: float, spread_sight: np.ndarray | None = None) -> np.ndarray:
        """(K, 3, 5, 4) T_k(s, a, c') of each scenario k, from the view-context s (see :func:`view_contexts`).

        p(c' = Visible | c, a) is the action's sight of the scenario's target, which is where its
        particle says in Visible and Occluded. In Disappearance someone took it: an action finds
        it with its ``spread_sight`` of the Disappearance spread, and Search, with the person
        known, with ``carried_sight``. Track keeps a Visible target that is in view with the
        configured T(Visible, Track, Visible) per discount step, ``track_length`` steps long; a
        Visible target outside the view (as after a fast move) is found by Track's sight like an
        Occluded one. Irrecoverable keeps the configured T(c, a, Visible). The rest of each row keeps the configured proportions over the
        other contexts (fig. 4); a row with no mass off Visible stays in its context.
        """
        k = sight.shape[1]
        base = np.broadcast_to(matrices[:, _FROM_CONTEXT], (k, 3, _NUM_VIEW_CONTEXTS, 4))
        p_vis = base[..., _VISIBLE].copy()  # (K, 3, 5)
        for c in (_VISIBLE, _OCCLUDED, _IN_VIEW):
            p_vis[:, :, c] = sight.T
        p_vis[:, :, _DISAPPEARANCE] = sight.T if spread_sight is None else np.asarray(spread_sight, np.float64)[None, :]
        p_vis[:, _TRACK, _IN_VIEW] = matrices[_TRACK, _VISIBLE, _VISIBLE] ** track_length
        if carried_sight is not None:
            p_vis[:, _SEARCH, _DISAPPEARANCE] = carried_sight
        rest = base.copy()
        rest[..., _VISIBLE] = 0.0
        total = rest.sum(axis=-1, keepdims=True)
        stay = np.broadcast_to(np.eye(4)[_FROM_CONTEXT], rest.shape)
        rest = np.where(total > 0.0, rest / np.where(total > 0.0, total, 1.0), stay)
        out = (1.0 - p_vis)[..., None] * rest
        out[..., _VISIBLE] += p_vis
        return out

    # -- dynamics -------------------------------------------------------------------------------
    def step_discounts(self) -> np.ndarray:
        """(3,) gamma_a: each action discounts what follows by its expected duration (semi-MDP)."""
        return self._step_discount

    def feature_probabilities(self, states: np.ndarray) -> np.ndarray:
        """p(theta_i = 1 | s) for each row, (B, 4), from the shared observation model; d of eq. 32
        is the robot-target cell distance in metres."""
        d = self.resolution * np.hypot(states[:, 1] - states[:, 3], states[:, 2] - states[:, 4])
        return self.observations.feature_probabilities(states[:, 0], distance=d)

    def step(self, states, random_numbers, action):
        """g(s, a, phi): context by T_k(c, a, .), robot cell by the action, Theta by p(Theta | s').

        The context is drawn from the uniform phi; the robot moves by the completed action (Track
        approaches the target to within ``track_cells``, Search goes to the nearest known person,
        ActiveMove to q*; without a person or q* the robot stays); the features are drawn one by
        one from the residual of the same uniform. Compiled, row by row
        (:func:`tracker._context_kernels.step`); ``action`` is one action for every row, or (B,).
        """
        states = np.ascontiguousarray(states, np.int64)
        b = states.shape[0]
        actions = np.full(b, int(action), np.int64) if np.ndim(action) == 0 else np.ascontiguousarray(action, np.int64)
        u = np.ascontiguousarray(random_numbers, np.float64)
        if states.ndim != 2 or states.shape[1] != 7 or u.shape != (b,) or actions.shape != (b,):
            raise InvalidInputError(f"step: expected (B, 7) states, (B,) random numbers and actions, got {states.shape}, {u.shape}, {actions.shape}")
        nxt = np.empty_like(states)
        rewards = np.empty(b)
        obs = np.empty(b, np.int64)
        r = self.rewards
        bad = _context_kernels.step(states, u, actions, self._cum_transition, float(self.track_cells), self.person_cells, self._q_star,
                                    self._lim, self.observations.table, self._xi, float(r.psi), float(r.reward_visible), r.info_gain,
                                    r.step_discount, r.step_length, nxt, rewards, obs)
        if bad >= 0:
            raise InvalidInputError(f"step: row {bad} has a context, scenario or action out of range: {states[bad].tolist()}, action {actions[bad]}")
        return nxt, rewards, obs

    def observation_probability(self, observations, states, action):
        """p(Theta | s') = prod_i p(theta_i | s') (after eq. 31)."""
        bits = decode_theta(observations)
        return self.observations.probability(bits, self.feature_probabilities(np.asarray(states, np.int64)))

    def sample_initial(self, n, rng):
        raise NotImplementedError("context POMDP: start states come from the agent's belief (ContextPlanner.start_states)")

    def upper_bound(self, states):
        """The scenario's MDP value: the optimum if the context and the target's particle were known."""
        states = np.asarray(states)
        return self._mdp_value[states[:, 5], view_contexts(states)]

    def default_policy(self, states, groups, num_groups):
        """Per node: argmax_a of the node's mean expected one-step reward, the one-step argmax
        (compiled: :func:`tracker._context_kernels.default_policy`)."""
        out = np.empty(num_groups, np.int64)
        states = np.ascontiguousarray(states, np.int64)
        bad = _context_kernels.default_policy(states, np.ascontiguousarray(groups, np.int64), int(num_groups), self._r_kas, out)
        if bad >= 0:
            raise InvalidInputError(f"default policy: row {bad} has a context, scenario or group out of range: {states[bad].tolist()}")
        return out

    def tail_value(self, states):
        """Exact value of repeating ``tail_action`` forever from each state's scenario and context."""
        states = np.asarray(states)
        return self._fixed_value[self.tail_action, states[:, 5], view_contexts(states)]

    def _scenario_mdp_value(self) -> np.ndarray:
        """(K, 5) optimal values of each scenario's view-context MDP, by policy iteration."""
        t, r, g = self._chain, self._r_kas, self._step_discount
        k, n = t.shape[0], _NUM_VIEW_CONTEXTS
        policy = np.argmax(r, axis=1)  # (K, 5)
        rows = np.arange(k)[:, None]
        cols = np.arange(n)[None, :]
        eye = np.eye(n)
        for _ in range(64):
            t_pi = t[rows, policy, cols]  # (K, 5, 5)
            v = np.linalg.solve(eye - g[policy][..., None] * t_pi, r[rows, policy, cols][..., None])[..., 0]
            q = r + g[None, :, None] * np.einsum("kacd,kd->kac", t, v)
            better = np.argmax(q, axis=1)
            improved = q[rows, better, cols] > q[rows, policy, cols] + 1e-12
            if not improved.any():
                return v
            policy = np.where(improved, better, policy)
        return v


def view_contexts(states: np.ndarray) -> np.ndarray:
    """(B,) the view-context of each state: its context, or ``_IN_VIEW`` (4) for Visible in the current view.

    Track keeps a target in view only if it is in view; a Visible target out of view (it left the
    field of view fast) is to be found like an Occluded one.
    """
    states = np.asarray(states)
    return np.where((states[:, 0] == _VISIBLE) & (states[:, 6] == 1), _IN_VIEW, states[:, 0])


@dataclass
class PlanningInput:
    """What the agent hands the planner at a decision.

    Attributes:
        context_belief: (4,) b(s) over V/O/D/I (eq. 22-23).
        particles: (N, 3) target particles in ``map``.
        weights: (N,) particle weights.
        q: (5,) robot configuration (x, y, theta, pan, tilt).
        q_star: (5,) the view selection's next configuration, or None.
        people: (P, 3) positions of the people known to the agent.
        info_gain: (3,) IG of the view each action leads to, indexed by Action.
        world: the static world (its bounds define the grid).
        action_models: what each action is expected to achieve from this belief
            (:func:`tracker.action_models.build_action_models` over the same particles).
    """

    context_belief: np.ndarray
    particles: np.ndarray
    weights: np.ndarray
    q: np.ndarray
    q_star: np.ndarray | None
    people: np.ndarray
    info_gain: np.ndarray
    world: WorldMap
    action_models: ActionModels

    def validated(self) -> "PlanningInput":
        """Arrays as float64 with checked shapes; raises InvalidInputError naming what is wrong."""
        b = np.asarray(self.context_belief, np.float64)
        if b.shape != (4,) or not np.all(np.isfinite(b)) or np.any(b < 0) or b.sum() <= 0:
            raise InvalidInputError(f"planning input: context_belief must be 4 nonnegative finite numbers, got {self.context_belief!r}")
        parts = np.asarray(self.particles, np.float64)
        if parts.ndim != 2 or parts.shape[1] != 3 or len(parts) == 0 or not np.all(np.isfinite(parts)):
            raise InvalidInputError(f"planning input: particles must be a non-empty finite (N, 3) array, got shape {parts.shape}")
        w = np.asarray(self.weights, np.float64)
        if w.shape != (len(parts),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise InvalidInputError(f"planning input: weights must be {len(parts)} nonnegative finite numbers, not all zero")
        q = np.asarray(self.q, np.float64)
        if q.shape != (5,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"planning input: q must be 5 finite numbers, got {self.q!r}")
        qs = None
        if self.q_star is not None:
            qs = np.asarray(self.q_star, np.float64)
            if qs.shape != (5,) or not np.all(np.isfinite(qs)):
                raise InvalidInputError(f"planning input: q_star must be 5 finite numbers or None, got {self.q_star!r}")
        people = np.asarray(self.people, np.float64).reshape(-1, 3) if np.size(self.people) else np.zeros((0, 3))
        if not np.all(np.isfinite(people)):
            raise InvalidInputError("planning input: people positions must be finite")
        ig = np.asarray(self.info_gain, np.float64)
        if ig.shape != (3,) or not np.all(np.isfinite(ig)):
            raise InvalidInputError(f"planning input: info_gain must be 3 finite numbers (Track, Search, ActiveMove), got {self.info_gain!r}")
        m = self.action_models
        if m.sight.shape != (3, len(parts)) or m.fail_time.shape != (3,) or not (
            np.all(np.isfinite(m.hit_time)) and np.all(np.isfinite(m.fail_time))
        ):
            raise InvalidInputError(f"planning input: action models must cover 3 actions x {len(parts)} particles with finite times")
        return PlanningInput(b / b.sum(), parts, w / w.sum(), q, qs, people, ig, self.world, m)


@dataclass
class PlanDecision:
    """The planner's choice: the action, the root's bounds, what the search cost, and why.

    Attributes:
        relocation: (3, 2) the action models' (re-location probability, expected duration in s)
            per action, as the planner used them.
        note: a sentence for the operator when the planner did not search (no view sees the belief).
    """

    action: Action
    lower_bound: float
    upper_bound: float
    trials: int
    elapsed_s: float
    relocation: np.ndarray = field(default_factory=lambda: np.full((3, 2), np.nan))
    note: str | None = None


NO_VIEW_NOTE = "no view sees any of the target belief: Search (scan, or follow the person who may have it)"
"""What the planner says when it falls back: no action's views see any particle, so nothing the
tree could compare would differ; Search is the action that looks beyond the belief."""


class ContextPlanner:
    """Plans Track / Search / ActiveMove over the context POMDP with DESPOT (or POMCP).

    Args:
        config: tracker configuration; ``planner`` gives K, D, lambda, xi, gamma, budgets.
        rng: generator of the scenarios (a seed and ``planner.max_trials > 0`` reproduce a decision).
        method: ``"despot"`` (the paper's) or ``"pomcp"`` (baseline).
    """

    def __init__(self, config: TrackerConfig, rng: np.random.Generator, *, method: Literal["despot", "pomcp"] = "despot"):
        if method not in ("despot", "pomcp"):
            raise ValueError(f"context planner: method must be 'despot' or 'pomcp', got {method!r}")
        self.config = config
        self.rng = rng
        self.method = method

    def grid(self, world: WorldMap) -> tuple[np.ndarray, float, tuple[int, int]]:
        """(origin (2,), resolution, (nx, ny)) of the planning grid over the world's bounds."""
        res = self.config.planner.grid_resolution
        x0, x1, y0, y1 = world.bounds
        shape = (max(1, int(math.ceil((x1 - x0) / res))), max(1, int(math.ceil((y1 - y0) / res))))
        return np.array([x0, y0]), res, shape

    def to_cells(self, xy: np.ndarray, world: WorldMap) -> np.ndarray:
        """(M, 2) metric positions -> (M, 2) grid cells, clipped into the grid."""
        origin, res, shape = self.grid(world)
        # Clipped before dividing and casting: a far position (any finite float) lands on the edge.
        offset = np.clip(np.asarray(xy, np.float64)[:, :2] - origin, 0.0, res * np.array(shape))
        return np.minimum(np.floor(offset / res).astype(np.int64), np.array(shape) - 1)

    def build_model(self, inp: PlanningInput, particle_index: np.ndarray) -> ContextPOMDP:
        """The POMDP of this decision; scenario k's target is particle ``particle_index[k]``."""
        _, res, shape = self.grid(inp.world)
        qs = None if inp.q_star is None else self.to_cells(inp.q_star[None, :2], inp.world)[0]
        people = self.to_cells(inp.people, inp.world) if len(inp.people) else None
        m = inp.action_models
        return ContextPOMDP(self.config, grid_shape=shape, resolution=res, info_gain=inp.info_gain,
                            sight=m.sight[:, particle_index], durations=m.summary(inp.context_belief)[:, 1],
                            carried_sight=m.carried_sight, spread_sight=m.spread_sight,
                            q_star_cell=qs, person_cells=people, tail_weights=inp.context_belief)

    def start_states(self, inp: PlanningInput, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n start states and their particles: context ~ b(s), target ~ particles by weight, robot at q.

        Returns:
            ((n, 7) states (c, rx, ry, tx, ty, k, v) with k = 0..n-1 the scenario and v = 1 for a
            Visible target in Track's view, (n,) particle index per scenario).
        """
        ctx = self.rng.choice(4, size=n, p=inp.context_belief)
        pi = self.rng.choice(len(inp.particles), size=n, p=inp.weights)
        tc = self.to_cells(inp.particles[pi], inp.world)
        rc = self.to_cells(inp.q[None, :2], inp.world)
        in_view = (ctx == _VISIBLE) & (inp.action_models.sight[_TRACK, pi] > 0)
        states = np.column_stack([ctx, np.repeat(rc, n, axis=0), tc, np.arange(n), in_view]).astype(np.int64)
        return states, pi

    def decide(self, inp: PlanningInput, *, started_at: float | None = None) -> PlanDecision:
        """Choose the next action; within ``planner.time_budget_s`` wall time unless a trial budget is set.

        When no action's views see any particle (:meth:`ActionModels.sees_anything`), the planner
        does not search: it returns Search with :data:`NO_VIEW_NOTE`.

        Args:
            inp: the beliefs, the per-action information gains and the action models.
            started_at: ``time.perf_counter()`` when the decision began, if earlier than this call
                (the agent's view selection that feeds ``inp``); the budget counts from there, so
                the whole decision stays within it.
        """
        t0 = time.perf_counter() if started_at is None else started_at
        inp = inp.validated()
        relocation = inp.action_models.summary(inp.context_belief)
        if not inp.action_models.sees_anything():
            return PlanDecision(Action.SEARCH, math.nan, math.nan, 0, time.perf_counter() - t0, relocation, NO_VIEW_NOTE)
        pc = self.config.planner
        starts, particle_index = self.start_states(inp, pc.num_scenarios)
        model = self.build_model(inp, particle_index)
        remaining = max(1e-3, pc.search_budget_share * pc.time_budget_s - (time.perf_counter() - t0))
        rollout_depth = pc.rollout_depth or None
        if self.method == "despot":
            # predictive_stop: the budget covers building the root and no trial is started that would overrun
            options = DespotOptions.from_planner_config(pc, seconds=remaining, rollout_depth=rollout_depth, predictive_stop=True)
            result = Despot(model, options, self.rng).search(starts)
        else:
            options = PomcpOptions.from_planner_config(pc, seconds=remaining, rollout_depth=rollout_depth)
            result = Pomcp(model, options, self.rng).search(starts)
        return PlanDecision(
            action=Action(result.action),
            lower_bound=result.lower_bound,
            upper_bound=result.upper_bound,
            trials=result.trials,
            elapsed_s=time.perf_counter() - t0,
            relocation=relocation,
        )
