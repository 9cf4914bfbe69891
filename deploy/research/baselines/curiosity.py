"""Curiosity rewards of the exploration baselines (paper §IV): shared scaling, and DP.

Both baselines reward the prediction error of a model trained online on what the robot sees,
so the reward is high where the robot has rarely been and falls as places become familiar:

- RND (``deploy/research/baselines/rnd.py``, Burda et al. 2018): a predictor imitates a fixed random
  network's embedding of the observation;
- DP, forward-dynamics prediction (:class:`ForwardDynamics`; Pathak et al. 2017, "Curiosity-
  driven Exploration by Self-supervised Prediction", and its feature-space variant in Burda
  et al. 2019, "Large-Scale Study of Curiosity-Driven Learning"): a model predicts the next
  observation's feature from the current one and the action; its squared error is the reward.
  Pathak et al. learn the feature space with an inverse-dynamics head; we predict in the
  frozen encoder's feature space, the one DGMem and RND use, so every method sees the same
  features (Burda et al. 2019 found fixed features competitive).

Rewards are divided by a running standard deviation of the discounted intrinsic return
(:class:`ReturnScale`), as both papers do, so the PPO advantage scale does not drift with the
model's error scale. Pure torch/numpy: no ground truth, no transport.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


class ReturnScale:
    """Running standard deviation of the discounted intrinsic return (Welford's algorithm)."""

    def __init__(self, discount: float = 0.99) -> None:
        self.discount = float(discount)
        self._ret = 0.0
        self._m2 = self._mean = 0.0
        self._n = 0

    def scale(self, r: float) -> float:
        """``r`` divided by the running std of returns, after adding ``r`` to the return."""
        self._ret = self._ret * self.discount + r
        self._n += 1
        d = self._ret - self._mean
        self._mean += d / self._n
        self._m2 += d * (self._ret - self._mean)
        std = (self._m2 / max(1, self._n - 1)) ** 0.5 if self._n > 1 else 1.0
        return r / (std + 1e-8)


def mlp(d_in: int, d_out: int, hidden: int = 128) -> nn.Sequential:
    """The two-hidden-layer network both curiosity models use."""
    return nn.Sequential(nn.Linear(d_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
                         nn.ReLU(), nn.Linear(hidden, d_out))


class ForwardDynamics:
    """DP: the error of predicting the next feature from (feature, action) is the reward."""

    def __init__(self, feature_dim: int, n_actions: int, lr: float = 1e-3, seed: int = 0,
                 discount: float = 0.99, hidden: int = 256) -> None:
        torch.manual_seed(seed)
        self.n_actions = int(n_actions)
        self.model = mlp(feature_dim + n_actions, feature_dim, hidden)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=lr)
        self.returns = ReturnScale(discount)

    def _input(self, feats: np.ndarray, actions: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(feats, np.float32))
        a = torch.nn.functional.one_hot(torch.as_tensor(np.asarray(actions, np.int64)),
                                        self.n_actions).to(x.dtype)
        return torch.cat([x, a], -1)

    def error(self, feats: np.ndarray, actions: np.ndarray, next_feats: np.ndarray
              ) -> np.ndarray:
        """Per-transition prediction error 0.5 * mean squared error (unscaled)."""
        y = torch.as_tensor(np.asarray(next_feats, np.float32))
        with torch.no_grad():
            return (0.5 * ((self.model(self._input(feats, actions)) - y) ** 2).mean(-1)).numpy()

    def reward(self, feat: np.ndarray, action: int, next_feat: np.ndarray) -> float:
        """Scaled intrinsic reward of one transition."""
        e = float(self.error(feat[None], np.array([action]), next_feat[None])[0])
        return self.returns.scale(e)

    def fit(self, feats: np.ndarray, actions: np.ndarray, next_feats: np.ndarray,
            epochs: int = 4) -> float:
        """Train the model on a batch of transitions; returns the last loss."""
        x = self._input(feats, actions)
        y = torch.as_tensor(np.asarray(next_feats, np.float32))
        loss = torch.zeros(())
        for _ in range(epochs):
            loss = 0.5 * ((self.model(x) - y) ** 2).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        return float(loss.detach())
