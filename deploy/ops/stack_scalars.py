"""``dgmem up``'s TensorBoard scalars: every process's metrics, as the supervisor receives
them, in ``<run_dir>/tensorboard/stack/`` (``common/scalars.py``).

Each ``metrics`` value of each process becomes ``<role>/<id>/<name>`` (``actor/actor0/
coverage``, ``memory/main/nodes``, ``learner/main/dropped_stale``, bad messages by reason when
a process reports them as ``bad_messages/<reason>``), beside the stack's own ``stack/
env_steps``, ``stack/steps_per_s`` and ``stack/restarts``; the step is the stack's total
env steps. One point per ``period`` seconds (each process's latest report).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

from dgmem.common.scalars import Scalars, tb_dir

if TYPE_CHECKING:       # the supervisor imports this module: no cycle at run time
    from dgmem.ops.supervisor.progress import Progress


class StackScalars:
    """Writes :class:`Progress`'s latest metrics at most every ``period`` seconds."""

    def __init__(self, run_dir: Path, period: float = 1.0) -> None:
        self.scalars = Scalars(tb_dir(run_dir, "stack"))
        self.period = float(period)
        self.t0 = time.time()
        self.last = 0.0

    def update(self, progress: Progress, now: float, restarts: int, force: bool = False
               ) -> None:
        """A point now if ``period`` has passed since the last (``force``: in any case)."""
        if not force and now - self.last < self.period:
            return
        self.last = now
        steps = progress.env_steps()
        for (role, ident), values in list(progress.latest.items()):
            self.scalars.add(values, steps, f"{role}/{ident}")
        self.scalars.add({"env_steps": steps,
                          "steps_per_s": steps / max(1e-9, now - self.t0),
                          "restarts": restarts}, steps, "stack")

    def close(self) -> None:
        self.scalars.close()
