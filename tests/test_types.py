"""The tracker's input types refuse malformed values when they are constructed, naming what is wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tracker.types import CameraIntrinsics, Command, Detection, Frame, InvalidInputError, RobotConfiguration

INTR = CameraIntrinsics.from_fov(160, 120)
Q = RobotConfiguration(1.0, 2.0, 0.5, 0.0, 0.0)


@pytest.mark.parametrize("name", ["x", "y", "theta", "pan", "tilt"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_frame_with_a_non_finite_q_is_refused_at_construction(name, value):
    with pytest.raises(InvalidInputError, match=rf"robot configuration: {name} must be a finite number, got {value!r}"):
        Frame(0.0, RobotConfiguration(**{name: value}), INTR)
    q = np.zeros(5)
    q[["x", "y", "theta", "pan", "tilt"].index(name)] = value
    with pytest.raises(InvalidInputError, match=rf"robot configuration: {name} must be a finite number"):
        Frame(0.0, RobotConfiguration.from_array(q), INTR)


def test_a_frame_refuses_a_q_that_is_not_a_configuration_and_a_non_finite_time():
    with pytest.raises(InvalidInputError, match="frame at t=0.0: q must be a RobotConfiguration"):
        Frame(0.0, np.zeros(5), INTR)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="frame: t must be a finite time, got nan"):
        Frame(math.nan, Q, INTR)
    with pytest.raises(InvalidInputError, match="robot configuration: x must be a finite number, got 'a'"):
        RobotConfiguration(x="a")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"expected 5 values \(x, y, theta, pan, tilt\), got shape \(4,\)"):
        RobotConfiguration.from_array([0.0, 0.0, 0.0, 0.0])


def test_a_frame_refuses_images_of_another_size_than_its_intrinsics():
    with pytest.raises(InvalidInputError, match=r"depth must be a numeric \(120, 160\) array .* got shape \(10, 10\)"):
        Frame(0.0, Q, INTR, depth=np.ones((10, 10), np.float32))
    with pytest.raises(InvalidInputError, match="depth must be"):
        Frame(0.0, Q, INTR, depth=[[1.0] * 160] * 120)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match=r"rgb must be a uint8 \(120, 160, 3\) array, got shape \(120, 160, 3\) of float64"):
        Frame(0.0, Q, INTR, rgb=np.zeros((120, 160, 3)))
    # NaN depth is the documented "unknown": accepted.
    frame = Frame(0.0, Q, INTR, depth=np.full((120, 160), np.nan, np.float32), rgb=np.zeros((120, 160, 3), np.uint8))
    assert frame.depth.shape == (120, 160)


def test_a_frame_refuses_a_malformed_scan_and_keeps_no_return_ranges():
    with pytest.raises(InvalidInputError, match="scan angles and ranges must be numeric 1-D arrays of one length"):
        Frame(0.0, Q, INTR, scan=(np.zeros(3), np.zeros(2)))
    with pytest.raises(InvalidInputError, match="scan must be a tuple"):
        Frame(0.0, Q, INTR, scan=("a", "b"))  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="scan angles must be finite"):
        Frame(0.0, Q, INTR, scan=(np.array([math.nan]), np.array([0.1])))
    frame = Frame(0.0, Q, INTR, scan=(np.array([0.0, 0.1]), np.array([math.inf, math.nan])))
    assert np.isinf(frame.scan[1][0]) and np.isnan(frame.scan[1][1])


def test_a_frame_holds_a_tuple_of_detections():
    det = Detection("target", (1.0, 2.0, 3.0, 4.0))
    with pytest.raises(InvalidInputError, match="detections must be a tuple of Detection"):
        Frame(0.0, Q, INTR, detections=[det])  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="detections must be a tuple of Detection"):
        Frame(0.0, Q, INTR, detections=(det, "target"))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"label": "ghost", "bbox": (0, 0, 5, 5)}, "detection: label must be one of ('target', 'person', 'object'), got 'ghost'"),
        ({"label": "target", "bbox": (math.nan, 0, 5, 5)}, "detection 'target': bbox must be 4 finite numbers"),
        ({"label": "target", "bbox": (0, 0, 5)}, "detection 'target': bbox must be 4 finite numbers"),
        ({"label": "object", "bbox": (50, 50, 40, 60)}, "detection 'object': bbox (50, 50, 40, 60) is empty or inverted"),
        ({"label": "person", "bbox": (0, 0, 5, 5), "score": math.inf}, "detection 'person': score must be a finite number"),
        ({"label": "target", "bbox": (0, 0, 5, 5), "point": (1.0, math.nan, 0.0)}, "detection 'target': point must be 3 finite numbers"),
        ({"label": "target", "bbox": (0, 0, 5, 5), "point": (1.0, 2.0)}, "detection 'target': point must be 3 finite numbers"),
    ],
)
def test_a_malformed_detection_is_refused_at_construction(kwargs, message):
    with pytest.raises(InvalidInputError) as err:
        Detection(**kwargs)
    assert str(err.value).startswith(message), str(err.value)


def test_validated_clips_the_box_and_score_and_refuses_a_box_outside_the_image():
    d = Detection("target", (-5, 10, 170, 20), score=1.5, point=(1, 2, 3)).validated(INTR)
    assert d == Detection("target", (0.0, 10.0, 160.0, 20.0), score=1.0, point=(1.0, 2.0, 3.0))
    with pytest.raises(InvalidInputError, match="lies outside the 160x120 image"):
        Detection("target", (500, 500, 600, 600)).validated(INTR)


def test_a_command_refuses_what_is_not_a_number_and_leaves_non_finite_values_to_the_safety_layer():
    with pytest.raises(InvalidInputError, match="command: vx must be a number, got '0.1'"):
        Command(vx="0.1")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="command: wz must be a number, got None"):
        Command(wz=None)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="command: tilt must be a number or None, got True"):
        Command(tilt=True)
    c = Command(vx=math.nan, pan=math.inf)  # zeroed / dropped by tracker.safety with a reason
    assert math.isnan(c.vx) and c.pan == math.inf


def test_camera_intrinsics_refuse_non_positive_focal_lengths_and_sizes():
    with pytest.raises(InvalidInputError, match="fx must be a positive finite number"):
        CameraIntrinsics(fx=0.0, fy=1.0, cx=0.0, cy=0.0, width=4, height=4)
    with pytest.raises(InvalidInputError, match="cy must be finite"):
        CameraIntrinsics(fx=1.0, fy=1.0, cx=0.0, cy=math.nan, width=4, height=4)
    with pytest.raises(InvalidInputError, match="width must be a positive integer"):
        CameraIntrinsics(fx=1.0, fy=1.0, cx=0.0, cy=0.0, width=4.0, height=4)  # type: ignore[arg-type]
