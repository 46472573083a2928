"""Which target to serve, when the agent tracks several (the paper's multi-object extension).

Every target keeps its own filter, context belief and failure clock (:mod:`tracker.target`); the
robot serves one at a time: the decision (:mod:`tracker.decision`) reads the served target's
belief and the executors follow it. The choice is made at the replanning points: the running
action completes, a target is found or lost (its confirmed sighting starts or stops), a target's
most likely context changes (:attr:`tracker.target.TargetTrack.context_changed`, the rule by which
the served target's decision replans), or the served one is declared Irrecoverable.

``targets.attention = "value"`` serves the target of highest value

    v_t = w_t * u_t * max_a p_t(a) * gamma^(tau_t(a) / discount_time_s),   a in {Track, Search},

with w_t its priority (``targets.priorities``, or the operator's), u_t the seconds since it was
last seen (confirmed), and p_t(a), tau_t(a) the action models' re-location probability and
expected time (:class:`tracker.action_models.ActionModels`, mixed with the target's Disappearance
share), discounted as the planner discounts an action of that length (a semi-MDP step). It is
the chance of bringing the target back soon, weighted by how long it has been out of sight and by
how much it matters: a target in view needs nothing (u_t = 0), a long-lost one that a look would
find comes first, one that nothing would find does not hold the robot. ActiveMove's chance needs a
view selection of its own per target and is left out of the choice; the served target's decision
then weighs all three actions. While every target has value 0 (all in view), and for
``targets.min_dwell_s`` after a switch or after the served target's first finding since the switch
(the agent restarts the dwell then), unless it is lost for good, the served target is kept: a target
just found is watched before the robot may turn away from it, where leaving at once would give up
the sighting it spent the search on (its value drops to 0 the moment it is found). The dwell
restarts once per switch: restarted at every finding, a target whose detections flicker would hold
the robot for good while the others are lost. Irrecoverable targets are skipped, so a lost one
never stops the robot while another can be served; an operator can pin one target.

``targets.attention = "turns"`` (the evaluation's method ``despot-turns``) is the baseline: the
targets in turn, ``targets.dwell_s`` each, skipping Irrecoverable ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Mapping

import numpy as np

from .action_models import ActionModels
from .config import TrackerConfig
from .types import Action

__all__ = ["TargetValue", "target_value", "choose_target"]

_CHOICE_ACTIONS = (Action.TRACK, Action.SEARCH)
"""The actions whose re-location chance the choice weighs (no view selection needed)."""


@dataclass(frozen=True)
class TargetValue:
    """What the choice knows of one target at a replanning point.

    Attributes:
        unseen_s: u_t, seconds since its last confirmed sighting.
        relocation: max over Track and Search of p_t(a) gamma^(tau_t(a) / discount_time_s).
        priority: w_t.
        failed: declared Irrecoverable.
    """

    unseen_s: float
    relocation: float
    priority: float
    failed: bool

    @property
    def value(self) -> float:
        """v_t (0 for an Irrecoverable target)."""
        return 0.0 if self.failed else self.priority * self.unseen_s * self.relocation


def target_value(models: ActionModels, context_belief: np.ndarray, *, unseen_s: float, priority: float, failed: bool,
                 config: TrackerConfig) -> TargetValue:
    """A target's :class:`TargetValue` from its action models and context belief."""
    summary = models.summary(context_belief)
    rows = summary[list(_CHOICE_ACTIONS)]
    gamma, step = config.planner.gamma, config.planner.discount_time_s
    relocation = float(np.max(rows[:, 0] * gamma ** (rows[:, 1] / step)))
    return TargetValue(unseen_s=max(float(unseen_s), 0.0), relocation=relocation, priority=priority, failed=failed)


def choose_target(values: Mapping[str, TargetValue], *, served: str, served_since_s: float,
                  attention: Literal["value", "turns"], config: TrackerConfig) -> str:
    """The target to serve (the module's rules).

    Args:
        values: every target's :class:`TargetValue`, in the targets' order.
        served: the target served now.
        served_since_s: how long it has been served (``value``: since it was served, or first found since).
        attention: the rule, ``value`` or ``turns``.
        config: ``targets.min_dwell_s`` and ``targets.dwell_s``.
    """
    names = list(values)
    alive = [n for n in names if not values[n].failed]
    if not alive:
        return served
    cfg = config.targets
    if attention == "turns":
        if served in alive and served_since_s < cfg.dwell_s:
            return served
        order = names[names.index(served) + 1:] + names[:names.index(served) + 1]
        return next(n for n in order if n in alive)
    if served in alive and served_since_s < cfg.min_dwell_s:
        return served
    best = max(alive, key=lambda n: values[n].value)
    if values[best].value <= 0.0 or (served in alive and values[best].value <= values[served].value):
        return served if served in alive else best
    return best
