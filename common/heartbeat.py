"""A process's heartbeat: a small file its loop rewrites, which ``dgmem up``'s supervisor reads.

The supervisor gives each child the file's path in ``DGMEM_HEARTBEAT_FILE`` (a child started by
hand has none, and every call here is then a no-op). The loop that does the process's work
beats once per iteration (:func:`beat`, written at most every :data:`PERIOD_S`), so a process
that is alive but stuck -- a deadlock, a wedged call -- stops beating, and the supervisor
restarts it once the file is older than ``stack.heartbeat_deadline_s``. Work known to be long
(building the HNSW index at 100k nodes, ~33 s; loading a big graph; a learner update) runs
inside :func:`long_operation`, which beats from a helper thread for at most ``max_s``
seconds, so a healthy service never restart-loops and a stuck long operation is still caught.

The file also carries counters that the supervisor trusts more than a metrics message (which
anyone on the bus could forge): the actor's ``env_steps`` (``counters``). Its content::

    {"pid": 1234, "t": 1700000000.0, "counters": {"env_steps": 512}}

Writing never raises: on a full disk the file's time is still touched (no space needed), so a
disk-full run directory does not get healthy services restarted.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger("dgmem.heartbeat")

ENV = "DGMEM_HEARTBEAT_FILE"
PERIOD_S = 0.5
"""A beat rewrites the file at most this often (the deadline is many times longer)."""


class Heartbeat:
    """One process's heartbeat file (``path`` None: no supervisor is watching; no-ops)."""

    def __init__(self, path: str | Path | None, period_s: float = PERIOD_S) -> None:
        self.path = Path(path) if path else None
        self.period_s = float(period_s)
        self.counters: dict[str, float] = {}
        self.failures = 0
        self._last = -1e18
        self._lock = threading.Lock()
        self._long = 0              # long operations under way (their thread beats)

    def beat(self, force: bool = False) -> None:
        """Rewrite the file if :data:`PERIOD_S` has passed (or ``force``)."""
        if self.path is None:
            return
        now = time.monotonic()
        if not force and now - self._last < self.period_s:
            return
        with self._lock:
            self._last = now
            self._write()

    def _write(self) -> None:
        assert self.path is not None
        body = json.dumps({"pid": os.getpid(), "t": time.time(),
                           "counters": dict(self.counters)}).encode()
        tmp = self.path.with_name(self.path.name + ".tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(body)
            os.replace(tmp, self.path)
        except OSError as exc:
            self.failures += 1
            if self.failures == 1:
                log.warning("heartbeat %s: cannot write (%s); touching it instead", self.path,
                            exc)
            try:
                os.utime(self.path)             # needs no space: a full disk still beats
            except OSError:
                pass

    @contextmanager
    def long_operation(self, what: str, max_s: float = 600.0) -> Iterator[None]:
        """Beat from a helper thread while the block runs, for at most ``max_s`` seconds (a
        block stuck longer than that is then caught by the deadline like any other)."""
        if self.path is None:
            yield
            return
        done = threading.Event()
        until = time.monotonic() + max_s

        def keep_beating() -> None:
            while not done.wait(self.period_s) and time.monotonic() < until:
                self.beat(force=True)
            if not done.is_set():
                log.warning("heartbeat: %s is still running after %.0f s: no longer beating",
                            what, max_s)
        t = threading.Thread(target=keep_beating, name="dgmem-heartbeat", daemon=True)
        self._long += 1
        t.start()
        try:
            yield
        finally:
            done.set()
            t.join()
            self._long -= 1
            self.beat(force=True)


_current = Heartbeat(os.environ.get(ENV) or None)


def current() -> Heartbeat:
    """This process's heartbeat (from ``DGMEM_HEARTBEAT_FILE``; a no-op one without it)."""
    return _current


def beat(force: bool = False) -> None:
    _current.beat(force)


def long_operation(what: str, max_s: float = 600.0):  # noqa: ANN201 - a context manager
    return _current.long_operation(what, max_s)


def read(path: Path) -> tuple[float, dict[str, float]] | None:
    """(the file's modification time, its counters) or None when there is no file yet. A
    half-written or unreadable body still gives the time (counters empty)."""
    try:
        mtime = path.stat().st_mtime
    except OSError:
        return None
    try:
        counters = json.loads(path.read_bytes()).get("counters", {})
        if not isinstance(counters, dict):
            counters = {}
    except (OSError, ValueError, AttributeError):
        counters = {}
    return mtime, {str(k): float(v) for k, v in counters.items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)}
