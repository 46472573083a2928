"""Context features Theta = (theta_Target, theta_OR, theta_Depth, theta_Human), paper eq. 28-31.

One :class:`FeatureExtractor` per tracker turns each :class:`~tracker.types.Frame` into a
:class:`Features` record. It keeps the short history the features need:

* the last target bounding box BB^i_{k-1} (kept for ``feature_memory_s`` after the target is lost),
  against which the overlap ratio of eq. 28 is computed. The box is kept with the target's 3D
  point and carried into each new frame by projecting that point with the frame's camera pose
  (its size scaled by the change of depth): the head and the base move while the target is lost,
  and a box left at its old pixels would test whatever the camera now looks at there. A box whose
  point falls outside the new image carries no evidence, and a detection whose 3D point is not
  nearer than that point (by lambda_depth) is beside or behind it, not over it;
* the per-frame median depth inside the target box while the target was seen, whose median over
  the window Delta T = ``depth_window_s`` ending at the last sighting is the reference depth
  Z-bar^i of eq. 29. The paper averages; a median, because a target moving fast fills its
  box with background for a frame or two (the box lags the object), and averaging those frames
  in makes the reference deeper than the target, so that the target leaving looks like a
  "depth drop" and an occluder.

The extractor never raises on frame content: malformed detections and depth pixels are dropped
and the reason is listed in :attr:`Features.rejected`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .config import AgentConfig, ContextConfig, HeadChain, TrackerConfig
from .kinematics import camera_pose, project, world_to_camera
from .sensor import in_fov, occluded
from .types import CameraIntrinsics, Detection, Frame, InvalidInputError, Occluder, SphereOccluder

__all__ = ["Features", "FeatureExtractor", "DetectionGate", "Sightings", "OcclusionEvidence", "overlap_ratio"]

BBox = tuple[float, float, float, float]


def overlap_ratio(occluder_bbox: BBox, target_bbox: BBox) -> float:
    """Overlap ratio OR^ij = area(BB^j_k ∩ BB^i_{k-1}) / area(BB^i_{k-1}), eq. 28.

    Args:
        occluder_bbox: BB^j_k, the (possibly occluding) detection's box (u0, v0, u1, v1).
        target_bbox: BB^i_{k-1}, the target's last box (u0, v0, u1, v1).

    Returns:
        The share of the target box covered by the other box, in [0, 1]; 0 for an empty target box.
    """
    ju0, jv0, ju1, jv1 = occluder_bbox
    iu0, iv0, iu1, iv1 = target_bbox
    area_i = max(0.0, iu1 - iu0) * max(0.0, iv1 - iv0)
    if area_i <= 0.0:
        return 0.0
    w = max(0.0, min(ju1, iu1) - max(ju0, iu0))
    h = max(0.0, min(jv1, iv1) - max(jv0, iv0))
    return float(w * h / area_i)


@dataclass(frozen=True, eq=False)
class Features:
    """The feature vector Theta of eq. 31 for one frame, with the quantities behind it.

    Attributes:
        target: theta_Target, a target detection exists (z_k non-empty).
        overlap: theta_OR (eq. 28): some non-target box covers more than lambda_OR of the last target
            box and no target is detected.
        depth_drop: theta_Depth (eq. 29-30): the depth inside the last target box dropped by more than
            lambda_depth and no target is detected.
        human: theta_Human, a person is detected.
        overlap_ratio: max OR^ij over the non-target detections (0 when there is no last target box).
        depth_drop_m: Delta Z^i_k of eq. 29 in metres (0.0 when it cannot be computed).
        target_point: (3,) map-frame point of the best (highest score) target detection, or None.
        target_bbox: that detection's bbox, or None.
        occluder_point: (3,) estimated position x_occ of what now covers the last target box (only when
            theta_OR or theta_Depth holds): the occluding detection's point, else the back-projected
            median depth of the last target box; None otherwise.
        people: (P, 3) map-frame positions of detected persons that carry a point.
        rejected: reasons for inputs that were dropped this frame.
    """

    target: bool = False
    overlap: bool = False
    depth_drop: bool = False
    human: bool = False
    overlap_ratio: float = 0.0
    depth_drop_m: float = 0.0
    target_point: np.ndarray | None = None
    target_bbox: BBox | None = None
    occluder_point: np.ndarray | None = None
    people: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    rejected: tuple[str, ...] = ()

    def as_array(self) -> np.ndarray:
        """Theta = (theta_Target, theta_OR, theta_Depth, theta_Human) as a (4,) float array of 0/1 (eq. 31)."""
        return np.array([self.target, self.overlap, self.depth_drop, self.human], dtype=np.float64)


def _pixel_window(bbox: BBox, intrinsics: CameraIntrinsics) -> tuple[slice, slice]:
    """Row/column slices of the pixels a (clipped) bbox touches."""
    u0, v0, u1, v1 = bbox
    c0 = int(np.clip(math.floor(u0), 0, intrinsics.width))
    c1 = int(np.clip(math.ceil(u1), 0, intrinsics.width))
    r0 = int(np.clip(math.floor(v0), 0, intrinsics.height))
    r1 = int(np.clip(math.ceil(v1), 0, intrinsics.height))
    return slice(r0, r1), slice(c0, c1)


class FeatureExtractor:
    """Computes Theta (eq. 28-31) frame by frame, keeping the short history the features need.

    Args:
        context_cfg: thresholds lambda_OR, lambda_depth, the depth window Delta T and the bbox memory.
        head: the fixed head chain used to back-project depth into the map (HSR defaults if None).
    """

    def __init__(self, context_cfg: ContextConfig, head: HeadChain | None = None) -> None:
        self.cfg = context_cfg
        self.head = head or HeadChain()
        self.reset()

    def reset(self) -> None:
        """Forget the last target box and the depth history."""
        self._last_bbox: BBox | None = None
        self._last_point: np.ndarray | None = None  # the target's map point when _last_bbox was seen
        self._last_pose: np.ndarray | None = None  # the camera pose of that frame
        self._last_target_t: float | None = None
        self._last_t: float | None = None
        # (t, median depth in the target box) for frames where the target was detected.
        self._depth_history: deque[tuple[float, float]] = deque()

    # ------------------------------------------------------------------ helpers
    def _valid_detections(self, frame: Frame, rejected: list[str]) -> list[Detection]:
        """The frame's detections clipped to the image (they checked their values when built); a
        detection wholly outside the image is dropped with a reason."""
        out: list[Detection] = []
        for k, det in enumerate(frame.detections):
            try:
                out.append(det.validated(frame.intrinsics))
            except InvalidInputError as err:
                rejected.append(f"detection {k}: {err}")
        return out

    @staticmethod
    def _clean_depth(frame: Frame, rejected: list[str]) -> np.ndarray | None:
        """The depth image as float64 with unknown pixels NaN (the frame checked its shape and type)."""
        if frame.depth is None:
            return None
        arr = np.asarray(frame.depth, dtype=np.float64)
        bad = ~np.isfinite(arr) | (arr <= 0.0)
        # NaN is the documented "unknown" value and not worth a note; inf, zero and negative are.
        odd = bad & ~np.isnan(arr)
        if np.any(odd):
            rejected.append(f"depth: {int(np.count_nonzero(odd))} infinite, zero or negative pixels treated as unknown")
        if np.any(bad):
            arr = np.where(bad, np.nan, arr)
        return arr

    @staticmethod
    def _median_in(depth: np.ndarray | None, bbox: BBox, intrinsics: CameraIntrinsics) -> float | None:
        if depth is None:
            return None
        rows, cols = _pixel_window(bbox, intrinsics)
        patch = depth[rows, cols]
        patch = patch[np.isfinite(patch)]
        if patch.size == 0:
            return None
        return float(np.median(patch))

    @staticmethod
    def _back_project(pose: np.ndarray, intr: CameraIntrinsics, bbox: BBox, z: float) -> np.ndarray | None:
        """Map point at depth z along the ray through the bbox centre (optical frame -> map, ``pose`` the camera's)."""
        u = 0.5 * (bbox[0] + bbox[2])
        v = 0.5 * (bbox[1] + bbox[3])
        p_cam = np.array([(u - intr.cx) / intr.fx * z, (v - intr.cy) / intr.fy * z, z, 1.0])
        p = (pose @ p_cam)[:3]
        return p if np.all(np.isfinite(p)) else None

    def _carried_box(self, bbox: BBox | None, pose: np.ndarray, intr: CameraIntrinsics) -> tuple[BBox | None, float]:
        """The last target box as this frame's camera sees its point, and how much nearer (m) the point is now.

        Without a 3D point (no depth at the sighting) the box stays where it was. A point behind
        the camera or outside the image gives None: the camera no longer looks where the target was.
        """
        if bbox is None or self._last_point is None or self._last_pose is None:
            return bbox, 0.0
        if np.allclose(pose, self._last_pose):
            return bbox, 0.0
        u0, v0, z0 = project(world_to_camera(self._last_point[None], self._last_pose), intr)
        u1, v1, z1 = project(world_to_camera(self._last_point[None], pose), intr)
        if not (np.isfinite(u1[0]) and np.isfinite(v1[0]) and z1[0] > 0.0 and z0[0] > 0.0):
            return None, 0.0
        scale = float(z0[0] / z1[0])
        du, dv = float(u1[0] - u0[0]), float(v1[0] - v0[0])
        cu, cv = 0.5 * (bbox[0] + bbox[2]) + du, 0.5 * (bbox[1] + bbox[3]) + dv
        hw, hh = 0.5 * (bbox[2] - bbox[0]) * scale, 0.5 * (bbox[3] - bbox[1]) * scale
        if not (0.0 <= cu < intr.width and 0.0 <= cv < intr.height):
            return None, 0.0
        return (cu - hw, cv - hh, cu + hw, cv + hh), float(z0[0] - z1[0])

    # ------------------------------------------------------------------ main
    def extract(self, frame: Frame) -> Features:
        """Theta for one frame (eq. 28-31), updating the history.

        theta_OR = (max_j OR^ij > lambda_OR) and no target; theta_Depth = (Delta Z > lambda_depth) and
        no target, with Delta Z = median target-box depth over Delta T - current median depth in the same
        box. The reference window is taken over the frames in which the target was seen, ending at the
        last sighting, so the occluder's own depth never dilutes it (the paper's window ends at k).
        """
        rejected: list[str] = []
        t = frame.t
        if self._last_t is not None and t < self._last_t:
            rejected.append(f"frame time {t} is before the previous {self._last_t}; history reset")
            self.reset()

        detections = self._valid_detections(frame, rejected)
        depth = self._clean_depth(frame, rejected)
        intr = frame.intrinsics

        targets = [d for d in detections if d.label == "target"]
        others = [d for d in detections if d.label in ("object", "person")]
        persons = [d for d in detections if d.label == "person"]
        best = max(targets, key=lambda d: d.score) if targets else None
        has_target = best is not None

        # Last target box BB^i_{k-1}, forgotten feature_memory_s after the last sighting, seen
        # from this frame's camera; depth_shift: how much nearer the camera now is to its point.
        last_bbox = self._last_bbox
        if last_bbox is not None and self._last_target_t is not None:
            if t - self._last_target_t > self.cfg.feature_memory_s:
                last_bbox = None
        pose = camera_pose(frame.q, self.head)
        last_bbox, depth_shift = self._carried_box(last_bbox, pose, intr)
        target_z = None  # optical depth of where the target was, from this camera
        if last_bbox is not None and self._last_point is not None:
            target_z = float(world_to_camera(self._last_point[None], pose)[0, 2])

        # eq. 28: overlap ratio against the last target box.
        max_or = 0.0
        occluding: Detection | None = None
        if last_bbox is not None:
            for det in others:
                if target_z is not None and det.point is not None and (
                    float(world_to_camera(np.asarray(det.point, dtype=np.float64)[None], pose)[0, 2])
                    >= target_z
                ):
                    continue  # not nearer than where the target was: beside or behind it, no occluder
                r = overlap_ratio(det.bbox, last_bbox)
                if r > max_or:
                    max_or, occluding = r, det
        theta_or = (max_or > self.cfg.lambda_or) and not has_target

        # eq. 29-30: depth drop inside the last target box.
        delta_z = 0.0
        current_median: float | None = None
        if last_bbox is not None and self._depth_history:
            current_median = self._median_in(depth, last_bbox, intr)
            if current_median is not None:
                with np.errstate(over="ignore", invalid="ignore"):
                    reference = float(np.median([z for _, z in self._depth_history])) - depth_shift
                    delta_z = reference - current_median
                if not math.isfinite(delta_z):
                    rejected.append("depth: reference depth overflowed; depth drop not computed")
                    delta_z = 0.0
        theta_depth = (delta_z > self.cfg.lambda_depth) and not has_target

        # x_occ: what now covers the last target box.
        occluder_point: np.ndarray | None = None
        if theta_or or theta_depth:
            if theta_or and occluding is not None and occluding.point is not None:
                occluder_point = np.asarray(occluding.point, dtype=np.float64)
            else:
                z = current_median if current_median is not None else self._median_in(depth, last_bbox, intr)
                if z is not None and last_bbox is not None:
                    occluder_point = self._back_project(pose, intr, last_bbox, z)

        people_pts = [p.point for p in persons if p.point is not None]
        people = np.asarray(people_pts, dtype=np.float64).reshape(-1, 3)

        # Update the history.
        self._last_t = float(t)
        if best is not None:
            self._last_bbox = best.bbox
            self._last_pose = pose
            self._last_target_t = float(t)
            z_target = self._median_in(depth, best.bbox, intr)
            if z_target is not None:
                self._depth_history.append((float(t), z_target))
            while self._depth_history and self._depth_history[0][0] < t - self.cfg.depth_window_s:
                self._depth_history.popleft()
            # The box's 3D point at the window's median depth: the detection's own point comes from
            # this frame's box, which a fast target fills with background.
            self._last_point = None
            if self._depth_history:
                self._last_point = self._back_project(pose, intr, best.bbox, float(np.median([z for _, z in self._depth_history])))
            elif best.point is not None:
                self._last_point = np.asarray(best.point, dtype=np.float64)
        elif last_bbox is None:
            self._last_bbox = None
            self._last_target_t = None
            self._depth_history.clear()

        return Features(
            target=has_target,
            overlap=bool(theta_or),
            depth_drop=bool(theta_depth),
            human=bool(persons),
            overlap_ratio=float(max_or),
            depth_drop_m=float(delta_z),
            target_point=None if best is None or best.point is None else np.asarray(best.point, dtype=np.float64),
            target_bbox=None if best is None else best.bbox,
            occluder_point=occluder_point,
            people=people,
            rejected=tuple(rejected),
        )


class DetectionGate:
    """Holds back a target detection that the belief finds implausible until it is confirmed.

    A single false positive far from the particle cloud would otherwise re-seed the filter and
    flip the context to Visible; a real re-detection repeats in the next frames. A detection is
    implausible when its squared Mahalanobis distance to the belief (covariance plus the
    detection variance) exceeds ``gate_mahalanobis``^2; it passes once ``gate_confirm_frames``
    such detections in a row lie within ``gate_confirm_distance`` of each other.

    Args:
        cfg: the agent section (gate parameters).
        detection_variance: the sensor's detection variance (m^2).
    """

    def __init__(self, cfg: AgentConfig, detection_variance: float) -> None:
        self.cfg = cfg
        self.detection_variance = detection_variance
        self._held: list[np.ndarray] = []

    def apply(self, features: Features, belief) -> Features:
        """``features``, or a copy without the target when its detection is held back.

        Args:
            features: this frame's features.
            belief: the particle belief before this frame, or None before the first.
        """
        if features.target_point is None or belief is None:
            self._held.clear()
            return features
        cfg = self.cfg
        p = np.asarray(features.target_point, dtype=np.float64)
        if belief.mahalanobis2(p, self.detection_variance) <= cfg.gate_mahalanobis**2:
            self._held.clear()
            return features
        if self._held and np.linalg.norm(p - self._held[-1]) > cfg.gate_confirm_distance:
            self._held.clear()
        self._held.append(p)
        if len(self._held) >= cfg.gate_confirm_frames:
            self._held.clear()
            return features
        return dataclasses.replace(features, target=False, target_point=None, target_bbox=None,
                                   rejected=features.rejected + ("target detection held back until confirmed",))


class Sightings:
    """The target's sighting history: confirmed re-detections and the last confirmed sighting.

    A re-detection is confirmed by ``success_frames`` detections in a row, so that a stray false
    positive cannot keep a lost target "found" (the failure clock restarts on confirmed ones only).

    Args:
        success_frames: detections in a row that confirm a re-detection.

    Attributes:
        last_seen_t: time of the last confirmed sighting (or of the first frame), None before it.
        last_seen_point: (3,) where the target was then, or None.
    """

    def __init__(self, success_frames: int) -> None:
        self.success_frames = success_frames
        self.last_seen_t: float | None = None
        self.last_seen_point: np.ndarray | None = None
        self._streak = 0

    def update(self, features: Features, t: float) -> bool:
        """Count this frame's detection; returns whether the target is confirmed seen."""
        self._streak = self._streak + 1 if features.target else 0
        confirmed = self._streak >= self.success_frames
        if confirmed or self.last_seen_t is None:
            self.last_seen_t = t
            if features.target_point is not None:
                self.last_seen_point = np.asarray(features.target_point, dtype=np.float64)
        return confirmed

    def restart_clock(self, t: float | None) -> None:
        """Count the time unseen from ``t`` (the operator resumed after a declared failure)."""
        self.last_seen_t = t


class OcclusionEvidence:
    """Keeps theta_OR / theta_Depth up while the believed target position stays hidden.

    Eq. 28-30 fire at the onset of an occlusion, from the last target box; once the robot moves
    that box means nothing, and the bare absence of the features would read as Disappearance.
    So after a loss the depth test of eq. 29-30 is also applied at the pixel of the point where
    the target was last seen (a reading nearer than that point by lambda_depth: something is in
    front of it), or of the current estimate before any sighting, and
    when the estimate is out of view, an occluder found at the onset or placed by the operator
    that lies on the line of sight keeps theta_OR up. The occluder found at the onset (x_occ,
    a sphere of ``estimated_occluder_radius``) is kept until the target is seen again.

    The depth test looks at the last sighting, not at the estimate, because the estimate does not
    stay put after a loss: the sensor model's negative information (eq. 13) removes the particles
    the camera sees and keeps those behind the surfaces it measures, so the estimate sinks behind
    whatever the target stood on or in front of, and that surface would then read as an occluder
    (a target that left the view fast would look occluded).

    Args:
        config: the tracker configuration (sensor, context and agent sections).

    Attributes:
        estimated: the occluders found by the features, for the sensor model and eq. 36.
    """

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        self.estimated: tuple[SphereOccluder, ...] = ()

    def update(self, features: Features, *, estimate: np.ndarray, pose: np.ndarray, frame: Frame,
               markers: tuple[Occluder, ...], last_seen: np.ndarray | None = None) -> Features:
        """The features with the persistent evidence added; then the found occluders are updated.

        Args:
            last_seen: (3,) where the target was last seen (confirmed), or None before any sighting.
        """
        features = self._persist(features, estimate, pose, frame, markers, last_seen)
        if features.target:
            self.estimated = ()
        elif features.occluder_point is not None and (features.overlap or features.depth_drop):
            p = tuple(float(c) for c in features.occluder_point)
            self.estimated = (SphereOccluder(center=p, radius=self.config.agent.estimated_occluder_radius, name="estimated"),)
        return features

    def _persist(self, features: Features, est: np.ndarray, pose: np.ndarray, frame: Frame,
                 markers: tuple[Occluder, ...], last_seen: np.ndarray | None) -> Features:
        if features.target:
            return features
        cfg = self.config
        depth_drop, overlap = features.depth_drop, features.overlap
        probe = est if last_seen is None else np.asarray(last_seen, dtype=np.float64)
        probe_in_view = bool(in_fov(probe[None], pose, frame.intrinsics, cfg.sensor)[0])
        in_view = bool(in_fov(est[None], pose, frame.intrinsics, cfg.sensor)[0])
        if probe_in_view and frame.depth is not None and frame.depth.shape == (frame.intrinsics.height, frame.intrinsics.width):
            pc = world_to_camera(probe[None], pose)[0]
            u, v, _ = project(pc, frame.intrinsics)
            u, v = int(u), int(v)
            r = cfg.agent.estimate_depth_window_px
            patch = frame.depth[max(v - r, 0): v + r + 1, max(u - r, 0): u + r + 1]
            valid = patch[np.isfinite(patch) & (patch > 0)]
            if valid.size:
                depth_drop |= bool(float(np.median(valid)) < pc[2] - cfg.context.lambda_depth)
        found = markers + self.estimated
        if found and (probe_in_view or not in_view):
            # a found occluder on the line of sight to where the target was (in view) or to the estimate
            point = probe if probe_in_view else est
            overlap |= bool(occluded(point[None], pose[:3, 3], found)[0, 0])
        if (depth_drop, overlap) == (features.depth_drop, features.overlap):
            return features
        return dataclasses.replace(features, depth_drop=depth_drop, overlap=overlap)
