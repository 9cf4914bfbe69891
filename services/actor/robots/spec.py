"""Which robot an actor drives and how it speaks: :class:`RobotSpec`, from the config or a
one-line text such as ``tb4,mode=ros2dds,connect=tcp/192.168.1.20:7447`` (``dgmem up --robot``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from dgmem.common.config import RobotConfig
from dgmem.common.errors import ConfigError
from dgmem.services.actor.robots import keys as K
from dgmem.services.actor.robots.ros2 import CAMERA_TYPES, CMD_TYPES, ODOMETRY

MODES = ("native", "ros2dds", "rmw_zenoh")
COMMANDS = ("discrete", "velocity")


@dataclass(frozen=True)
class RobotSpec:
    """One robot. Build it with :meth:`from_config` or :func:`parse_robot_spec`."""

    key: str            #: PREFIX: native topics, e-stop and the actor's token live under it
    mode: str           #: "native" | "ros2dds" | "rmw_zenoh"
    command: str        #: "discrete" | "velocity"; ROS 2 modes always use velocity
    connect: str        #: Zenoh endpoint to join; "" uses [transport]
    namespace: str      #: ROS 2 modes: namespace of the robot's topics ("" for none)
    domain_id: int      #: rmw_zenoh: ROS_DOMAIN_ID
    camera_type: str    #: ROS 2: "CompressedImage" | "Image"
    camera_topic: str   #: ROS 2 topic names, e.g. "/odom"
    odom_topic: str
    cmd_topic: str
    cmd_type: str       #: ROS 2: "Twist" | "TwistStamped"
    type_hash: str      #: rmw_zenoh: "rihs01" | "none"

    @classmethod
    def from_config(cls, key: str, rc: RobotConfig, **over: object) -> "RobotSpec":
        """The [robot] defaults for robot ``key``; ``over`` replaces fields by name. The ROS 2
        namespace defaults to ``key`` (the ``-n`` of zenoh-bridge-ros2dds, docs/robots.md)."""
        base = dict(key=key, mode=rc.mode, command=rc.command, connect="", namespace=key,
                    domain_id=rc.ros2_domain_id, camera_type=rc.ros2_camera_type,
                    camera_topic=rc.ros2_camera_topic, odom_topic=rc.ros2_odom_topic,
                    cmd_topic=rc.ros2_cmd_topic, cmd_type=rc.ros2_cmd_type,
                    type_hash=rc.rmw_zenoh_type_hash)
        unknown = set(over) - set(base)
        if unknown:
            raise ConfigError(f"unknown robot spec field(s) {', '.join(sorted(unknown))}; "
                              f"known: {', '.join(base)}")
        base.update(over)
        spec = cls(**base)  # type: ignore[arg-type]
        spec.validate()
        return spec

    @property
    def ros2(self) -> bool:
        return self.mode != "native"

    @property
    def velocity(self) -> bool:
        """Velocity commands: always for ROS 2 robots (cmd_vel has no discrete actions)."""
        return self.ros2 or self.command == "velocity"

    def validate(self) -> None:
        errs = []
        if self.mode not in MODES:
            errs.append(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.command not in COMMANDS:
            errs.append(f"command must be one of {', '.join(COMMANDS)}, got {self.command!r}")
        if self.camera_type not in CAMERA_TYPES:
            errs.append(f"camera_type must be one of {', '.join(CAMERA_TYPES)}, "
                        f"got {self.camera_type!r}")
        if self.cmd_type not in CMD_TYPES:
            errs.append(f"cmd_type must be one of {', '.join(CMD_TYPES)}, got {self.cmd_type!r}")
        if self.type_hash not in ("rihs01", "none"):
            errs.append(f"type_hash must be 'rihs01' or 'none', got {self.type_hash!r}")
        if isinstance(self.domain_id, bool) or not isinstance(self.domain_id, int) \
                or self.domain_id < 0:
            errs.append(f"domain_id must be an integer >= 0, got {self.domain_id!r}")
        if errs:
            raise ConfigError(f"robot {self.key!r}: " + "; ".join(errs))
        self.keys()  # key syntax errors are ConfigErrors too

    def keys(self) -> K.RobotKeys:
        """The key expressions of this robot (``keys.py`` documents the mapping)."""
        if self.mode == "native":
            return K.native_keys(self.key)
        ctl = K.control_keys(self.key)
        cam_t, cmd_t = CAMERA_TYPES[self.camera_type], CMD_TYPES[self.cmd_type]
        if self.mode == "ros2dds":
            cam = K.ros2dds_key(self.namespace, self.camera_topic)
            odom = K.ros2dds_key(self.namespace, self.odom_topic)
            cmd = K.ros2dds_key(self.namespace, self.cmd_topic)
            return K.RobotKeys(cam, cam, odom, odom, cmd, cmd, **ctl)

        def rz(topic: str, ros_type: str, hash_chunk: str) -> str:
            return K.rmw_zenoh_key(self.domain_id, self.namespace, topic, ros_type, hash_chunk)

        h = self.type_hash
        return K.RobotKeys(rz(self.camera_topic, cam_t, K.type_hash(cam_t, h)),
                           rz(self.camera_topic, cam_t, "*"),
                           rz(self.odom_topic, ODOMETRY, K.type_hash(ODOMETRY, h)),
                           rz(self.odom_topic, ODOMETRY, "*"),
                           rz(self.cmd_topic, cmd_t, K.type_hash(cmd_t, h)),
                           rz(self.cmd_topic, cmd_t, "*"), **ctl)


def parse_robot_spec(text: str, rc: RobotConfig) -> RobotSpec:
    """``PREFIX[,field=value]...``, e.g. ``tb4,mode=rmw_zenoh,namespace=,domain_id=3``.

    Fields are :class:`RobotSpec`'s; the rest come from [robot]. One-line ConfigError on
    anything malformed."""
    parts = [p.strip() for p in text.split(",")]
    key = parts[0]
    over: dict[str, int | str] = {}
    names = {f.name: f.type for f in dataclasses.fields(RobotSpec)}
    for p in parts[1:]:
        if "=" not in p:
            raise ConfigError(f"robot spec {text!r}: expected field=value, got {p!r}")
        name, value = (s.strip() for s in p.split("=", 1))
        if name not in names or name == "key":
            raise ConfigError(f"robot spec {text!r}: unknown field {name!r}; known: "
                              f"{', '.join(n for n in names if n != 'key')}")
        if names[name] in ("int", int):
            try:
                over[name] = int(value)
            except ValueError:
                raise ConfigError(f"robot spec {text!r}: {name} must be an integer, "
                                  f"got {value!r}") from None
        else:
            over[name] = value
    return RobotSpec.from_config(key, rc, **over)
