"""Which target each detection is of: by the name a detector gives it, else by position.

A detector that tells targets apart names each ``"target"`` detection (:attr:`Detection.target`:
an ArUco id, an ONNX class or a colour range per target). A named detection goes to the target of
that name, and a name no target has is ignored as a target. A detection without a name comes
from a detector that knows one target label; it goes

- to the one target, when a single target is tracked (the single-object tracker, unchanged);
- otherwise by gated nearest neighbour on the beliefs: the pairs (detection, target) with the
  smallest squared Mahalanobis distance of the detection's point to the target's particle belief
  (its covariance inflated by the detection variance, as :class:`tracker.features.DetectionGate`
  measures it) are taken first, one detection per target and one target per detection, up to the
  gate ``agent.gate_mahalanobis``. The detections left, best score first, go to the targets that
  have none yet: to one without a belief (its first frame) in the targets' order, else to the
  nearest (its :class:`~tracker.features.DetectionGate` then holds a far detection back until it
  is confirmed, as for one target). A detection without a 3D point goes to no target: nothing
  tells whose it is.

Each target then sees the frame with its own detections labelled ``"target"`` and the other
targets' labelled ``"object"``: another target in front of it is an occluder of it (eq. 28's
overlap ratio).
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

from .particles import ParticleBelief
from .types import Detection, Frame

__all__ = ["frames_by_target"]


def frames_by_target(frame: Frame, beliefs: Mapping[str, ParticleBelief | None], *, gate_mahalanobis: float,
                     detection_variance: float) -> dict[str, Frame]:
    """Each target's view of ``frame``: its own detections as ``"target"``, the other targets' as ``"object"``.

    Args:
        frame: the frame as the robot gave it.
        beliefs: every target's particle belief before this frame (None before its first), by name,
            in the targets' order.
        gate_mahalanobis: the association gate (Mahalanobis distance).
        detection_variance: a detection's variance (m^2) added to each belief's covariance.

    Returns:
        A frame per target name; with one target and no named detections, ``frame`` itself.
    """
    names = list(beliefs)
    targets = [k for k, d in enumerate(frame.detections) if d.label == "target"]
    if len(names) == 1 and all(frame.detections[k].target is None for k in targets):
        return {names[0]: frame}
    owner: dict[int, str] = {}
    unnamed = []
    for k in targets:
        name = frame.detections[k].target
        if name is None:
            unnamed.append(k)
        elif name in beliefs:
            owner[k] = name
    if len(names) == 1:
        owner.update({k: names[0] for k in unnamed})
    else:
        owner.update(_nearest_neighbours(frame, unnamed, beliefs, gate_mahalanobis**2, detection_variance))
    return {name: _relabelled(frame, targets, owner, name) for name in names}


def _nearest_neighbours(frame: Frame, unnamed: list[int], beliefs: Mapping[str, ParticleBelief | None], gate2: float,
                        detection_variance: float) -> dict[int, str]:
    """Unnamed detections -> targets, greedily from the closest pair within the gate (the module's rule)."""
    placed = [k for k in unnamed if frame.detections[k].point is not None]
    m2 = {(k, name): belief.mahalanobis2(frame.detections[k].point, detection_variance)
          for k in placed for name, belief in beliefs.items() if belief is not None}
    owner: dict[int, str] = {}
    for d2, k, name in sorted((d2, k, name) for (k, name), d2 in m2.items() if d2 <= gate2):
        if k not in owner and name not in owner.values():
            owner[k] = name
    left = sorted((k for k in placed if k not in owner), key=lambda k: -frame.detections[k].score)
    for k in left:
        free = [n for n in beliefs if n not in owner.values()]
        if not free:
            break
        new = [n for n in free if beliefs[n] is None]
        owner[k] = new[0] if new else min(free, key=lambda n: m2[k, n])
    return owner


def _relabelled(frame: Frame, targets: list[int], owner: Mapping[int, str], name: str) -> Frame:
    detections = list(frame.detections)
    for k in targets:
        mine = owner.get(k) == name
        d = detections[k]
        if not mine:
            # another target's detection is an object that may hide this one; one of no target is dropped
            detections[k] = dataclasses.replace(d, label="object", target=None) if k in owner else None
    return dataclasses.replace(frame, detections=tuple(d for d in detections if d is not None))
