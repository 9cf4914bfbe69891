"""Procedural wall and floor textures, generated (never downloaded), one look per room.

Each room draws a distinct (pattern, colour) pair from its house's palette, so rooms differ in
appearance the way real rooms do (paint, wallpaper, flooring) and place recognition has
something to hold on to. Patterns are kept to moderate contrast: a close-up of a bare wall
stays feature-poor, as real walls are, while furniture and doorways carry the detail.
"""

from __future__ import annotations

import colorsys

import cv2
import numpy as np

SIZE = 128

#: Hue ranges (0..1), saturation and value ranges of each palette.
PALETTES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "warm": ((0.0, 0.16), (0.25, 0.6), (0.55, 0.95)),
    "cool": ((0.45, 0.75), (0.2, 0.55), (0.5, 0.95)),
    "earth": ((0.05, 0.2), (0.2, 0.5), (0.35, 0.8)),
    "mono": ((0.0, 1.0), (0.0, 0.12), (0.35, 0.95)),
    "pastel": ((0.0, 1.0), (0.15, 0.35), (0.8, 1.0)),
    "vivid": ((0.0, 1.0), (0.55, 0.9), (0.5, 0.95)),
    "mixed": ((0.0, 1.0), (0.1, 0.8), (0.4, 0.95)),
}

WALL_PATTERNS = ("plain_noise", "stripes_v", "stripes_h", "checker", "bricks", "dots",
                 "diagonal", "plaid", "gradient", "panels")
FLOOR_PATTERNS = ("planks", "tiles", "carpet", "checker_floor")


def _colour(rng: np.random.Generator, palette: str) -> np.ndarray:
    (h0, h1), (s0, s1), (v0, v1) = PALETTES[palette]
    h, s, v = rng.uniform(h0, h1), rng.uniform(s0, s1), rng.uniform(v0, v1)
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return np.array([r, g, b]) * 255.0


def _mix(base: np.ndarray, mask: np.ndarray, contrast: float) -> np.ndarray:
    """Base colour darkened by ``contrast`` where ``mask`` is 1."""
    img = np.empty((SIZE, SIZE, 3), np.float64)
    img[:] = base
    img *= (1.0 - contrast * mask)[..., None]
    return img


def make_texture(pattern: str, rng: np.random.Generator, palette: str) -> np.ndarray:
    """One SIZE x SIZE RGB uint8 texture of ``pattern`` in a colour drawn from ``palette``."""
    base = _colour(rng, palette)
    yy, xx = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    period = int(rng.integers(10, 28))
    mask: np.ndarray = np.zeros((SIZE, SIZE))
    contrast = float(rng.uniform(0.12, 0.3))
    if pattern == "plain_noise":
        mask = cv2.GaussianBlur(rng.random((SIZE, SIZE)), (0, 0), 4) * 2
    elif pattern == "stripes_v":
        mask = ((xx // period) % 2).astype(float)
    elif pattern == "stripes_h":
        mask = ((yy // period) % 2).astype(float)
    elif pattern in ("checker", "checker_floor"):
        mask = (((xx // period) + (yy // period)) % 2).astype(float)
        contrast = max(contrast, 0.3) if pattern == "checker_floor" else contrast
    elif pattern == "bricks":
        bh, bw = period, period * 2
        row = yy // bh
        shift = (row % 2) * (bw // 2)
        mask = (((yy % bh) < 2) | (((xx + shift) % bw) < 2)).astype(float)
        contrast = max(contrast, 0.3)
    elif pattern == "dots":
        cx = (xx % period) - period / 2
        cy = (yy % period) - period / 2
        mask = ((cx ** 2 + cy ** 2) < (period / 4) ** 2).astype(float)
    elif pattern == "diagonal":
        mask = (((xx + yy) // period) % 2).astype(float)
    elif pattern == "plaid":
        mask = 0.5 * ((xx // period) % 2) + 0.5 * ((yy // period) % 2)
    elif pattern == "gradient":
        mask = yy / SIZE
    elif pattern == "panels":
        mask = (((xx % (period * 2)) < 3) | ((yy % (period * 3)) < 3)).astype(float)
    elif pattern == "planks":
        ph = period
        mask = ((yy % ph) < 2).astype(float)
        grain = cv2.GaussianBlur(rng.random((SIZE, SIZE)), (0, 0), sigmaX=12, sigmaY=1)
        mask = np.clip(mask + grain * 1.2, 0, 1)
    elif pattern == "tiles":
        mask = (((xx % period) < 2) | ((yy % period) < 2)).astype(float)
        contrast = max(contrast, 0.35)
    elif pattern == "carpet":
        mask = cv2.GaussianBlur(rng.random((SIZE, SIZE)), (0, 0), 1.5) * 1.5
    else:
        raise ValueError(f"unknown texture pattern {pattern!r}")
    img = _mix(base, np.clip(mask, 0, 1), contrast)
    img += rng.normal(0, 3.0, img.shape)  # a little paint grain
    return np.clip(img, 0, 255).astype(np.uint8)


def room_textures(n_rooms: int, rng: np.random.Generator, palette: str
                  ) -> list[tuple[np.ndarray, np.ndarray]]:
    """(wall, floor) textures for ``n_rooms`` rooms; wall patterns cycle so neighbours differ."""
    patterns = list(rng.permutation(WALL_PATTERNS))
    out = []
    for i in range(n_rooms):
        wall = make_texture(str(patterns[i % len(patterns)]), rng, palette)
        floor = make_texture(str(FLOOR_PATTERNS[int(rng.integers(len(FLOOR_PATTERNS)))]), rng,
                             "earth" if palette != "mono" else "mono")
        out.append((wall, floor))
    return out
