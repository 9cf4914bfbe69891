"""Recurrent PPO on DGMem rewards (paper §III-D, Implementation Details).

Data may come from older policy versions (actors apply new weights when they arrive): the
importance ratio is always taken against the *behaviour* log-probabilities recorded when
acting, and steps acted by a policy more than ``max_policy_lag`` versions old are masked out
of the loss and counted (they still run through the GRU, which keeps the hidden state true).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from dgmem.common.messages import Segment
from dgmem.models.policy import PolicyNet
from dgmem.services.learner.rollout import gae


@dataclass
class PPOBatch:
    """Segments stacked and padded to [B, T] tensors, with advantages and returns."""

    obs: torch.Tensor
    goal: torch.Tensor
    actions: torch.Tensor
    logp: torch.Tensor
    adv: torch.Tensor
    returns: torch.Tensor
    starts: torch.Tensor
    h0: torch.Tensor
    mask: torch.Tensor          # real, fresh-enough steps
    dropped: int                # steps masked for policy lag
    steps: int                  # real steps in the batch


def make_batch(segments: list[Segment], version: int, max_lag: int, discount: float,
               lam: float, device: str = "cpu") -> PPOBatch:
    B = len(segments)
    T = max(len(s) for s in segments)
    D = segments[0].obs.shape[1]
    H = segments[0].h0.shape[0]
    obs = np.zeros((B, T, D), np.float32)
    goal = np.zeros((B, T, D), np.float32)
    actions = np.zeros((B, T), np.int64)
    logp = np.zeros((B, T), np.float32)
    adv = np.zeros((B, T), np.float32)
    ret = np.zeros((B, T), np.float32)
    starts = np.zeros((B, T), bool)
    mask = np.zeros((B, T), bool)
    h0 = np.zeros((B, H), np.float32)
    dropped = 0
    for b, s in enumerate(segments):
        n = len(s)
        a, r = gae(s, discount, lam)
        obs[b, :n], goal[b, :n] = s.obs, s.goal
        actions[b, :n], logp[b, :n] = s.actions, s.logp
        adv[b, :n], ret[b, :n] = a, r
        starts[b, :n] = s.starts
        h0[b] = s.h0
        fresh = (version - s.versions) <= max_lag
        dropped += int((~fresh).sum())
        mask[b, :n] = fresh
    t = lambda x: torch.as_tensor(x, device=device)  # noqa: E731
    return PPOBatch(t(obs), t(goal), t(actions), t(logp), t(adv), t(ret), t(starts), t(h0),
                    t(mask), dropped, sum(len(s) for s in segments))


def ppo_loss(net: PolicyNet, batch: PPOBatch, clip: float, value_coef: float,
             entropy_coef: float) -> tuple[torch.Tensor, dict[str, float]]:
    """Clipped surrogate + value MSE - entropy bonus, averaged over masked steps."""
    logits, values, _ = net(batch.obs, batch.goal, batch.h0, batch.starts)
    logp_all = torch.log_softmax(logits, -1)
    logp = logp_all.gather(-1, batch.actions.unsqueeze(-1)).squeeze(-1)
    m = batch.mask.to(logits.dtype)
    n = m.sum().clamp(min=1.0)
    adv = batch.adv
    mean = (adv * m).sum() / n
    std = (((adv - mean) ** 2 * m).sum() / n).sqrt()
    adv = (adv - mean) / (std + 1e-8)
    ratio = torch.exp(logp - batch.logp)        # against the behaviour policy
    surr = torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv)
    policy_loss = -(surr * m).sum() / n
    value_loss = (((values - batch.returns) ** 2) * m).sum() / n
    entropy = (-(logp_all.exp() * logp_all).sum(-1) * m).sum() / n
    loss = policy_loss + value_coef * value_loss - entropy_coef * entropy
    with torch.no_grad():
        clipfrac = (((ratio - 1).abs() > clip).to(m.dtype) * m).sum() / n
        approx_kl = (((ratio - 1) - torch.log(ratio)) * m).sum() / n
    return loss, {"policy_loss": float(policy_loss.detach()),
                  "value_loss": float(value_loss.detach()),
                  "entropy": float(entropy.detach()), "clipfrac": float(clipfrac),
                  "approx_kl": float(approx_kl)}


@torch.no_grad()
def goal_sensitivity(net: PolicyNet, batch: PPOBatch, seed: int = 0) -> float:
    """How much the policy listens to its goal: the mean total variation between
    pi(. | o, g) and pi(. | o, g') over the batch's real steps, g' the goals of the same steps
    shuffled (a fixed permutation, so the figure is comparable update to update). 0: the goal
    is ignored; 1: every shuffled goal flips the action."""
    B, T, D = batch.goal.shape
    flat = batch.goal.reshape(B * T, D)
    gen = torch.Generator().manual_seed(seed)
    other = flat[torch.randperm(B * T, generator=gen)].reshape(B, T, D)
    p, _, _ = net(batch.obs, batch.goal, batch.h0, batch.starts)
    q, _, _ = net(batch.obs, other, batch.h0, batch.starts)
    tv = 0.5 * (torch.softmax(p, -1) - torch.softmax(q, -1)).abs().sum(-1)
    m = batch.mask.to(tv.dtype)
    return float((tv * m).sum() / m.sum().clamp(min=1.0))
