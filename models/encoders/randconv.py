"""Random convolutional features: a fixed, seeded, untrained three-layer conv net.

A benchmark candidate: random filters with pooling are known to be surprisingly good
place descriptors. The last layer has no ReLU, so features are zero-mean and unrelated
views have cosine near 0 (needed for the paper's d_s threshold to mean "same view").
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from torch import nn

from dgmem.models.encoders.base import l2_normalise


class RandomConvEncoder:
    """3 random conv layers on a 64x64 input, 4x4 average pooled: ``dim`` = 32 * 16 = 512."""

    name = "randconv"

    def __init__(self, seed: int = 0) -> None:
        g = torch.Generator().manual_seed(seed)
        self.net = nn.Sequential(nn.Conv2d(3, 32, 5, 2, 2), nn.ReLU(), nn.Conv2d(32, 64, 3, 2, 1),
                                 nn.ReLU(), nn.Conv2d(64, 32, 3, 2, 1), nn.AdaptiveAvgPool2d(4),
                                 nn.Flatten())
        with torch.no_grad():
            for m in self.net:
                if isinstance(m, nn.Conv2d):
                    fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
                    m.weight.copy_(torch.randn(m.weight.shape, generator=g) / fan_in ** 0.5)
                    if m.bias is not None:
                        m.bias.zero_()
        self.net.eval()
        self.dim = 32 * 16

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        if len(images) == 0:
            return np.zeros((0, self.dim), np.float32)
        x = np.stack([cv2.resize(im, (64, 64), interpolation=cv2.INTER_AREA) for im in images])
        x = x.astype(np.float32) / 127.5 - 1.0
        t = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))
        with torch.inference_mode():
            return l2_normalise(self.net(t).numpy())
