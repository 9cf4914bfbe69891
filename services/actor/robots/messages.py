"""The native robot wire: MessagePack maps on PREFIX/camera, PREFIX/odom and PREFIX/cmd.

Declared as the stack's own messages are (``common/messages.py``): one ``msgspec.Struct`` per
record, its bounds in the annotations, decoded and validated in one pass by msgspec.
``decode`` raises :class:`BadRobotMessage` with a counter name. Unknown extra keys are ignored
so a robot may send more than we read; there is no ``type`` tag (each topic carries one
record kind). The full contract, with examples, is ``docs/robots.md``.

ROS 2 messages are translated into these same records (``ros2.py``), so everything after the
wire (validation, ordering, safety) is shared. For such records ``seq`` is the header stamp in
nanoseconds (-1 when the stamp is unset) and ``format`` may name a raw encoding (``rgb8`` ...).
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

import msgpack
import msgspec

from dgmem.common.robot import ACTION_NAMES
from dgmem.services.actor.robots.errors import BadRobotMessage

SCHEMA_VERSION = 1
#: Compressed formats a native camera message may carry.
IMAGE_FORMATS = ("jpeg", "png")
#: The zero-motion command; every robot must obey it at once.
STOP = "stop"
CMD_ACTIONS = (*ACTION_NAMES, STOP)

_FMAX = 1.7976931348623157e308
Num = Annotated[float, msgspec.Meta(ge=-_FMAX, le=_FMAX)]          # finite
Seq = Annotated[int, msgspec.Meta(ge=-1)]      # -1: a ROS 2 header without a stamp
Side = Annotated[int, msgspec.Meta(ge=1)]


def _reason(text: str) -> str:
    if "missing required field" in text:
        return "missing_field"
    if re.search(r"Expected `float` [<>]= -?1\.7976931348623157e\+308", text):
        return "not_finite"                          # the finite bound, not a range
    return "bad_field"


def _decode(cls: type, data: bytes, what: str):  # noqa: ANN202 - an instance of cls
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise BadRobotMessage("bad_msgpack", f"{what}: not MessagePack ({exc})") from None
    if not isinstance(m, dict):
        raise BadRobotMessage("bad_msgpack", f"{what}: expected a map, got {type(m).__name__}")
    v = m.get("v")
    if v != SCHEMA_VERSION:
        raise BadRobotMessage("bad_version", f"{what}: schema version {v!r}, expected "
                                             f"{SCHEMA_VERSION}")
    if isinstance(m.get("seq"), int) and not isinstance(m.get("seq"), bool) and m["seq"] < 0:
        raise BadRobotMessage("bad_field", f"{what}: seq must be an integer >= 0, got "
                                           f"{m['seq']!r}")
    try:
        return _decoder(cls).decode(data)
    except msgspec.ValidationError as exc:
        raise BadRobotMessage(_reason(str(exc)), f"{what}: {exc}") from None


_ENC = msgspec.msgpack.Encoder()
_DECODERS: dict[type, msgspec.msgpack.Decoder] = {}


def _decoder(cls: type) -> msgspec.msgpack.Decoder:
    d = _DECODERS.get(cls)
    if d is None:
        d = _DECODERS[cls] = msgspec.msgpack.Decoder(cls)
    return d


class _Record(msgspec.Struct, frozen=True):
    def encode(self) -> bytes:
        return _ENC.encode({"v": SCHEMA_VERSION, **msgspec.structs.asdict(self)})


class CameraMsg(_Record, frozen=True):
    """PREFIX/camera, robot → actor: one compressed image."""

    seq: Seq        #: increasing per stream; a big jump back means the robot restarted
    t: Num          #: capture time, seconds since the Unix epoch on the robot's clock
    format: str     #: "jpeg" or "png" (raw encodings only from ROS 2 ``Image``)
    width: Side     #: pixels, as declared by the robot (checked against the decoded image)
    height: Side
    data: Annotated[bytes, msgspec.Meta(min_length=1)]     #: the compressed image file

    def encode(self) -> bytes:
        return _ENC.encode({"v": SCHEMA_VERSION, "seq": self.seq, "t": self.t,
                            "format": self.format, "width": self.width, "height": self.height,
                            "data": bytes(self.data)})

    @classmethod
    def decode(cls, data: bytes) -> CameraMsg:
        m = _decode(_NativeCamera, data, "camera")
        return cls(m.seq, m.t, m.format, m.width, m.height, m.data)


class _NativeCamera(CameraMsg, frozen=True):
    """A native camera message: only the compressed formats travel on PREFIX/camera."""

    format: Literal["jpeg", "png"]


class OdomMsg(_Record, frozen=True):
    """PREFIX/odom, robot → actor: the robot's own pose estimate in its odometry frame."""

    seq: Seq
    t: Num          #: measurement time, robot clock, seconds since the Unix epoch
    x: Num          #: metres
    y: Num
    z: Num
    yaw: Num        #: radians, counter-clockwise, x forward

    @classmethod
    def decode(cls, data: bytes) -> OdomMsg:
        return _decode(cls, data, "odom")


class ActionCmd(_Record, frozen=True):
    """PREFIX/cmd, actor → robot, discrete mode: one action of the paper's set, or stop."""

    seq: Seq
    t: Num          #: send time, the actor's clock
    action: str     #: "move_ahead" | "turn_left" | "turn_right" | "stop"


class _NativeAction(ActionCmd, frozen=True):
    action: Literal["move_ahead", "turn_left", "turn_right", "stop"]


class VelocityCmd(_Record, frozen=True):
    """PREFIX/cmd, actor → robot, velocity mode: drive at (linear, angular) for ``duration``
    seconds, then stop by yourself. A newer command replaces an unfinished one."""

    seq: Seq
    t: Num
    linear: Num     #: m/s along the heading
    angular: Num    #: rad/s, counter-clockwise
    duration: Annotated[float, msgspec.Meta(ge=0.0, le=_FMAX)]   #: seconds, > 0


def decode_cmd(data: bytes) -> ActionCmd | VelocityCmd:
    """Either command form; a map with ``action`` is discrete, one with ``linear`` velocity."""
    try:
        m = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception:  # noqa: BLE001 - the decoder below says why
        m = None
    if isinstance(m, dict) and "action" in m:
        a = _decode(_NativeAction, data, "cmd")
        return ActionCmd(a.seq, a.t, a.action)
    if isinstance(m, dict) and "linear" in m:
        cmd = _decode(VelocityCmd, data, "cmd")
        return cmd
    if isinstance(m, dict) and m.get("v") == SCHEMA_VERSION:
        raise BadRobotMessage("missing_field",
                              "cmd: needs 'action' or 'linear'/'angular'/'duration'")
    _decode(ActionCmd, data, "cmd")                # raises the msgpack/version reason
    raise AssertionError("unreachable")  # pragma: no cover
