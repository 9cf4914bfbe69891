"""The live status line of ``dgmem up``: redrawn in place twice a second on a terminal, a
plain log line every 5 s otherwise (a log file or CI). Each line also samples the progress
history that the plots and the summary's steady rate are drawn from."""

from __future__ import annotations

import sys
from typing import TextIO

from dgmem.ops.progressbar import duration
from dgmem.ops.supervisor.progress import Progress

WIDTH = 150


def status_text(progress: Progress, steps: int, elapsed: float, restarts: int,
                total: int = 0) -> str:
    """One status line: steps (of ``total`` with the time left at the rate so far, when the
    run has a budget) and their rate, graph size, coverage, policy version, the policy's
    entropy and imitation accuracy, goal success rate, restarts."""
    rate = steps / max(1e-9, elapsed)
    if total > 0:
        left = f", {duration((total - steps) / rate)} left" if 0 < rate and steps < total \
            else ""
        head = f"steps {steps}/{total} ({rate:.0f}/s{left})"
    else:
        head = f"steps {steps} ({rate:.0f}/s)"
    return (f"{head}  nodes "
            f"{progress.get('memory', 'nodes'):.0f}  edges "
            f"{progress.get('memory', 'edges'):.0f}  coverage "
            f"{progress.get('actor', 'coverage'):.3f}  policy v"
            f"{progress.get('learner', 'version'):.0f}  entropy "
            f"{progress.get('learner', 'entropy'):.2f}  IL acc "
            f"{progress.get('learner', 'il_accuracy'):.2f}  success "
            f"{progress.get('memory', 'success_rate'):.2f}  restarts {restarts}")


class StatusLine:
    """Shows :func:`status_text` at most every ``interval`` seconds and records a history
    sample each time."""

    def __init__(self, t0: float, out: TextIO | None = None, tty: bool | None = None,
                 total: int = 0) -> None:
        self.t0 = t0
        self.total = int(total)
        self.out = out or sys.stdout
        self.tty = self.out.isatty() if tty is None else tty
        self.interval = 0.5 if self.tty else 5.0
        self.last = 0.0

    def update(self, progress: Progress, now: float, restarts: int) -> None:
        if now - self.last <= self.interval:
            return
        self.last = now
        steps = progress.env_steps()
        line = status_text(progress, steps, now - self.t0, restarts, self.total)
        progress.history.append({"t": now - self.t0, "steps": steps,
                                 "coverage": progress.get("actor", "coverage"),
                                 "reward": progress.get("memory", "reward_mean"),
                                 "nodes": progress.get("memory", "nodes")})
        if self.tty:
            self.out.write("\r" + line[:WIDTH].ljust(WIDTH))
            self.out.flush()
        else:
            print(line, file=self.out, flush=True)

    def close(self) -> None:
        """End the redrawn line so what follows starts on its own."""
        if self.tty:
            self.out.write("\n")
