"""The ideal detector (the tracker's own sensor model) and visibility counts, on the rendered label image.

For every instance with a detector label (target, person, movable box -> "object"; look-alikes
never) that has at least ``min_visible_pixels`` visible pixels *and* at least
``min_visible_fraction`` of the pixels it would cover unoccluded, the detector reports it with
probability p_d * xi(d), the depth coefficient of eq. 32, ``xi(d) = 1 / (1 + exp(beta (d - d_max)))``.
The bbox spans its visible pixels; the 3D point is the bbox centre back-projected at the median
valid depth inside the bbox, plus isotropic Gaussian noise. An object hidden behind another has
no visible pixels and so is truly missing. When no true target detection is made, a false target
detection appears with probability p_e (eq. 13's rate outside the FOV) on a random pixel with
valid depth. Its parameters are :class:`hsr_bridge.sim.sensing.IdealDetectorParams` (the
``"ideal"`` profile), not the tracker's configuration; the realistic detector is
:mod:`.realistic_detector`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from tracker.types import CameraIntrinsics, Detection

from .camera import RenderResult
from .sensing import IdealDetectorParams
from .world import Instance

__all__ = ["LABELS", "VisibilityThresholds", "TruthVisibility", "InstanceVisibility", "ideal_recall_falloff", "visibility",
           "backproject", "detect"]

LABELS = ("target", "person", "object")

SCORE_BASE = 0.8
"""Ideal detector: score = p (SCORE_BASE + SCORE_PER_VISIBLE_FRACTION x visible fraction), clipped to [0, 1]."""
SCORE_PER_VISIBLE_FRACTION = 0.2
FALSE_POSITIVE_SCORE = 0.5
"""Ideal detector: the score of a false target detection."""


class VisibilityThresholds(Protocol):
    """Anything with the two pixel thresholds of "visible" (a detector's parameters, the truth's rule)."""

    @property
    def min_visible_pixels(self) -> int: ...

    @property
    def min_visible_fraction(self) -> float: ...


@dataclass(frozen=True)
class TruthVisibility:
    """The ground truth's rule for "the target could be seen in this image" (whatever the sensing profile).

    Attributes:
        min_visible_pixels: at least this many visible pixels ...
        min_visible_fraction: ... and at least this share of the pixels it would cover unoccluded.
    """

    min_visible_pixels: int = 4
    min_visible_fraction: float = 0.2


@dataclass(frozen=True)
class InstanceVisibility:
    """How much of one instance the camera sees."""

    visible_pixels: int
    projected_pixels: int

    @property
    def fraction(self) -> float:
        return self.visible_pixels / self.projected_pixels if self.projected_pixels > 0 else 0.0

    def is_visible(self, thresholds: VisibilityThresholds) -> bool:
        return self.visible_pixels >= thresholds.min_visible_pixels and self.fraction >= thresholds.min_visible_fraction


def ideal_recall_falloff(d, d_max: float, beta: float):
    """The ideal detector's recall falloff with distance, 1 / (1 + exp(beta (d - d_max))).

    The ideal profile detects as the filter assumes (the paper's xi(d) of eq. 32), but the simulator
    models the world, not the tracker: it keeps its own copy of the rule and never reads the
    tracker's sensor model (a test pins the two to the same values).
    """
    return 1.0 / (1.0 + np.exp(beta * (np.asarray(d, dtype=np.float64) - d_max)))


def visibility(render: RenderResult, instance_id: int) -> InstanceVisibility:
    """Visible and unoccluded pixel counts of one instance in a render."""
    rect = render.rects.get(instance_id)
    if rect is None:
        return InstanceVisibility(0, int(render.projected[instance_id]))
    v0, v1, u0, u1 = rect
    n = int(np.count_nonzero(render.labels[v0:v1, u0:u1] == instance_id))
    return InstanceVisibility(n, int(render.projected[instance_id]))


def backproject(u: float, v: float, z: float, intr: CameraIntrinsics, pose: np.ndarray) -> np.ndarray:
    """The point at optical depth z on the ray through pixel coordinates (u, v), in the frame of ``pose``."""
    pc = np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])
    return pose[:3, :3] @ pc + pose[:3, 3]


def detect(render: RenderResult, instances: tuple[Instance, ...], pose: np.ndarray, intrinsics: CameraIntrinsics,
           params: IdealDetectorParams, rng: np.random.Generator) -> list[Detection]:
    """Detections of one frame by the ideal detector.

    Random draws happen in a fixed order (instance id order, then the false positive), so a
    seeded generator reproduces the detections exactly.

    Args:
        render: the frame (labels, per-instance projections, and the depth image the points are
            measured in).
        instances: the world's instance table (ids index it).
        pose: T_camera of the frame in the frame the points are expressed in (the believed one).
        intrinsics: the camera's intrinsics.
        params: p_d, p_e, d_max, beta (eq. 13, 32) and the pixel thresholds and noise.
        rng: the detector's random generator.
    """
    pose = np.asarray(pose, dtype=np.float64)
    out: list[Detection] = []
    target_found = False
    for iid in sorted(render.rects):
        inst = instances[iid]
        if inst.label is None or inst.kind == "lookalike":
            continue
        v0, v1, u0, u1 = render.rects[iid]
        mask = render.labels[v0:v1, u0:u1] == iid
        n = int(np.count_nonzero(mask))
        vis = InstanceVisibility(n, int(render.projected[iid]))
        if not vis.is_visible(params):
            continue
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        bv0, bv1 = v0 + int(rows[0]), v0 + int(rows[-1]) + 1
        bu0, bu1 = u0 + int(cols[0]), u0 + int(cols[-1]) + 1
        patch = render.depth[bv0:bv1, bu0:bu1]
        valid = patch[np.isfinite(patch)]
        if valid.size == 0:  # no depth in the box (all nearer than d_min): no 3D point, no detection
            continue
        d = float(np.median(valid))
        p = float(params.p_d * ideal_recall_falloff(d, params.recognition_range_m, params.depth_slope))
        draw = rng.random(5)
        if draw[0] >= p:
            continue
        label = inst.label
        if params.label_confusion > 0 and draw[1] < params.label_confusion:
            others = [lb for lb in LABELS if lb != label]
            label = others[int(draw[2] * len(others)) % len(others)]
        point = backproject(0.5 * (bu0 + bu1), 0.5 * (bv0 + bv1), d, intrinsics, pose)
        point = point + params.point_noise_std_m * rng.standard_normal(3)
        score = float(np.clip(p * (SCORE_BASE + SCORE_PER_VISIBLE_FRACTION * vis.fraction), 0.0, 1.0))
        out.append(Detection(label=label, bbox=(float(bu0), float(bv0), float(bu1), float(bv1)), score=score,
                             point=(float(point[0]), float(point[1]), float(point[2])),
                             target=inst.target if label == inst.label else None))
        target_found |= label == "target"
    if not target_found and params.p_e > 0:
        draw = rng.random(3)
        if draw[0] < params.p_e:
            fp = _false_positive(render, intrinsics, pose, params, draw[1:], rng)
            if fp is not None:
                out.append(named_false_target(fp, instances, rng))
    return out


def named_false_target(detection: Detection, instances: tuple[Instance, ...], rng: np.random.Generator) -> Detection:
    """A false target detection as a detector that tells targets apart makes it: under the name of a
    target drawn uniformly, in a world of several targets (one more draw from ``rng``); unchanged
    (nameless) in a one-target world."""
    names = [i.target for i in instances if i.target is not None]
    if not names:
        return detection
    return replace(detection, target=names[int(rng.random() * len(names)) % len(names)])


def _false_positive(render: RenderResult, intr: CameraIntrinsics, pose: np.ndarray, params: IdealDetectorParams,
                    draw: np.ndarray, rng: np.random.Generator) -> Detection | None:
    h, w = render.depth.shape
    u = int(draw[0] * w)
    v = int(draw[1] * h)
    z = render.depth[v, u]
    if not np.isfinite(z):
        return None
    s = params.false_positive_size_px
    u0, v0 = max(0, u - s // 2), max(0, v - s // 2)
    u1, v1 = min(w, u0 + s), min(h, v0 + s)
    point = backproject(u + 0.5, v + 0.5, float(z), intr, pose) + params.point_noise_std_m * rng.standard_normal(3)
    return Detection(label="target", bbox=(float(u0), float(v0), float(u1), float(v1)), score=FALSE_POSITIVE_SCORE,
                     point=(float(point[0]), float(point[1]), float(point[2])))
