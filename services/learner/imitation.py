"""The imitation phase, PPG-style (paper §III-D, Eqs. 6-8).

Batches of edge trajectories from DGMem are cloned with cross-entropy to the stored actions,
regularised by beta * KL(pi_old || pi) where pi_old is the policy frozen at the start of the
phase, so that imitation does not undo what PPO learned (Cobbe et al., Phasic Policy
Gradient). The paper writes J^ce as an expectation of log-likelihood; we minimise its negative.
"""

from __future__ import annotations

import torch

from common.messages import ImitationBatch
from services.learner.policy import PolicyNet


def batch_tensors(batch: ImitationBatch, device: str = "cpu",
                  weighting: str = "step") -> dict[str, torch.Tensor]:
    """The batch as tensors, with each real step's loss ``weight``: ``"step"``, every step
    alike (a 7-step walk outweighs a one-step hindsight demonstration 7 to 1); ``"row"``,
    every demonstration alike (its steps share a weight of 1)."""
    B, T, _ = batch.obs.shape
    obs = torch.as_tensor(batch.obs, device=device)
    goal = torch.as_tensor(batch.goal, device=device).unsqueeze(1).expand(B, T, -1)
    starts = torch.zeros(B, T, dtype=torch.bool, device=device)
    starts[:, 0] = True
    mask = torch.as_tensor(batch.mask, device=device)
    weight = mask.to(torch.float32)
    if weighting == "row":
        weight = weight / weight.sum(1, keepdim=True).clamp(min=1.0)
    return {"obs": obs, "goal": goal.contiguous(), "starts": starts,
            "actions": torch.as_tensor(batch.actions, device=device),
            "mask": mask, "weight": weight}


def il_accuracy(logits: torch.Tensor, t: dict[str, torch.Tensor]) -> float:
    """Share of real steps whose most likely action is the stored one."""
    m = t["mask"].to(logits.dtype)
    hit = (logits.argmax(-1) == t["actions"]).to(m.dtype) * m
    return float(hit.sum() / m.sum().clamp(min=1.0))


def il_logits(net: PolicyNet, t: dict[str, torch.Tensor]) -> torch.Tensor:
    h0 = net.initial_state(t["obs"].shape[0], t["obs"].device)
    logits, _, _ = net(t["obs"], t["goal"], h0, t["starts"])
    return logits


def il_loss(net: PolicyNet, t: dict[str, torch.Tensor], old_logits: torch.Tensor,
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
