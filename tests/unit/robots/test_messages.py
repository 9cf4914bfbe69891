"""The native robot wire: round trips and every way a message can be malformed."""

from __future__ import annotations

import math

import msgpack
import pytest

from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import (
    ActionCmd,
    CameraMsg,
    OdomMsg,
    VelocityCmd,
    decode_cmd,
)


def pack(**m) -> bytes:
    return msgpack.packb({"v": 1, **m})


CAM = dict(seq=3, t=1.5, format="jpeg", width=4, height=2, data=b"\xff\xd8xx")
ODOM = dict(seq=7, t=2.0, x=1.0, y=-2.0, z=0.0, yaw=0.5)


def test_records_round_trip():
    cam = CameraMsg(**CAM)
    assert CameraMsg.decode(cam.encode()) == cam
    odom = OdomMsg(**ODOM)
    assert OdomMsg.decode(odom.encode()) == odom
    for cmd in (ActionCmd(1, 0.5, "move_ahead"), ActionCmd(2, 0.5, "stop"),
                VelocityCmd(3, 0.5, 0.25, -0.5, 1.0)):
        assert decode_cmd(cmd.encode()) == cmd


def test_the_documented_map_is_what_goes_on_the_wire():
    """docs/robots.md shows these maps; a robot written from the docs must interoperate."""
    assert msgpack.unpackb(OdomMsg(**ODOM).encode()) == {"v": 1, **ODOM}
    assert msgpack.unpackb(ActionCmd(1, 0.5, "turn_left").encode()) == \
        {"v": 1, "seq": 1, "t": 0.5, "action": "turn_left"}
    assert msgpack.unpackb(VelocityCmd(1, 0.5, 0.2, 0.1, 1.0).encode()) == \
        {"v": 1, "seq": 1, "t": 0.5, "linear": 0.2, "angular": 0.1, "duration": 1.0}


def test_unknown_extra_fields_are_ignored_and_ints_accepted_as_numbers():
    m = OdomMsg.decode(pack(**{**ODOM, "x": 1, "covariance": [0.1]}))
    assert m.x == 1.0 and isinstance(m.x, float)


@pytest.mark.parametrize("data,reason", [
    (b"\xc1", "bad_msgpack"),                              # never-used msgpack byte
    (msgpack.packb([1, 2]), "bad_msgpack"),                # not a map
    (msgpack.packb({"v": 2, **ODOM}), "bad_version"),
    (msgpack.packb(ODOM), "bad_version"),                   # no version at all
    (pack(**{k: v for k, v in ODOM.items() if k != "yaw"}), "missing_field"),
    (pack(**{**ODOM, "seq": -1}), "bad_field"),
    (pack(**{**ODOM, "seq": True}), "bad_field"),          # bool is not an int here
    (pack(**{**ODOM, "seq": 1.5}), "bad_field"),
    (pack(**{**ODOM, "x": "1"}), "bad_field"),
    (pack(**{**ODOM, "x": math.nan}), "not_finite"),
    (pack(**{**ODOM, "yaw": math.inf}), "not_finite"),
])
def test_bad_odometry_is_rejected_with_a_reason(data, reason):
    with pytest.raises(BadRobotMessage) as exc:
        OdomMsg.decode(data)
    assert exc.value.reason == reason


@pytest.mark.parametrize("fields,reason", [
    ({"format": "bmp"}, "bad_field"),
    ({"data": b""}, "bad_field"),
    ({"data": "text"}, "bad_field"),
    ({"width": 0}, "bad_field"),
    ({"t": math.nan}, "not_finite"),
])
def test_bad_camera_messages_are_rejected(fields, reason):
    with pytest.raises(BadRobotMessage) as exc:
        CameraMsg.decode(pack(**{**CAM, **fields}))
    assert exc.value.reason == reason


@pytest.mark.parametrize("fields,reason", [
    ({"action": "jump"}, "bad_field"),
    ({}, "missing_field"),                                  # neither action nor linear
    ({"linear": 0.1, "angular": 0.0}, "missing_field"),     # no duration
    ({"linear": 0.1, "angular": 0.0, "duration": -1.0}, "bad_field"),
    ({"linear": math.nan, "angular": 0.0, "duration": 1.0}, "not_finite"),
])
def test_bad_commands_are_rejected(fields, reason):
    with pytest.raises(BadRobotMessage) as exc:
        decode_cmd(pack(seq=1, t=0.0, **fields))
    assert exc.value.reason == reason
