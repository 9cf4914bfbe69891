"""The colours and text style every dgmem picture shares: the live view's scene, the run's
PNG plots (``dgmem.tools.plots``) and ``dgmem graph render`` colour nodes and edges alike, so a
graph reads the same in Foxglove and in ``plots/graph.png``."""

from __future__ import annotations

import math

import cv2

FONT = cv2.FONT_HERSHEY_SIMPLEX
INK = (30, 30, 30)
"""Text and axes (RGB)."""
MUTED = (110, 110, 110)
CURVE = (31, 119, 180)
"""A curve's line (RGB)."""


def visit_rgb(visits: int, most: int) -> tuple[float, float, float]:
    """A node's colour in 0..1 RGB: pale blue (never revisited) to deep red (the most
    visited), on a log scale because a few hub nodes gather most visits."""
    f = 0.0 if most <= 0 else min(1.0, math.log1p(max(0, visits)) / math.log1p(most))
    return 0.25 + 0.7 * f, 0.55 - 0.4 * f, 0.95 - 0.8 * f


def edge_rgb(count: int) -> tuple[float, float, float]:
    """An edge's colour in 0..1 RGB: light grey for one traversal, darker with more."""
    f = min(1.0, math.log1p(max(0, count)) / math.log1p(50))
    return 0.6 - 0.4 * f, 0.6 - 0.35 * f, 0.7 - 0.2 * f


def rgb255(c: tuple[float, float, float]) -> tuple[int, int, int]:
    r, g, b = c
    return int(round(255 * r)), int(round(255 * g)), int(round(255 * b))
