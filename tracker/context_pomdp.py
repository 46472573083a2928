"""The context POMDP of paper section 3.3 and the planner facade the agent calls.

States s = (c, robot cell, target cell): the context c in {Visible, Occluded, Disappearance,
Irrecoverable} and the robot's and the target's cells on a 2D grid of
``config.planner.grid_resolution`` over the world's bounds (section 3.3.1, "positions of the robot
and target are represented in 2D using an occupancy grid"). A state is an int64 row
(c, rx, ry, tx, ty).

Actions are :class:`tracker.types.Action`. One POMDP step is one *completed* action (eq. 27:
contexts change only when an action completes), so an action moves the robot cell all the way:

* Track: toward the target cell until the robot is within ``executor.track_distance`` of it;
* Search: to the person cell nearest the robot, if any person is known; otherwise the robot stays
  and turns its head (the cell does not change);
* ActiveMove: to the cell of q* (the view the view selection chose), or stays when there is none.

The target cell stays put (its uncertainty is the spread of the particle cloud the start states
are drawn from). The context follows the configured matrices T(c, a, c') of fig. 4
(``context.transition_track/_search/_active_move``, which include the direct Occluded <->
Disappearance transitions). The observation is the feature vector Theta of eq. 31 encoded as
theta_Target + 2 theta_OR + 4 theta_Depth + 8 theta_Human, with p(Theta | s) = prod_i p(theta_i | c)
from ``context.observation_table``; in Visible p(theta_Target = 1) is multiplied by the depth
coefficient xi(d) = 1 / (1 + exp(beta (d - d_max))) of eq. 32, d the robot-target cell distance in
metres. The reward (eq. 33-34) is r = psi IG(a) + R if the next context is Visible, psi IG(a)
otherwise; IG(a), the information gain of the view action a leads to, is computed by the agent from
the particle cloud and passed in (:class:`PlanningInput`).

Departures from the paper: the reward is taken on the context reached by the action (s') rather
than the current one, since an action is what makes the target visible; the upper bound is the
exact value of the context-only MDP (the robot cell only affects observations), and the default
policy repeats the action of best expected one-step reward under the node's context frequencies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .config import TrackerConfig
from .despot import Despot, DespotOptions
from .pomcp import Pomcp, PomcpOptions
from .context import NUM_OBSERVATIONS, ContextObservationModel, ContextTransitionModel, decode_theta
from .pomdp import ModelDefaults, categorical_from_uniform
from .types import Action, Context, InvalidInputError, WorldMap

__all__ = [
    "ContextRewardModel",
    "ContextPOMDP",
    "PlanningInput",
    "PlanDecision",
    "ContextPlanner",
]

_TRACK, _SEARCH, _ACTIVE_MOVE = int(Action.TRACK), int(Action.SEARCH), int(Action.ACTIVE_MOVE)
_VISIBLE = int(Context.VISIBLE)


@dataclass(frozen=True)
class ContextRewardModel:
    """The reward of eq. 33-34: r = psi IG(a) + R if the context reached is Visible, psi IG(a) otherwise.

    Attributes:
        psi: the information gain's weight (``planner.psi``).
        reward_visible: R (``planner.reward_visible``).
        info_gain: (3,) IG(a) of the view each action leads to, indexed by Action (eq. 17).
    """

    psi: float
    reward_visible: float
    info_gain: np.ndarray

    def reward(self, next_contexts: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(B,) r(c', a) of each row."""
        return self.psi * self.info_gain[actions] + np.where(next_contexts == _VISIBLE, self.reward_visible, 0.0)

    def expected(self, transition: np.ndarray) -> np.ndarray:
        """(3, 4) expected one-step reward r(c, a) = psi IG(a) + R T(c, a, Visible) under T[a, c, c']."""
        return self.psi * self.info_gain[:, None] + self.reward_visible * transition[:, :, _VISIBLE]


class ContextPOMDP(ModelDefaults):
    """The context POMDP for one decision (see the module docstring); implements POMDPModel.

    Its transition and observation models are the filter's (:mod:`tracker.context`); its reward
    model is :class:`ContextRewardModel`.

    Args:
        config: the tracker configuration (context, planner, sensor, executor sections).
        grid_shape: (nx, ny) cells of the grid.
        resolution: cell size (m).
        info_gain: (3,) IG(a) per action, from the particle cloud.
        q_star_cell: (2,) cell of q*, or None.
        person_cells: (P, 2) cells of the people known to the agent.
    """

    num_actions = 3
    num_observations = NUM_OBSERVATIONS

    def __init__(self, config: TrackerConfig, *, grid_shape: tuple[int, int], resolution: float, info_gain: np.ndarray,
                 q_star_cell: np.ndarray | None = None, person_cells: np.ndarray | None = None,
                 tail_weights: np.ndarray | None = None):
        cc, pc = config.context, config.planner
        self.discount = pc.gamma
        self.grid_shape = tuple(int(v) for v in grid_shape)
        self.resolution = float(resolution)
        self.track_cells = config.executor.track_distance / self.resolution
        self.transitions = ContextTransitionModel(cc)
        self.observations = ContextObservationModel(cc, config.sensor)
        self.rewards = ContextRewardModel(pc.psi, pc.reward_visible, np.asarray(info_gain, dtype=np.float64).reshape(3))
        self.transition = self.transitions.matrices
        self._cum_transition = np.cumsum(self.transition, axis=2)
        self._cum_transition[:, :, -1] = 1.0
        self.q_star_cell = None if q_star_cell is None else np.asarray(q_star_cell, np.int64).reshape(2)
        self.person_cells = np.zeros((0, 2), np.int64) if person_cells is None else np.asarray(person_cells, np.int64).reshape(-1, 2)
        self._r_ca = self.rewards.expected(self.transition)  # r(c, a), (3, 4)
        self._mdp_value = self._context_mdp_value()
        # tail of truncated rollouts: one fixed action, its exact Markov-chain value per context
        eye = np.eye(4)
        self._fixed_value = np.stack([np.linalg.solve(eye - self.discount * self.transition[a], self._r_ca[a]) for a in range(3)])
        w = np.full(4, 0.25) if tail_weights is None else np.asarray(tail_weights, np.float64)
        self.tail_action = int(np.argmax(self._fixed_value @ w))

    # -- dynamics -------------------------------------------------------------------------------
    def move_robot(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Robot cell after each completed action (Track / Search / ActiveMove), (B, 2)."""
        robot = states[:, 1:3].astype(np.float64)
        target = states[:, 3:5].astype(np.float64)
        # Track: approach the target to within track_cells
        delta = robot - target
        dist = np.hypot(delta[:, 0], delta[:, 1])
        scale = np.where(dist > self.track_cells, self.track_cells / np.maximum(dist, 1e-9), 1.0)
        track = np.rint(target + delta * scale[:, None])
        new = robot.copy()
        new = np.where((actions == _TRACK)[:, None], track, new)
        if len(self.person_cells):
            d = np.hypot(robot[:, None, 0] - self.person_cells[None, :, 0], robot[:, None, 1] - self.person_cells[None, :, 1])
            nearest = self.person_cells[np.argmin(d, axis=1)].astype(np.float64)
            new = np.where((actions == _SEARCH)[:, None], nearest, new)
        if self.q_star_cell is not None:
            new = np.where((actions == _ACTIVE_MOVE)[:, None], self.q_star_cell[None, :].astype(np.float64), new)
        lim = np.array(self.grid_shape) - 1
        return np.clip(new, 0, lim).astype(np.int64)

    def feature_probabilities(self, states: np.ndarray) -> np.ndarray:
        """p(theta_i = 1 | s) for each row, (B, 4), from the shared observation model; d of eq. 32
        is the robot-target cell distance in metres."""
        d = self.resolution * np.hypot(states[:, 1] - states[:, 3], states[:, 2] - states[:, 4])
        return self.observations.feature_probabilities(states[:, 0], distance=d)

    def step(self, states, random_numbers, action):
        """g(s, a, phi): context by T(c, a, .), robot cell by the action, Theta by p(Theta | s')."""
        states = np.asarray(states, np.int64)
        a = np.broadcast_to(np.asarray(action, np.int64), (len(states),))
        c2, u = categorical_from_uniform(self._cum_transition[a, states[:, 0]], np.asarray(random_numbers, np.float64))
        nxt = states.copy()
        nxt[:, 0] = c2
        nxt[:, 1:3] = self.move_robot(states, a)
        p = self.feature_probabilities(nxt)
        obs = np.zeros(len(states), np.int64)
        for i in range(4):  # four features, each drawn from the residual of the same random number
            bit = u < p[:, i]
            obs |= bit.astype(np.int64) << i
            u = np.where(bit, u / p[:, i], (u - p[:, i]) / (1.0 - p[:, i]))
            u = np.clip(u, 0.0, np.nextafter(1.0, 0.0))
        return nxt, self.rewards.reward(c2, a), obs

    def observation_probability(self, observations, states, action):
        """p(Theta | s') = prod_i p(theta_i | s') (after eq. 31)."""
        bits = decode_theta(observations)
        return self.observations.probability(bits, self.feature_probabilities(np.asarray(states, np.int64)))

    def sample_initial(self, n, rng):
        raise NotImplementedError("context POMDP: start states come from the agent's belief (ContextPlanner.start_states)")

    def upper_bound(self, states):
        return self._mdp_value[np.asarray(states)[:, 0]]

    def default_policy(self, states, groups, num_groups):
        """Per node: argmax_a sum_c p_node(c) r(c, a), the best one-step action for the node's contexts."""
        counts = np.bincount(groups * 4 + states[:, 0], minlength=num_groups * 4).reshape(num_groups, 4)
        return np.argmax(counts @ self._r_ca.T, axis=1).astype(np.int64)

    def tail_value(self, states):
        """Exact value of repeating ``tail_action`` forever from each state's context."""
        return self._fixed_value[self.tail_action, np.asarray(states)[:, 0]]

    def _context_mdp_value(self) -> np.ndarray:
        v = np.zeros(4)
        for _ in range(10_000):
            q = self._r_ca + self.discount * self.transition @ v  # (3, 4)
            nv = q.max(axis=0)
            if np.max(np.abs(nv - v)) < 1e-10:
                return nv
            v = nv
        return v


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
    """

    context_belief: np.ndarray
    particles: np.ndarray
    weights: np.ndarray
    q: np.ndarray
    q_star: np.ndarray | None
    people: np.ndarray
    info_gain: np.ndarray
    world: WorldMap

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
        return PlanningInput(b / b.sum(), parts, w / w.sum(), q, qs, people, ig, self.world)


@dataclass
class PlanDecision:
    """The planner's choice: the action, the root's bounds, and what the search cost."""

    action: Action
    lower_bound: float
    upper_bound: float
    trials: int
    elapsed_s: float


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

    def build_model(self, inp: PlanningInput) -> ContextPOMDP:
        _, res, shape = self.grid(inp.world)
        qs = None if inp.q_star is None else self.to_cells(inp.q_star[None, :2], inp.world)[0]
        people = self.to_cells(inp.people, inp.world) if len(inp.people) else None
        return ContextPOMDP(self.config, grid_shape=shape, resolution=res, info_gain=inp.info_gain,
                            q_star_cell=qs, person_cells=people, tail_weights=inp.context_belief)

    def start_states(self, inp: PlanningInput, n: int) -> np.ndarray:
        """n start states: context ~ b(s), target cell ~ particles by weight, robot cell = cell of q."""
        ctx = self.rng.choice(4, size=n, p=inp.context_belief)
        pi = self.rng.choice(len(inp.particles), size=n, p=inp.weights)
        tc = self.to_cells(inp.particles[pi], inp.world)
        rc = self.to_cells(inp.q[None, :2], inp.world)
        return np.column_stack([ctx, np.repeat(rc, n, axis=0), tc]).astype(np.int64)

    def decide(self, inp: PlanningInput, *, started_at: float | None = None) -> PlanDecision:
        """Choose the next action; within ``planner.time_budget_s`` wall time unless a trial budget is set.

        Args:
            inp: the beliefs and the per-action information gains.
            started_at: ``time.perf_counter()`` when the decision began, if earlier than this call
                (the agent's view selection that feeds ``inp``); the budget counts from there, so
                the whole decision stays within it.
        """
        t0 = time.perf_counter() if started_at is None else started_at
        inp = inp.validated()
        pc = self.config.planner
        model = self.build_model(inp)
        starts = self.start_states(inp, pc.num_scenarios)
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
        )


def main(argv: list[str] | None = None) -> int:  # pragma: no cover - convenience only
    """Print one decision for each concentrated context belief (a quick smoke view)."""
    cfg = TrackerConfig()
    planner = ContextPlanner(cfg, np.random.default_rng(0))
    for c in Context:
        b = np.full(4, 1e-3)
        b[c] = 1.0
        inp = PlanningInput(b, np.zeros((10, 3)) + [1.0, 0.0, 0.5], np.ones(10), np.zeros(5), np.array([1.5, 1.0, 0, 0, 0]), np.zeros((0, 3)), np.zeros(3), WorldMap())
        d = planner.decide(inp)
        print(f"{c.name:14s} -> {d.action.name:12s} l={d.lower_bound:.2f} U={d.upper_bound:.2f} trials={d.trials} {d.elapsed_s * 1e3:.0f} ms")
    return 0
