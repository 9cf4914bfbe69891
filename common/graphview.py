"""What a navigator needs from a graph memory, whichever process holds it.

``dgmem eval``, ``dgmem gridworld`` and the tests navigate over an in-process DGMem
(``dgmem.evaluation.evaluate.DGMemView``). The navigator needs only these two calls, so a process
without
the graph can implement them over the memory service's queryables (``nodes``, ``path``:
docs/protocol.md) and run the same navigator code.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class GraphView(Protocol):
    def node_features(self) -> tuple[np.ndarray, np.ndarray]:
        """(node ids [N] int64, L2-normalised features [N, D] float32)."""
        ...

    def path(self, a: int, b: int, radius: float = 0.0, min_cos: float = 1.0, hops: int = 2
             ) -> list[int] | None:
        """A fewest-steps node path a -> b, or None when unconnected: BFS over the edges, or
        (``radius`` > 0) over the edges plus shortcuts to nodes within ``hops`` edges, ``radius``
        m in pose and ``min_cos`` in view (``dgmem.services.memory.exploration.planning_path``)."""
        ...


@runtime_checkable
class PosedGraphView(GraphView, Protocol):
    def node_poses(self) -> np.ndarray:
        """[N, 4] float: each node's stored pose estimate (x, y, z, yaw) in the graph's frame,
        in the order of :meth:`node_features` (the odometry-tracking navigator steers by it)."""
        ...

    def view_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """(features [M, D] unit float32, poses [M, 4] x, y, z, yaw): every view the graph
        keeps with a pose -- the nodes and each edge's stored trajectory -- for localizing a
        goal image more finely than by nodes alone."""
        ...

    def edge_waypoints(self, a: int, b: int) -> np.ndarray | None:
        """[K, 2] positions (graph frame) along the best trajectory stored with edge (a, b),
        ordered from a to b; None when a and b share no edge or it has no trajectory."""
        ...
