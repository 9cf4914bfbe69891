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

With K envs (``ActorCore(encoder, policy, envs=K)``), ``decide_batch(images)`` gives the K
decisions from one encoder call and one policy forward, and ``set_goal(g, k)`` sets env k's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from dgmem.common.messages import Goal
from dgmem.models.policy import PolicyNet
from dgmem.models.weights import apply_weights, read_metadata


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
    """Acts with the current policy toward the current subgoal, for ``envs`` robots at once.

    Each env k has its own GRU state, reset flag, goal episode, goal and subgoal (set by the
    goal messages of its own env id); :meth:`decide_batch` encodes the K frames in one
    encoder call and runs one batched policy forward over them (a batch-of-one
    forward is mostly framework overhead). With one env, :meth:`decide` is the same single
    forward as before, and ``episode``, ``subgoal``, ``goal_feature`` read env 0.
    """

    def __init__(self, encoder, policy: PolicyNet, seed: int = 0, envs: int = 1,
                 explore_eps: float = 0.0) -> None:
        """``explore_eps``: the share of each action drawn uniformly (``learner.explore_eps``;
        the recorded log-probability is the mixture's, so PPO's ratio stays true)."""
        if envs < 1:
            raise ValueError(f"an actor core steps at least one env, got {envs}")
        self.encoder = encoder
        self.policy = policy.eval()
        self.envs = int(envs)
        self.version = 0
        self.run_steps = 0          # the run's env-step count of the newest weights applied
        self.h = policy.initial_state(self.envs)           # [K, H]
        self.starts = [True] * self.envs
        self.episodes = [0] * self.envs
        self.goals = [-1] * self.envs
        self.subgoals = [-1] * self.envs
        self.goal_features = np.zeros((self.envs, encoder.dim), np.float32)
        self.gen = torch.Generator().manual_seed(seed)
        self.explore_eps = float(explore_eps)

    # env 0's state, by the names a one-env actor has always had
    @property
    def episode(self) -> int:
        return self.episodes[0]

    @property
    def goal(self) -> int:
        return self.goals[0]

    @property
    def subgoal(self) -> int:
        return self.subgoals[0]

    @property
    def start(self) -> bool:
        return self.starts[0]

    @property
    def goal_feature(self) -> np.ndarray:
        return self.goal_features[0]

    def set_goal(self, g: Goal, env: int = 0) -> None:
        """A new goal episode or subgoal of env ``env`` resets that env's GRU state (only
        that env's) before its next decision."""
        if g.episode != self.episodes[env] or g.subgoal != self.subgoals[env]:
            self.starts[env] = True
        self.episodes[env], self.goals[env], self.subgoals[env] = g.episode, g.goal, g.subgoal
        self.goal_features[env] = g.feature          # a copy into the writable [K, D] buffer

    def apply_weights(self, blob: bytes) -> int:
        """Load checked weights (a :class:`WeightsError` leaves the old ones in place); their
        ``env_steps`` metadata, when there, moves :attr:`run_steps` (never back)."""
        self.version = apply_weights(blob, self.policy)
        steps = read_metadata(blob).get("env_steps", "")
        if steps.isdigit():
            self.run_steps = max(self.run_steps, int(steps))
        return self.version

    def feature(self, image: np.ndarray) -> np.ndarray:
        return self.encoder.encode([image])[0]

    def decide(self, image: np.ndarray, feature: np.ndarray | None = None) -> Decision:
        """Env 0's decision (an actor with one env)."""
        f = self.feature(image) if feature is None else feature
        return self._decide(np.asarray(f, np.float32)[None], [0])[0]

    def decide_batch(self, images: Sequence[np.ndarray], envs: Sequence[int] | None = None
                     ) -> list[Decision]:
        """The decisions of envs ``envs`` (default: all, in order) on their ``images``: one
        encoder call over the frames, one policy forward over the envs' GRU states."""
        envs = list(range(self.envs)) if envs is None else list(envs)
        if len(images) != len(envs):
            raise ValueError(f"{len(images)} images for {len(envs)} envs")
        return self._decide(np.asarray(self.encoder.encode(list(images)), np.float32), envs)

    def _decide(self, feats: np.ndarray, envs: list[int]) -> list[Decision]:
        idx = envs if len(envs) != self.envs else None         # None: every env, in order
        h = self.h if idx is None else self.h[idx]
        starts = [self.starts[k] for k in envs]
        goal = self.goal_features if idx is None else self.goal_features[idx]
        hidden = h.numpy().copy()
        a, logp, v, h2 = self.policy.act(torch.as_tensor(feats), torch.as_tensor(goal), h,
                                         torch.tensor(starts), generator=self.gen,
                                         explore_eps=self.explore_eps)
        # never in place: the state may be an inference-mode tensor
        self.h = h2 if idx is None else self.h.index_copy(0, torch.tensor(idx), h2)
        out = []
        for i, k in enumerate(envs):
            if starts[i]:
                hidden[i] = 0.0      # the state the policy actually used
            self.starts[k] = False
            out.append(Decision(feats[i], int(a[i]), float(logp[i]), float(v[i]), hidden[i],
                                starts[i], self.version, self.episodes[k], self.subgoals[k]))
        return out
