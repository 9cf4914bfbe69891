"""A uniform hash grid over node positions: which nodes lie within r metres of a pose?

Every decision of §III-B (admission, localization) compares an observation with the nodes
near it in pose: the combined distance C^e + a*C^s with C^s in [-1, 1] can only fall under
d_locate for nodes with C^e < d_locate + a, and admission's pose test is C^e < d_e. So a
query needs only the cells within that radius; its cost follows the local node density,
which admission keeps bounded, not the graph's size.
"""

from __future__ import annotations

import math

import numpy as np


class PoseGrid:
    """Node ids bucketed by (x, y) cell of side ``cell``; a query reads the 3x3 block around it."""

    def __init__(self, cell: float) -> None:
        if not cell > 0:
            raise ValueError(f"grid cell must be > 0, got {cell}")
        self.cell = float(cell)
        self._cells: dict[tuple[int, int], list[int]] = {}

    def _key(self, x: float, y: float) -> tuple[int, int]:
        return math.floor(x / self.cell), math.floor(y / self.cell)

    def add(self, node: int, x: float, y: float) -> None:
        self._cells.setdefault(self._key(x, y), []).append(node)

    def add_many(self, ids: np.ndarray, xy: np.ndarray) -> None:
        keys = np.floor(xy / self.cell).astype(np.int64)
        for n, (i, j) in zip(ids.tolist(), keys.tolist()):
            self._cells.setdefault((i, j), []).append(n)

    def near(self, x: float, y: float) -> np.ndarray:
        """Ids of every node within ``cell`` metres of (x, y) (and some a little farther)."""
        i, j = self._key(x, y)
        out: list[int] = []
        get = self._cells.get
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                c = get((i + di, j + dj))
                if c:
                    out.extend(c)
        return np.array(out, dtype=np.int64)
