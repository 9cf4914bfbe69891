"""What a navigator needs from a graph memory, whichever process holds it.

In ``dgmem train``, ``dgmem eval`` and tests the in-process DGMem implements it; on an actor of
the running stack a small client of the memory service's queryables does (the stack issue). The
navigator's code is the same in both (docs/architecture.md, "One interface, two sides").
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class GraphView(Protocol):
    def node_features(self) -> tuple[np.ndarray, np.ndarray]:
        """(node ids [N] int64, L2-normalised features [N, D] float32)."""
        ...

    def path(self, a: int, b: int, radius: float = 0.0, min_cos: float = 1.0
             ) -> list[int] | None:
        """A fewest-steps node path a -> b, or None when unconnected: BFS over the edges, plus
        (``radius`` > 0) shortcuts between nodes two edges apart within ``radius`` m in pose and
        ``min_cos`` in view (``services.memory.exploration.planning_path``)."""
        ...
