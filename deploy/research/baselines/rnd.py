"""Random Network Distillation (Burda et al. 2018), the curiosity baseline of paper §IV.

A fixed random target network embeds each observation; a predictor learns to match it. The
prediction error is the intrinsic reward: high on rarely seen observations, falling as they
become familiar. Rewards are divided by a running standard deviation of intrinsic returns, as
in the paper that introduced it.
"""

from __future__ import annotations

import numpy as np
import torch

from dgmem.research.baselines.curiosity import ReturnScale
from dgmem.research.baselines.curiosity import mlp as _mlp


class RND:
    """Intrinsic rewards for observation features."""

    def __init__(self, feature_dim: int, embed: int = 64, lr: float = 1e-3, seed: int = 0,
                 discount: float = 0.99) -> None:
        g = torch.Generator().manual_seed(seed)
        self.target = _mlp(feature_dim, embed)
        for p in self.target.parameters():
            with torch.no_grad():
                p.copy_(torch.randn(p.shape, generator=g) * (1.0 / max(1, p.shape[-1]) ** 0.5))
            p.requires_grad_(False)
        self.predictor = _mlp(feature_dim, embed)
        self.opt = torch.optim.Adam(self.predictor.parameters(), lr=lr)
        self.discount = discount
        self.returns = ReturnScale(discount)

    def error(self, feats: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(feats, np.float32))
        with torch.no_grad():
            return ((self.predictor(x) - self.target(x)) ** 2).mean(-1).numpy()

    def reward(self, feat: np.ndarray) -> float:
        """Normalised intrinsic reward of one observation (running std of returns)."""
        return self.returns.scale(float(self.error(feat[None])[0]))

    def fit(self, feats: np.ndarray, epochs: int = 4) -> float:
        """Train the predictor on a batch of observations; returns the last loss."""
        x = torch.as_tensor(np.asarray(feats, np.float32))
        loss = torch.zeros(())
        for _ in range(epochs):
            loss = ((self.predictor(x) - self.target(x)) ** 2).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        return float(loss.detach())
