"""Order and time of robot streams: duplicates, late messages, restarts, the robot's clock.

Camera and odometry are *state* streams: only the newest value matters. So a message that is
older than one already accepted is dropped as late (the newer state supersedes it), and an
exact repeat is dropped as a duplicate; both are counted. A sender that restarts its counter
would otherwise look late forever, so a jump back by more than ``restart_gap`` is taken as a
restart. Commands (the reference driver) use the same filter: a duplicated ``move_ahead``
must never move the robot twice.
"""

from __future__ import annotations

import statistics
from collections import deque

NEW, DUPLICATE, LATE, RESTART = "new", "duplicate", "late", "restart"


class SequenceFilter:
    """Classifies each message's order key (``seq``, or a stamp in ns; negative: unordered)."""

    def __init__(self, restart_gap: int, memory: int = 64) -> None:
        self.restart_gap = restart_gap
        self.last: int | None = None
        self._seen: deque[int] = deque(maxlen=memory)

    def admit(self, order: int) -> str:
        if order < 0:  # the sender does not order its messages (ROS 2 stamp left at zero)
            return NEW
        if order in self._seen:
            return DUPLICATE
        if self.last is not None and order < self.last:
            if self.last - order <= self.restart_gap:
                return LATE
            self.reset()
            verdict = RESTART
        else:
            verdict = NEW
        self.last = order
        self._seen.append(order)
        return verdict

    def reset(self) -> None:
        """Forget the stream (a new sender, e.g. a new actor's liveliness token)."""
        self.last = None
        self._seen.clear()


class ClockOffset:
    """The robot clock's offset from ours: the median of (receive time - stamp) over recent
    messages, so transport delay is included and a few odd stamps do not move it.

    ``observe`` returns False for a stamp further than ``bound`` from the estimate (a clock
    jump or a garbage stamp); it still enters the window, so a real clock step is followed
    after half a window. ``skewed`` says the offset itself exceeds ``bound`` (the robot's
    clock is not synchronised: docs/robots.md asks for chrony/NTP); stamps are then still
    re-based onto our clock through the estimate.
    """

    MIN_SAMPLES = 5

    def __init__(self, bound_s: float, window: int = 21) -> None:
        self.bound = bound_s
        self._offsets: deque[float] = deque(maxlen=window)
        self.offset: float | None = None

    def observe(self, t_robot: float, t_local: float) -> bool:
        if t_robot <= 0:  # unset stamp: nothing to learn, nothing to reject
            return True
        off = t_local - t_robot
        ok = self.offset is None or len(self._offsets) < self.MIN_SAMPLES \
            or abs(off - self.offset) <= self.bound
        self._offsets.append(off)
        if len(self._offsets) >= self.MIN_SAMPLES or self.offset is None:
            self.offset = statistics.median(self._offsets)
        return ok

    @property
    def skewed(self) -> bool:
        return self.offset is not None and len(self._offsets) >= self.MIN_SAMPLES \
            and abs(self.offset) > self.bound

    def to_local(self, t_robot: float, t_local: float) -> float:
        """A robot stamp on our clock; the receive time when there is no estimate yet."""
        if t_robot <= 0 or self.offset is None or len(self._offsets) < self.MIN_SAMPLES:
            return t_local
        return t_robot + self.offset
