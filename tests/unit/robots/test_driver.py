"""The reference driver's robot on a real pybullet scene, without any network."""

from __future__ import annotations

import math

import pytest

from dgmem.common.config import with_overrides
from dgmem.services.actor.robots.driver import DriverCore
from dgmem.services.actor.robots.kinematics import step, sweep_clear
from dgmem.services.actor.sim.world import make_robot


@pytest.fixture
def core(cfg):
    rc = with_overrides(cfg, robot={"driver_action_s": 0.2}).robot
    robot = make_robot(cfg.sim)
    try:
        yield DriverCore(robot, rc, cfg.sim.move_step, math.radians(cfg.sim.turn_deg))
    finally:
        robot.close()


def run(core, seconds: float, t0: float = 0.0, dt: float = 0.02) -> float:
    t = t0
    for _ in range(round(seconds / dt)):
        t += dt
        core.tick(t, dt)
    return t


def to_wall(core) -> float:
    """Distance ahead to the first contact, in 1 cm steps."""
    r = core.robot
    d = 0.0
    while sweep_clear(r.collides, r.x, r.y, r.yaw, d + 0.01, r.radius):
        d += 0.01
    return d


def test_discrete_actions_take_time_and_land_exactly(core):
    r = core.robot
    x0, y0, yaw0 = r.x, r.y, r.yaw
    core.action("move_ahead", 0.0)
    run(core, 0.1)
    assert 0.05 < math.hypot(r.x - x0, r.y - y0) < 0.2      # under way, not teleported
    core.action("turn_left", 0.1)                           # busy: refused
    assert core.counters["cmd_refused_busy"] == 1
    run(core, 0.2, 0.1)
    assert math.hypot(r.x - x0, r.y - y0) == pytest.approx(0.25)
    assert core.motion is None and core.odom_pose().x == pytest.approx(0.25)
    core.action("turn_right", 1.0)
    run(core, 0.3, 1.0)
    assert math.remainder(r.yaw - yaw0, 2 * math.pi) == pytest.approx(-math.radians(30))


def test_a_blocked_discrete_move_does_not_start(core):
    r = core.robot
    d = to_wall(core)
    r.x += math.cos(r.yaw) * (d - 0.1)   # 10 cm from the wall: a 25 cm move cannot happen
    r.y += math.sin(r.yaw) * (d - 0.1)
    x, y = r.x, r.y
    core.action("move_ahead", 0.0)
    run(core, 0.5)
    assert (r.x, r.y) == (x, y) and core.counters["blocked"] == 1


def test_velocity_stops_at_contact_and_never_enters_an_obstacle(core):
    r = core.robot
    core.velocity(1.0, 0.0, 2.0, 0.0)
    t = run(core, 2.5)
    assert core.motion is None and core.counters["blocked"] >= 1
    assert not r.collides(r.x, r.y) and to_wall(core) < 0.05
    core.velocity(0.0, 1.0, 0.5, t)
    yaw = r.yaw
    run(core, 0.6, t)
    assert abs(math.remainder(r.yaw - yaw - 0.5, 2 * math.pi)) < 1e-9  # exact duration


def test_commands_are_clamped_to_the_physical_bounds(core):
    core.velocity(50.0, -50.0, 99.0, 0.0)
    assert core.velocity_now == (core.rc.max_speed, -core.rc.max_turn_rate)
    assert core.motion.end == core.rc.max_cmd_duration_s
    assert core.counters["cmd_clamped"] == 2


def test_estop_halts_at_once_and_latches_until_released(core):
    r = core.robot
    core.velocity(0.0, 1.0, 1.0, 0.0)
    run(core, 0.1)
    core.estop()
    yaw = r.yaw
    core.velocity(0.0, 1.0, 1.0, 0.2)
    core.action("turn_left", 0.2)
    core.twist(0.0, 1.0, 0.2)
    run(core, 0.5, 0.2)
    assert r.yaw == yaw and core.counters["cmd_refused_estop"] == 3
    core.release()
    core.action("turn_left", 1.0)
    run(core, 0.3, 1.0)
    assert r.yaw != yaw


def test_a_ros_twist_lapses_unless_renewed(core):
    r = core.robot
    yaw0 = r.yaw
    core.twist(0.0, 1.0, 0.0)
    t = run(core, 1.0)              # timeout 0.5 s: the robot stopped by itself
    assert core.motion is None
    assert math.remainder(r.yaw - yaw0, 2 * math.pi) == pytest.approx(0.5)
    yaw0 = r.yaw
    for _ in range(10):             # renewed at 10 Hz: keeps turning, without losing time
        core.twist(0.0, 1.0, t)
        t = run(core, 0.1, t)
    assert abs(math.remainder(r.yaw - yaw0, 2 * math.pi)) == pytest.approx(1.0, abs=1e-6)
    core.twist(0.0, 0.0, t)         # a zero twist stops at once
    assert core.motion is None


def test_kinematic_step_refuses_a_translation_into_a_wall_but_still_turns():
    def wall(x, y):
        return x > 1.0
    assert step(wall, 0.0, 0.0, 0.0, 0.5, 0.3, 0.18) == (0.5, 0.0, 0.3, 0.5, False)
    x, y, yaw, travelled, blocked = step(wall, 0.9, 0.0, 0.0, 0.5, 0.3, 0.18)
    assert (x, y, travelled, blocked) == (0.9, 0.0, 0.0, True) and yaw == 0.3
    # a thin wall between start and end is not jumped over
    assert not sweep_clear(lambda x, y: 0.49 < x < 0.51, 0.0, 0.0, 0.0, 1.0, 0.18)
