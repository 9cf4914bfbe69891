"""The safety layer's pure parts; docs/robots.md, Safety.

- :class:`Watchdog`: camera and odometry must keep coming; when either is silent for
  ``robot.watchdog_s`` (default 1 s) the adapter commands zero motion and refuses to act.
- :class:`RateLimiter`: at most ``robot.max_cmd_rate_hz`` motion commands a second.
- :class:`OdomGate`: odometry that moved faster than the robot physically can is a jump and
  is rejected; a run of mutually consistent jumps is a reset of the robot's odometry.
- :class:`MotionMonitor`: a discrete action waits for odometry to confirm it; a robot that
  did not move (enough) is reported blocked, the protocol's collision flag.

Nothing here touches the network or the clock: callers pass ``now``.
"""

from __future__ import annotations

import math

from dgmem.common.robot import wrap_angle
from dgmem.services.actor.robots.messages import OdomMsg

TRIP, RECOVER = "trip", "recover"


class Watchdog:
    """Freshness of the observation streams. Armed once every stream has been heard."""

    def __init__(self, timeout_s: float, streams: tuple[str, ...] = ("camera", "odom")) -> None:
        self.timeout = timeout_s
        self.last: dict[str, float | None] = {s: None for s in streams}
        self.tripped = False
        self.trips = 0

    def feed(self, stream: str, now: float) -> None:
        self.last[stream] = now

    @property
    def armed(self) -> bool:
        return all(v is not None for v in self.last.values())

    def silent(self, now: float) -> list[str]:
        """Streams never heard, or silent for longer than the timeout."""
        return [s for s, t in self.last.items() if t is None or now - t > self.timeout]

    def check(self, now: float) -> str | None:
        """TRIP once when an armed stream falls silent, RECOVER once when all are back."""
        silent = self.silent(now)
        if silent and self.armed and not self.tripped:
            self.tripped = True
            self.trips += 1
            return TRIP
        if not silent and self.tripped:
            self.tripped = False
            return RECOVER
        return None


class RateLimiter:
    """A minimum interval between motion commands."""

    def __init__(self, max_hz: float) -> None:
        self.period = 1.0 / max_hz
        self.last = -math.inf

    def wait(self, now: float) -> float:
        """Seconds to wait before the next command may go."""
        return max(0.0, self.last + self.period - now)

    def mark(self, now: float) -> None:
        self.last = now


class OdomGate:
    """Rejects odometry that jumps beyond a physical bound (docs/robots.md, Bad input).

    Between two messages ``dt`` apart (robot stamps; receive times if stamps do not advance)
    the robot can travel at most ``max_speed * dt + slack_m`` and turn at most
    ``max_turn_rate * dt + slack_rad``. ``reset_after`` consecutive rejected messages that
    are consistent *with each other* are a re-initialised odometry (e.g. a driver restart):
    the newest is accepted and the caller re-bases its frame (``RESET``).
    """

    OK, JUMP, RESET = "ok", "jump", "reset"

    def __init__(self, max_speed: float, max_turn_rate: float, slack_m: float,
                 slack_rad: float, reset_after: int) -> None:
        self.max_speed, self.max_turn_rate = max_speed, max_turn_rate
        self.slack_m, self.slack_rad = slack_m, slack_rad
        self.reset_after = reset_after
        self.last: tuple[OdomMsg, float] | None = None
        self._jumped: list[tuple[OdomMsg, float]] = []

    def _within(self, a: tuple[OdomMsg, float], b: tuple[OdomMsg, float]) -> bool:
        (ma, ra), (mb, rb) = a, b
        dt = mb.t - ma.t if ma.t > 0 and mb.t > ma.t else max(0.0, rb - ra)
        dist = math.dist((ma.x, ma.y, ma.z), (mb.x, mb.y, mb.z))
        turn = abs(wrap_angle(mb.yaw - ma.yaw))
        return dist <= self.max_speed * dt + self.slack_m \
            and turn <= self.max_turn_rate * dt + self.slack_rad

    def check(self, m: OdomMsg, recv: float) -> str:
        cur = (m, recv)
        if self.last is None or self._within(self.last, cur):
            self.last = cur
            self._jumped.clear()
            return self.OK
        if self._jumped and not self._within(self._jumped[-1], cur):
            self._jumped.clear()
        self._jumped.append(cur)
        if len(self._jumped) >= self.reset_after:
            self.last = cur
            self._jumped.clear()
            return self.RESET
        return self.JUMP


class MotionMonitor:
    """Follows odometry after one command: did it move, has it stopped, how far did it get.

    ``forward`` (m) and ``turn`` (rad) are what the command should achieve. Progress is the
    displacement along the start heading over ``forward`` for a move, the signed rotation
    over ``turn`` for a turn. Motion has *settled* when the pose has stayed within
    ``eps_m``/``eps_rad`` of where it last changed for ``settle_s``, over two or more
    messages (silence alone is not standing still: the watchdog handles silence).
    """

    def __init__(self, start: OdomMsg, forward: float, turn: float, eps_m: float,
                 eps_rad: float, settle_s: float) -> None:
        self.start = start
        self.forward, self.turn = forward, turn
        self.eps_m, self.eps_rad, self.settle_s = eps_m, eps_rad, settle_s
        self.anchor = start
        self.moved = False
        self.last_change: float | None = None
        self.samples_since_change = 0
        self.latest = start
        self.rotated = 0.0  # summed step by step, so turns beyond pi are measured right

    def _differs(self, a: OdomMsg, b: OdomMsg) -> bool:
        return math.hypot(b.x - a.x, b.y - a.y) > self.eps_m \
            or abs(wrap_angle(b.yaw - a.yaw)) > self.eps_rad

    def update(self, m: OdomMsg, now: float) -> None:
        self.rotated += wrap_angle(m.yaw - self.latest.yaw)
        self.latest = m
        if self._differs(self.anchor, m):
            self.anchor = m
            self.moved = True
            self.last_change = now
            self.samples_since_change = 0
        else:
            self.samples_since_change += 1

    def settled(self, now: float) -> bool:
        return self.moved and self.last_change is not None \
            and now - self.last_change >= self.settle_s and self.samples_since_change >= 2

    def progress(self) -> float:
        """Fraction of the commanded motion achieved (1.0 = all of it)."""
        s, m = self.start, self.latest
        if self.forward:
            along = (m.x - s.x) * math.cos(s.yaw) + (m.y - s.y) * math.sin(s.yaw)
            return along / self.forward
        if self.turn:
            return self.rotated / self.turn
        return 1.0
