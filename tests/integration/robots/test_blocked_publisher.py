"""A motion command whose put blocks (a congested link) must not hold up the watchdog or an
e-stop: the adapter once published motion while holding the lock its pump thread
needs, and the same send lock as the stop, so a blocked publisher stalled both for as long
as the put blocked (up to 5 s, as measured then)."""

from __future__ import annotations

import threading
import time

import pytest

from dgmem.common.config import with_overrides
from dgmem.common.robot import MOVE_AHEAD
from dgmem.services.actor.robots.errors import EStopped
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.spec import RobotSpec
from tests.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]


class _BlockingPublisher:
    """The motion publisher with a put that blocks until released (at most 5 s)."""

    def __init__(self, real) -> None:  # noqa: ANN001 - a zenoh.Publisher
        self.real = real
        self.release = threading.Event()
        self.blocked = threading.Event()

    def put(self, payload, **kw) -> None:  # noqa: ANN001
        self.blocked.set()
        self.release.wait(5.0)
        self.real.put(payload, **kw)

    def undeclare(self) -> None:
        self.real.undeclare()


def test_an_estop_is_obeyed_and_sent_while_a_motion_put_is_blocked(fast_cfg, router, robot_key,
                                                                  start_driver, odom_tap):
    cfg = with_overrides(fast_cfg, robot={"move_ahead_twist": [0.3, 0.0, 2.0]})
    start_driver(sets={"move_ahead_twist": [0.3, 0.0, 2.0]})
    spec = RobotSpec.from_config(robot_key, cfg.robot, connect=router, mode="native",
                                 command="velocity")
    with make_robot(spec, cfg) as robot:
        robot.observe()
        blocking = _BlockingPublisher(robot._pub)
        robot._pub = blocking
        out: dict = {}

        def go() -> None:
            try:
                out["result"] = robot.act(MOVE_AHEAD)
            except Exception as exc:  # noqa: BLE001 - inspected below
                out["error"] = exc
        th = threading.Thread(target=go, daemon=True)
        th.start()
        assert blocking.blocked.wait(5.0)               # act() is inside the motion put
        t0 = time.time()
        odom_tap.session.put(spec.keys().estop, b"")
        # the pump thread latches the e-stop and sends its stop while the put still blocks
        wait_until(lambda: robot.health().get("stops_estop", 0) >= 1,
                   cfg.robot.watchdog_s, "the e-stop's stop to go out")
        assert time.time() - t0 <= cfg.robot.watchdog_s
        assert robot.health()["estopped"] and not blocking.release.is_set()
        blocking.release.set()
        th.join(5)
        assert isinstance(out.get("error"), EStopped), out
