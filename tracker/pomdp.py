"""The discrete POMDP model interface shared by the online solvers, and a particle belief.

A model is *determinised* (Ye et al., JAIR 2017, section 3; paper section 3.3.3, the simulative
model g(s, a, phi) -> (s', z)): given a batch of states, one uniform random number per row and an
action, :meth:`POMDPModel.step` returns the same next states, rewards and observations every time.
Everything is vectorised over a leading batch axis (scenarios, particles); there is no per-state
Python call on a solver's hot path.

Four parts of a model are optional, declared on :class:`POMDPModel` with neutral defaults in
:class:`ModelDefaults`: terminal states (``has_terminal_states``, ``is_terminal``), the exact value
of a blind tail policy (``tail_value``, for truncated rollouts), the exact return of the
default policy computed without stepping (``default_policy_value``, which RockSample has; the
solvers then use it instead of a rollout), and a discount per action (``step_discounts``: a
semi-MDP whose actions last different times discounts each step by its action's duration; the
default is ``discount`` for every action).

The lower bound of a node is the value of a *belief-based* default policy: the model maps a group
of scenarios (the particles of one node) to one action for the whole group, so the rollout is a
policy the agent could execute and its value is a valid lower bound (:func:`rollout_values`);
DESPOT splits each group by the observations of the rollout, as the reference does, so the
policy acts on the particles consistent with what it has seen.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "POMDPModel",
    "ModelDefaults",
    "StateParticles",
    "search_budget",
    "BeliefDepletedError",
    "rollout_values",
    "group_mode",
]


_KEY_LIMIT = 1 << 62
"""Bound on a packed (group, observation) key of :func:`rollout_values`."""
_PAIR_TABLE_LIMIT = 1 << 20
"""Most (group, observation) pairs renumbered through a table (no sort) in :func:`rollout_values`."""


@runtime_checkable
class POMDPModel(Protocol):
    """A discrete-action, discrete-observation POMDP with a batched deterministic simulator.

    Attributes:
        num_actions: |A|; actions are ints 0..num_actions-1.
        discount: gamma in [0, 1).
    """

    num_actions: int
    discount: float

    def step(self, states: np.ndarray, random_numbers: np.ndarray, action: int | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """g(s, a, phi): states (B, ...), random_numbers (B,) uniform in [0, 1), action an int or (B,) ints.

        Returns (next_states (B, ...), rewards (B,) float64, observations (B,) int64); a pure function.
        Terminal states step to themselves with reward 0.
        """
        ...

    def observation_probability(self, observations: np.ndarray, states: np.ndarray, action: int | np.ndarray) -> np.ndarray:
        """Z(s', a, o) = p(o | s', a) for each row: observations (B,), next states (B, ...) -> (B,)."""
        ...

    def sample_initial(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n states drawn from the initial belief b0."""
        ...

    def upper_bound(self, states: np.ndarray) -> np.ndarray:
        """U0(s): an upper bound on the optimal value from each state (B,)."""
        ...

    def default_policy(self, states: np.ndarray, groups: np.ndarray, num_groups: int) -> np.ndarray:
        """One action per group of rows (num_groups,) that depends only on the group's states as a set.

        Rows of a group are the scenarios of one belief node, so the rollout it drives is a policy
        over beliefs and its value lower-bounds the optimum (DESPOT's L0).
        """
        ...

    has_terminal_states: bool
    """Whether :meth:`is_terminal` can hold anywhere (the solvers skip the test when it cannot)."""

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        """(B,) bool: the state is terminal (it steps to itself with reward 0)."""
        ...

    def tail_value(self, states: np.ndarray) -> np.ndarray:
        """(B,) exact value of the blind policy a truncated rollout follows from each state."""
        ...

    def default_policy_value(self, states: np.ndarray, groups: np.ndarray, num_groups: int) -> np.ndarray | None:
        """(B,) the default policy's exact return from each row, or None to roll it out."""
        ...

    def step_discounts(self) -> np.ndarray:
        """(num_actions,) the factor that discounts what follows each action (a semi-MDP step)."""
        ...


class ModelDefaults:
    """The optional parts of :class:`POMDPModel` with their neutral defaults; models inherit and override."""

    has_terminal_states = False

    def is_terminal(self, states: np.ndarray) -> np.ndarray:
        """No terminal states."""
        return np.zeros(len(states), dtype=bool)

    def tail_value(self, states: np.ndarray) -> np.ndarray:
        """No blind tail policy: truncated rollouts need one."""
        raise NotImplementedError(f"{type(self).__name__} has no tail_value: roll out to the full depth (rollout_depth None)")

    def default_policy_value(self, states: np.ndarray, groups: np.ndarray, num_groups: int) -> np.ndarray | None:
        """No closed form: the solvers roll the default policy out."""
        return None

    def step_discounts(self) -> np.ndarray:
        """Every action discounts by ``discount`` (one step, one factor)."""
        return np.full(self.num_actions, self.discount)


def search_budget(planner, seconds: float) -> tuple[float | None, int]:
    """The planner's budget rule for one search: (time budget in seconds or None, trial budget).

    A trial budget (``planner.max_trials > 0``) replaces the time budget, which makes a seeded
    search deterministic; otherwise the search gets ``seconds`` and no trial limit.

    Args:
        planner: :class:`tracker.config.PlannerConfig`.
        seconds: the time this search may take when no trial budget is set.
    """
    return (None, planner.max_trials) if planner.max_trials > 0 else (seconds, 0)


class BeliefDepletedError(RuntimeError):
    """No particle of a belief is consistent with an observation."""


def group_mode(values: np.ndarray, groups: np.ndarray, num_groups: int, num_values: int, *, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Most frequent value per group, vectorised: returns (mode (G,), count of the mode (G,)).

    ``mask`` drops rows (e.g. terminal states); a group with no row gets mode 0 and count 0.
    """
    keep = np.ones(values.shape[0], bool) if mask is None else mask
    counts = np.bincount(groups[keep] * num_values + values[keep], minlength=num_groups * num_values).reshape(num_groups, num_values)
    mode = counts.argmax(axis=1)
    return mode, counts[np.arange(num_groups), mode]


def rollout_values(
    model: POMDPModel,
    states: np.ndarray,
    groups: np.ndarray,
    num_groups: int,
    random_streams: np.ndarray,
    *,
    tail: bool = False,
    split_by_observation: bool = False,
) -> np.ndarray:
    """Discounted return of the model's default policy from each row, rolled out in one batch.

    Rows whose state is terminal (``model.is_terminal``, for a model with terminal states) are dropped from
    the batch as soon as they end. With ``tail=True`` the rollout stops after the streams' T steps
    and adds gamma^T ``model.tail_value(s_T)``, the exact value of a blind policy the model
    follows from there (so the sum stays the value of one executable policy, a valid lower bound).

    With ``split_by_observation=True`` each group is split by the observation of every step, as
    the reference DESPOT's ``DefaultPolicy::RecursiveValue`` partitions a node's particles: the
    policy then acts on the particles consistent with what the rollout has observed (a policy over
    histories, still executable); without it a group keeps the node's particles to the end.

    Args:
        model: the POMDP.
        states: (M, ...) start states (depth Delta of their node).
        groups: (M,) group (node) of each row; the policy picks one action per group.
        num_groups: number of groups.
        random_streams: (M, T) the scenarios' random numbers for depths Delta..Delta+T-1.

    Returns:
        (M,) sum_t (prod_{t' < t} gamma_{a_t'}) r_t, discounted from the start depth (DESPOT's
        per-scenario L0); gamma_a is ``model.step_discounts()[a]``, gamma for a plain POMDP.
    """
    m, horizon = random_streams.shape
    values = np.zeros(m)
    scale = np.ones(m)
    step_discount = model.step_discounts()
    rows = np.arange(m)
    s, g = states, groups
    has_terminal = model.has_terminal_states
    for t in range(horizon):
        actions = np.asarray(model.default_policy(s, g, num_groups), dtype=np.int64)[g]
        s, r, o = model.step(s, random_streams[rows, t], actions)
        values[rows] += scale * r
        scale *= step_discount[actions]
        if has_terminal:
            live = ~model.is_terminal(s)
            if not live.all():
                rows, s, g, scale, o = rows[live], s[live], g[live], scale[live], o[live]
                if len(rows) == 0:
                    return values
        if split_by_observation and t + 1 < horizon:
            g, num_groups = _split_groups(g, num_groups, np.asarray(o, dtype=np.int64))
    if tail:
        values[rows] += scale * np.asarray(model.tail_value(s), dtype=np.float64)
    return values


def _split_groups(groups: np.ndarray, num_groups: int, observations: np.ndarray) -> tuple[np.ndarray, int]:
    """Renumber rows by (group, observation) pair, 0..G'-1; a pair table when small, else a sort."""
    span = int(observations.max()) + 1 if len(observations) else 1
    if num_groups * span <= _PAIR_TABLE_LIMIT:
        key = groups * span + observations
        present = np.bincount(key, minlength=num_groups * span) > 0
        number = np.cumsum(present) - 1
        return number[key], int(present.sum())
    if num_groups * span < _KEY_LIMIT:
        keys, inverse = np.unique(groups * span + observations, return_inverse=True)
    else:  # too many (group, observation) pairs for one int64 key
        keys, inverse = np.unique(np.stack([groups, observations], axis=1), axis=0, return_inverse=True)
    return inverse.reshape(-1), len(keys)


@dataclass
class StateParticles:
    """A weighted particle belief over a discrete model's states (the solvers' belief between steps).

    Attributes:
        states: (N, ...) particles.
        weights: (N,) normalised weights.
    """

    states: np.ndarray
    weights: np.ndarray

    @classmethod
    def from_model(cls, model: POMDPModel, n: int, rng: np.random.Generator) -> "StateParticles":
        """N particles from the model's initial belief, equal weights."""
        states = model.sample_initial(n, rng)
        return cls(states=states, weights=np.full(len(states), 1.0 / len(states)))

    def __post_init__(self) -> None:
        self.weights = np.asarray(self.weights, dtype=np.float64)
        if self.weights.shape != (len(self.states),):
            raise ValueError(f"particle belief: weights shape {self.weights.shape} does not match {len(self.states)} particles")
        total = self.weights.sum()
        if not np.isfinite(total) or total <= 0 or np.any(self.weights < 0):
            raise ValueError("particle belief: weights must be nonnegative, finite and not all zero")
        self.weights = self.weights / total

    @property
    def ess(self) -> float:
        """Effective sample size 1 / sum(w^2)."""
        return float(1.0 / np.sum(self.weights**2))

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n states drawn with replacement by weight."""
        idx = rng.choice(len(self.weights), size=n, p=self.weights)
        return self.states[idx]

    def update(self, model: POMDPModel, action: int, observation: int, rng: np.random.Generator, *, max_retries: int = 20) -> "StateParticles":
        """b'(s') proportional to Z(s', a, o) sum_s T(s, a, s') b(s) (eq. 22-23), by simulation.

        Each particle is stepped with a fresh random number and weighted by p(o | s', a). When no
        particle survives (a rare observation), the belief is resampled and stepped again, up to
        ``max_retries`` times, before :class:`BeliefDepletedError` is raised.
        """
        n = len(self.weights)
        src = self.states
        w = self.weights
        for _ in range(max_retries + 1):
            nxt, _, _ = model.step(src, rng.random(n), action)
            like = model.observation_probability(np.full(n, observation, dtype=np.int64), nxt, action)
            new_w = w * like
            if new_w.sum() > 0:
                belief = StateParticles(states=nxt, weights=new_w)
                if belief.ess < 0.5 * n:
                    idx = _systematic(belief.weights, n, rng)
                    belief = StateParticles(states=belief.states[idx], weights=np.full(n, 1.0 / n))
                return belief
            src = self.sample(n, rng)
            w = np.full(n, 1.0 / n)
        raise BeliefDepletedError(f"no particle is consistent with observation {observation} after action {action}")


def _systematic(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(np.cumsum(weights), positions), len(weights) - 1)
