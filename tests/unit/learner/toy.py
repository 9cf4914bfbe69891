"""A tiny goal-reaching task for learner tests: a line of cells, one-hot features."""

from __future__ import annotations

import numpy as np
import torch

from dgmem.common.messages import Segment

N = 7          # cells
D = 8          # feature width (one-hot, padded)


def onehot(i: int) -> np.ndarray:
    v = np.zeros(D, np.float32)
    v[i] = 1.0
    return v


class LineEnvs:
    """E independent line worlds; actions 0 = right, 1 = left, 2 = stay."""

    def __init__(self, n_envs: int, seed: int, max_steps: int = 12) -> None:
        self.rng = np.random.default_rng(seed)
        self.E = n_envs
        self.max_steps = max_steps
        self.pos = self.rng.integers(N, size=n_envs)
        self.goal = np.array([self._new_goal(p) for p in self.pos])
        self.t = np.zeros(n_envs, int)
        self.start = np.ones(n_envs, bool)
        self.successes = 0
        self.episodes = 0

    def _new_goal(self, pos: int) -> int:
        g = int(self.rng.integers(N - 1))
        return g + (g >= pos)

    def features(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.stack([onehot(p) for p in self.pos]), np.stack([onehot(g) for g in self.goal]))

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rewards = np.zeros(self.E, np.float32)
        dones = np.zeros(self.E, bool)
        for e, a in enumerate(actions):
            d = abs(self.pos[e] - self.goal[e])
            move = 1 if a == 0 else -1 if a == 1 else 0
            self.pos[e] = int(np.clip(self.pos[e] + move, 0, N - 1))
            rewards[e] = 0.1 * (d - abs(self.pos[e] - self.goal[e])) - 0.01
            self.t[e] += 1
            self.start[e] = False
            if self.pos[e] == self.goal[e]:
                rewards[e] += 1.0
                dones[e] = True
                self.successes += 1
            if dones[e] or self.t[e] >= self.max_steps:
                self.episodes += 1
                self.goal[e] = self._new_goal(self.pos[e])
                self.t[e] = 0
                self.start[e] = True
        return rewards, dones


def collect(net, envs: LineEnvs, h: torch.Tensor, T: int, version: int
            ) -> tuple[list[Segment], torch.Tensor]:
    """T steps of every env with ``net``; one Segment per env."""
    E = envs.E
    buf = {k: [] for k in ("obs", "goal", "actions", "logp", "values", "rewards", "starts",
                           "dones", "truncs")}
    h0 = h.clone()
    for _ in range(T):
        o, g = envs.features()
        starts = envs.start.copy()
        a, logp, v, h = net.act(torch.as_tensor(o), torch.as_tensor(g), h,
                                torch.as_tensor(starts))
        r, d = envs.step(a.numpy())
        trunc = envs.start & ~d                    # timed out: a new goal without arriving
        for k, x in zip(buf, (o, g, a.numpy(), logp.numpy(), v.numpy(), r, starts, d, trunc)):
            buf[k].append(x)
    o, g = envs.features()
    with torch.no_grad():
        _, _, boot, _ = net.act(torch.as_tensor(o), torch.as_tensor(g), h,
                                torch.as_tensor(envs.start.copy()))
    segs = []
    for e in range(E):
        segs.append(Segment(
            obs=np.stack([x[e] for x in buf["obs"]]), goal=np.stack([x[e] for x in buf["goal"]]),
            actions=np.array([x[e] for x in buf["actions"]], np.int64),
            logp=np.array([x[e] for x in buf["logp"]], np.float32),
            values=np.array([x[e] for x in buf["values"]], np.float32),
            rewards=np.array([x[e] for x in buf["rewards"]], np.float32),
            starts=np.array([x[e] for x in buf["starts"]], bool),
            dones=np.array([x[e] for x in buf["dones"]], bool),
            truncs=np.array([x[e] for x in buf["truncs"]], bool),
            versions=np.full(T, version, np.int64), h0=h0[e].numpy().copy(),
            bootstrap=float(boot[e]), actor=f"env{e}"))
    return segs, h


def greedy_success(net, episodes: int = 200, seed: int = 123) -> float:
    """Fraction of fresh episodes solved greedily within the step limit."""
    rng = np.random.default_rng(seed)
    wins = 0
    for _ in range(episodes):
        pos = int(rng.integers(N))
        g = int(rng.integers(N - 1))
        g += g >= pos
        h = net.initial_state(1)
        start = torch.ones(1, dtype=torch.bool)
        for _t in range(12):
            a, _, _, h = net.act(torch.as_tensor(onehot(pos))[None],
                                 torch.as_tensor(onehot(g))[None], h, start, greedy=True)
            start = torch.zeros(1, dtype=torch.bool)
            a = int(a)
            pos = int(np.clip(pos + (1 if a == 0 else -1 if a == 1 else 0), 0, N - 1))
            if pos == g:
                wins += 1
                break
    return wins / episodes
