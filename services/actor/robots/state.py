"""What the adapter believes about one robot, fed one decoded message at a time (pure).

Every message goes through the same gauntlet, and every refusal is logged (at the 1st, 10th,
100th ... occurrence, so a bad stream cannot flood the log) and counted in ``counters`` under
``<stream>_<reason>``, which ``health()`` reports:

    order (duplicate / late / restart) → clock (stamp outliers) → content (image decode and
    fit; odometry jump gate) → accepted: the watchdog is fed, the state updated.

Poses are re-based to the first accepted odometry, so the learning system sees a pose
relative to the start (paper §III-A); an odometry reset is re-based so the pose continues.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque

import numpy as np

from dgmem.common.config import RobotConfig
from dgmem.common.robot import Observation, Pose, wrap_angle
from dgmem.services.actor.robots import images
from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import CameraMsg, OdomMsg
from dgmem.services.actor.robots.ordering import (
    DUPLICATE,
    LATE,
    RESTART,
    ClockOffset,
    SequenceFilter,
)
from dgmem.services.actor.robots.safety import OdomGate, Watchdog

log = logging.getLogger("dgmem.robot")


class RobotState:
    """Latest image and pose of one robot, with its counters; not thread-safe (the adapter
    holds a lock around it)."""

    def __init__(self, rc: RobotConfig, width: int, height: int, ros2: bool,
                 name: str = "robot") -> None:
        self.rc, self.width, self.height, self.name = rc, width, height, name
        # a native seq counts messages; a ROS 2 "seq" is the header stamp in nanoseconds
        gap = int(rc.stamp_restart_gap_s * 1e9) if ros2 else rc.seq_restart_gap
        self.cam_order, self.odom_order = SequenceFilter(gap), SequenceFilter(gap)
        self.cam_clock = ClockOffset(rc.clock_skew_bound_s)
        self.odom_clock = ClockOffset(rc.clock_skew_bound_s)
        self.gate = OdomGate(rc.max_speed, rc.max_turn_rate, rc.odom_slack_m, rc.odom_slack_rad,
                             rc.odom_reset_after)
        self.watchdog = Watchdog(rc.watchdog_s)
        self.counters: Counter[str] = Counter()
        self.image: np.ndarray | None = None
        self.image_t = 0.0      #: capture time on our clock
        self.image_recv = 0.0   #: receive time
        self.odom: OdomMsg | None = None  #: last accepted, in the robot's odometry frame
        self.odom_recv = 0.0
        self.odom_log: deque[tuple[float, OdomMsg]] = deque(maxlen=512)
        self._origin: tuple[float, float, float, float] | None = None  # x, y, z, yaw
        self._skew_flagged = False
        self.estopped = False
        self.last_collided = False

    # -- counting ---------------------------------------------------------------------
    def count(self, name: str, detail: str = "") -> None:
        self.counters[name] += 1
        n = self.counters[name]
        if n == 1 or math.log10(n).is_integer():
            log.warning("%s: %s (x%d)%s", self.name, name, n, f": {detail}" if detail else "")

    def reject(self, stream: str, exc: BadRobotMessage) -> None:
        """A message of ``stream`` that could not be decoded at all."""
        self.count(f"{stream}_{exc.reason}", str(exc))

    def _order_and_clock(self, stream: str, order: SequenceFilter, clock: ClockOffset,
                         seq: int, t: float, recv: float) -> bool:
        verdict = order.admit(seq)
        if verdict in (DUPLICATE, LATE):
            self.count(f"{stream}_{verdict}", f"seq {seq} (last {order.last})")
            return False
        if verdict == RESTART:
            self.count(f"{stream}_restart", f"seq fell back to {seq}")
        if not clock.observe(t, recv):
            off = recv - t - (clock.offset or 0.0)  # observe() has set the offset by now
            self.count(f"{stream}_clock_jump", f"stamp {t:.3f} is {off:+.3f}"
                                               f" s off the robot clock's offset")
            return False
        if clock.skewed and not self._skew_flagged:
            self._skew_flagged = True
            self.count("clock_skewed", f"robot clock is {clock.offset:+.3f} s from ours "
                                       f"(bound {self.rc.clock_skew_bound_s} s); stamps re-based")
        elif self._skew_flagged and not (self.cam_clock.skewed or self.odom_clock.skewed):
            self._skew_flagged = False
        return True

    # -- streams ----------------------------------------------------------------------
    def on_camera(self, msg: CameraMsg, recv: float) -> bool:
        if not self._order_and_clock("camera", self.cam_order, self.cam_clock, msg.seq, msg.t,
                                     recv):
            return False
        try:
            img, notes = images.decode(msg, self.rc.max_image_side)
        except BadRobotMessage as exc:
            self.reject("camera", exc)
            return False
        for note in notes:
            self.count(f"camera_{note}", f"seq {msg.seq}")
        img, resized = images.fit(img, self.width, self.height)
        if resized:
            self.counters["camera_resized"] += 1  # expected for most cameras: counted, not logged
        self.image, self.image_recv = img, recv
        self.image_t = self.cam_clock.to_local(msg.t, recv)
        self.counters["camera_frames"] += 1
        self.watchdog.feed("camera", recv)
        return True

    def on_odom(self, msg: OdomMsg, recv: float) -> bool:
        if not self._order_and_clock("odom", self.odom_order, self.odom_clock, msg.seq, msg.t,
                                     recv):
            return False
        verdict = self.gate.check(msg, recv)
        if verdict == OdomGate.JUMP:
            last = self.odom
            self.count("odom_jump", f"({msg.x:.2f}, {msg.y:.2f}, {msg.yaw:.2f}) after "
                                    f"({last.x:.2f}, {last.y:.2f}, {last.yaw:.2f})" if last else "")
            return False
        if verdict == OdomGate.RESET:
            self.count("odom_reset", f"odometry re-initialised at ({msg.x:.2f}, {msg.y:.2f}); "
                                     f"pose re-based to continue")
            self._rebase(msg)
        if self._origin is None:
            self._origin = (msg.x, msg.y, msg.z, msg.yaw)
        self.odom, self.odom_recv = msg, recv
        self.odom_log.append((recv, msg))
        self.counters["odom_messages"] += 1
        self.watchdog.feed("odom", recv)
        return True

    def _rebase(self, new: OdomMsg) -> None:
        """Choose the origin so that ``new`` maps to the pose reported last."""
        if self._origin is None or self.odom is None:
            return
        p = self.pose()
        oyaw = wrap_angle(new.yaw - p.yaw)
        c, s = math.cos(oyaw), math.sin(oyaw)
        self._origin = (new.x - (c * p.x - s * p.y), new.y - (s * p.x + c * p.y), new.z - p.z,
                        oyaw)

    # -- what the actor sees ----------------------------------------------------------
    def pose(self) -> Pose:
        """The latest accepted odometry relative to the start (paper §III-A)."""
        if self.odom is None or self._origin is None:
            return Pose(0.0, 0.0, 0.0, 0.0)
        ox, oy, oz, oyaw = self._origin
        dx, dy = self.odom.x - ox, self.odom.y - oy
        c, s = math.cos(-oyaw), math.sin(-oyaw)
        return Pose(c * dx - s * dy, s * dx + c * dy, self.odom.z - oz,
                    wrap_angle(self.odom.yaw - oyaw))

    def has_data(self) -> bool:
        return self.image is not None and self.odom is not None

    def fresh(self, now: float) -> bool:
        """Both streams heard within the watchdog time (and the watchdog has seen it too)."""
        return self.has_data() and not self.watchdog.silent(now) and not self.watchdog.tripped

    def observation(self) -> Observation:
        assert self.image is not None, "observation() before the first image"
        return Observation(self.image, self.pose(), self.image_t, self.last_collided)

    def health(self, now: float) -> dict[str, object]:
        silent = self.watchdog.silent(now)
        return {"ok": self.fresh(now) and not self.estopped, "estopped": self.estopped,
                "watchdog_tripped": self.watchdog.tripped, "watchdog_trips": self.watchdog.trips,
                "silent": silent, "clock_skewed": self.cam_clock.skewed or self.odom_clock.skewed,
                "clock_offset_s": self.odom_clock.offset, **dict(self.counters)}
