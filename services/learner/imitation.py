"""The imitation phase, PPG-style (paper §III-D, Eqs. 6-8).

Batches of edge trajectories from DGMem are cloned with cross-entropy to the stored actions,
regularised by beta * KL(pi_old || pi) where pi_old is the policy frozen at the start of the
phase, so that imitation does not undo what PPO learned (Cobbe et al., Phasic Policy
Gradient). The paper writes J^ce as an expectation of log-likelihood; we minimise its negative.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from dgmem.common.messages import ImitationBatch
from dgmem.models.policy import PolicyNet


def batch_tensors(batch: ImitationBatch, device: str = "cpu",
                  weighting: str = "step") -> dict[str, Any]:
    """The batch as tensors, with each real step's loss ``weight``: ``"step"``, every step
    alike (a 7-step walk outweighs a one-step hindsight demonstration 7 to 1); ``"row"``,
    every demonstration alike (its steps share a weight of 1)."""
    B, T, _ = batch.obs.shape
    # rows sorted by length and run in buckets of similar length (:func:`il_logits`): half a
    # batch is one-step hindsight demonstrations, which padded to the longest walk cost as
    # much as it; the order of rows does not change any loss or accuracy
    lengths = np.asarray(batch.mask, bool).sum(1)
    order = np.argsort(lengths, kind="stable")
    idx = torch.as_tensor(order, device=device)
    obs = torch.as_tensor(batch.obs, device=device)[idx]
    goal = torch.as_tensor(batch.goal, device=device)[idx].unsqueeze(1).expand(B, T, -1)
    starts = torch.zeros(B, T, dtype=torch.bool, device=device)
    starts[:, 0] = True
    mask = torch.as_tensor(batch.mask, device=device)[idx]
    weight = mask.to(torch.float32)
    if weighting == "row":
        weight = weight / weight.sum(1, keepdim=True).clamp(min=1.0)
    return {"obs": obs, "goal": goal.contiguous(), "starts": starts,
            "actions": torch.as_tensor(batch.actions, device=device)[idx],
            "mask": mask, "weight": weight,
            "buckets": _buckets(lengths[order].tolist(), T)}


def _buckets(sorted_lengths: list[int], T: int) -> list[tuple[int, int, int]]:
    """(first row, end row, steps) of each run of rows whose lengths share a power-of-two
    range (1, 2, 3-4, 5-8, ...), trimmed to the longest of them."""
    out: list[tuple[int, int, int]] = []
    start = 0
    for i in range(1, len(sorted_lengths) + 1):
        if i == len(sorted_lengths) or _band(sorted_lengths[i]) != _band(sorted_lengths[start]):
            out.append((start, i, max(1, min(T, sorted_lengths[i - 1]))))
            start = i
    return out


def _band(n: int) -> int:
    return max(0, int(n) - 1).bit_length()


def il_accuracy(logits: torch.Tensor, t: dict[str, Any]) -> float:
    """Share of real steps whose most likely action is the stored one."""
    m = t["mask"].to(logits.dtype)
    hit = (logits.argmax(-1) == t["actions"]).to(m.dtype) * m
    return float(hit.sum() / m.sum().clamp(min=1.0))


def il_logits(net: PolicyNet, t: dict[str, Any]) -> torch.Tensor:
    """Logits [B, T, A] of every row from its own start; each bucket of rows runs only its
    own steps (the logits beyond them are 0, and masked)."""
    obs, goal, starts = t["obs"], t["goal"], t["starts"]
    buckets = t.get("buckets") or [(0, obs.shape[0], obs.shape[1])]
    T = obs.shape[1]
    parts = []
    for a, b, n in buckets:
        h0 = net.initial_state(b - a, obs.device)
        logits, _, _ = net(obs[a:b, :n], goal[a:b, :n], h0, starts[a:b, :n])
        parts.append(torch.nn.functional.pad(logits, (0, 0, 0, T - n)))
    return torch.cat(parts, 0)


def il_loss(net: PolicyNet, t: dict[str, Any], old_logits: torch.Tensor,
            beta: float) -> tuple[torch.Tensor, dict[str, float]]:
    """Cross-entropy to the stored actions + beta * KL(pi_old || pi) over real steps."""
    logits = il_logits(net, t)
    logp = torch.log_softmax(logits, -1)
    m = t.get("weight", t["mask"]).to(logp.dtype)
    n = m.sum().clamp(min=1e-8)
    ce = -(logp.gather(-1, t["actions"].unsqueeze(-1)).squeeze(-1) * m).sum() / n   # Eq. 6
    old_logp = torch.log_softmax(old_logits, -1)
    kl = ((old_logp.exp() * (old_logp - logp)).sum(-1) * m).sum() / n               # Eq. 7
    loss = ce + beta * kl                                                            # Eq. 8
    with torch.no_grad():
        acc = il_accuracy(logits, t)
    return loss, {"il_ce": float(ce.detach()), "il_kl": float(kl.detach()),
                  "il_accuracy": acc}
