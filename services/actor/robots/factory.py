"""``make_robot(spec)``: a ready robot adapter from a :class:`RobotSpec` or its one-line text.

For the actor service and ``dgmem up --robot``::

    robot = make_robot("tb4,mode=ros2dds", cfg)        # or make_robot(RobotSpec(...), cfg)
    try:
        obs = robot.observe()
        ...
    finally:
        robot.close()                                  # stops the robot, closes the session
"""

from __future__ import annotations

import zenoh

from dgmem.common.config import Config, load_config
from dgmem.services.actor.robots.adapter import ZenohRobot
from dgmem.services.actor.robots.spec import RobotSpec, parse_robot_spec


def make_robot(spec: RobotSpec | str, cfg: Config | None = None,
               session: zenoh.Session | None = None, identity: str | None = None) -> ZenohRobot:
    """Open the adapter for ``spec`` (a RobotSpec, or text for :func:`parse_robot_spec`).

    Without ``session`` it opens its own client session to ``spec.connect`` (or
    ``cfg.transport``) as ``identity`` (the actor's id: its certificate and user when TLS or
    auth is on) and closes it on ``close()``; a given session is left open. Raises
    ``ConfigError`` (one line) for a malformed spec, an unreachable router, or a robot that
    another actor already drives.
    """
    cfg = cfg if cfg is not None else load_config()
    if isinstance(spec, str):
        spec = parse_robot_spec(spec, cfg.robot)
    return ZenohRobot(spec, cfg, session, identity)
