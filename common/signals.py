"""Stop signals that can never deadlock a process, and a stop deadline that always holds.

A Python signal handler runs in the main thread *between two bytecodes of whatever that thread
was doing*. If it takes a lock, it can deadlock on a lock that the interrupted frame holds:
``threading.Event.set()`` takes the event's condition lock, and the main thread holds that
same lock for a moment inside every ``Event.wait``/``Event.set``. A second signal landing in
the first handler's ``set()`` (Ctrl-C, then the supervisor's SIGTERM; the parent-death signal
beside the supervisor's own) re-enters it and waits forever on itself.

So the handlers installed here do nothing that can block: they set a plain attribute. The
interpreter's C-level handler also writes one byte to a pipe (``signal.set_wakeup_fd``), and a
small relay thread, blocked on that pipe, turns the flag into the stop event outside any
handler, where taking a lock is safe. The relay also arms the process's stop deadline: if the
process is still alive ``deadline_s`` after the first stop signal (stuck in a long search, a
blocked send, a hung close), it writes one line to stderr and ends with
:data:`DEADLINE_EXIT`, so no process outlives its stop request, supervised or orphaned.

A stop signal that arrives while the interpreter is already finalizing (a burst of them, or
Ctrl-C followed by the supervisor's SIGTERM, against a process that stops in a few
milliseconds) would meet the default action, because CPython restores it for every signal
with a Python handler as it shuts down, and the process that had stopped cleanly would be
reported killed by that signal. So at exit (``atexit``: the main thread, after non-daemon
threads have been joined) the stop signals are ignored; SIGKILL and the deadline still hold.
"""

from __future__ import annotations

import atexit
import os
import select
import signal
import threading
import time

DEADLINE_EXIT = 75
"""Exit status of a process that its own stop deadline ended (the supervisor counts these)."""

POLL_S = 0.2
"""The relay also looks at the flag this often, in case other code replaced the wakeup pipe
(``signal.set_wakeup_fd`` holds one pipe per process)."""

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalFlag:
    """What a stop handler sets: a plain attribute, nothing else."""

    def __init__(self) -> None:
        self.raised = False
        self.signum = 0
        self.at = 0.0

    def handler(self, signum: int, _frame: object) -> None:
        # attribute stores only: no lock, no allocation that could wait on another thread
        if not self.raised:
            self.at = time.monotonic()
            self.signum = signum
        self.raised = True


def stop_on_signals(stop: threading.Event, deadline_s: float = 0.0,
                    signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> threading.Event:
    """Set ``stop`` soon after SIGINT/SIGTERM, from a relay thread, never from the handler.

    ``deadline_s`` > 0: the process ends with :data:`DEADLINE_EXIT` if it is still alive that
    long after the first signal. Call from the main thread (Python's rule for handlers).
    Returns ``stop``."""
    flag = SignalFlag()
    r, w = os.pipe()
    os.set_blocking(w, False)           # the C handler must never block on a full pipe
    for sig in signals:
        signal.signal(sig, flag.handler)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    atexit.register(_ignore, signals)
    threading.Thread(target=_relay, args=(flag, stop, r, deadline_s),
                     name="stop-signal-relay", daemon=True).start()
    return stop


def _ignore(signals: tuple[signal.Signals, ...]) -> None:
    """Ignore the stop signals from here to the process's end (CPython keeps an ignore
    disposition through finalization, where it would restore a handler to the default)."""
    for sig in signals:
        signal.signal(sig, signal.SIG_IGN)


def _relay(flag: SignalFlag, stop: threading.Event, fd: int, deadline_s: float) -> None:
    """Wait for the flag (woken by the pipe, or by the poll), then set ``stop``; then hold the
    stop deadline."""
    while not flag.raised:
        ready, _, _ = select.select([fd], [], [], POLL_S)
        if ready:
            try:
                os.read(fd, 512)        # the bytes are signal numbers; the flag says which
            except OSError:
                return
    stop.set()
    if deadline_s <= 0:
        return
    remaining = flag.at + deadline_s - time.monotonic()
    if remaining > 0:
        time.sleep(remaining)
    # still alive past the deadline: os.write, not logging (the stuck thread may hold its lock)
    os.write(2, (f"dgmem: stop deadline of {deadline_s:g} s passed after signal "
                 f"{flag.signum}; exiting now\n").encode())
    os._exit(DEADLINE_EXIT)
