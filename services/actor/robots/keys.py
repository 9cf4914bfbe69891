"""Key expressions of the robot topics, for the native wire and both ROS 2 bridges.

- native:  ``PREFIX/camera``, ``PREFIX/odom``, ``PREFIX/cmd``.
- zenoh-bridge-ros2dds: a ROS topic is the Zenoh key of its name without the leading slash,
  under the bridge's namespace (``-n /tb4``: ``/cmd_vel`` → ``tb4/cmd_vel``).
- rmw_zenoh: ``<domain>/<topic without the slash>/<DDS type>/<type hash>``, e.g.
  ``0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45...``; we subscribe with ``*`` for
  the hash and publish with the hash of the definition (``TypeHashNotSupported`` on Humble).
  rmw_zenoh drops a sample that lacks its attachment (``rmw_zenoh_attachment``).

Always, for every mode: ``PREFIX/estop`` (any message halts the robot and the actor),
``PREFIX/estop_release`` (clears a latched e-stop) and the liveliness token ``PREFIX/actor``
of the actor driving the robot (the robot halts when it goes away). See docs/robots.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from dgmem.common.errors import ConfigError
from dgmem.services.actor.robots.ros2 import TYPESTORE

#: rmw_zenoh's hash chunk on Humble, which has no type hashes
HUMBLE_TYPE_HASH = "TypeHashNotSupported"
_CHUNK = re.compile(r"^[A-Za-z0-9_\-.:%]+$")


def check_key(key: str, what: str = "robot key") -> str:
    """A concrete key expression: non-empty chunks, no wildcards, no leading/trailing '/'."""
    chunks = key.split("/")
    if not key or any(not c or not _CHUNK.match(c) for c in chunks):
        raise ConfigError(f"invalid {what} {key!r}: expected chunks of letters, digits, "
                          f"'_-.:%' separated by '/', with no wildcards")
    return key


def _join(*parts: str) -> str:
    return "/".join(p.strip("/") for p in parts if p.strip("/"))


def ros2dds_key(namespace: str, topic: str) -> str:
    """zenoh-bridge-ros2dds: ``[namespace/]topic`` without the leading slashes."""
    return check_key(_join(namespace, topic), "ROS 2 topic key")


def dds_type_name(ros_type: str) -> str:
    """``geometry_msgs/msg/Twist`` → ``geometry_msgs::msg::dds_::Twist_`` (the DDS name)."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def type_hash(ros_type: str, style: str) -> str:
    """rmw_zenoh's hash chunk: RIHS01 from the definition ('rihs01') or Humble's ('none')."""
    return TYPESTORE.hash_rihs01(ros_type) if style == "rihs01" else HUMBLE_TYPE_HASH


def rmw_zenoh_key(domain: int, namespace: str, topic: str, ros_type: str, hash_chunk: str) -> str:
    """rmw_zenoh: ``<domain>/[ns/]topic/<DDS type>/<hash>``; ``hash_chunk='*'`` to subscribe."""
    base = check_key(_join(str(domain), namespace, topic), "ROS 2 topic key")
    return f"{base}/{dds_type_name(ros_type)}/{hash_chunk}"


@dataclass(frozen=True)
class RobotKeys:
    """Every key of one robot. ``*_sub`` may hold a wildcard (subscribe); the others are the
    concrete keys to publish on (the reference driver publishes camera/odom, the adapter cmd)."""

    camera: str
    camera_sub: str
    odom: str
    odom_sub: str
    cmd: str
    cmd_sub: str
    estop: str
    estop_release: str
    actor: str  #: liveliness token of the actor driving this robot


def control_keys(prefix: str) -> dict[str, str]:
    """The keys every mode shares: e-stop, its release and the actor's liveliness token."""
    check_key(prefix)
    return {"estop": f"{prefix}/estop", "estop_release": f"{prefix}/estop_release",
            "actor": f"{prefix}/actor"}


def native_keys(prefix: str) -> RobotKeys:
    check_key(prefix)
    cam, odom, cmd = f"{prefix}/camera", f"{prefix}/odom", f"{prefix}/cmd"
    return RobotKeys(cam, cam, odom, odom, cmd, cmd, **control_keys(prefix))
