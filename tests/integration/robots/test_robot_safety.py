"""Safety over real processes: watchdog, e-stop, and the actor going away.

Each test starts a long velocity command (0.3 m/s for 2 s) and interrupts it; the odometry
the driver publishes, recorded by a separate session, shows when the robot really stopped.
Driver and test run on one host, so the driver's odometry stamps share the test's clock.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dgmem.common.config import with_overrides
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT
from dgmem.services.actor.robots.errors import EStopped, RobotUnavailable
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.spec import RobotSpec
from tests.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]

LONG = {"move_ahead_twist": [0.3, 0.0, 2.0]}
LONG_S = 2.0
ROOT = Path(__file__).resolve().parents[3]
WIRES = {"native": ((), "native"), "ros2dds": (("--ros2", "--bridge", "ros2dds"), "ros2dds")}


def _act_in_background(robot, action: int) -> tuple[threading.Thread, dict]:
    out: dict = {}

    def go() -> None:
        try:
            out["result"] = robot.act(action)
        except Exception as exc:  # the test inspects what act() raised
            out["error"] = exc

    th = threading.Thread(target=go, daemon=True)
    th.start()
    return th, out


@pytest.mark.parametrize("wire", list(WIRES))
def test_watchdog_stops_the_robot_within_its_deadline_when_the_camera_stops(
        wire, fast_cfg, router, robot_key, start_driver, odom_tap):
    args, mode = WIRES[wire]
    cfg = with_overrides(fast_cfg, robot=LONG)
    driver = start_driver(*args, sets=LONG)
    odom_tap.ros2 = mode != "native"
    spec = RobotSpec.from_config(robot_key, cfg.robot, connect=router, mode=mode,
                                 command="velocity")
    with make_robot(spec, cfg) as robot:
        robot.observe()
        t_start = time.time()
        th, out = _act_in_background(robot, MOVE_AHEAD)
        odom_tap.wait_moving(0.1)
        t0 = time.time()
        driver.proc.send_signal(signal.SIGUSR1)  # the driver's camera falls silent
        th.join(5)
        stopped_at = odom_tap.wait_still()
        assert isinstance(out.get("error"), RobotUnavailable), out
        assert not isinstance(out["error"], EStopped)
        # stopped by the watchdog's deadline, long before the 2 s command would have ended
        assert stopped_at - t0 <= cfg.robot.watchdog_s + 0.2, (stopped_at - t0)
        assert stopped_at < t_start + LONG_S - 0.5
        h = robot.health()
        assert h["watchdog_trips"] == 1 and h["watchdog_tripped"] and not h["ok"]
        assert h["silent"] == ["camera"]
        with pytest.raises(RobotUnavailable):
            robot.act(TURN_LEFT)  # refuses to command motion while blind
        driver.proc.send_signal(signal.SIGUSR1)  # camera back
        assert robot.wait_ready(3.0)
        assert not robot.act(TURN_LEFT).observation.collided


@pytest.mark.parametrize("wire", list(WIRES))
def test_estop_halts_motion_within_one_command_period(wire, fast_cfg, router, robot_key,
                                                     start_driver, odom_tap):
    args, mode = WIRES[wire]
    cfg = with_overrides(fast_cfg, robot=LONG)
    driver = start_driver(*args, sets=LONG)
    odom_tap.ros2 = mode != "native"
    spec = RobotSpec.from_config(robot_key, cfg.robot, connect=router, mode=mode,
                                 command="velocity")
    period = 1.0 / cfg.robot.cmd_rate_hz
    with make_robot(spec, cfg) as robot:
        robot.observe()
        th, out = _act_in_background(robot, MOVE_AHEAD)
        odom_tap.wait_moving(0.1)
        t0 = time.time()
        odom_tap.session.put(spec.keys().estop, b"")  # "any message halts all motion at once"
        th.join(5)
        stopped_at = odom_tap.wait_still()
        assert isinstance(out.get("error"), EStopped), out
        assert stopped_at - t0 <= period, (stopped_at - t0, period)
        wait_until(lambda: "E-STOP" in driver.output(), 2.0, "the driver to report the e-stop")
        # latched on both sides: the adapter refuses at once, the driver ignores motion
        t = time.time()
        with pytest.raises(EStopped):
            robot.act(MOVE_AHEAD)
        assert time.time() - t < 0.1
        assert robot.health()["estopped"]
        robot.clear_estop()
        assert robot.wait_ready(3.0)
        obs = robot.act(TURN_LEFT).observation
        # the adapter confirms a turn once odometry shows robot.min_turn_fraction of it (a
        # loaded machine's driver may not finish the whole 30 degrees in its time slice)
        want = cfg.robot.min_turn_fraction * math.radians(cfg.robot.turn_deg)
        assert not obs.collided and abs(obs.pose.yaw) >= want, (obs.pose.yaw, want)


def test_the_driver_halts_when_the_actor_goes_away(fast_robot, router, robot_key, start_driver,
                                                  odom_tap):
    """SIGKILL of the actor process mid-motion: no stop is ever sent; the vanishing
    liveliness token must halt the robot."""
    driver = start_driver(sets=LONG)
    robot_cfg = {**fast_robot, **LONG}
    script = (
        "from dgmem.common.config import load_config, with_overrides\n"
        "from dgmem.services.actor.robots.factory import make_robot\n"
        f"cfg = with_overrides(load_config(), robot={robot_cfg!r})\n"
        f"r = make_robot({robot_key + ',command=velocity,connect=' + router!r}, cfg)\n"
        "r.observe()\n"
        "print('moving', flush=True)\n"
        "r.act(0)\n")
    actor = subprocess.Popen([sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        assert actor.stdout is not None
        seen = []
        for line in actor.stdout:  # logging may print before our marker
            seen.append(line)
            if "moving" in line:
                break
        assert seen and "moving" in seen[-1], "".join(seen)
        odom_tap.wait_moving(0.1)
        t0 = time.time()
        actor.kill()
        actor.wait(5)
        stopped_at = odom_tap.wait_still()
        assert stopped_at - t0 <= 0.25, (stopped_at - t0)
        wait_until(lambda: "actor gone: halted" in driver.output(), 2.0,
                   "the driver to report the halt")
    finally:
        if actor.poll() is None:
            actor.kill()
            actor.wait(5)
