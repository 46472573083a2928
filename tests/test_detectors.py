"""Detector front ends: ArUco on a drawn marker, a tiny ONNX model, HSV colour blobs, 3D points."""

from __future__ import annotations

import numpy as np
import pytest

import cv2

from hsr_bridge.detectors import (
    ArucoConfig,
    ColorConfig,
    DetectorConfig,
    DetectorConfigError,
    OnnxConfig,
    OnnxDetector,
    make_detector,
    point_from_depth,
)
from tracker.types import CameraIntrinsics


def marker_image(marker_id: int, *, side: int = 60, at: tuple[int, int] = (100, 50), size=(240, 320), dictionary="DICT_4X4_50"):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    m = cv2.aruco.generateImageMarker(d, marker_id, side)
    img = np.full(size + (3,), 255, np.uint8)
    u, v = at
    img[v:v + side, u:u + side] = m[:, :, None]
    return img


def test_aruco_marker_drawn_with_cv2_aruco_is_the_target_with_its_box():
    img = marker_image(3, at=(100, 50))
    img2 = marker_image(7, at=(200, 150))
    img[150:210, 200:260] = img2[150:210, 200:260]
    det = make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(target_id=3, person_ids=(7,))))
    found = {d.label: d for d in det.detect(img)}
    assert set(found) == {"target", "person"}
    np.testing.assert_allclose(found["target"].bbox, (100, 50, 160, 110), atol=2.0)
    np.testing.assert_allclose(found["person"].bbox, (200, 150, 260, 210), atol=2.0)


def test_aruco_names_each_target_by_its_marker_id():
    img = marker_image(3, at=(100, 50))
    img2 = marker_image(7, at=(200, 150))
    img[150:210, 200:260] = img2[150:210, 200:260]
    det = make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(targets=(("cup", 7), ("keys", 3)))))
    found = {d.target: d for d in det.detect(img)}
    assert set(found) == {"cup", "keys"} and {d.label for d in found.values()} == {"target"}
    np.testing.assert_allclose(found["keys"].bbox, (100, 50, 160, 110), atol=2.0)
    np.testing.assert_allclose(found["cup"].bbox, (200, 150, 260, 210), atol=2.0)
    assert all(d.target is None for d in make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(target_id=3))).detect(img))
    with pytest.raises(DetectorConfigError, match="marker id 3 names two targets"):
        make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(targets=(("cup", 3), ("keys", 3)))))
    with pytest.raises(DetectorConfigError, match="distinct non-empty names"):
        make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(targets=(("cup", 3), ("cup", 4)))))


def test_aruco_ignores_markers_with_other_ids_and_rejects_unknown_dictionary():
    det = make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(target_id=1)))
    assert det.detect(marker_image(5)) == ()
    with pytest.raises(DetectorConfigError, match="dictionary"):
        make_detector(DetectorConfig(kind="aruco", aruco=ArucoConfig(dictionary="DICT_NOPE")))


def test_point_from_depth_back_projects_the_box_centre_median_depth():
    intr = CameraIntrinsics(fx=100.0, fy=120.0, cx=80.0, cy=60.0, width=160, height=120)
    depth = np.full((120, 160), 5.0, np.float32)
    depth[40:60, 100:120] = 2.0      # the object
    depth[40:42, 100:120] = np.nan  # a few invalid pixels do not matter
    pose = np.eye(4)
    pose[:3, 3] = (1.0, -2.0, 0.5)
    p = point_from_depth((100, 40, 120, 60), depth, intr, pose, window=0.5)
    cu, cv = 110.0, 50.0
    expected = np.array([(cu - 80) / 100 * 2.0, (cv - 60) / 120 * 2.0, 2.0]) + (1.0, -2.0, 0.5)
    np.testing.assert_allclose(p, expected, atol=1e-9)
    assert point_from_depth((0, 0, 10, 10), np.full((120, 160), np.nan, np.float32), intr, pose) is None


# -- ONNX ----------------------------------------------------------------------------------------

S = 64  # network input size


def tiny_yolo(path, rows: np.ndarray) -> None:
    """An ONNX model whose output is ``rows`` (plus 0 x mean(input)), in YOLOv5 layout."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    init = [numpy_helper.from_array(rows.astype(np.float32), "rows"),
            numpy_helper.from_array(np.zeros((1,), np.float32), "zero"),
            numpy_helper.from_array(np.array([1, 1, 1], np.int64), "shape")]
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=1),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Reshape", ["z", "shape"], ["z3"]),
             helper.make_node("Add", ["rows", "z3"], ["output"])]
    graph = helper.make_graph(nodes, "tiny_yolo", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, S, S])],
                              [helper.make_tensor_value_info("output", TensorProto.FLOAT, list(rows.shape))], initializer=init)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


# rows: cx, cy, w, h, objectness, p(cup), p(person)  (network pixels, 64 x 64 input)
ROWS = np.array([[
    [32.0, 16.0, 20.0, 10.0, 0.9, 0.9, 0.1],   # cup, score 0.81
    [33.0, 16.0, 20.0, 10.0, 0.8, 0.9, 0.1],   # the same cup again, score 0.72: suppressed by NMS
    [10.0, 40.0, 8.0, 16.0, 0.9, 0.05, 0.95],  # person, score 0.855
    [50.0, 50.0, 6.0, 6.0, 0.2, 0.9, 0.1],     # cup below threshold (0.18)
]], dtype=np.float32)


def test_onnx_tiny_model_is_loaded_and_its_boxes_decoded(tmp_path):
    model = tmp_path / "tiny.onnx"
    tiny_yolo(model, ROWS)
    cfg = OnnxConfig(model_path=str(model), class_names=("cup", "person"), target_class="cup", person_class="person",
                     input_size=S, score_threshold=0.3, nms_threshold=0.45)
    det = make_detector(DetectorConfig(kind="onnx", onnx=cfg))
    img = np.zeros((128, 256, 3), np.uint8)  # scale 256/64 = 4 in u, 128/64 = 2 in v
    out = sorted(det.detect(img), key=lambda d: d.label)
    assert [d.label for d in out] == ["person", "target"]
    person, target = out
    np.testing.assert_allclose(target.bbox, ((32 - 10) * 4, (16 - 5) * 2, (32 + 10) * 4, (16 + 5) * 2), atol=1e-3)
    assert target.score == pytest.approx(0.81, abs=1e-6)
    np.testing.assert_allclose(person.bbox, ((10 - 4) * 4, (40 - 8) * 2, (10 + 4) * 4, (40 + 8) * 2), atol=1e-3)
    assert person.score == pytest.approx(0.855, abs=1e-6)


def test_onnx_yolov8_layout_is_decoded_transposed(tmp_path):
    model = tmp_path / "tiny.onnx"
    tiny_yolo(model, ROWS)
    det = OnnxDetector(OnnxConfig(model_path=str(model), class_names=("cup", "person"), target_class="cup", input_size=S, score_threshold=0.5))
    # YOLOv8: (1, 4 + C, N), no objectness
    v8 = np.array([[[20.0, 40.0], [20.0, 40.0], [10.0, 4.0], [10.0, 4.0], [0.7, 0.1], [0.2, 0.6]]], np.float32)
    out = sorted(det.decode(v8, (64, 64)), key=lambda r: r[0])
    assert [(lab, round(s, 3)) for lab, _, s in out] == [(("person", None), 0.6), (("target", None), 0.7)]
    np.testing.assert_allclose(out[1][1], (15, 15, 25, 25))


def test_onnx_names_each_target_by_its_class(tmp_path):
    model = tmp_path / "tiny.onnx"
    tiny_yolo(model, ROWS)
    cfg = OnnxConfig(model_path=str(model), class_names=("cup", "person"), targets=(("mug", "cup"),), person_class="person",
                     input_size=S, score_threshold=0.3)
    out = {d.label: d for d in make_detector(DetectorConfig(kind="onnx", onnx=cfg)).detect(np.zeros((128, 256, 3), np.uint8))}
    assert out["target"].target == "mug" and out["person"].target is None
    with pytest.raises(DetectorConfigError, match="detector.onnx.targets: unknown class 'phone'"):
        make_detector(DetectorConfig(kind="onnx", onnx=OnnxConfig(model_path=str(model), class_names=("cup", "person"),
                                                                   targets=(("mug", "cup"), ("mobile", "phone")))))


def test_onnx_missing_file_and_unknown_class_are_clear_startup_errors(tmp_path):
    with pytest.raises(DetectorConfigError, match="no such model file"):
        make_detector(DetectorConfig(kind="onnx", onnx=OnnxConfig(model_path=str(tmp_path / "nope.onnx"), class_names=("cup",), target_class="cup", person_class="")))
    model = tmp_path / "tiny.onnx"
    tiny_yolo(model, ROWS)
    with pytest.raises(DetectorConfigError, match="unknown class 'mug'"):
        make_detector(DetectorConfig(kind="onnx", onnx=OnnxConfig(model_path=str(model), class_names=("cup", "person"), target_class="mug")))


# -- colour ----------------------------------------------------------------------------------------

def test_color_detector_finds_flat_coloured_blobs_with_hue_wrap():
    img = np.full((120, 160, 3), (150, 150, 140), np.uint8)  # grey floor
    img[30:50, 40:52] = (30, 140, 220)                     # target colour (blue)
    img[30:50, 40:46] = (20, 90, 140)                      # ... half of it in shade (same hue, darker)
    img[60:100, 100:120] = (200, 40, 60)                   # person: red with hue just below 180 (wraps)
    img[5:7, 5:7] = (30, 140, 220)                         # 4 px speck: below min_area
    cfg = ColorConfig(target_hsv=((95, 120, 40), (110, 255, 255)), person_hsv=((170, 120, 40), (8, 255, 255)), min_area_px=6)
    det = make_detector(DetectorConfig(kind="color", color=cfg))
    out = {d.label: d.bbox for d in det.detect(img)}
    assert out == {"target": (40.0, 30.0, 52.0, 50.0), "person": (100.0, 60.0, 120.0, 100.0)}


def test_color_detector_names_each_target_by_its_colour_range():
    img = np.full((120, 160, 3), (150, 150, 140), np.uint8)
    img[30:50, 40:52] = (30, 140, 220)   # blue: H about 104
    img[60:80, 90:100] = (40, 200, 60)   # green: H about 63
    blue, green = ((95, 120, 40), (110, 255, 255)), ((55, 120, 40), (70, 255, 255))
    det = make_detector(DetectorConfig(kind="color", color=ColorConfig(targets=(("bottle", blue), ("apple", green)))))
    out = {d.target: (d.label, d.bbox) for d in det.detect(img)}
    assert out == {"bottle": ("target", (40.0, 30.0, 52.0, 50.0)), "apple": ("target", (90.0, 60.0, 100.0, 80.0))}
    with pytest.raises(DetectorConfigError, match="detector.color.targets"):
        make_detector(DetectorConfig(kind="color", color=ColorConfig(targets=(("apple", ((0, 0, 0), (200, 255, 255))),))))


def test_color_detector_rejects_bad_ranges():
    with pytest.raises(DetectorConfigError, match="target_hsv"):
        make_detector(DetectorConfig(kind="color", color=ColorConfig(target_hsv=((0, 0, 0), (200, 255, 255)))))


def test_the_tracker_tracks_the_targets_the_detector_names_and_refuses_one_it_never_names():
    from hsr_bridge.detectors import track_detector_targets
    from tracker.config import TrackerConfig

    named = DetectorConfig(kind="aruco", aruco=ArucoConfig(targets=(("cup", 3), ("keys", 7))))
    assert track_detector_targets(TrackerConfig(), named).targets.names == ("cup", "keys")
    one = TrackerConfig().replace(targets__names=["keys"])  # a configuration may track some of them
    assert track_detector_targets(one, named).targets.names == ("keys",)
    with pytest.raises(DetectorConfigError, match=r"also tracks \['wallet'\]"):
        track_detector_targets(TrackerConfig().replace(targets__names=["cup", "wallet"]), named)
    unnamed = DetectorConfig(kind="aruco")
    assert track_detector_targets(TrackerConfig(), unnamed) == TrackerConfig()
