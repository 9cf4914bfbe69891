"""The encoder interface: a batch of RGB views in, L2-normalised float32 rows out.

Paper §III-B: each node keeps Phi(I_i), and visual similarity is the cosine between features
(C^s = -cos). Every encoder therefore returns unit rows, so a dot product *is* the cosine and
the graph never renormalises. The loop that uses it::

    enc = make_encoder(cfg.memory)
    feats = enc.encode([obs.image for obs in batch])     # (N, enc.dim) float32, unit rows
    cos = feats @ feats.T
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Encoder(Protocol):
    """Maps RGB images to unit-length feature rows."""

    #: Registry name, stored with the graph so a graph is never read with another encoder.
    name: str
    #: Length of every feature row.
    dim: int

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N, dim) float32 L2-normalised rows for N HxWx3 uint8 RGB images."""
        ...


def l2_normalise(x: np.ndarray, eps: float = 1e-8) -> np.ndarray:
    """Rows scaled to unit length; an all-zero row (a flat grey frame) stays zero."""
    x = np.asarray(x, dtype=np.float32)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.where(n > eps, x / np.maximum(n, eps), 0.0).astype(np.float32)
