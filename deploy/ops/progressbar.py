"""Progress of the long commands (``dgmem train``, ``eval``, ``gridworld``, the benches), on
stderr so that stdout (``--json``) stays clean.

On a terminal, a tqdm bar: position, rate and time left, redrawn in place. Anywhere else (a
log file, CI, a pipe) a bar would fill the log with carriage returns, so a plain line every
``DGMEM_PROGRESS_EVERY`` seconds (10 by default) and one at the end::

    train: 1536/20000 steps (7.7 %), 212.4 steps/s, 1 min 27 s left, v6 nodes 41

``DGMEM_PROGRESS`` chooses: ``auto`` (the default: a bar on a terminal, lines otherwise),
``bar``, ``lines`` or ``off``. The command's own log lines go through :meth:`ProgressBar.log`,
which lifts the bar while they print.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from typing import Any, TextIO

MODES = ("auto", "bar", "lines", "off")
DEFAULT_EVERY_S = 10.0


def _mode(mode: str | None) -> str:
    m = (mode or os.environ.get("DGMEM_PROGRESS", "") or "auto").strip().lower()
    return m if m in MODES else "auto"


def _every(every_s: float | None) -> float:
    if every_s is not None:
        return float(every_s)
    try:
        return max(0.0, float(os.environ.get("DGMEM_PROGRESS_EVERY", DEFAULT_EVERY_S)))
    except ValueError:
        return DEFAULT_EVERY_S


def _columns(stream: TextIO) -> int:
    """The terminal's width (0 when unknown: a pseudo-terminal nobody sized)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


def duration(s: float) -> str:
    """``1 h 02 min``, ``3 min 12 s``, ``42 s``."""
    s = max(0, int(round(s)))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60} s"
    return f"{s} s"


class ProgressBar:
    """One long loop's progress; a no-op when ``enabled`` is false or the mode is ``off``.

    ``total`` may be None (unknown length: count and rate, no time left) or set later with
    :meth:`set` (``total=``)."""

    def __init__(self, total: float | None, desc: str, unit: str = "it", *,
                 initial: float = 0, enabled: bool = True, stream: TextIO | None = None,
                 mode: str | None = None, every_s: float | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.stream = stream if stream is not None else sys.stderr
        m = _mode(mode) if enabled else "off"
        if m == "auto":
            isatty = getattr(self.stream, "isatty", None)
            m = "bar" if isatty is not None and isatty() else "lines"
        self.mode = m
        self.every = _every(every_s)
        self.clock = clock
        self.t0 = clock()
        self.start = self.n = float(initial)
        self.last_line = self.t0
        self.note = ""
        self._printed: float | None = None
        self._bar: Any = None
        self._closed = False
        if m == "bar":
            from tqdm import tqdm
            sized = _columns(self.stream) > 0      # a terminal of unknown size: 100 columns
            self._bar = tqdm(total=total, desc=desc, unit=unit, initial=initial,
                             file=self.stream, dynamic_ncols=sized,
                             ncols=None if sized else 100, nrows=None if sized else 24,
                             mininterval=0.5, smoothing=0.1,
                             leave=True)

    # -- position ---------------------------------------------------------------------
    def update(self, n: float = 1) -> None:
        self.set(self.n + n)

    def set(self, n: float, total: float | None = None, note: str | None = None) -> None:
        """Move to position ``n`` (absolute); optionally change the total and the note."""
        if self.mode == "off":
            return
        if total is not None and total != self.total:
            self.total = total
            if self._bar is not None:
                self._bar.total = total
        if note is not None:
            self.note = note
            if self._bar is not None:
                self._bar.set_postfix_str(note, refresh=False)
        if self._bar is not None:
            step = n - self.n
            self._bar.update(int(step) if float(step).is_integer() else step)   # 2/2, not 2.0/2
            self.n = float(n)
            return
        self.n = float(n)
        now = self.clock()
        if now - self.last_line >= self.every:
            self.last_line = now
            self._line(now)

    def callback(self) -> Callable[[int, int], None]:
        """``f(done, total)``: for code that reports progress as a callback."""
        return lambda done, total: self.set(done, total=total)

    # -- output -----------------------------------------------------------------------
    def text(self, now: float | None = None) -> str:
        """The plain line for the position now."""
        now = self.clock() if now is None else now
        el = max(1e-9, now - self.t0)
        rate = (self.n - self.start) / el
        num = f"{self.n:g}" if self.total is None else f"{self.n:g}/{self.total:g}"
        parts = [f"{self.desc}: {num} {self.unit}s"]
        if self.total:
            parts[0] += f" ({100.0 * self.n / self.total:.1f} %)"
        parts.append(f"{rate:.3g} {self.unit}s/s" if rate >= 1 or rate == 0
                     else f"{1 / rate:.3g} s/{self.unit}")
        if self.total and rate > 0 and self.n < self.total:
            parts.append(f"{duration((self.total - self.n) / rate)} left")
        elif self.total and self.n >= self.total:
            parts.append(f"done in {duration(el)}")
        if self.note:
            parts.append(self.note)
        return ", ".join(parts)

    def _line(self, now: float) -> None:
        self._printed = self.n
        print(self.text(now), file=self.stream, flush=True)

    @contextlib.contextmanager
    def lifted(self) -> Iterator[None]:
        """Print something else (to stdout or stderr) without breaking the bar."""
        if self._bar is None:
            yield
            return
        from tqdm import tqdm
        with tqdm.external_write_mode(file=self.stream):
            yield

    def log(self, sink: Callable[[str], None]) -> Callable[[str], None]:
        """``sink`` (e.g. ``print``), wrapped so that its lines do not break the bar."""
        def say(msg: str) -> None:
            with self.lifted():
                sink(msg)
        return say

    def close(self, final: bool = True) -> None:
        """The last line (or the finished bar); idempotent. Nothing when nothing moved or
        when not ``final`` (an error ends the loop: its one line stays the only output)."""
        if self._closed or self.mode == "off":
            self._closed = True
            return
        self._closed = True
        if self._bar is not None:
            if not final:
                self._bar.leave = False        # an error: clear the bar
            self._bar.close()
        elif final and self.n != self.start and self._printed != self.n:
            self._line(self.clock())           # the end, unless the last line showed it

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(final=exc_type is None)
