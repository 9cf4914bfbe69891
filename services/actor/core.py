"""The actor's pure core: features on the actor, the local policy, its GRU state and subgoal.

Both the actor service (over Zenoh) and ``dgmem train`` (in one process) step robots through
this class, so the acting logic has one code path. The loop::

    core = ActorCore(encoder, policy)
    obs = robot.observe()
    while running:
        d = core.decide(obs.image)           # feature, action, log-prob, value, GRU state
        send(d, obs)                         # to the memory: an ObservationRecord
        obs = robot.act(d.action).observation
        for g in goal_updates(): core.set_goal(g)
        for blob in new_weights(): core.apply_weights(blob)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from common.messages import Goal
from services.learner.policy import PolicyNet
from services.learner.weights import apply_weights


@dataclass(frozen=True)
class Decision:
    feature: np.ndarray       # [D] of the current image
    action: int
    logp: float
    value: float
    hidden: np.ndarray        # [H] GRU state before this decision
    start: bool               # the state was reset before this decision
    version: int
    episode: int
    subgoal: int


class ActorCore:
    """Acts with the current policy toward the current subgoal."""

    def __init__(self, encoder, policy: PolicyNet, seed: int = 0) -> None:
        self.encoder = encoder
        self.policy = policy.eval()
        self.version = 0
        self.h = policy.initial_state(1)
        self.start = True
        self.episode = 0
        self.goal = -1
        self.subgoal = -1
        self.goal_feature = np.zeros(encoder.dim, np.float32)
        self.gen = torch.Generator().manual_seed(seed)

    def set_goal(self, g: Goal) -> None:
        """A new goal episode or subgoal resets the GRU state before the next decision."""
        if g.episode != self.episode or g.subgoal != self.subgoal:
            self.start = True
        self.episode, self.goal, self.subgoal = g.episode, g.goal, g.subgoal
        self.goal_feature = np.array(g.feature, np.float32)      # writable: torch reads it

    def apply_weights(self, blob: bytes) -> int:
        """Load checked weights (a :class:`WeightsError` leaves the old ones in place)."""
        self.version = apply_weights(blob, self.policy)
        return self.version

    def feature(self, image: np.ndarray) -> np.ndarray:
        return self.encoder.encode([image])[0]

    def decide(self, image: np.ndarray, feature: np.ndarray | None = None) -> Decision:
        f = self.feature(image) if feature is None else feature
        hidden = self.h[0].numpy().copy()
        start = self.start
        a, logp, v, self.h = self.policy.act(
            torch.as_tensor(f)[None], torch.as_tensor(self.goal_feature)[None], self.h,
            torch.tensor([start]), generator=self.gen)
        if start:
            hidden[:] = 0.0      # the state the policy actually used
        self.start = False
        return Decision(f, int(a[0]), float(logp[0]), float(v[0]), hidden, start, self.version,
                        self.episode, self.subgoal)
