"""ROS message decoding without rclpy, and the ROS parameters."""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace as NS

import numpy as np
import pytest

from hsr_bridge.ros.decoding import (
    DecodeError,
    camera_info_k,
    decode_camera_info,
    decode_depth,
    decode_image,
    decode_joint_state,
    decode_odometry,
    decode_rgb,
    encode_depth_16uc1,
    quaternion_from_yaw,
    stamp_to_seconds,
)
from hsr_bridge.ros.params import ParamsError, RosParams, load_params, params_from_dict
from tracker.assets import asset_path


def header(t: float = 12.5) -> NS:
    return NS(stamp=NS(sec=int(t), nanosec=int(round((t - int(t)) * 1e9))), frame_id="cam")


def image(encoding: str, width: int, height: int, step: int, data: bytes, big: int = 0) -> NS:
    return NS(header=header(), height=height, width=width, encoding=encoding, is_bigendian=big, step=step, data=data)


# -- images -------------------------------------------------------------------------------------

def test_rgb8_with_row_padding_keeps_pixels_and_skips_padding():
    # 2 x 2 rgb8, step 8 (6 bytes of pixels + 2 padding bytes 0xEE per row)
    rows = [bytes([1, 2, 3, 4, 5, 6, 0xEE, 0xEE]), bytes([7, 8, 9, 10, 11, 12, 0xEE, 0xEE])]
    rgb = decode_rgb(image("rgb8", 2, 2, 8, b"".join(rows)))
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert rgb.tolist() == [[[1, 2, 3], [4, 5, 6]], [[7, 8, 9], [10, 11, 12]]]


def test_bgr8_and_bgra8_are_returned_in_rgb_order():
    bgr = decode_rgb(image("bgr8", 1, 1, 3, bytes([10, 20, 30])))
    assert bgr[0, 0].tolist() == [30, 20, 10]
    bgra = decode_rgb(image("bgra8", 2, 1, 8, bytes([1, 2, 3, 255, 4, 5, 6, 0])))
    assert bgra[0].tolist() == [[3, 2, 1], [6, 5, 4]]
    rgba = decode_rgb(image("rgba8", 1, 1, 4, bytes([9, 8, 7, 128])))
    assert rgba[0, 0].tolist() == [9, 8, 7]


def test_mono8_is_replicated_to_three_channels():
    rgb = decode_rgb(image("mono8", 3, 1, 3, bytes([0, 100, 255])))
    assert rgb[0].tolist() == [[0, 0, 0], [100, 100, 100], [255, 255, 255]]


def test_16uc1_millimetres_little_and_big_endian():
    values = [0, 1234, 65535, 400]
    le = struct.pack("<4H", *values)
    be = struct.pack(">4H", *values)
    for data, big in ((le, 0), (be, 1)):
        d = decode_depth(image("16UC1", 2, 2, 4, data, big))
        assert d.dtype == np.float32
        assert math.isnan(d[0, 0])  # 0 mm = no return
        np.testing.assert_allclose([d[0, 1], d[1, 0], d[1, 1]], [1.234, 65.535, 0.4], rtol=1e-6)


def test_32fc1_metres_big_endian_and_invalid_values_to_nan():
    values = [2.5, float("nan"), -1.0, 0.0, float("inf"), 0.75]
    data = struct.pack(">6f", *values)
    d = decode_depth(image("32FC1", 3, 2, 12, data, big=1))
    assert d[0, 0] == pytest.approx(2.5) and d[1, 2] == pytest.approx(0.75)
    assert np.isnan(d[0, 1]) and np.isnan(d[0, 2]) and np.isnan(d[1, 0]) and np.isnan(d[1, 1])


def test_aliases_8uc3_is_bgr_and_mono16_is_millimetres():
    assert decode_rgb(image("8UC3", 1, 1, 3, bytes([1, 2, 3])))[0, 0].tolist() == [3, 2, 1]
    assert decode_depth(image("mono16", 1, 1, 2, struct.pack("<H", 2500)))[0, 0] == pytest.approx(2.5)


def test_resize_to_tracker_size_scales_intrinsics_boxes_and_samples_depth():
    from hsr_bridge.ros.ros_robot import resize_frame_inputs
    from tracker.kinematics import project
    from tracker.types import CameraIntrinsics, Detection

    intr = CameraIntrinsics(fx=577.0, fy=579.0, cx=321.0, cy=242.0, width=640, height=480)
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.arange(480 * 640, dtype=np.float32).reshape(480, 640)
    det = Detection("target", (100.0, 40.0, 140.0, 200.0))
    rgb_s, depth_s, intr_s, (det_s,) = resize_frame_inputs(rgb, depth, intr, (det,), 160, 120)
    assert rgb_s.shape == (120, 160, 3) and depth_s.shape == (120, 160)
    assert det_s.bbox == (25.0, 10.0, 35.0, 50.0)
    # small pixel (u, v) covers big pixels 4u..4u+3: depth comes from the one under its centre (4u + 2)
    assert depth_s[7, 11] == depth[4 * 7 + 2, 4 * 11 + 2]
    # a 3D point lands in the same place of both images
    p = np.array([[0.3, -0.2, 2.0]])
    u, v, _ = project(p, intr)
    us, vs, _ = project(p, intr_s)
    assert (us[0], vs[0]) == pytest.approx((u[0] / 4, v[0] / 4))


def test_decode_image_accepts_array_buffer_like_rclpy():
    import array

    raw = array.array("B", struct.pack("<2H", 7, 9))
    arr, enc = decode_image(image("16UC1", 2, 1, 4, raw))
    assert enc == "16UC1" and arr.dtype == np.uint16 and arr.tolist() == [[7, 9]]


def test_depth_16uc1_encoding_round_trip_rounds_to_millimetres():
    d = np.array([[1.2344, np.nan], [0.0, 3.0006]], dtype=np.float32)
    msg = encode_depth_16uc1(NS(header=header()), d)
    assert msg.step == 4 and len(msg.data) == 8
    back = decode_depth(msg)
    np.testing.assert_allclose(back[0, 0], 1.234, atol=1e-6)
    np.testing.assert_allclose(back[1, 1], 3.001, atol=1e-6)
    assert np.isnan(back[0, 1]) and np.isnan(back[1, 0])


@pytest.mark.parametrize(
    "msg, words",
    [
        (image("rgb8", 4, 2, 10, bytes(20)), "step"),            # step < 4 * 3
        (image("yuv422", 2, 2, 4, bytes(8)), "encoding"),         # unknown encoding
        (image("rgb8", 4, 2, 12, bytes(17)), "truncated"),        # 17 < 12 + 12
        (image("16UC1", 0, 2, 0, b""), "width"),
        (image("rgb8", 1, 1, 3, None), "data"),
        (image("rgb8", 1, 1, 3, bytes(3), big=7), "is_bigendian"),
    ],
)
def test_malformed_images_raise_decode_error_naming_the_field(msg, words):
    with pytest.raises(DecodeError, match=words):
        decode_image(msg)


def test_depth_encoding_is_refused_as_colour_and_vice_versa():
    with pytest.raises(DecodeError, match="colour"):
        decode_rgb(image("16UC1", 1, 1, 2, bytes(2)))
    with pytest.raises(DecodeError, match="depth"):
        decode_depth(image("rgb8", 1, 1, 3, bytes(3)))


# -- camera_info, odometry, joint states ------------------------------------------------------------

def test_camera_info_principal_point_zero_falls_back_to_image_centre():
    info = NS(width=640, height=480, k=[554.3, 0, 0, 0, 554.3, 0, 0, 0, 1])
    intr = decode_camera_info(info)
    assert (intr.cx, intr.cy) == (320.0, 240.0) and intr.fx == pytest.approx(554.3)
    real = decode_camera_info(NS(width=640, height=480, K=[577.0, 0, 318.2, 0, 579.0, 243.9, 0, 0, 1]))
    # ROS puts pixel centres at integers, the tracker at u + 0.5
    assert (real.fx, real.fy) == (577.0, 579.0) and (real.cx, real.cy) == pytest.approx((318.7, 244.4))
    k = camera_info_k(real)
    assert k[2] == pytest.approx(318.2) and k[5] == pytest.approx(243.9)


@pytest.mark.parametrize("k", [[1, 2, 3], [0, 0, 320, 0, 500, 240, 0, 0, 1], [500, 0, float("nan"), 0, 500, 240, 0, 0, 1]])
def test_camera_info_bad_k_is_rejected(k):
    with pytest.raises(DecodeError, match="camera_info"):
        decode_camera_info(NS(width=640, height=480, k=k))


def odometry(x, y, yaw, t=3.25):
    qx, qy, qz, qw = quaternion_from_yaw(yaw)
    return NS(header=header(t), pose=NS(pose=NS(position=NS(x=x, y=y, z=0.0), orientation=NS(x=qx, y=qy, z=qz, w=qw))),
              twist=NS(twist=NS(linear=NS(x=0.1, y=0.0, z=0.0), angular=NS(x=0.0, y=0.0, z=-0.2))))


def test_odometry_pose_and_yaw():
    o = decode_odometry(odometry(1.5, -2.0, 2.8))
    assert (o.x, o.y) == (1.5, -2.0) and o.theta == pytest.approx(2.8)
    assert o.t == pytest.approx(3.25) and (o.vx, o.wz) == (0.1, -0.2)


def test_nan_odometry_is_rejected():
    with pytest.raises(DecodeError, match="non-finite"):
        decode_odometry(odometry(float("nan"), 0.0, 0.0))


def test_joint_state_picks_head_joints_from_a_full_list():
    msg = NS(header=header(), name=["arm_lift_joint", "head_tilt_joint", "head_pan_joint"], position=[0.2, -0.3, 1.1])
    j = decode_joint_state(msg)
    assert (j.pan, j.tilt) == (1.1, -0.3)


def test_joint_state_without_head_joints_is_rejected_naming_them():
    msg = NS(header=header(), name=["arm_lift_joint", "wrist_roll_joint"], position=[0.2, 0.0])
    with pytest.raises(DecodeError, match="head_pan_joint, head_tilt_joint"):
        decode_joint_state(msg)
    with pytest.raises(DecodeError, match="names"):
        decode_joint_state(NS(header=header(), name=["head_pan_joint", "head_tilt_joint"], position=[0.0]))


def test_stamp_to_seconds():
    assert stamp_to_seconds(NS(sec=5, nanosec=250_000_000)) == 5.25


# -- parameters ---------------------------------------------------------------------------------

def test_shipped_hsr_parameter_file_has_hsr_defaults():
    p = load_params(asset_path("hsr_params.yaml"))
    assert p == RosParams()  # the file spells out the defaults
    assert p.topics.cmd_vel == "/omni_base_controller/cmd_vel"
    assert p.topics.depth == "/head_rgbd_sensor/depth_registered/image_rect_raw"
    assert p.qos.cmd_vel_reliability == "best_effort"
    assert (p.command.rate_hz, p.command.hold_s, p.sync.image_slop_s) == (20.0, 0.4, 0.05)
    assert p.world_bounds == (-10.0, 10.0, -10.0, 10.0) and p.map_from_odom == (0.0, 0.0, 0.0)
    assert p.detector.kind == "aruco" and p.detector.aruco.person_ids == () and p.detector.onnx.input_size == 640


def test_fake_hsr_parameter_file_uses_color_detector_and_ground_truth():
    p = load_params(asset_path("fake_hsr_params.yaml"))
    assert p.detector.kind == "color" and p.topics.ground_truth == "/activetrack/fake_hsr/ground_truth"
    # everything else keeps the HSR defaults
    assert p.topics.cmd_vel == RosParams().topics.cmd_vel and p.command == RosParams().command


def test_params_dotted_overrides_and_unknown_keys(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    topics.odometry: /odom\n    sync:\n      image_slop_s: 0.02\n")
    p = load_params(f, overrides={"detector.kind": "none"})
    assert p.topics.odometry == "/odom" and p.sync.image_slop_s == 0.02 and p.detector.kind == "none"
    with pytest.raises(ParamsError, match="topics.odom_topic: unknown"):
        params_from_dict({"topics": {"odom_topic": "/x"}})
    with pytest.raises(ParamsError, match="qos.cmd_vel_reliability"):
        params_from_dict({"qos": {"cmd_vel_reliability": "sometimes"}})
