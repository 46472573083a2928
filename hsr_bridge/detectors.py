"""Detector front ends: RGB (+ registered depth) -> :class:`tracker.types.Detection`.

Three kinds, chosen by :class:`DetectorConfig.kind`:

- ``aruco``: OpenCV ArUco markers; one marker id is the target, optional ids mark people and
  other objects. Needs no weights, so it is the default on the real HSR.
- ``onnx``: a YOLO-style ONNX model (the user's weights file) run with OpenCV's dnn module;
  class names for the target and for people come from the config.
- ``color``: HSV thresholds per label, for the fake HSR whose rendered RGB has flat colours.

With several targets (the tracker's ``targets.names``), each front end's ``targets`` list names
them: ``[name, marker id]``, ``[name, class name]`` or ``[name, [[h, s, v], [h, s, v]]]``. Each
target detection then carries its target's name (:attr:`tracker.types.Detection.target`); with
the list empty, the one target's detections carry none.

Every detection whose box has valid depth also gets a 3D ``point`` in ``map``: the median depth
in the centre of the box, back-projected through the intrinsics and the camera pose
(the ``z_t`` of the sensor model, eq. 13). cv2 is imported inside functions only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, Sequence

import numpy as np

from tracker.config import ConfigError, TrackerConfig, check_target_names
from tracker.types import CameraIntrinsics, Detection

__all__ = [
    "DetectorConfigError",
    "ArucoConfig",
    "OnnxConfig",
    "ColorConfig",
    "DetectorConfig",
    "Detector",
    "ArucoDetector",
    "OnnxDetector",
    "ColorDetector",
    "NullDetector",
    "make_detector",
    "point_from_depth",
    "track_detector_targets",
]


class DetectorConfigError(ValueError):
    """The detector cannot start: a missing model file, an unknown class or marker dictionary."""


@dataclass(frozen=True)
class ArucoConfig:
    """ArUco front end."""

    dictionary: str = "DICT_4X4_50"
    """Name of an OpenCV predefined dictionary (``cv2.aruco.DICT_*``)."""
    target_id: int = 0
    """Marker id stuck on the target (one target; not used when ``targets`` is given)."""
    targets: tuple[tuple[str, int], ...] = ()
    """Several targets: ``[name, marker id]`` pairs, e.g. ``[[cup, 3], [keys, 7]]``."""
    person_ids: tuple[int, ...] = ()
    """Marker ids worn by people (optional)."""
    object_ids: tuple[int, ...] = ()
    """Marker ids on other objects that may occlude (optional)."""


@dataclass(frozen=True)
class OnnxConfig:
    """YOLO-style ONNX front end (YOLOv5 rows ``cx, cy, w, h, obj, classes...`` or YOLOv8 ``cx, cy, w, h, classes...``)."""

    model_path: str = ""
    """The user's ``.onnx`` weights file."""
    class_names: tuple[str, ...] = ()
    """Class names in the model's output order (e.g. the 80 COCO names)."""
    target_class: str = ""
    """Class name of the target (must be in ``class_names``; not used when ``targets`` is given)."""
    targets: tuple[tuple[str, str], ...] = ()
    """Several targets: ``[name, class name]`` pairs, e.g. ``[[cup, cup], [keys, cell phone]]``."""
    person_class: str = "person"
    """Class name of people ("" to ignore people)."""
    object_classes: tuple[str, ...] = ()
    """Class names reported as occluding objects."""
    input_size: int = 640
    """Square network input (pixels); the image is resized (not letterboxed) to it."""
    layout: Literal["auto", "yolov5", "yolov8"] = "auto"
    """Output layout; ``auto`` tells them apart by the number of columns and the shape."""
    score_threshold: float = 0.4
    """Minimum class score (times objectness for YOLOv5)."""
    nms_threshold: float = 0.45
    """IoU above which overlapping boxes of one class are suppressed."""


@dataclass(frozen=True)
class ColorConfig:
    """HSV thresholds (OpenCV ranges: H 0..179, S and V 0..255) per label; empty = label off.

    A lower hue above the upper hue wraps around red (e.g. 170..10). The defaults match the
    built-in simulator's flat colours (``hsr_bridge/sim``'s default target, person and movable
    colours), whose shading changes V but not H or S.
    """

    target_hsv: tuple[tuple[int, int, int], tuple[int, int, int]] | tuple = ((95, 150, 40), (110, 255, 255))
    """Target colour range (default: the simulator's blue bottle, RGB (30, 140, 220); not used when
    ``targets`` is given)."""
    targets: tuple[tuple[str, tuple[tuple[int, int, int], tuple[int, int, int]]], ...] = ()
    """Several targets: ``[name, [[h, s, v], [h, s, v]]]`` pairs, one colour range each."""
    person_hsv: tuple[tuple[int, int, int], tuple[int, int, int]] | tuple = ((172, 120, 40), (8, 255, 255))
    """Person colour range (default: the simulator's red people, RGB (200, 80, 70); wraps through 0)."""
    object_hsv: tuple[tuple[int, int, int], tuple[int, int, int]] | tuple = ((17, 160, 60), (23, 255, 255))
    """Occluding-object colour range (default: the simulator's orange movable boxes, RGB (200, 150, 60))."""
    min_area_px: int = 6
    """Blobs with fewer pixels are ignored."""
    max_targets: int = 1
    """Largest blobs reported as each target (1: the biggest only)."""


@dataclass(frozen=True)
class DetectorConfig:
    """Which detector front end runs and how detections get a 3D point.

    Not yet part of ``TrackerConfig`` (it is an HSR-side concern): it is loaded from the
    ``detector`` section of the ROS parameter file (see :mod:`hsr_bridge.ros.params`).
    """

    kind: Literal["aruco", "onnx", "color", "none"] = "aruco"
    """The front end; ``none`` reports no detections."""
    depth_window: float = field(default=0.5)
    """Fraction of the box (centred) whose median depth gives the detection's point."""
    min_depth: float = 0.1
    """Depth below this (m) is ignored when computing the point."""
    aruco: ArucoConfig = field(default_factory=ArucoConfig)
    onnx: OnnxConfig = field(default_factory=OnnxConfig)
    color: ColorConfig = field(default_factory=ColorConfig)


    @property
    def target_names(self) -> tuple[str, ...]:
        """The targets the chosen front end names (its ``targets``); empty when it knows one, unnamed."""
        front = {"aruco": self.aruco, "onnx": self.onnx, "color": self.color}.get(self.kind)
        return tuple(name for name, _ in front.targets) if front is not None else ()


def track_detector_targets(config: TrackerConfig, detector: DetectorConfig) -> TrackerConfig:
    """``config`` tracking the targets the detector names (see :meth:`TrackerConfig.tracking`).

    Raises:
        DetectorConfigError: the detector names targets and ``config`` tracks one it never names
            (that target would never be seen).
    """
    names = detector.target_names
    config = config.tracking(names)
    missing = [n for n in config.targets.names if n not in names]
    if names and missing:
        raise DetectorConfigError(f"detector.{detector.kind}.targets names {list(names)}, but the tracker also tracks "
                                  f"{missing} (targets.names): name every tracked target in the detector")
    return config


class Detector(Protocol):
    """A detector front end."""

    def detect(self, rgb: np.ndarray, *, depth: np.ndarray | None = None, intrinsics: CameraIntrinsics | None = None,
               camera_pose: np.ndarray | None = None) -> tuple[Detection, ...]:
        """Detections in ``rgb`` ((H, W, 3) uint8, RGB order); points need depth, intrinsics and pose."""
        ...


def point_from_depth(bbox: Sequence[float], depth: np.ndarray, intrinsics: CameraIntrinsics, camera_pose: np.ndarray,
                     *, window: float = 0.5, min_depth: float = 0.1) -> tuple[float, float, float] | None:
    """3D point in ``map`` of a box: median depth of its central ``window`` fraction, back-projected.

    Args:
        bbox: (u0, v0, u1, v1) pixels of ``depth``'s image.
        depth: (H, W) metres along the optical axis, NaN unknown.
        intrinsics: of ``depth``.
        camera_pose: (4, 4) T_map_camera (optical frame).

    Returns:
        (x, y, z) or None when the window has no valid depth.
    """
    h, w = depth.shape
    u0, v0, u1, v1 = (float(b) for b in bbox)
    cu, cv = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
    hw, hh = 0.5 * window * (u1 - u0), 0.5 * window * (v1 - v0)
    a0, a1 = int(np.clip(np.floor(cu - hw), 0, w - 1)), int(np.clip(np.ceil(cu + hw), 1, w))
    b0, b1 = int(np.clip(np.floor(cv - hh), 0, h - 1)), int(np.clip(np.ceil(cv + hh), 1, h))
    patch = depth[b0:max(b1, b0 + 1), a0:max(a1, a0 + 1)]
    valid = patch[np.isfinite(patch) & (patch >= min_depth)]
    if valid.size == 0:
        return None
    z = float(np.median(valid))
    p_cam = np.array([(cu - intrinsics.cx) / intrinsics.fx * z, (cv - intrinsics.cy) / intrinsics.fy * z, z, 1.0])
    p = np.asarray(camera_pose, dtype=np.float64) @ p_cam
    if not np.all(np.isfinite(p[:3])):
        return None
    return float(p[0]), float(p[1]), float(p[2])


Labelled = tuple[str, "str | None"]
"""A detector output's label and, for a target of several, its name."""


def _labelled(targets: Sequence[tuple[str, Any]], single: Any, key: str) -> list[tuple[Any, Labelled]]:
    """What each named target is detected by, or the one unnamed target's (``single``).

    Raises:
        DetectorConfigError: a target name that is empty, not a string, or repeated.
    """
    if not targets:
        return [(single, ("target", None))]
    try:
        check_target_names(tuple(name for name, _ in targets), f"detector.{key}.targets")
    except ConfigError as err:
        raise DetectorConfigError(str(err)) from None
    return [(by, ("target", name)) for name, by in targets]


class _PointMixin:
    depth_window: float = 0.5
    min_depth: float = 0.1

    def _with_points(self, raw: list[tuple[Labelled, tuple[float, float, float, float], float]], depth, intrinsics,
                     camera_pose) -> tuple[Detection, ...]:
        out = []
        for (label, name), bbox, score in raw:
            point = None
            if depth is not None and intrinsics is not None and camera_pose is not None:
                point = point_from_depth(bbox, depth, intrinsics, camera_pose, window=self.depth_window, min_depth=self.min_depth)
            out.append(Detection(label=label, bbox=tuple(float(b) for b in bbox), score=float(np.clip(score, 0.0, 1.0)),
                                 point=point, target=name))
        return tuple(out)


def _check_rgb(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"detector: expected an (H, W, 3) uint8 RGB image, got {rgb.shape} {rgb.dtype}")
    return rgb


class NullDetector:
    """Reports nothing (``kind = "none"``)."""

    def detect(self, rgb, *, depth=None, intrinsics=None, camera_pose=None) -> tuple[Detection, ...]:
        return ()


class ArucoDetector(_PointMixin):
    """ArUco markers: ``target_id`` (or each of ``targets``) -> "target", ``person_ids`` -> "person",
    ``object_ids`` -> "object"."""

    def __init__(self, config: ArucoConfig, *, depth_window: float = 0.5, min_depth: float = 0.1) -> None:
        import cv2

        name = config.dictionary
        if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
            known = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
            raise DetectorConfigError(f"detector.aruco.dictionary: unknown {name!r} (known: {', '.join(known)})")
        self.config = config
        self.depth_window, self.min_depth = depth_window, min_depth
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        self._detector = cv2.aruco.ArucoDetector(dictionary, cv2.aruco.DetectorParameters())
        self._labels: dict[int, Labelled] = {}
        for i, labelled in _labelled(config.targets, config.target_id, "aruco"):
            if int(i) in self._labels:
                raise DetectorConfigError(f"detector.aruco.targets: marker id {int(i)} names two targets")
            self._labels[int(i)] = labelled
        for i in config.person_ids:
            self._labels.setdefault(int(i), ("person", None))
        for i in config.object_ids:
            self._labels.setdefault(int(i), ("object", None))

    def detect(self, rgb, *, depth=None, intrinsics=None, camera_pose=None) -> tuple[Detection, ...]:
        import cv2

        gray = cv2.cvtColor(_check_rgb(rgb), cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self._detector.detectMarkers(gray)
        raw = []
        if ids is not None:
            for c, i in zip(corners, np.asarray(ids).reshape(-1)):
                label = self._labels.get(int(i))
                if label is None:
                    continue
                pts = np.asarray(c, dtype=np.float64).reshape(-1, 2)
                # OpenCV corners put pixel centres at integers; the tracker's boxes at u + 0.5
                bbox = (pts[:, 0].min() + 0.5, pts[:, 1].min() + 0.5, pts[:, 0].max() + 0.5, pts[:, 1].max() + 0.5)
                raw.append((label, bbox, 1.0))
        return self._with_points(raw, depth, intrinsics, camera_pose)


class OnnxDetector(_PointMixin):
    """A YOLO-style ONNX model through ``cv2.dnn``.

    Raises:
        DetectorConfigError: at construction, if the model file is missing or unreadable, or the
            target/person/object class names are not among ``class_names``.
    """

    def __init__(self, config: OnnxConfig, *, depth_window: float = 0.5, min_depth: float = 0.1) -> None:
        import cv2

        self.config = config
        self.depth_window, self.min_depth = depth_window, min_depth
        names = list(config.class_names)
        if not names:
            raise DetectorConfigError("detector.onnx.class_names: empty; list the model's class names in output order")
        if not config.target_class and not config.targets:
            raise DetectorConfigError("detector.onnx.target_class: not set")
        self._labels: dict[int, Labelled] = {}
        target_key = "targets" if config.targets else "target_class"
        for cls_name, labelled, key in ([(c, labelled, target_key) for c, labelled in _labelled(config.targets, config.target_class, "onnx")]
                                        + ([(config.person_class, ("person", None), "person_class")] if config.person_class else [])
                                        + [(c, ("object", None), "object_classes") for c in config.object_classes]):
            if cls_name not in names:
                raise DetectorConfigError(f"detector.onnx.{key}: unknown class {cls_name!r} (model classes: {', '.join(names[:20])}{' ...' if len(names) > 20 else ''})")
            self._labels.setdefault(names.index(cls_name), labelled)
        path = Path(config.model_path).expanduser()
        if not config.model_path or not path.is_file():
            raise DetectorConfigError(f"detector.onnx.model_path: no such model file {str(path)!r}")
        try:
            self._net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as err:
            raise DetectorConfigError(f"detector.onnx.model_path: OpenCV cannot load {str(path)!r}: {err}") from None
        self._num_classes = len(names)

    def decode(self, output: np.ndarray, image_size: tuple[int, int]) -> list[tuple[Labelled, tuple[float, float, float, float], float]]:
        """Network output -> ((label, target name), bbox in image pixels, score), after per-class NMS.

        Args:
            output: raw network output, (1, N, 5 + C) (YOLOv5), (1, 4 + C, N) or (1, N, 4 + C) (YOLOv8).
            image_size: (width, height) of the original image.
        """
        import cv2

        out = np.asarray(output, dtype=np.float32)
        out = out.reshape(out.shape[-2], out.shape[-1]) if out.ndim >= 2 else out.reshape(1, -1)
        c = self._num_classes
        layout = self.config.layout
        if layout == "auto":
            if out.shape[1] == 5 + c:
                layout = "yolov5"
            elif out.shape[1] == 4 + c:
                layout = "yolov8"
            elif out.shape[0] in (5 + c, 4 + c):
                out = out.T
                layout = "yolov5" if out.shape[1] == 5 + c else "yolov8"
            else:
                raise ValueError(f"detector.onnx: output shape {output.shape} fits neither YOLOv5 ({5 + c} columns) nor YOLOv8 ({4 + c})")
        elif layout == "yolov8" and out.shape[1] != 4 + c:
            out = out.T
        elif layout == "yolov5" and out.shape[1] != 5 + c:
            out = out.T
        if layout == "yolov5":
            cls_scores = out[:, 5:5 + c] * out[:, 4:5]
        else:
            cls_scores = out[:, 4:4 + c]
        cls = np.argmax(cls_scores, axis=1)
        score = cls_scores[np.arange(len(cls)), cls]
        keep = score >= self.config.score_threshold
        width, height = image_size
        sx, sy = width / self.config.input_size, height / self.config.input_size
        boxes = out[keep, :4]
        cls, score = cls[keep], score[keep]
        result = []
        for k in np.unique(cls):
            label = self._labels.get(int(k))
            if label is None:
                continue
            idx = np.flatnonzero(cls == k)
            b = boxes[idx]
            xywh = [[float((bx - bw / 2) * sx), float((by - bh / 2) * sy), float(bw * sx), float(bh * sy)] for bx, by, bw, bh in b]
            kept = cv2.dnn.NMSBoxes(xywh, [float(s) for s in score[idx]], self.config.score_threshold, self.config.nms_threshold)
            for j in np.asarray(kept).reshape(-1):
                x, y, bw, bh = xywh[int(j)]
                bbox = (max(0.0, x), max(0.0, y), min(float(width), x + bw), min(float(height), y + bh))
                if bbox[2] > bbox[0] and bbox[3] > bbox[1]:
                    result.append((label, bbox, float(score[idx[int(j)]])))
        return result

    def detect(self, rgb, *, depth=None, intrinsics=None, camera_pose=None) -> tuple[Detection, ...]:
        import cv2

        rgb = _check_rgb(rgb)
        s = self.config.input_size
        blob = cv2.dnn.blobFromImage(rgb, scalefactor=1.0 / 255.0, size=(s, s), swapRB=False, crop=False)
        self._net.setInput(blob)
        output = self._net.forward()
        raw = self.decode(output, (rgb.shape[1], rgb.shape[0]))
        return self._with_points(raw, depth, intrinsics, camera_pose)


class ColorDetector(_PointMixin):
    """Flat-colour blobs by HSV thresholds: the biggest blob(s) of each target, every person/object blob."""

    def __init__(self, config: ColorConfig, *, depth_window: float = 0.5, min_depth: float = 0.1) -> None:
        self.config = config
        self.depth_window, self.min_depth = depth_window, min_depth
        self._ranges: list[tuple[Labelled, np.ndarray, np.ndarray]] = []
        ranges = [(rng, labelled, "targets" if config.targets else "target_hsv")
                  for rng, labelled in _labelled(config.targets, config.target_hsv, "color")]
        for rng, labelled, key in ranges + [(config.person_hsv, ("person", None), "person_hsv"),
                                             (config.object_hsv, ("object", None), "object_hsv")]:
            if not rng:
                continue
            arr = np.asarray(rng, dtype=np.int64)
            if arr.shape != (2, 3) or np.any(arr < 0) or np.any(arr[:, 0] > 179) or np.any(arr[:, 1:] > 255):
                raise DetectorConfigError(f"detector.color.{key}: expected [[h, s, v], [h, s, v]] with H 0..179, S/V 0..255, got {rng!r}")
            self._ranges.append((labelled, arr[0], arr[1]))

    def _mask(self, hsv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        import cv2

        if lo[0] <= hi[0]:
            return cv2.inRange(hsv, lo.astype(np.uint8), hi.astype(np.uint8))
        a = cv2.inRange(hsv, np.array([lo[0], lo[1], lo[2]], np.uint8), np.array([179, hi[1], hi[2]], np.uint8))
        b = cv2.inRange(hsv, np.array([0, lo[1], lo[2]], np.uint8), np.array([hi[0], hi[1], hi[2]], np.uint8))
        return a | b

    def detect(self, rgb, *, depth=None, intrinsics=None, camera_pose=None) -> tuple[Detection, ...]:
        import cv2

        hsv = cv2.cvtColor(_check_rgb(rgb), cv2.COLOR_RGB2HSV)
        raw = []
        for labelled, lo, hi in self._ranges:
            mask = self._mask(hsv, lo, hi)
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            blobs = [stats[i] for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= self.config.min_area_px]
            blobs.sort(key=lambda s: -int(s[cv2.CC_STAT_AREA]))
            if labelled[0] == "target":
                blobs = blobs[: self.config.max_targets]
            for s in blobs:
                x, y, w, h = (float(s[k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
                raw.append((labelled, (x, y, x + w, y + h), 1.0))
        return self._with_points(raw, depth, intrinsics, camera_pose)


def make_detector(config: DetectorConfig) -> Detector:
    """Build the configured front end; raises :class:`DetectorConfigError` if it cannot start."""
    kw: dict[str, Any] = {"depth_window": config.depth_window, "min_depth": config.min_depth}
    if config.kind == "aruco":
        return ArucoDetector(config.aruco, **kw)
    if config.kind == "onnx":
        return OnnxDetector(config.onnx, **kw)
    if config.kind == "color":
        return ColorDetector(config.color, **kw)
    if config.kind == "none":
        return NullDetector()
    raise DetectorConfigError(f"detector.kind: unknown {config.kind!r} (choose aruco, onnx, color or none)")
