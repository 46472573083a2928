"""Simulated object detector working on the rendered label image (not on ground truth alone).

For every instance with a detector label (target, person, movable box -> "object") that has at
least ``min_visible_pixels`` visible pixels *and* at least ``min_visible_fraction`` of the pixels
it would cover unoccluded, the detector reports it with probability p_d * xi(d), the depth
coefficient of eq. 32, ``xi(d) = 1 / (1 + exp(beta (d - d_max)))``. The bbox spans its visible
pixels; the 3D point is the bbox centre back-projected at the median valid depth inside the
bbox, plus isotropic Gaussian noise. An object hidden behind another has no visible pixels and
so is truly missing. When no true target detection is made, a false target detection appears
with probability p_e (eq. 13's rate outside the FOV) on a random pixel with valid depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracker.config import SensorConfig
from tracker.types import CameraIntrinsics, Detection

from .camera import RenderResult
from .world import Instance

__all__ = ["DetectorParams", "InstanceVisibility", "depth_coefficient", "visibility", "detect"]

LABELS = ("target", "person", "object")


@dataclass(frozen=True)
class DetectorParams:
    """Detector simulation parameters not in :class:`tracker.config.SensorConfig`.

    Attributes:
        min_visible_pixels: fewer visible pixels than this -> never detected (and not "truly visible").
        min_visible_fraction: partial-visibility threshold: visible / unoccluded pixel count.
        point_noise_std: std (m) per axis of the noise added to a detection's 3D point (a good
            depth camera; much smaller than the tracker's assumed ``sensor.detection_variance``).
        false_positive_rate: per-frame probability of a false target detection when the target
            is not detected; None uses ``sensor.p_e``.
        label_confusion: probability that a detection's label is swapped for another one (off).
        false_positive_size_px: side (pixels) of a false detection's bbox.
    """

    min_visible_pixels: int = 4
    min_visible_fraction: float = 0.2
    point_noise_std: float = 0.02
    false_positive_rate: float | None = None
    label_confusion: float = 0.0
    false_positive_size_px: int = 6


@dataclass(frozen=True)
class InstanceVisibility:
    """How much of one instance the camera sees."""

    visible_pixels: int
    projected_pixels: int

    @property
    def fraction(self) -> float:
        return self.visible_pixels / self.projected_pixels if self.projected_pixels > 0 else 0.0

    def is_visible(self, params: DetectorParams) -> bool:
        return self.visible_pixels >= params.min_visible_pixels and self.fraction >= params.min_visible_fraction


def depth_coefficient(d, sensor: SensorConfig):
    """xi(d) = 1 / (1 + exp(beta (d - d_max))), eq. 32."""
    return 1.0 / (1.0 + np.exp(sensor.depth_slope * (np.asarray(d, dtype=np.float64) - sensor.d_max)))


def visibility(render: RenderResult, instance_id: int) -> InstanceVisibility:
    """Visible and unoccluded pixel counts of one instance in a render."""
    rect = render.rects.get(instance_id)
    if rect is None:
        return InstanceVisibility(0, int(render.projected[instance_id]))
    v0, v1, u0, u1 = rect
    n = int(np.count_nonzero(render.labels[v0:v1, u0:u1] == instance_id))
    return InstanceVisibility(n, int(render.projected[instance_id]))


def _backproject(u: float, v: float, z: float, intr: CameraIntrinsics, pose: np.ndarray) -> np.ndarray:
    pc = np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z])
    return pose[:3, :3] @ pc + pose[:3, 3]


def detect(render: RenderResult, instances: tuple[Instance, ...], pose: np.ndarray, intrinsics: CameraIntrinsics,
           sensor: SensorConfig, params: DetectorParams, rng: np.random.Generator) -> list[Detection]:
    """Detections of one frame.

    Random draws happen in a fixed order (instance id order, then the false positive), so a
    seeded generator reproduces the detections exactly.

    Args:
        render: the rendered frame (labels, depth, per-instance projections).
        instances: the world's instance table (ids index it).
        pose: T_map_camera of the frame.
        intrinsics: the camera's intrinsics.
        sensor: p_d, p_e, d_max, beta (eq. 13, 32).
        params: the simulation-only parameters.
        rng: the detector's random generator.
    """
    pose = np.asarray(pose, dtype=np.float64)
    out: list[Detection] = []
    target_found = False
    for iid in sorted(render.rects):
        inst = instances[iid]
        if inst.label is None:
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
        if valid.size == 0:  # everything nearer than d_min: the depth camera sees nothing
            continue
        d = float(np.median(valid))
        p = float(sensor.p_d * depth_coefficient(d, sensor))
        draw = rng.random(5)
        if draw[0] >= p:
            continue
        label = inst.label
        if params.label_confusion > 0 and draw[1] < params.label_confusion:
            others = [lb for lb in LABELS if lb != label]
            label = others[int(draw[2] * len(others)) % len(others)]
        point = _backproject(0.5 * (bu0 + bu1), 0.5 * (bv0 + bv1), d, intrinsics, pose)
        point = point + params.point_noise_std * rng.standard_normal(3)
        score = float(np.clip(p * (0.8 + 0.2 * vis.fraction), 0.0, 1.0))
        out.append(Detection(label=label, bbox=(float(bu0), float(bv0), float(bu1), float(bv1)), score=score,
                             point=(float(point[0]), float(point[1]), float(point[2]))))
        target_found |= label == "target"
    rate = sensor.p_e if params.false_positive_rate is None else params.false_positive_rate
    if not target_found and rate > 0:
        draw = rng.random(3)
        if draw[0] < rate:
            fp = _false_positive(render, intrinsics, pose, params, draw[1:], rng)
            if fp is not None:
                out.append(fp)
    return out


def _false_positive(render: RenderResult, intr: CameraIntrinsics, pose: np.ndarray, params: DetectorParams,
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
    point = _backproject(u + 0.5, v + 0.5, float(z), intr, pose) + params.point_noise_std * rng.standard_normal(3)
    return Detection(label="target", bbox=(float(u0), float(v0), float(u1), float(v1)), score=0.5,
                     point=(float(point[0]), float(point[1]), float(point[2])))
