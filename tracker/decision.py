"""Decision policies: how the agent picks Track, Search or ActiveMove at a replanning point.

The agent replans when the running action completes, when the most likely context changes, or
when its policy asks for it (:meth:`DecisionPolicy.wants_replan`). One :class:`DecisionPolicy`
per decision method, chosen once by name from :data:`POLICIES`, the only list of method names
in the code base; adding a method is one class here and one registry entry.

* ``despot`` (the paper's, section 3.3) and ``pomcp`` plan over the context POMDP
  (:mod:`tracker.context_pomdp`) from the context belief, the particle belief and the
  information gain of the view each action leads to (eq. 17);
* ``greedy`` tracks while the target is seen and otherwise moves to the best view q* (eq. 21),
  without the POMDP;
* ``passive`` is a constant-velocity particle filter with head tracking only: it never moves
  the base and its motion model stays Visible (the context belief is kept as an observer);
* ``table`` is the fixed map from the most likely context to an action (Visible -> Track,
  Occluded -> ActiveMove, Disappearance -> Search, Irrecoverable -> hold still), with the same
  estimator, executors and replanning triggers as despot: what the POMDP search adds over the
  map it would reduce to;
* ``oracle-context`` is despot with the context belief replaced by the true context (one-hot,
  in the motion mixture and in the planner), for the evaluation only: what imperfect context
  estimation costs.

A method is a :class:`MethodSpec`: its policy and where its context belief comes from.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Protocol, Sequence

import numpy as np

from .action_models import TakenTargetBelief, build_action_models
from .config import TrackerConfig
from .context_pomdp import ContextPlanner, PlanningInput
from .information import action_information_gain
from .particles import ParticleBelief
from .people import PERSON_OCCLUDER
from .types import Action, CameraIntrinsics, Context, Occluder, WorldMap
from .view_selection import ViewPlanner

__all__ = [
    "DecisionInput",
    "DecisionPolicy",
    "PomdpPolicy",
    "GreedyPolicy",
    "PassivePolicy",
    "TablePolicy",
    "MethodSpec",
    "POLICIES",
    "METHODS",
    "Method",
    "make_policy",
    "method_spec",
    "motion_belief",
]

Method = str
"""A decision method's name: a key of :data:`POLICIES`."""


@dataclass(frozen=True)
class DecisionInput:
    """What a policy sees at a replanning point.

    Attributes:
        q: (5,) robot configuration (x, y, theta, pan, tilt).
        target_seen: theta_Target of this frame (after the detection gate).
        context_belief: (4,) b(s) over (V, O, D, I), eq. 22-23.
        belief: the particle belief over the target position.
        estimate: (3,) target estimate (weighted particle mean).
        people: (P, 3) the person believed to carry the target (at most one; may be empty).
        passersby: (P, 6) every person seen this frame, position and velocity
            (:class:`tracker.people.PersonTracks`).
        spread: where a target taken by someone unknown may still be
            (:class:`tracker.action_models.TakenTargetBelief`), or None.
        intrinsics: camera intrinsics of this frame.
        occluders: every occluder the tracker knows this cycle (world, markers, estimated, people).
        world: the static world.
        views: the view selection, which a policy asks for q* (eq. 21) when it needs one.
    """

    q: np.ndarray
    target_seen: bool
    context_belief: np.ndarray
    belief: ParticleBelief
    estimate: np.ndarray
    people: np.ndarray
    intrinsics: CameraIntrinsics
    occluders: Sequence[Occluder]
    world: WorldMap
    views: ViewPlanner
    passersby: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    spread: TakenTargetBelief | None = None


class DecisionPolicy(Protocol):
    """One decision method.

    Attributes:
        name: the policy's name (a method's, or its solver's).
        moves_base: False for a policy that only turns the head (the base command is dropped).
        uses_context: False for a policy whose motion model ignores the context belief (Visible only).
        explanation: what the last decision was based on, for the operator: (3, 2) re-location
            probability and expected duration (s) per action (NaN when the policy has none),
            and a note, or None.
    """

    name: str
    moves_base: bool = True
    uses_context: bool = True
    explanation: tuple[np.ndarray, str | None] = (np.full((3, 2), np.nan), None)

    def wants_replan(self, *, target_seen: bool, action: Action | None) -> bool:
        """A replanning trigger of the policy's own, besides completion and context change (none by default)."""
        return False

    def decide(self, inp: DecisionInput) -> Action | None:
        """The next high-level action, or None to hold still."""
        ...


class PomdpPolicy(DecisionPolicy):
    """The context POMDP solved online (section 3.3): DESPOT (the paper's) or POMCP.

    Args:
        config: the tracker configuration.
        rng: the planner's own random stream.
        solver: ``"despot"`` or ``"pomcp"``.
    """

    def __init__(self, config: TrackerConfig, rng: np.random.Generator, *, solver: Literal["despot", "pomcp"]) -> None:
        self.name = solver
        self.config = config
        self.planner = ContextPlanner(config, rng, method=solver)

    def decide(self, inp: DecisionInput) -> Action:
        started = time.perf_counter()  # the planning budget covers the view selection too
        q_star = inp.views.select(inp.belief, inp.q, inp.estimate, inp.occluders, inp.intrinsics)
        info_gain = action_information_gain(inp.belief, inp.q, inp.estimate, q_star=q_star, people=inp.people,
                                            intrinsics=inp.intrinsics, occluders=inp.occluders, config=self.config)
        positions, weights = inp.belief.positions, inp.belief.weights()
        models = build_action_models(positions, weights, inp.q, inp.estimate, q_star=q_star, taker=inp.people,
                                     people=inp.passersby, static_occluders=[o for o in inp.occluders if o.name != PERSON_OCCLUDER],
                                     intrinsics=inp.intrinsics, config=self.config, spread=inp.spread)
        decision = self.planner.decide(
            PlanningInput(
                context_belief=inp.context_belief.copy(),
                particles=positions,
                weights=weights,
                q=inp.q,
                q_star=q_star,
                people=inp.people,
                info_gain=info_gain,
                world=inp.world,
                action_models=models,
            ),
            started_at=started,
        )
        self.explanation = (decision.relocation, decision.note)
        return decision.action


class GreedyPolicy(DecisionPolicy):
    """Track while the target is seen, otherwise move to the best view q* (eq. 21)."""

    name = "greedy"

    def wants_replan(self, *, target_seen: bool, action: Action | None) -> bool:
        return target_seen != (action == Action.TRACK)

    def decide(self, inp: DecisionInput) -> Action:
        if inp.target_seen:
            return Action.TRACK
        inp.views.select(inp.belief, inp.q, inp.estimate, inp.occluders, inp.intrinsics)
        return Action.ACTIVE_MOVE


class PassivePolicy(DecisionPolicy):
    """Head tracking only, with a constant-velocity motion model (the baseline of section 4)."""

    name = "passive"
    moves_base = False
    uses_context = False

    def decide(self, inp: DecisionInput) -> Action:
        return Action.TRACK


_TABLE: dict[Context, Action | None] = {
    Context.VISIBLE: Action.TRACK,
    Context.OCCLUDED: Action.ACTIVE_MOVE,
    Context.DISAPPEARANCE: Action.SEARCH,
    Context.IRRECOVERABLE: None,
}


class TablePolicy(DecisionPolicy):
    """The fixed context-to-action map the context POMDP would reduce to without its search."""

    name = "table"

    def decide(self, inp: DecisionInput) -> Action | None:
        action = _TABLE[Context(int(np.argmax(inp.context_belief)))]
        if action == Action.ACTIVE_MOVE:
            inp.views.select(inp.belief, inp.q, inp.estimate, inp.occluders, inp.intrinsics)
        return action


@dataclass(frozen=True)
class MethodSpec:
    """A decision method: its policy, and where its context belief comes from.

    Attributes:
        make_policy: the policy from the configuration and the planner's random stream.
        context: ``"estimated"``, the agent's own context estimator (eq. 22-23); ``"oracle"``, the
            true context read from the simulator's ground truth (evaluation only).
        attention: how the target to serve is chosen among several (:mod:`tracker.attention`);
            None: the configuration's ``targets.attention``.
    """

    make_policy: Callable[[TrackerConfig, np.random.Generator], DecisionPolicy]
    context: Literal["estimated", "oracle"] = "estimated"
    attention: Literal["value", "turns"] | None = None


POLICIES: dict[str, MethodSpec] = {
    "despot": MethodSpec(lambda config, rng: PomdpPolicy(config, rng, solver="despot")),
    "pomcp": MethodSpec(lambda config, rng: PomdpPolicy(config, rng, solver="pomcp")),
    "greedy": MethodSpec(lambda config, rng: GreedyPolicy()),
    "table": MethodSpec(lambda config, rng: TablePolicy()),
    "passive": MethodSpec(lambda config, rng: PassivePolicy()),
    "oracle-context": MethodSpec(lambda config, rng: PomdpPolicy(config, rng, solver="despot"), context="oracle"),
    "despot-turns": MethodSpec(lambda config, rng: PomdpPolicy(config, rng, solver="despot"), attention="turns"),
}
"""Every decision method by name."""

METHODS: tuple[str, ...] = tuple(POLICIES)
"""The decision methods' names, in the registry's order (for command-line choices and reports)."""


def method_spec(method: str) -> MethodSpec:
    """The registry entry of a decision method.

    Raises:
        ValueError: ``method`` is not in :data:`POLICIES`.
    """
    try:
        return POLICIES[method]
    except KeyError:
        raise ValueError(f"decision method must be one of {', '.join(METHODS)}, got {method!r}") from None


def make_policy(method: str, config: TrackerConfig, rng: np.random.Generator) -> DecisionPolicy:
    """The policy of a decision method (see :func:`method_spec`)."""
    return method_spec(method).make_policy(config, rng)


def motion_belief(policy: DecisionPolicy, context_belief: np.ndarray) -> np.ndarray:
    """The context mixture the motion model predicts with (eq. 3-6): the belief, or Visible only."""
    if policy.uses_context:
        return context_belief
    b = np.zeros(len(Context))
    b[Context.VISIBLE] = 1.0
    return b
