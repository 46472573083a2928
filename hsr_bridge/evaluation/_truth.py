"""The true context of a simulated frame: the rule from the simulator's ground truth to the four contexts.

The ``oracle-context`` method reads it instead of estimating the context, and it labels training
data for a learned context model. The simulator knows why the target is or is not seen
(:data:`hsr_bridge.sim.TargetStatus`); each reason is the context whose motion model (eq. 35-37)
describes where the target goes next:

=============  ===============  ==================================================================
status         context          why
=============  ===============  ==================================================================
visible        Visible          in view and detectable
out_of_fov     Visible          free and unoccluded, only outside the cone (a fast move out of
                                view included): it moves on as eq. 35 predicts, and turning the
                                head finds it; no occluder and no person is involved
occluded       Occluded         in the cone, but something stands in front of it (eq. 36)
carried        Disappearance    a person has it (eq. 37)
hidden         Disappearance    the scenario has concealed or removed it, after a person took it
=============  ===============  ==================================================================

Irrecoverable is never the truth of a frame: it is the agent's verdict after the failure timeout,
which the oracle's belief keeps like the estimator's.
"""

from __future__ import annotations

from tracker.types import Context

from ..sim import SimGroundTruth

__all__ = ["TRUE_CONTEXT", "true_context"]

TRUE_CONTEXT: dict[str, Context] = {
    "visible": Context.VISIBLE,
    "out_of_fov": Context.VISIBLE,
    "occluded": Context.OCCLUDED,
    "carried": Context.DISAPPEARANCE,
    "hidden": Context.DISAPPEARANCE,
}
"""The rule, by :attr:`SimGroundTruth.target_status`."""


def true_context(truth: SimGroundTruth) -> Context:
    """The context of the frame the ground truth describes (see the module docstring)."""
    return TRUE_CONTEXT[truth.target_status]
