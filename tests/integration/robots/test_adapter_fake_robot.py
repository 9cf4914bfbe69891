"""The adapter against a scripted robot in the test process (real Zenoh, no pybullet): the
safety paths that need exact control of what the robot says."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest
import zenoh

from dgmem.common.config import with_overrides
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT
from dgmem.common.transport import open_client
from dgmem.services.actor.robots.errors import EStopped, RobotUnavailable
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.messages import CameraMsg, OdomMsg, decode_cmd
from dgmem.services.actor.robots.spec import RobotSpec
from tests.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


class FakeRobot:
    """Publishes a constant image and a settable pose at 20 Hz; records the commands."""

    def __init__(self, cfg, endpoint: str, key: str) -> None:
        self.key = key
        self.session = open_client(cfg.transport, endpoint)
        self.cmd_sub = self.session.declare_subscriber(f"{key}/cmd",
                                                       zenoh.handlers.FifoChannel(256))
        self.estop_sub = self.session.declare_subscriber(f"{key}/estop",
                                                         zenoh.handlers.FifoChannel(16))
        ok, buf = cv2.imencode(".jpg", np.full((48, 64, 3), 90, np.uint8))
        self.jpeg = buf.tobytes()
        self.x = 0.0
        self.camera_on = self.odom_on = True
        self.clock_offset = 0.0
        self.cmds: list[tuple[float, object]] = []
        self.estops = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.is_set():
            now = time.time()
            while (s := self.cmd_sub.try_recv()) is not None:
                self.cmds.append((now, decode_cmd(s.payload.to_bytes())))
            while self.estop_sub.try_recv() is not None:
                self.estops += 1
            seq += 1
            t = now + self.clock_offset
            if self.odom_on:
                self.session.put(f"{self.key}/odom", OdomMsg(seq, t, self.x, 0, 0, 0).encode())
            if self.camera_on:
                self.session.put(f"{self.key}/camera",
                                 CameraMsg(seq, t, "jpeg", 64, 48, self.jpeg).encode())
            time.sleep(0.05)

    def actions(self) -> list[str]:
        return [getattr(c, "action", "velocity") for _, c in self.cmds]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.session.close()


@pytest.fixture
def fake(fast_cfg, router, robot_key):
    f = FakeRobot(fast_cfg, router, robot_key)
    try:
        yield f
    finally:
        f.close()


def adapter(cfg, router, key, **robot):
    cfg = with_overrides(cfg, robot=robot) if robot else cfg
    return make_robot(RobotSpec.from_config(key, cfg.robot, connect=router, mode="native",
                                            command="discrete"), cfg)


def health_if(robot, flag: str) -> dict | None:
    """The robot's health report when ``flag`` is set in it, else None (for wait_until)."""
    h = robot.health()
    return h if h[flag] else None


def test_a_robot_that_does_not_move_is_blocked_and_told_to_stop(fast_cfg, router, robot_key,
                                                                fake):
    with adapter(fast_cfg, router, robot_key) as robot:
        first = robot.observe()
        assert first.image.shape == (64, 64, 3)  # 64x48 from the robot, fitted to [sim]
        t = time.time()
        obs = robot.act(MOVE_AHEAD).observation
        took = time.time() - t
        assert obs.collided and obs.pose == first.pose
        assert fast_cfg.robot.confirm_timeout_s <= took < fast_cfg.robot.confirm_timeout_s + 0.5
        wait_until(lambda: len(fake.cmds) >= 2, 2.0, "two commands at the robot")
        assert fake.actions() == ["move_ahead", "stop"]
        h = robot.health()
        assert h["blocked"] == 1 and h["camera_resized"] >= 1


def test_commands_respect_the_maximum_rate(fast_cfg, router, robot_key, fake):
    with adapter(fast_cfg, router, robot_key, max_cmd_rate_hz=2.0, cmd_rate_hz=2.0,
                 driver_cmd_timeout_s=1.0, confirm_timeout_s=0.1) as robot:
        robot.observe()
        for _ in range(3):
            robot.act(TURN_LEFT)  # blocked at once: without the limit these go out at ~4 Hz

        def turns() -> list[float]:  # the adapter's send times
            return [c.t for _, c in fake.cmds if c.action != "stop"]
        wait_until(lambda: len(turns()) >= 3, 2.0, "three turns at the robot")
        sent = turns()
        assert len(sent) == 3
        assert min(b - a for a, b in zip(sent, sent[1:])) >= 0.5


def test_silent_odometry_stops_acting(fast_cfg, router, robot_key, fake):
    with adapter(fast_cfg, router, robot_key) as robot:
        robot.observe()
        fake.odom_on = False
        h = wait_until(lambda: health_if(robot, "watchdog_tripped"),
                       fast_cfg.robot.watchdog_s + 1.0, "the watchdog to trip")
        assert h["silent"] == ["odom"] and not h["ok"]
        n = len(fake.cmds)
        with pytest.raises(RobotUnavailable, match="odom"):
            robot.act(MOVE_AHEAD)
        assert all(getattr(c, "action", None) == "stop" for _, c in fake.cmds[n:])
        wait_until(lambda: "stop" in fake.actions(), 2.0,
                   "the watchdog's zero-motion command at the robot")
        fake.odom_on = True
        assert robot.wait_ready(2.0)


def test_no_robot_at_all_is_a_clear_error(fast_cfg, router, robot_key):
    with adapter(fast_cfg, router, robot_key + "_absent", startup_timeout_s=0.5) as robot:
        with pytest.raises(RobotUnavailable, match="no camera, odom within 0.5 s"):
            robot.observe()
        assert not robot.wait_ready(0.2)


def test_a_skewed_robot_clock_is_flagged_and_rebased(fast_cfg, router, robot_key, fake):
    fake.clock_offset = 30.0  # the robot's clock is 30 s fast
    with adapter(fast_cfg, router, robot_key) as robot:
        robot.observe()
        h = wait_until(lambda: health_if(robot, "clock_skewed"), 5.0,
                       "enough messages for the clock estimate")
        assert h["clock_offset_s"] == pytest.approx(-30.0, abs=0.2)
        obs = robot.observe()
        assert abs(obs.t - time.time()) < 1.0  # the observation is on our clock


def test_estop_from_the_adapter_reaches_the_robot_and_latches(fast_cfg, router, robot_key, fake):
    with adapter(fast_cfg, router, robot_key) as robot:
        robot.observe()
        robot.estop()
        wait_until(lambda: fake.estops >= 1 and "stop" in fake.actions(), 2.0,
                   "the e-stop and a stop command at the robot")
        assert fake.estops == 1
        with pytest.raises(EStopped):
            robot.act(TURN_LEFT)
        assert not robot.wait_ready(0.2)
        robot.clear_estop()
        assert robot.wait_ready(1.0)
        assert robot.act(TURN_LEFT).observation.collided  # the fake never turns
