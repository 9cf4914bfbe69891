"""[robot] range checks: every violation is reported, each naming its field."""

from __future__ import annotations

import pytest

from dgmem.common.config import load_config
from dgmem.common.errors import ConfigError


def test_defaults_are_the_documented_safety_values(cfg):
    r = cfg.robot
    assert r.watchdog_s == 1.0                          # docs/robots.md: default 1 s
    assert (r.move_step, r.turn_deg) == (0.25, 30.0)    # paper §III-A
    assert r.move_ahead_twist[0] * r.move_ahead_twist[2] == pytest.approx(0.25)
    assert r.turn_left_twist[1] * r.turn_left_twist[2] == pytest.approx(0.5235988)


@pytest.mark.parametrize("override,needle", [
    ("robot.mode='ros1'", "robot.mode must be one of"),
    ("robot.watchdog_s=0", "robot.watchdog_s must be > 0"),
    ("robot.watchdog_s=0.1", "must exceed robot.settle_s"),
    ("robot.min_move_fraction=1.5", "robot.min_move_fraction must be in (0, 1]"),
    ("robot.cmd_rate_hz=50.0", "must not exceed robot.max_cmd_rate_hz"),
    ("robot.cmd_rate_hz=1.0", "re-send a twist within robot.driver_cmd_timeout_s"),
    ("robot.move_ahead_twist=[0.25, 0.0]", "robot.move_ahead_twist must be [linear"),
    ("robot.move_ahead_twist=[0.25, 0.0, 5.0]", "duration <= robot.max_cmd_duration_s"),
    ("robot.move_ahead_twist=[2.0, 0.0, 1.0]", "exceeds robot.max_speed"),
    ("robot.move_ahead_twist=[-0.2, 0.0, 1.0]", "must drive forward"),
    ("robot.turn_left_twist=[0.0, -0.5, 1.0]", "must turn counter-clockwise"),
    ("robot.turn_right_twist=[0.0, 0.5, 1.0]", "must turn clockwise"),
    ("robot.image_width=4", "robot.image_width must be 0"),
    ("robot.ros2_odom_topic='/'", "robot.ros2_odom_topic must be a ROS topic"),
    ("robot.ros2_cmd_topic='/cmd/*'", "robot.ros2_cmd_topic must be a ROS topic"),
    ("robot.rmw_zenoh_type_hash='md5'", "robot.rmw_zenoh_type_hash must be one of"),
    ("robot.odom_reset_after=0", "robot.odom_reset_after must be >= 1"),
])
def test_robot_range_checks(override, needle):
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=[override])
    assert needle in str(exc.value)
