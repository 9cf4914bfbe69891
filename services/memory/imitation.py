"""Imitation data from edge trajectories (paper §III-D, 'Second, ...').

Each stored tau_ij is a demonstration of going from node i to node j: the policy sees
observation k and the goal image (node j's feature) and should take action k. A batch is
padded to its longest trajectory; ``mask`` marks the real steps (padded actions are 0, a valid
index, so a consumer that gathers log-probabilities before masking never indexes out of range).
:meth:`ImitationBatch.to_rollout` gives the learner's wire type, ``dgmem.common.messages``'s.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dgmem.common.messages import ImitationBatch as TrainingBatch
from dgmem.services.memory.graph import Graph


class ImitationBatch(NamedTuple):
    """B demonstrations, padded to T steps (actions and features 0 where ``mask`` is False)."""

    features: np.ndarray        # (B, T, D) float32: observation at each step
    goal_features: np.ndarray   # (B, D) float32: the destination node's feature
    actions: np.ndarray         # (B, T) int64: action taken at each step
    mask: np.ndarray            # (B, T) bool
    lengths: np.ndarray         # (B,) int64
    edges: list[tuple[int, int]]  # (src, dst) node ids of each demonstration

    def to_rollout(self) -> TrainingBatch:
        """The learner's :class:`dgmem.common.messages.ImitationBatch` (obs, goal, actions,
        mask)."""
        return TrainingBatch(obs=self.features, goal=self.goal_features, actions=self.actions,
                             mask=self.mask)


def sample_batch(graph: Graph, rng: np.random.Generator, batch_size: int,
                 max_len: int | None = None) -> ImitationBatch | None:
    """``batch_size`` trajectories drawn uniformly (with replacement) from the edges that have
    one; None when no edge has a trajectory yet. ``max_len`` truncates long ones."""
    trajs = [e.traj for e in graph.edges.values() if e.traj is not None and e.traj.length > 0]
    if not trajs or batch_size < 1:
        return None
    picks = [trajs[int(k)] for k in rng.integers(len(trajs), size=batch_size)]
    lengths = np.array([t.length if max_len is None else min(t.length, max_len) for t in picks])
    t_max, dim = int(lengths.max()), graph.dim
    feats = np.zeros((batch_size, t_max, dim), np.float32)
    acts = np.zeros((batch_size, t_max), np.int64)
    mask = np.zeros((batch_size, t_max), bool)
    goals = np.zeros((batch_size, dim), np.float32)
    for b, (t, n) in enumerate(zip(picks, lengths)):
        feats[b, :n] = t.features[:n]
        acts[b, :n] = t.actions[:n]
        mask[b, :n] = True
        goals[b] = graph.features[t.dst]
    return ImitationBatch(feats, goals, acts, mask, lengths.astype(np.int64),
                          [(t.src, t.dst) for t in picks])
