"""Restart policy: a child that exits is restarted after an exponential back-off (1, 2, 4, ...
s, at most 30 s); more than 5 exits within two minutes and the supervisor gives up and stops
the stack (:class:`StackFailed`, exit 1).

:class:`RestartPolicy` is the pure rule (failure times in, a delay or "give up" out);
:class:`Restarter` applies it to the children once per supervisor tick."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from dgmem.common.errors import RuntimeFailure, StackError
from dgmem.ops.supervisor.children import Child

log = logging.getLogger("dgmem.up")


class StackFailed(StackError, RuntimeFailure):
    """A child kept crashing; the stack was stopped (its summary is still written)."""


@dataclass(frozen=True)
class RestartPolicy:
    """When to restart a child that exited, and when to stop trying."""

    max_failures: int = 5
    """Give up when a child has exited more often than this within :attr:`window_s`."""
    window_s: float = 120.0
    """Exits older than this no longer count (two minutes)."""
    base_delay_s: float = 1.0
    """The first restart's delay; each further exit in the window doubles it."""
    max_delay_s: float = 30.0

    def record(self, failures: Sequence[float], now: float) -> list[float]:
        """The exit times that still count, with one more exit at ``now``."""
        return [t for t in failures if now - t < self.window_s] + [now]

    def delay(self, failures: Sequence[float]) -> float | None:
        """Seconds to wait before the next start given the recent exits (as returned by
        :meth:`record`), or None to give up."""
        if len(failures) > self.max_failures:
            return None
        return min(self.max_delay_s, self.base_delay_s * 2.0 ** (len(failures) - 1))


class Restarter:
    """Notices exited children, schedules their restarts, starts them when due, and counts
    every restart (the status line's and summary's ``restarts``). With a
    ``heartbeat_deadline_s`` (``stack.heartbeat_deadline_s``), a child that is alive but whose
    heartbeat is older than that is stuck: it is killed (SIGKILL; counted in ``stuck``), and
    its exit is then restarted like any other (so a child stuck again and again still
    reaches the give-up rule)."""

    def __init__(self, policy: RestartPolicy | None = None,
                 heartbeat_deadline_s: float = 0.0) -> None:
        self.policy = policy or RestartPolicy()
        self.restarts = 0
        self.stuck = 0
        self.deadline_s = float(heartbeat_deadline_s)

    def _kill_if_stuck(self, k: Child, now: float) -> None:
        if self.deadline_s <= 0 or k.done:
            return
        age = k.heartbeat_age(now)
        if age is None or age <= self.deadline_s:
            return
        assert k.proc is not None
        log.warning("%s is stuck: no heartbeat for %.0f s (stack.heartbeat_deadline_s = %g); "
                    "killing it to restart it", k.name, age, self.deadline_s)
        k.proc.kill()
        try:
            k.proc.wait(5)
        except Exception:  # noqa: BLE001 - noticed as exited on a later tick either way
            pass
        k.stuck_kills += 1
        self.stuck += 1

    def tend(self, kids: Iterable[Child], now: float) -> str | None:
        """One pass over ``kids`` at time ``now``. Returns the give-up message (naming the
        child, its last exit code and its log) when one has failed too often; the caller
        then stops the stack. Children never started (``proc`` None) are left alone."""
        for k in kids:
            if k.proc is not None and k.alive():
                self._kill_if_stuck(k, now)
            if k.proc is None or k.done or k.alive():
                continue
            if k.quota and k.proc.returncode == 0 and k.next_start == 0.0:
                k.done = True                    # ran its share of --steps: finished
                log.info("%s finished its %d steps", k.name, k.quota)
                continue
            if k.next_start == 0.0:              # just noticed: schedule a restart
                code = k.proc.returncode
                k.failures = self.policy.record(k.failures, now)
                delay = self.policy.delay(k.failures)
                if delay is None:
                    return (f"{k.name} failed {len(k.failures)} times in two minutes "
                            f"(last exit code {code}); giving up: see {k.log_path}")
                k.next_start = now + delay
                log.warning("%s exited with code %s; restarting in %.0f s", k.name, code, delay)
            elif now >= k.next_start:
                k.restarts += 1
                self.restarts += 1
                k.next_start = 0.0
                k.start()
        return None
