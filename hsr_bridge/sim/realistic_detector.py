"""The realistic detector: misses in bursts, recall that falls with size, occlusion and truncation,
jittered boxes, look-alikes taken for the target, label confusion, clutter.

It is deliberately not the tracker's sensor model (p_d * xi(d), eq. 13 and 32). Per perception
frame, every instance with a detector label (target, person, movable box, look-alike) that has at
least ``min_visible_pixels`` visible pixels goes through these steps (parameters:
:class:`hsr_bridge.sim.sensing.RealisticDetectorParams`, values and sources in ``docs/sensing.md``):

1. Recall, :func:`recall`: ``r = recall_max * c * s(h) * ramp(f; f0, f1) * ramp(g; g0, g1)`` with

   * ``c`` the Gilbert-Elliott channel factor: each instance has a two-state Markov chain
     (:class:`TwoStateChannel`) that goes good -> bad with ``channel_p_good_to_bad`` and bad ->
     good with ``channel_p_bad_to_good`` per frame; ``c = 1`` when good, ``recall_bad`` when bad.
     Misses therefore come in bursts (of mean length ``1 / channel_p_bad_to_good`` frames when
     ``recall_bad = 0``), as motion blur, glare or an unlucky pose last several frames;
   * ``s(h) = 1 / (1 + exp(-(h - size_half_recall_px) / size_recall_width_px))``, the logistic
     size factor of the apparent height ``h = H fy_det / z`` (pixels of the detector's image) of
     the whole object, physical height ``H``, at the median true depth ``z`` of its visible
     pixels: recall falls with distance, faster for small objects;
   * ``f`` the visible fraction (visible / unoccluded pixels), ``g`` the share of the object's
     projected box inside the image (image-border truncation), and
     ``ramp(x; x0, x1) = clip((x - x0) / (x1 - x0), 0, 1)``.

2. Detected when a uniform draw is below ``r``. Its label is the instance's, except that a
   detected target is called ``"object"`` with probability ``target_as_object``, and a look-alike
   is called ``"target"`` while its confusion channel (a second :class:`TwoStateChannel`, on for a
   stationary share ``lookalike_confusion * similarity`` of the frames, in spells of mean length
   ``confusion_mean_frames``) is on: false positives cluster on look-alikes.
3. Box: the bbox of the visible pixels, its centre moved by ``N(0, (j w)^2)`` and ``N(0, (j h)^2)``
   (``j = bbox_center_jitter``, ``w, h`` its size), each side scaled by ``exp(N(0, bbox_scale_std^2))``,
   clipped to the image.
4. Point: the box centre back-projected at the median *measured* depth inside the box, with the
   camera pose the robot believes (odometry and joint readings), as a real pipeline computes it.
5. Score: ``clip(r' + N(0, score_noise_std^2), 0, 1)``, ``r' = r`` (times ``similarity`` for a
   look-alike called "target").

Per frame, besides, a clutter false target appears with probability ``clutter_rate`` on a uniform
pixel with measured depth; its box is the target's size at that depth, its score uniform in
``[0, recall_max]``.

Every frame draws fixed-size blocks (one row per instance id) from four streams (channel states,
detection and label draws, box and score noise, clutter), so what one object does never shifts
the draws of another.
"""

from __future__ import annotations

import math

import numpy as np

from tracker.types import CameraIntrinsics, Detection

from .camera import RenderResult
from .detector import backproject, named_false_target
from .sensing import RealisticDetectorParams
from .world import World

__all__ = ["TwoStateChannel", "ramp", "recall", "RealisticDetector"]

_BOX_DRAWS = 5
"""Normal draws per instance and frame: centre u, centre v, log width scale, log height scale, score."""
_CLUTTER_DRAWS = 4
"""Uniform draws per frame for clutter: occurs, pixel u, pixel v, score."""


class TwoStateChannel:
    """n independent two-state Markov chains (the Gilbert-Elliott channel), stepped once per frame.

    Each chain goes off -> on with probability ``p_on`` and on -> off with ``p_off`` per step, so a
    spell on lasts ``1 / p_off`` steps on average (geometric) and the chain is on for a share
    ``p_on / (p_on + p_off)`` of the steps; the first state is drawn from that stationary share.

    Args:
        n: number of chains.
        p_on: P(off -> on) per step, scalar or (n,).
        p_off: P(on -> off) per step, scalar or (n,).
        rng: the generator (n uniform draws per step, n at construction).

    Attributes:
        on: (n,) bool, the current states.
    """

    def __init__(self, n: int, p_on, p_off, rng: np.random.Generator):
        self.p_on = np.broadcast_to(np.asarray(p_on, dtype=np.float64), (n,)).copy()
        self.p_off = np.broadcast_to(np.asarray(p_off, dtype=np.float64), (n,)).copy()
        self.rng = rng
        total = self.p_on + self.p_off
        stationary = np.divide(self.p_on, total, out=np.zeros(n), where=total > 0)
        self.on = rng.random(n) < stationary

    def step(self) -> np.ndarray:
        """Advance every chain one step; returns the new states (n,) bool."""
        u = self.rng.random(self.on.shape[0])
        self.on = np.where(self.on, u >= self.p_off, u < self.p_on)
        return self.on


def ramp(x, x0: float, x1: float):
    """clip((x - x0) / (x1 - x0), 0, 1): 0 at or below x0, 1 at or above x1."""
    return np.clip((np.asarray(x, dtype=np.float64) - x0) / (x1 - x0), 0.0, 1.0)


def recall(params: RealisticDetectorParams, apparent_height_px, visible_fraction, in_image_fraction, bad):
    """Detection probability of an instance (step 1 of the module docstring); vectorised.

    Args:
        params: the detector's parameters.
        apparent_height_px: H fy_det / z, the whole object's height in the detector's pixels.
        visible_fraction: visible / unoccluded pixels.
        in_image_fraction: share of the projected box inside the image.
        bad: the Gilbert-Elliott channel is in its bad state.
    """
    p = params
    size = 1.0 / (1.0 + np.exp(-(np.asarray(apparent_height_px, dtype=np.float64) - p.size_half_recall_px) / p.size_recall_width_px))
    channel = np.where(bad, p.recall_bad, 1.0)
    return (p.recall_max * channel * size * ramp(visible_fraction, p.min_visible_fraction, p.full_visible_fraction)
            * ramp(in_image_fraction, p.min_in_image_fraction, p.full_in_image_fraction))


def _in_image_fraction(extent: tuple[float, float, float, float], width: int, height: int) -> float:
    u_lo, u_hi, v_lo, v_hi = extent
    area = (u_hi - u_lo) * (v_hi - v_lo)
    if not area > 0:
        return 0.0
    inside = (min(u_hi, width) - max(u_lo, 0.0)) * (min(v_hi, height) - max(v_lo, 0.0))
    return float(max(inside, 0.0) / area)


class RealisticDetector:
    """The realistic detector of one run (it keeps the channels' states between frames).

    Args:
        world: the world (instance table, the target's size for clutter boxes).
        intrinsics: the render's intrinsics.
        params: the detector's parameters.
        detect_rng: detection and label draws.
        channel_rng: the Gilbert-Elliott and confusion channels.
        box_rng: box jitter and score noise.
        clutter_rng: clutter false positives.
    """

    def __init__(self, world: World, intrinsics: CameraIntrinsics, params: RealisticDetectorParams, *,
                 detect_rng: np.random.Generator, channel_rng: np.random.Generator, box_rng: np.random.Generator,
                 clutter_rng: np.random.Generator):
        self.params = params
        self.instances = world.instances
        self.intrinsics = intrinsics
        self.target_size_m = (2.0 * world.target.radius, world.target.height)
        # A look-alike resembles the world's first target; taken for it, it carries its name (None in a one-target world).
        self._lookalike_of = world.instances[world.target_id].target
        self.fy_detector = intrinsics.fy * params.detector_image_height_px / intrinsics.height
        self.detect_rng, self.box_rng, self.clutter_rng = detect_rng, box_rng, clutter_rng
        n = len(self.instances)
        self.miss_channel = TwoStateChannel(n, params.channel_p_good_to_bad, params.channel_p_bad_to_good, channel_rng)
        share = params.lookalike_confusion * np.array([i.similarity if i.kind == "lookalike" else 0.0 for i in self.instances])
        leave = 1.0 / params.confusion_mean_frames
        self.confusion_channel = TwoStateChannel(n, leave * share / (1.0 - share), leave, channel_rng)

    def detect(self, render: RenderResult, depth: np.ndarray, pose: np.ndarray) -> list[Detection]:
        """Detections of one frame.

        Args:
            render: the true render (labels, true depth ``hit_t``, projections, extents).
            depth: the measured depth image (noise and dropouts), where the points are measured.
            pose: the believed T_camera (odometry and joint readings).
        """
        p = self.params
        n = len(self.instances)
        bad = self.miss_channel.step()
        confused = self.confusion_channel.step()
        u = self.detect_rng.random((n, 2))
        g = self.box_rng.standard_normal((n, _BOX_DRAWS))
        c = self.clutter_rng.random(_CLUTTER_DRAWS)
        height, width = depth.shape
        pose = np.asarray(pose, dtype=np.float64)
        out: list[Detection] = []
        for iid in sorted(render.rects):
            inst = self.instances[iid]
            if inst.label is None:
                continue
            v0, v1, u0, u1 = render.rects[iid]
            mask = render.labels[v0:v1, u0:u1] == iid
            visible = int(np.count_nonzero(mask))
            if visible < p.min_visible_pixels:
                continue
            fraction = visible / int(render.projected[iid])
            z_true = float(np.median(render.hit_t[v0:v1, u0:u1][mask]))
            in_image = _in_image_fraction(render.extents[iid], width, height)
            r = float(recall(p, inst.height * self.fy_detector / z_true, fraction, in_image, bad[iid]))
            if not u[iid, 0] < r:
                continue
            label, score_factor, name = inst.label, 1.0, inst.target
            if inst.kind == "target" and u[iid, 1] < p.target_as_object:
                label, name = "object", None
            elif inst.kind == "lookalike" and confused[iid]:
                label, score_factor, name = "target", inst.similarity, self._lookalike_of
            rows = np.flatnonzero(mask.any(axis=1))
            cols = np.flatnonzero(mask.any(axis=0))
            bu0, bu1 = u0 + int(cols[0]), u0 + int(cols[-1]) + 1
            bv0, bv1 = v0 + int(rows[0]), v0 + int(rows[-1]) + 1
            bw, bh = bu1 - bu0, bv1 - bv0
            cu = 0.5 * (bu0 + bu1) + p.bbox_center_jitter * bw * g[iid, 0]
            cv = 0.5 * (bv0 + bv1) + p.bbox_center_jitter * bh * g[iid, 1]
            box = _clipped_box(cu, cv, bw * math.exp(p.bbox_scale_std * g[iid, 2]), bh * math.exp(p.bbox_scale_std * g[iid, 3]),
                               width, height)
            if box is None:
                continue
            z = _median_depth(depth, box)
            if z is None:  # no measured depth in the box: no 3D point, no detection
                continue
            point = backproject(0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3]), z, self.intrinsics, pose)
            score = float(np.clip(r * score_factor + p.score_noise_std * g[iid, 4], 0.0, 1.0))
            out.append(Detection(label=label, bbox=box, score=score, point=(float(point[0]), float(point[1]), float(point[2])),
                                 target=name))
        if c[0] < p.clutter_rate:
            clutter = self._clutter(depth, pose, c[1:])
            if clutter is not None:
                out.append(named_false_target(clutter, self.instances, self.clutter_rng))
        return out

    def _clutter(self, depth: np.ndarray, pose: np.ndarray, draw: np.ndarray) -> Detection | None:
        height, width = depth.shape
        uu, vv = int(draw[0] * width), int(draw[1] * height)
        z = float(depth[vv, uu])
        if not math.isfinite(z):
            return None
        intr = self.intrinsics
        box = _clipped_box(uu + 0.5, vv + 0.5, self.target_size_m[0] * intr.fx / z, self.target_size_m[1] * intr.fy / z, width, height)
        if box is None:
            return None
        point = backproject(uu + 0.5, vv + 0.5, z, intr, pose)
        return Detection(label="target", bbox=box, score=float(draw[2] * self.params.recall_max),
                         point=(float(point[0]), float(point[1]), float(point[2])))


def _clipped_box(cu: float, cv: float, w: float, h: float, width: int, height: int) -> tuple[float, float, float, float] | None:
    """(u0, v0, u1, v1) of a box of size w x h centred at (cu, cv), clipped to the image; None if empty."""
    u0, u1 = max(0.0, cu - 0.5 * w), min(float(width), cu + 0.5 * w)
    v0, v1 = max(0.0, cv - 0.5 * h), min(float(height), cv + 0.5 * h)
    if not (u1 > u0 and v1 > v0):
        return None
    return (float(u0), float(v0), float(u1), float(v1))


def _median_depth(depth: np.ndarray, box: tuple[float, float, float, float]) -> float | None:
    """Median of the finite depths of the pixels the box touches; None if there are none."""
    u0, v0, u1, v1 = box
    patch = depth[int(v0):int(math.ceil(v1)), int(u0):int(math.ceil(u1))]
    valid = patch[np.isfinite(patch)]
    return float(np.median(valid)) if valid.size else None
