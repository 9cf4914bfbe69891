"""ROS 2 records as they travel on Zenoh (rmw_zenoh, zenoh-bridge-ros2dds): CDR via rosbags.

Both bridges carry a message as its CDR serialization with the 4-byte encapsulation header,
exactly as DDS does. We never hand-write CDR: ``rosbags.typesys`` (a pure-Python, maintained
library) serializes and parses it from the message definitions. One dataclass per message,
holding every field, so that decode → encode reproduces the library's bytes (tested); the
``to_camera`` / ``to_odom`` methods translate into the native records of ``messages.py``.

The definitions of the five messages used here are identical from Humble to Jazzy (their
RIHS01 type hashes are equal), so one typestore serves every distribution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from rosbags.typesys import Stores, get_typestore

from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import CameraMsg, OdomMsg

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
_T = TYPESTORE.types

COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
#: config names (robot.ros2_camera_type / ros2_cmd_type) → full ROS type names
CAMERA_TYPES = {"CompressedImage": COMPRESSED_IMAGE, "Image": IMAGE}
CMD_TYPES = {"Twist": TWIST, "TwistStamped": TWIST_STAMPED}
#: raw Image encodings we accept, with their channel counts (8 bits per channel only)
RAW_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
_ZERO36 = (0.0,) * 36


def _deserialize(data: bytes, typename: str):
    try:
        return TYPESTORE.deserialize_cdr(data, typename)
    except Exception as exc:  # rosbags raises struct/index/unicode errors on malformed CDR
        raise BadRobotMessage("bad_cdr", f"{typename}: malformed CDR ({type(exc).__name__}: "
                                         f"{exc})") from None


def _serialize(msg, typename: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, typename))


def t_to_stamp(t: float) -> tuple[int, int]:
    """Seconds since the epoch → (sec, nanosec) of builtin_interfaces/msg/Time."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def _header(sec: int, nanosec: int, frame_id: str):
    return _T["std_msgs/msg/Header"](stamp=_T["builtin_interfaces/msg/Time"](sec=sec,
                                                                           nanosec=nanosec),
                                     frame_id=frame_id)


def _order(sec: int, nanosec: int) -> int:
    """The record's ``seq``: the stamp in nanoseconds, or -1 (unordered) for an unset stamp."""
    return sec * 1_000_000_000 + nanosec if (sec or nanosec) else -1


def _vec(v) -> tuple[float, float, float]:
    return float(v.x), float(v.y), float(v.z)


def _vector3(v: tuple[float, float, float]):
    return _T["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])


@dataclass(frozen=True)
class RosCompressedImage:
    """sensor_msgs/msg/CompressedImage."""

    sec: int
    nanosec: int
    frame_id: str
    format: str     #: "jpeg", "png", or image_transport's "rgb8; jpeg compressed bgr8"
    data: bytes

    def encode(self) -> bytes:
        msg = _T[COMPRESSED_IMAGE](header=_header(self.sec, self.nanosec, self.frame_id),
                                   format=self.format,
                                   data=np.frombuffer(self.data, dtype=np.uint8))
        return _serialize(msg, COMPRESSED_IMAGE)

    @classmethod
    def decode(cls, data: bytes) -> "RosCompressedImage":
        m = _deserialize(data, COMPRESSED_IMAGE)
        s = m.header.stamp
        return cls(int(s.sec), int(s.nanosec), m.header.frame_id, m.format,
                   np.asarray(m.data, dtype=np.uint8).tobytes())

    def to_camera(self) -> CameraMsg:
        f = self.format.lower()
        if "compresseddepth" in f:
            raise BadRobotMessage("bad_format", f"CompressedImage format {self.format!r} is a "
                                                f"depth image; a colour camera is needed")
        if "jpeg" in f or "jpg" in f:
            fmt = "jpeg"
        elif "png" in f:
            fmt = "png"
        else:
            raise BadRobotMessage("bad_format", f"CompressedImage format {self.format!r}: "
                                                f"expected jpeg or png")
        # width/height 0: a compressed ROS image does not declare its size
        return CameraMsg(_order(self.sec, self.nanosec), self.sec + self.nanosec * 1e-9, fmt,
                         0, 0, self.data)


@dataclass(frozen=True)
class RosImage:
    """sensor_msgs/msg/Image (raw pixels)."""

    sec: int
    nanosec: int
    frame_id: str
    height: int
    width: int
    encoding: str
    is_bigendian: int
    step: int       #: bytes per row, >= width * channels
    data: bytes

    def encode(self) -> bytes:
        msg = _T[IMAGE](header=_header(self.sec, self.nanosec, self.frame_id),
                        height=self.height, width=self.width, encoding=self.encoding,
                        is_bigendian=self.is_bigendian, step=self.step,
                        data=np.frombuffer(self.data, dtype=np.uint8))
        return _serialize(msg, IMAGE)

    @classmethod
    def decode(cls, data: bytes) -> "RosImage":
        m = _deserialize(data, IMAGE)
        s = m.header.stamp
        return cls(int(s.sec), int(s.nanosec), m.header.frame_id, int(m.height), int(m.width),
                   m.encoding, int(m.is_bigendian), int(m.step),
                   np.asarray(m.data, dtype=np.uint8).tobytes())

    @classmethod
    def from_rgb(cls, t: float, rgb: np.ndarray, frame_id: str = "camera") -> "RosImage":
        h, w = rgb.shape[:2]
        sec, ns = t_to_stamp(t)
        return cls(sec, ns, frame_id, h, w, "rgb8", 0, w * 3, np.ascontiguousarray(rgb).tobytes())

    def to_camera(self) -> CameraMsg:
        ch = RAW_ENCODINGS.get(self.encoding)
        if ch is None:
            raise BadRobotMessage("bad_encoding", f"Image encoding {self.encoding!r}: expected "
                                                  f"one of {', '.join(RAW_ENCODINGS)}")
        if self.width < 1 or self.height < 1 or self.step < self.width * ch:
            raise BadRobotMessage("bad_size", f"Image {self.width}x{self.height} with step "
                                              f"{self.step} is inconsistent for {self.encoding}")
        if len(self.data) < self.step * self.height:
            raise BadRobotMessage("bad_size", f"Image data has {len(self.data)} bytes, "
                                              f"{self.step * self.height} needed")
        rows = np.frombuffer(self.data, dtype=np.uint8)[:self.step * self.height]
        packed = rows.reshape(self.height, self.step)[:, :self.width * ch]  # drop row padding
        return CameraMsg(_order(self.sec, self.nanosec), self.sec + self.nanosec * 1e-9,
                         self.encoding, self.width, self.height, packed.tobytes())


@dataclass(frozen=True)
class RosOdometry:
    """nav_msgs/msg/Odometry; only the pose and the stamp reach the learning system."""

    sec: int
    nanosec: int
    frame_id: str
    child_frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]  #: quaternion x, y, z, w
    linear: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose_covariance: tuple[float, ...] = field(default=_ZERO36)
    twist_covariance: tuple[float, ...] = field(default=_ZERO36)

    def encode(self) -> bytes:
        T = _T
        q = self.orientation
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=self.position[0], y=self.position[1],
                                                      z=self.position[2]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])),
            covariance=np.asarray(self.pose_covariance, dtype=np.float64))
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T[TWIST](linear=_vector3(self.linear), angular=_vector3(self.angular)),
            covariance=np.asarray(self.twist_covariance, dtype=np.float64))
        msg = T[ODOMETRY](header=_header(self.sec, self.nanosec, self.frame_id),
                          child_frame_id=self.child_frame_id, pose=pose, twist=twist)
        return _serialize(msg, ODOMETRY)

    @classmethod
    def decode(cls, data: bytes) -> "RosOdometry":
        m = _deserialize(data, ODOMETRY)
        s, p, o = m.header.stamp, m.pose.pose.position, m.pose.pose.orientation
        return cls(int(s.sec), int(s.nanosec), m.header.frame_id, m.child_frame_id,
                   (float(p.x), float(p.y), float(p.z)),
                   (float(o.x), float(o.y), float(o.z), float(o.w)),
                   _vec(m.twist.twist.linear), _vec(m.twist.twist.angular),
                   tuple(float(v) for v in m.pose.covariance),
                   tuple(float(v) for v in m.twist.covariance))

    @classmethod
    def from_pose(cls, t: float, x: float, y: float, z: float, yaw: float,
                  linear: float = 0.0, angular: float = 0.0, frame_id: str = "odom",
                  child_frame_id: str = "base_footprint") -> "RosOdometry":
        sec, ns = t_to_stamp(t)
        return cls(sec, ns, frame_id, child_frame_id, (x, y, z),
                   (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
                   (linear, 0.0, 0.0), (0.0, 0.0, angular))

    def to_odom(self) -> OdomMsg:
        vals = (*self.position, *self.orientation)
        if not all(math.isfinite(v) for v in vals):
            raise BadRobotMessage("not_finite", f"Odometry pose has a non-finite value: {vals}")
        qx, qy, qz, qw = self.orientation
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if not 0.5 < norm < 1.5:
            raise BadRobotMessage("bad_quaternion", f"Odometry orientation {self.orientation} "
                                                    f"is not a rotation (norm {norm:.3f})")
        qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return OdomMsg(_order(self.sec, self.nanosec), self.sec + self.nanosec * 1e-9,
                       *self.position, yaw)


@dataclass(frozen=True)
class RosTwist:
    """geometry_msgs/msg/Twist: what the actor sends on cmd_vel."""

    linear: tuple[float, float, float]
    angular: tuple[float, float, float]

    @classmethod
    def planar(cls, linear: float, angular: float) -> "RosTwist":
        return cls((float(linear), 0.0, 0.0), (0.0, 0.0, float(angular)))

    def encode(self) -> bytes:
        return _serialize(_T[TWIST](linear=_vector3(self.linear),
                                    angular=_vector3(self.angular)), TWIST)

    @classmethod
    def decode(cls, data: bytes) -> "RosTwist":
        m = _deserialize(data, TWIST)
        return cls(_vec(m.linear), _vec(m.angular))


@dataclass(frozen=True)
class RosTwistStamped:
    """geometry_msgs/msg/TwistStamped (cmd_vel of some Jazzy robots)."""

    sec: int
    nanosec: int
    frame_id: str
    twist: RosTwist

    def encode(self) -> bytes:
        msg = _T[TWIST_STAMPED](header=_header(self.sec, self.nanosec, self.frame_id),
                                twist=_T[TWIST](linear=_vector3(self.twist.linear),
                                                angular=_vector3(self.twist.angular)))
        return _serialize(msg, TWIST_STAMPED)

    @classmethod
    def decode(cls, data: bytes) -> "RosTwistStamped":
        m = _deserialize(data, TWIST_STAMPED)
        s = m.header.stamp
        return cls(int(s.sec), int(s.nanosec), m.header.frame_id,
                   RosTwist(_vec(m.twist.linear), _vec(m.twist.angular)))


def encode_cmd(cmd_type: str, linear: float, angular: float, t: float) -> bytes:
    """A planar velocity command as ``cmd_type`` ('Twist' or 'TwistStamped')."""
    twist = RosTwist.planar(linear, angular)
    if cmd_type == "Twist":
        return twist.encode()
    sec, ns = t_to_stamp(t)
    return RosTwistStamped(sec, ns, "base_link", twist).encode()


def decode_cmd(cmd_type: str, data: bytes) -> tuple[float, float]:
    """(linear.x, angular.z) of a ``cmd_type`` command; other components must be zero-ish."""
    tw = RosTwist.decode(data) if cmd_type == "Twist" else RosTwistStamped.decode(data).twist
    vals = (*tw.linear, *tw.angular)
    if not all(math.isfinite(v) for v in vals):
        raise BadRobotMessage("not_finite", f"{cmd_type} has a non-finite value: {vals}")
    return tw.linear[0], tw.angular[2]


def decode_camera(camera_type: str, data: bytes) -> CameraMsg:
    """A camera message of ``camera_type`` ('CompressedImage' or 'Image') as a native record."""
    if camera_type == "CompressedImage":
        return RosCompressedImage.decode(data).to_camera()
    return RosImage.decode(data).to_camera()


def decode_odometry(data: bytes) -> OdomMsg:
    return RosOdometry.decode(data).to_odom()
