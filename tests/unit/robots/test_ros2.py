"""ROS 2 records: CDR round trips against bytes made by rosbags itself, and bad input.

The golden bytes are produced by building the message with rosbags' own classes and
``serialize_cdr`` (what rmw_zenoh / zenoh-bridge-ros2dds carry); our decode → encode must give
them back exactly, so no field is lost or mangled on the way.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.services.actor.robots import ros2
from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.ros2 import (
    TYPESTORE,
    RosCompressedImage,
    RosImage,
    RosOdometry,
    RosTwist,
    RosTwistStamped,
)

T = TYPESTORE.types


def header(sec=1712345678, nanosec=123456789, frame="odom"):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec,
                                                                         nanosec=nanosec),
                                    frame_id=frame)


def vec(x, y, z):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def lib_odometry(little_endian=True) -> bytes:
    yaw = 0.7
    msg = T[ros2.ODOMETRY](
        header=header(), child_frame_id="base_footprint",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=1.25, y=-3.5, z=0.01),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                              w=math.cos(yaw / 2))),
            covariance=np.arange(36, dtype=np.float64) * 0.01),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T[ros2.TWIST](linear=vec(0.2, 0.0, 0.0), angular=vec(0.0, 0.0, -0.4)),
            covariance=np.full(36, 0.5)))
    return bytes(TYPESTORE.serialize_cdr(msg, ros2.ODOMETRY, little_endian=little_endian))


def lib_compressed_image() -> bytes:
    data = np.frombuffer(b"\xff\xd8\xff\xe0 not really a jpeg \xff\xd9", dtype=np.uint8)
    msg = T[ros2.COMPRESSED_IMAGE](header=header(frame="oakd_rgb_camera_optical_frame"),
                                   format="rgb8; jpeg compressed bgr8", data=data)
    return bytes(TYPESTORE.serialize_cdr(msg, ros2.COMPRESSED_IMAGE))


def lib_twist() -> bytes:
    msg = T[ros2.TWIST](linear=vec(0.26, 0.0, 0.0), angular=vec(0.0, 0.0, 1.82))
    return bytes(TYPESTORE.serialize_cdr(msg, ros2.TWIST))


def test_odometry_cdr_round_trip_matches_the_library_bytes():
    golden = lib_odometry()
    rec = RosOdometry.decode(golden)
    assert rec.encode() == golden
    odom = rec.to_odom()
    assert (odom.x, odom.y, odom.z) == (1.25, -3.5, 0.01)
    assert odom.yaw == pytest.approx(0.7, abs=1e-12)
    assert odom.seq == 1712345678 * 10**9 + 123456789
    assert odom.t == pytest.approx(1712345678.123456789)


def test_compressed_image_cdr_round_trip_matches_the_library_bytes():
    golden = lib_compressed_image()
    rec = RosCompressedImage.decode(golden)
    assert rec.encode() == golden
    cam = rec.to_camera()
    assert cam.format == "jpeg" and cam.data.startswith(b"\xff\xd8")


def test_twist_cdr_round_trip_matches_the_library_bytes():
    golden = lib_twist()
    rec = RosTwist.decode(golden)
    assert rec.encode() == golden
    assert ros2.encode_cmd("Twist", 0.26, 1.82, 0.0) == golden
    assert ros2.decode_cmd("Twist", golden) == (0.26, 1.82)


def test_image_and_twist_stamped_round_trip():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    msg = T[ros2.IMAGE](header=header(), height=2, width=3, encoding="rgb8", is_bigendian=0,
                        step=9, data=rgb.reshape(-1))
    golden = bytes(TYPESTORE.serialize_cdr(msg, ros2.IMAGE))
    assert RosImage.decode(golden).encode() == golden
    msg = T[ros2.TWIST_STAMPED](header=header(frame="base_link"),
                                twist=T[ros2.TWIST](linear=vec(0.1, 0, 0),
                                                    angular=vec(0, 0, 0.2)))
    golden = bytes(TYPESTORE.serialize_cdr(msg, ros2.TWIST_STAMPED))
    assert RosTwistStamped.decode(golden).encode() == golden
    assert ros2.decode_cmd("TwistStamped", golden) == (0.1, 0.2)


def test_big_endian_cdr_decodes_to_the_same_values():
    assert RosOdometry.decode(lib_odometry(little_endian=False)) == \
        RosOdometry.decode(lib_odometry())


@pytest.mark.parametrize("cut", [0, 3, 10, 60])
def test_truncated_cdr_is_rejected(cut):
    with pytest.raises(BadRobotMessage) as exc:
        ros2.decode_odometry(lib_odometry()[:cut])
    assert exc.value.reason == "bad_cdr"


def test_unset_stamp_means_unordered():
    rec = RosOdometry.decode(lib_odometry())
    zero = RosOdometry(0, 0, *[getattr(rec, f) for f in ("frame_id", "child_frame_id",
                                                          "position", "orientation")])
    assert zero.to_odom().seq == -1


@pytest.mark.parametrize("q,reason", [((0.0, 0.0, 0.0, 0.0), "bad_quaternion"),
                                      ((0.0, 0.0, 3.0, 0.0), "bad_quaternion"),
                                      ((0.0, 0.0, math.nan, 1.0), "not_finite")])
def test_bad_orientation_is_rejected(q, reason):
    rec = RosOdometry(1, 0, "odom", "base", (0.0, 0.0, 0.0), q)
    with pytest.raises(BadRobotMessage) as exc:
        rec.to_odom()
    assert exc.value.reason == reason


def test_a_slightly_unnormalised_quaternion_is_normalised():
    rec = RosOdometry(1, 0, "odom", "base", (0.0, 0.0, 0.0),
                      (0.0, 0.0, 1.02 * math.sin(0.3), 1.02 * math.cos(0.3)))
    assert rec.to_odom().yaw == pytest.approx(0.6)


@pytest.mark.parametrize("fmt,reason", [("16UC1; compressedDepth", "bad_format"),
                                        ("tiff", "bad_format")])
def test_unusable_compressed_formats_are_rejected(fmt, reason):
    with pytest.raises(BadRobotMessage) as exc:
        RosCompressedImage(1, 0, "cam", fmt, b"\x00").to_camera()
    assert exc.value.reason == reason


def test_raw_image_row_padding_is_dropped():
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    padded = np.concatenate([rgb.reshape(2, 9), np.zeros((2, 7), np.uint8)], axis=1)
    cam = RosImage(1, 0, "cam", 2, 3, "rgb8", 0, 16, padded.tobytes()).to_camera()
    assert cam.data == rgb.tobytes() and (cam.width, cam.height) == (3, 2)


@pytest.mark.parametrize("kw,reason", [
    ({"encoding": "16UC1"}, "bad_encoding"),
    ({"encoding": "yuv422"}, "bad_encoding"),
    ({"step": 5}, "bad_size"),                   # shorter than width * 3
    ({"data": b"\x00" * 10}, "bad_size"),        # fewer bytes than step * height
    ({"width": 0}, "bad_size"),
])
def test_bad_raw_images_are_rejected(kw, reason):
    base = dict(sec=1, nanosec=0, frame_id="cam", height=2, width=3, encoding="rgb8",
                is_bigendian=0, step=9, data=b"\x00" * 18)
    with pytest.raises(BadRobotMessage) as exc:
        RosImage(**{**base, **kw}).to_camera()
    assert exc.value.reason == reason


def test_non_finite_twist_is_rejected():
    bad = RosTwist((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0)).encode()
    with pytest.raises(BadRobotMessage) as exc:
        ros2.decode_cmd("Twist", bad)
    assert exc.value.reason == "not_finite"
