"""The learner core: PPO updates, imitation phases and the policy version, in one object.

Cadence (documented in docs/learning.md): every call to :meth:`update` with ``nsteps`` steps
from each actor runs ``epochs`` PPO epochs over ``minibatches`` minibatches; after every
``il_every``-th PPO update, if imitation batches are given, one imitation phase runs
``il_epochs`` passes over them. Each update bumps the policy version by one; the learner
service publishes the weights with that version.

The learning rate decays linearly from ``lr`` to ``lr_final`` over ``total_steps``
environment steps (paper, Implementation Details).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import torch

from dgmem.common.config import LearnerConfig
from dgmem.common.messages import ImitationBatch, Segment
from dgmem.models.policy import PolicyNet, policy_for
from dgmem.services.learner.imitation import batch_tensors, il_accuracy, il_logits, il_loss
from dgmem.services.learner.ppo import PPOBatch, goal_sensitivity, make_batch, ppo_loss


class _Means:
    """Running means of a loop's stats (every minibatch or imitation step counts once)."""

    def __init__(self) -> None:
        self.sums: dict[str, float] = {}
        self.n: dict[str, int] = {}

    def add(self, stats: dict[str, float]) -> None:
        for k, v in stats.items():
            self.sums[k] = self.sums.get(k, 0.0) + float(v)
            self.n[k] = self.n.get(k, 0) + 1

    def means(self) -> dict[str, float]:
        return {k: self.sums[k] / self.n[k] for k in self.sums}


@dataclass
class Counters:
    """Step counters kept in checkpoints."""

    version: int = 0
    updates: int = 0
    il_phases: int = 0
    env_steps: int = 0
    dropped_stale: int = 0
    rejected_segments: int = 0
    last_stats: dict[str, float] = field(default_factory=dict)


class Learner:
    """PPO + imitation over one :class:`PolicyNet`; pure torch, no transport."""

    def __init__(self, cfg: LearnerConfig, feature_dim: int, n_actions: int, beta: float,
                 seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.cfg = cfg
        self.beta = float(beta)
        self.feature_dim = int(feature_dim)
        self.n_actions = int(n_actions)
        self.device = cfg.device
        self.net: PolicyNet = policy_for(cfg, feature_dim, n_actions, cfg.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, eps=1e-5)
        self.c = Counters()
        self.pending_il: list[ImitationBatch] = []
        """Imitation batches received since the last phase: all of them train at the next
        phase (none is dropped between phases), the oldest beyond the bound first out."""

    # -- schedule -------------------------------------------------------------------------
    def lr_now(self) -> float:
        """Linear decay from ``lr`` to ``lr_final`` over ``total_steps`` (a resolved config:
        ``dgmem.common.config.learner_config``); 0 is a run of unknown length: no schedule."""
        if self.cfg.total_steps <= 0:
            return self.cfg.lr
        frac = min(1.0, self.c.env_steps / self.cfg.total_steps)
        return self.cfg.lr + (self.cfg.lr_final - self.cfg.lr) * frac

    def _set_lr(self) -> None:
        for g in self.opt.param_groups:
            g["lr"] = self.lr_now()

    def _step(self, loss: torch.Tensor) -> None:
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.cfg.max_grad_norm)
        self.opt.step()

    # -- PPO ------------------------------------------------------------------------------
    def accept(self, segments: list[Segment]) -> list[Segment]:
        """Validated segments; malformed ones are counted and dropped."""
        ok = []
        for s in segments:
            try:
                s.validate(self.feature_dim, self.net.gru_size, self.n_actions)
                ok.append(s)
            except ValueError:
                self.c.rejected_segments += 1
        return ok

    def ppo_update(self, segments: list[Segment]) -> dict[str, float]:
        segments = self.accept(segments)
        if not segments:
            return {}
        batch = make_batch(segments, self.c.version, self.cfg.max_policy_lag,
                           self.cfg.discount, self.cfg.gae_lambda, self.device)
        self.c.env_steps += batch.steps
        self.c.dropped_stale += batch.dropped
        means = _Means()
        if batch.mask.any():
            self._set_lr()
            B = batch.obs.shape[0]
            for _ in range(self.cfg.epochs):
                order = torch.randperm(B)
                for idx in order.chunk(max(1, min(self.cfg.minibatches, B))):
                    sub = PPOBatch(batch.obs[idx], batch.goal[idx], batch.actions[idx],
                                   batch.logp[idx], batch.adv[idx], batch.returns[idx],
                                   batch.starts[idx], batch.h0[idx], batch.mask[idx], 0, 0)
                    loss, got = ppo_loss(self.net, sub, self.cfg.clip, self.cfg.value_coef,
                                         self.cfg.entropy_coef)
                    means.add(got)
                    self._step(loss)
        stats = means.means()
        if batch.mask.any():
            stats["goal_sensitivity"] = goal_sensitivity(self.net, batch)
        stats.update({"dropped_stale": float(batch.dropped), "lr": self.lr_now()})
        return stats

    # -- imitation ------------------------------------------------------------------------
    def il_phase(self, batches: list[ImitationBatch]) -> dict[str, float]:
        """One PPG-style imitation phase over ``batches`` (paper §III-D). Reports the means
        over its steps, and ``il_accuracy_heldout``: the accuracy of the policy *before* the
        phase on these batches, which it has never trained on (a fresh draw from the graph:
        an edge may have been drawn before, a batch never)."""
        if not batches:
            return {}
        self._set_lr()
        tensors = [batch_tensors(b, self.device, self.cfg.il_weighting) for b in batches]
        old = copy.deepcopy(self.net).eval()
        with torch.no_grad():
            old_logits = [il_logits(old, t) for t in tensors]
        held = sum(il_accuracy(ol, t) for t, ol in zip(tensors, old_logits)) / len(tensors)
        means = _Means()
        for _ in range(self.cfg.il_epochs):
            for t, ol in zip(tensors, old_logits):
                loss, got = il_loss(self.net, t, ol, self.beta)
                means.add(got)
                self._step(loss)
        self.c.il_phases += 1
        return {**means.means(), "il_accuracy_heldout": held,
                "il_batches_trained": float(len(batches))}

    # -- the cadence ----------------------------------------------------------------------
    def update(self, segments: list[Segment], imitation: list[ImitationBatch] | None = None
               ) -> dict[str, float]:
        """One PPO update, then an imitation phase when the cadence says so; new version."""
        stats = self.ppo_update(segments)
        self.c.updates += 1
        if imitation:
            self.pending_il.extend(imitation)
            del self.pending_il[:-max(1, self.cfg.il_max_pending)]
        stats["il_batches_trained"] = 0.0
        if self.pending_il and self.c.updates % max(1, self.cfg.il_every) == 0:
            stats.update(self.il_phase(self.pending_il))
            self.pending_il = []
        self.c.version += 1
        stats["version"] = float(self.c.version)
        self.c.last_stats = stats
        return stats

    # -- state ----------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"model": self.net.state_dict(), "optimizer": self.opt.state_dict(),
                "counters": {k: v for k, v in vars(self.c).items() if k != "last_stats"},
                "torch_rng": torch.get_rng_state(),
                "shape": {"feature_dim": self.feature_dim, "n_actions": self.n_actions,
                          "gru_size": self.net.gru_size, "fc_sizes": list(self.cfg.fc_sizes),
                          "input_norm": bool(self.net.input_norm)}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["model"])
        self.opt.load_state_dict(state["optimizer"])
        for k, v in state["counters"].items():
            setattr(self.c, k, int(v))
        torch.set_rng_state(state["torch_rng"])
