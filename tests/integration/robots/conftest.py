"""Real processes on loopback: a router per test, the reference driver as a subprocess.

Every process and session started here is cleaned up in ``finally`` blocks, even when a test
fails halfway.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from dgmem.common.config import Config, load_config, with_overrides
from dgmem.common.transport import free_port, open_client, router_config
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[3]
_keys = itertools.count()

#: faster than the defaults so the whole tier stays quick; safety semantics unchanged
FAST_ROBOT = {"move_ahead_twist": [0.5, 0.0, 0.5], "turn_left_twist": [0.0, 1.0471976, 0.5],
              "turn_right_twist": [0.0, -1.0471976, 0.5], "confirm_timeout_s": 0.4,
              "watchdog_s": 0.5, "startup_timeout_s": 20.0}


@pytest.fixture(scope="session")
def fast_robot() -> dict:
    """The [robot] overrides every test here runs with (adapter and driver alike)."""
    return dict(FAST_ROBOT)


@pytest.fixture(scope="session")
def fast_cfg() -> Config:
    return with_overrides(load_config(), robot=FAST_ROBOT)


def driver_sets(extra: dict | None = None) -> list[str]:
    """``--set`` arguments giving the driver the same [robot] section as the test's adapter."""
    out = []
    for k, v in {**FAST_ROBOT, **(extra or {})}.items():
        out += ["--set", f"robot.{k}={v}"]
    return out


@pytest.fixture
def router(fast_cfg: Config) -> Iterator[str]:
    """A Zenoh router of our own on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(fast_cfg.transport, endpoint)):
        yield endpoint


@pytest.fixture
def robot_key() -> str:
    return f"test/r{os.getpid()}_{next(_keys)}"


class Driver:
    """``python -m dgmem.ops.robot_sim`` as a subprocess, with its output collected."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "dgmem.ops.robot_sim", *args], cwd=ROOT,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if "robot_sim: ready" in line:
                self._ready.set()

    def wait_ready(self, timeout: float = 30.0) -> None:
        if not self._ready.wait(timeout):
            raise AssertionError(f"driver not ready in {timeout} s: {self.output()}")

    def output(self) -> str:
        return "\n".join(self.lines)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._reader.join(5)


@pytest.fixture
def start_driver(router: str, robot_key: str):
    """``start_driver(*extra_args)`` starts a driver on the test's router and robot key."""
    drivers: list[Driver] = []

    def start(*extra: str, sets: dict | None = None) -> Driver:
        d = Driver(["--robot-key", robot_key, "--connect", router, *driver_sets(sets), *extra])
        drivers.append(d)
        d.wait_ready()
        return d

    try:
        yield start
    finally:
        for d in drivers:
            d.stop()


class OdomTap:
    """A test-side session recording every odometry message of a robot with its receive
    time, to see from outside when the robot moved. Native and zenoh-bridge-ros2dds robots
    (namespace = key) both publish odometry on ``KEY/odom``; ``ros2`` picks the decoder."""

    def __init__(self, cfg: Config, endpoint: str, key: str) -> None:
        from dgmem.services.actor.robots.messages import OdomMsg
        from dgmem.services.actor.robots.ros2 import decode_odometry
        self.ros2 = False
        self._decoders = {False: OdomMsg.decode, True: decode_odometry}
        self.session = open_client(cfg.transport, endpoint)
        self.sub = self.session.declare_subscriber(f"{key}/odom", zenoh.handlers.FifoChannel(4096))
        self.samples: list[tuple[float, object]] = []

    def poll(self) -> list[tuple[float, object]]:
        while (s := self.sub.try_recv()) is not None:
            self.samples.append((time.time(), self._decoders[self.ros2](s.payload.to_bytes())))
        return self.samples

    def travelled(self) -> float:
        samples = self.poll()
        a, b = samples[0][1], samples[-1][1]
        return math.hypot(b.x - a.x, b.y - a.y)

    def last_change(self, eps: float = 1e-6) -> float:
        """Robot time (odom ``t``) of the last message whose pose differed from the one before."""
        samples = self.poll()
        last = samples[0][1].t
        for (_, a), (_, b) in zip(samples, samples[1:]):
            if abs(b.x - a.x) + abs(b.y - a.y) + abs(b.yaw - a.yaw) > eps:
                last = b.t
        return last

    def wait_moving(self, distance: float = 0.1, timeout: float = 5.0) -> None:
        """Until the odometry has covered ``distance`` metres (the robot is really moving)."""
        wait_until(lambda: len(self.poll()) >= 2 and self.travelled() > distance, timeout,
                   f"the robot to move {distance} m")

    def wait_still(self, settle: float = 0.3, timeout: float = 5.0) -> float:
        """:meth:`last_change` once the odometry has shown the robot still for ``settle``
        seconds (robot time) after it: the moment it stopped, with the evidence that it did."""
        def still() -> tuple[float] | None:
            samples = self.poll()
            if len(samples) < 2:
                return None
            last = self.last_change()
            return (last,) if samples[-1][1].t - last >= settle else None
        return wait_until(still, timeout, f"the robot to stand still for {settle} s")[0]

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


@pytest.fixture
def odom_tap(fast_cfg: Config, router: str, robot_key: str):
    tap = OdomTap(fast_cfg, router, robot_key)
    try:
        yield tap
    finally:
        tap.close()
