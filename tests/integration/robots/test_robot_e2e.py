"""The adapter drives the reference driver end to end over Zenoh, in every wire mode.

Asserted from the adapter's side: images and poses change as the robot moves, turns rotate by
the commanded angle, moves advance along the heading, and a move into a wall is reported as
a collision that leaves the pose in place. (That the graph grows from a robot's
steps needs the memory service; the stack tests check it.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.common.errors import ConfigError
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, Robot
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.spec import RobotSpec

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]

MODES = {
    # id: (driver arguments, spec fields)
    "native-discrete": ((), {"mode": "native", "command": "discrete"}),
    "native-velocity": ((), {"mode": "native", "command": "velocity"}),
    "ros2dds-compressed": (("--ros2", "--bridge", "ros2dds"),
                           {"mode": "ros2dds", "camera_type": "CompressedImage"}),
    "rmw_zenoh-raw": (("--ros2", "--bridge", "rmw_zenoh", "--image", "raw"),
                      {"mode": "rmw_zenoh", "camera_type": "Image"}),
}


def _expected(cfg, spec: RobotSpec) -> tuple[float, float]:
    """(metres per MoveAhead, radians per turn) the adapter commands in this mode."""
    rc = cfg.robot
    if spec.velocity:
        return rc.move_ahead_twist[0] * rc.move_ahead_twist[2], \
            rc.turn_left_twist[1] * rc.turn_left_twist[2]
    return rc.move_step, math.radians(rc.turn_deg)


@pytest.mark.parametrize("mode", list(MODES))
def test_adapter_drives_the_reference_driver(mode, fast_cfg, router, robot_key, start_driver):
    driver_args, fields = MODES[mode]
    start_driver(*driver_args)
    spec = RobotSpec.from_config(robot_key, fast_cfg.robot, connect=router, **fields)
    step, turn = _expected(fast_cfg, spec)
    with make_robot(spec, fast_cfg) as robot:
        assert isinstance(robot, Robot)  # the actor needs nothing but the protocol
        first = robot.observe()
        assert first.image.shape == (fast_cfg.sim.height, fast_cfg.sim.width, 3)
        assert first.image.dtype == np.uint8
        assert (first.pose.x, first.pose.y, first.pose.yaw) == (0.0, 0.0, 0.0)  # start frame

        left = robot.act(TURN_LEFT).observation
        assert not left.collided
        assert left.pose.yaw == pytest.approx(turn, abs=0.12 * turn)
        assert math.hypot(left.pose.x, left.pose.y) < 0.01          # turned in place
        assert not np.array_equal(left.image, first.image)           # the view rotated
        assert left.t > first.t

        back = robot.act(TURN_RIGHT).observation
        assert back.pose.yaw == pytest.approx(0.0, abs=0.25 * turn)

        # drive straight until a wall: every free move advances along the heading, the
        # blocked one is reported and leaves the pose where it was
        prev, moves, blocked = back, 0, None
        for _ in range(20):
            obs = robot.act(MOVE_AHEAD).observation
            adv = (obs.pose.x - prev.pose.x) * math.cos(prev.pose.yaw) \
                + (obs.pose.y - prev.pose.y) * math.sin(prev.pose.yaw)
            if obs.collided:
                blocked = (prev, obs)
                break
            assert adv >= fast_cfg.robot.min_move_fraction * step, (moves, adv)
            assert adv <= step * 1.1
            assert not np.array_equal(obs.image, prev.image)
            prev, moves = obs, moves + 1
        assert blocked is not None, "never reached a wall in 20 moves"
        assert moves >= 2
        before, after = blocked
        assert math.hypot(after.pose.x - before.pose.x, after.pose.y - before.pose.y) \
            < fast_cfg.robot.min_move_fraction * step
        # the collision flag holds for that step only
        unblocked = robot.act(TURN_LEFT).observation
        assert not unblocked.collided

        h = robot.health()
        assert h["ok"] and not h["estopped"] and h["watchdog_trips"] == 0
        assert h["blocked"] == 1 and h["actions"] == moves + 4
        assert not any(k.startswith(("camera_bad", "odom_bad", "odom_jump")) for k in h), h


def test_garbage_on_the_robot_topics_is_counted_and_survived(fast_cfg, router, robot_key,
                                                              start_driver):
    from dgmem.common.transport import open_client
    start_driver()
    spec = RobotSpec.from_config(robot_key, fast_cfg.robot, connect=router, mode="native")
    with make_robot(spec, fast_cfg) as robot, open_client(fast_cfg.transport, router) as s:
        robot.observe()
        s.put(f"{robot_key}/camera", b"\x93not a map")
        s.put(f"{robot_key}/odom", b"\xc1")
        obs = robot.act(TURN_LEFT).observation
        assert not obs.collided
        h = robot.health()
        assert h.get("camera_bad_msgpack", 0) >= 1 and h.get("odom_bad_msgpack", 0) >= 1, h
        assert h["ok"]


def test_a_second_actor_on_the_same_robot_is_refused(fast_cfg, router, robot_key, start_driver):
    start_driver()
    spec = RobotSpec.from_config(robot_key, fast_cfg.robot, connect=router, mode="native")
    with make_robot(spec, fast_cfg):
        with pytest.raises(ConfigError, match="already driven by another actor"):
            make_robot(spec, fast_cfg)
