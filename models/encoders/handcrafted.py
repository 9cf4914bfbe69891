"""Hand-made place descriptors that need no weights: candidates for the offline default.

* ``gradpyr`` - gradient-orientation histograms (HOG-like) and colour histograms on a spatial
  pyramid. Orientation histograms describe the layout of edges (door frames, corners, furniture)
  and are stable under the small viewpoint changes between two visits; the colour pyramid tells
  rooms apart (each room has its own paint and flooring). Each block is centred (its mean over
  bins subtracted) so that two unrelated views have cosine near 0 rather than near 1: the
  paper's d_s = -0.85 threshold (cos > 0.85) then means "the same view", as it does for the
  paper's ResNet18 features.
* ``tiny`` - a 16x16 colour thumbnail in Lab, zero-mean per channel: the classic baseline.

Both work on a fixed working size so features do not depend on the camera resolution.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from dgmem.models.encoders.base import Encoder, l2_normalise

WORK = 64          # working side in pixels
ORIENT_BINS = 9    # unsigned orientations, 20 degrees each
LEVELS = (1, 2, 4)
HUE_BINS = 16
VAL_BINS = 8
COLOUR_LEVELS = (1, 2, 4)
# Colour weighs twice the edges. In the design sweep (the bench's protocol on apartment,
# bungalow and villa, 8 hue / 4 value bins), colour weights 0.5 / 0.8 / 1.5 / 2 / 3 gave
# recall@1 0.72 / 0.78 / 0.82 / 0.82 / 0.84 while the share of unrelated views passing d_s
# grew (1.8 % at 1.5, 3.5 % at 2, 8 % at 3); 16 hue / 8 value bins then lifted weight 2 to
# 0.87. docs/memory.md has the final figures.
COLOUR_WEIGHT = 2.0


FINE = 4           # the finest pyramid level: LEVELS and COLOUR_LEVELS divide it
_CELL = (np.arange(WORK)[:, None] // (WORK // FINE) * FINE
         + np.arange(WORK)[None, :] // (WORK // FINE)).ravel()   # pixel -> fine cell


def _fine_cells(bins_of: np.ndarray, bins: int, weight: np.ndarray) -> np.ndarray:
    """Histogram of ``bins_of`` (per pixel, or per vote over repeated pixels) weighted by
    ``weight`` in each FINE x FINE cell: one bincount instead of a one-hot image per bin."""
    cell = np.tile(_CELL, len(bins_of) // _CELL.size)
    h = np.bincount(cell * bins + bins_of, weights=weight, minlength=FINE * FINE * bins)
    return h.reshape(FINE, FINE, bins).astype(np.float32)


def _pool(fine: np.ndarray, n: int) -> np.ndarray:
    """Sum FINE x FINE cells into n x n cells."""
    k = FINE // n
    return fine.reshape(n, k, n, k, fine.shape[-1]).sum(axis=(1, 3))


def _centre(block: np.ndarray) -> np.ndarray:
    """Hellinger root of each cell's normalised histogram, centred over bins, unit block norm.

    Centring makes the features signed: two unrelated views have cosine near 0, so the paper's
    d_s = -0.85 (cos > 0.85) keeps meaning "the same view" as with ResNet18 features.
    """
    block = np.sqrt(block / (block.sum(axis=-1, keepdims=True) + 1e-6))
    block = block - block.mean(axis=-1, keepdims=True)
    return block / (np.linalg.norm(block) + 1e-6)


class GradPyrEncoder:
    """Orientation and colour histogram pyramids: ``dim`` = 21 * 9 + 21 * (16 + 8) = 693."""

    name = "gradpyr"

    def __init__(self, colour_weight: float = COLOUR_WEIGHT) -> None:
        self.colour_weight = colour_weight
        self.dim = (sum(n * n for n in LEVELS) * ORIENT_BINS
                    + sum(n * n for n in COLOUR_LEVELS) * (HUE_BINS + VAL_BINS))

    def _one(self, image: np.ndarray) -> np.ndarray:
        img = cv2.resize(image, (WORK, WORK), interpolation=cv2.INTER_AREA)
        grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
        mag = np.sqrt(gx * gx + gy * gy)
        ang = (np.arctan2(gy, gx) % np.pi) / np.pi * ORIENT_BINS   # unsigned, in [0, 9)
        lo = np.floor(ang)
        frac = ang - lo
        lo = lo.astype(np.int64) % ORIENT_BINS
        hi = (lo + 1) % ORIENT_BINS
        # Each pixel votes (linearly interpolated) into the cell of the finest pyramid level
        # it lies in; coarser levels are sums of those cells (the same as pooling the pixels).
        orient = _fine_cells(np.concatenate([lo.ravel(), hi.ravel()]), ORIENT_BINS,
                             np.concatenate([(mag * (1 - frac)).ravel(), (mag * frac).ravel()]))
        blocks = [_centre(_pool(orient, n)).ravel() / len(LEVELS) ** 0.5 for n in LEVELS]
        hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV_FULL)
        hue = _fine_cells((hsv[..., 0].astype(np.int64) * HUE_BINS // 256).ravel(), HUE_BINS,
                          hsv[..., 1].astype(np.float32).ravel() / 256.0)  # weighted by sat.
        count = _fine_cells((hsv[..., 2].astype(np.int64) * VAL_BINS // 256).ravel(), VAL_BINS,
                            np.ones(WORK * WORK, np.float32))
        per_cell = (WORK // FINE) ** 2               # each pixel also puts 1e-3 in every bin
        val = count * (1.0 - 1e-3) + 1e-3 * per_cell
        colour = np.concatenate([hue, val], axis=-1)
        blocks += [self.colour_weight * _centre(_pool(colour, n)).ravel()
                   / len(COLOUR_LEVELS) ** 0.5 for n in COLOUR_LEVELS]
        return np.concatenate(blocks)

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        if len(images) == 0:
            return np.zeros((0, self.dim), np.float32)
        return l2_normalise(np.stack([self._one(im) for im in images]))


class TinyImageEncoder:
    """A ``side`` x ``side`` Lab thumbnail, zero-mean per channel (Torralba's tiny images)."""

    name = "tiny"

    def __init__(self, side: int = 16) -> None:
        self.side = side
        self.dim = side * side * 3

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        if len(images) == 0:
            return np.zeros((0, self.dim), np.float32)
        out = []
        for im in images:
            small = cv2.resize(im, (self.side, self.side), interpolation=cv2.INTER_AREA)
            lab = cv2.cvtColor(small, cv2.COLOR_RGB2LAB).astype(np.float32)
            lab -= lab.reshape(-1, 3).mean(axis=0)
            out.append(lab.ravel())
        return l2_normalise(np.stack(out))


class PyramidTinyEncoder:
    """``gradpyr`` and ``tiny`` side by side, their squared weights summing to 1 (unit rows).

    The two fail in opposite ways on small top-down views (the GridWorld check): ``tiny``'s
    per-channel mean removes a room's colour, so its best match for 77 % of the GridWorld's
    views lies in another room, while ``gradpyr``'s pooled histograms change so little between
    neighbouring cells (mean cosine 0.97) that the local policy learns its moves slowly. With
    weight 0.3 on gradpyr every view's best match is within two cells, 85 % of one-cell
    neighbours pass the admission similarity (cos > 0.85) and 1 % of two-cell ones do, so
    nodes sit about two cells apart (docs/learning.md, "GridWorld check").
    """

    name = "pyrtiny"

    def __init__(self, pyramid_weight: float = 0.3) -> None:
        self.parts: tuple[Encoder, ...] = (GradPyrEncoder(), TinyImageEncoder())
        self.scales = (pyramid_weight ** 0.5, (1.0 - pyramid_weight) ** 0.5)
        self.dim = sum(p.dim for p in self.parts)

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        if len(images) == 0:
            return np.zeros((0, self.dim), np.float32)
        return l2_normalise(np.concatenate([s * p.encode(images)
                                            for p, s in zip(self.parts, self.scales)], axis=1))
