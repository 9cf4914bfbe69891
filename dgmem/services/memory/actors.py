"""Per-actor state: where each actor is localized and what it did since (paper §III-B).

Several actors feed one graph; each keeps its own last node (localization "keeps fixed as
v_{t-1}" when nothing is close enough) and a trajectory buffer for edge iteration. The buffer
starts at the observation that best matched the current node (lowest combined distance D,
so the stored trajectory begins as close to node i as the actor came) and runs to the
observation that localized at the next node j: that segment becomes tau_ij when it is
shorter than the stored one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmem.services.memory.graph import Trajectory


@dataclass
class ActorState:
    """Localization and trajectory buffer of one actor."""

    max_len: int
    node: int | None = None
    best_d: float = float("inf")        # D of the buffer's first observation to ``node``
    steps: int = 0
    _f: list[np.ndarray] = field(default_factory=list)
    _a: list[int] = field(default_factory=list)
    _p: list[np.ndarray] = field(default_factory=list)
    _overflow: bool = False

    def push(self, feature: np.ndarray, action: int, pose: np.ndarray) -> None:
        """Append an observation and the action (-1: unknown) that led to it."""
        self.steps += 1
        self._f.append(feature)
        self._a.append(action)
        self._p.append(pose)
        if len(self._a) > self.max_len + 1:   # too long to be a useful demonstration
            self._overflow = True
        if self._overflow:                    # keep only the newest, a possible next start
            del self._f[:-1], self._a[:-1], self._p[:-1]

    def restart_here(self, d: float) -> None:
        """The newest observation is now the trajectory's start (best match of ``node``)."""
        self.best_d = d
        self._overflow = False
        del self._f[:-1], self._a[:-1], self._p[:-1]

    def enter(self, node: int, d: float) -> None:
        """Localization moved to ``node`` at the newest observation."""
        self.node = node
        self.restart_here(d)

    def trajectory(self, src: int, dst: int) -> Trajectory | None:
        """The buffered segment as tau_{src,dst}, or None if it is too long or lacks actions."""
        if self._overflow or len(self._f) < 2:
            return None
        actions = self._a[1:]
        if min(actions) < 0:        # some step came without its action: not replayable
            return None
        return Trajectory(src, dst, np.stack(self._f).astype(np.float32),
                          np.array(actions, dtype=np.int8),
                          np.stack(self._p).astype(np.float32))
