"""The hierarchical navigator composes a local policy that only knows neighbouring goals."""

from __future__ import annotations

import dataclasses
from collections import deque

import numpy as np
import pytest
import torch

from dgmem.common.graphview import GraphView
from dgmem.common.messages import ImitationBatch
from dgmem.navigation.navigator import Navigator
from dgmem.services.learner.learner import Learner
from tests.unit.learner.toy import D, N, onehot


class LineGraph:
    """Nodes 0..N-1 on a line, edges between neighbours, one-hot features."""

    def node_features(self):
        return np.arange(N, dtype=np.int64), np.stack([onehot(i) for i in range(N)])

    def path(self, a, b, radius=0.0, min_cos=1.0, hops=2):
        prev = {a: None}
        q = deque([a])
        while q:
            n = q.popleft()
            for m in (n - 1, n + 1):
                if 0 <= m < N and m not in prev:
                    prev[m] = n
                    q.append(m)
        if b not in prev:
            return None
        out = [b]
        while prev[out[-1]] is not None:
            out.append(prev[out[-1]])
        return out[::-1]


@pytest.fixture(scope="module")
def local_policy(cfg):
    """A policy cloned only on one-step trajectories between neighbouring nodes."""
    lc = dataclasses.replace(cfg.learner, lr=1e-3, il_epochs=30)
    learner = Learner(lc, D, 3, 0.1, seed=0)
    rows = [(i, j) for i in range(N) for j in (i - 1, i + 1) if 0 <= j < N]
    obs = np.stack([onehot(i) for i, _ in rows])[:, None]
    goal = np.stack([onehot(j) for _, j in rows])
    actions = np.array([[0 if j > i else 1] for i, j in rows])
    batch = ImitationBatch(obs=obs.astype(np.float32), goal=goal, actions=actions,
                           mask=np.ones((len(rows), 1), bool))
    for _ in range(8):
        learner.il_phase([batch])
    return learner.net


def run(nav: Navigator, start: int, goal: int | np.ndarray,
        kidnap: dict[int, int] | None = None, max_steps: int = 40):
    """Walk the line from ``start`` toward ``goal`` (a cell, or a goal feature); (end, steps)."""
    nav.reset(onehot(goal) if isinstance(goal, int) else goal)
    pos, steps = start, 0
    while steps < max_steps:
        if kidnap and steps in kidnap:
            pos = kidnap[steps]
        a = nav.step(onehot(pos))
        if a is None:
            break
        pos = int(np.clip(pos + (1 if a == 0 else -1 if a == 1 else 0), 0, N - 1))
        steps += 1
    return pos, steps


def test_reaches_every_goal_through_subgoals(local_policy, cfg):
    nav = Navigator(LineGraph(), local_policy, cfg.eval)
    assert isinstance(LineGraph(), GraphView)
    for start in range(N):
        for goal in range(N):
            pos, steps = run(nav, start, goal)
            assert pos == goal and nav.state.stopped, (start, goal, pos)
            assert steps == abs(goal - start)          # shortest path, no dithering


def test_replans_when_lost(local_policy, cfg):
    nav = Navigator(LineGraph(), local_policy, cfg.eval)
    pos, _ = run(nav, 0, 6, kidnap={2: 5, 3: 0})      # pushed ahead, then all the way back
    assert pos == 6 and nav.state.stopped
    assert nav.state.replans >= 1


def test_goal_localization_uses_the_value_among_similar_nodes(local_policy, cfg):
    nav = Navigator(LineGraph(), local_policy, dataclasses.replace(cfg.eval, top_k=1))
    assert nav.localize_goal(onehot(3)) == 3
    with pytest.raises(ValueError, match="no nodes"):
        class Empty(LineGraph):
            def node_features(self):
                return np.zeros(0, np.int64), np.zeros((0, D), np.float32)
        Navigator(Empty(), local_policy, cfg.eval)


class FixedPolicy(torch.nn.Module):
    """A stand-in local policy with fixed action preferences (logits), value 0."""

    gru_size = 4

    def __init__(self, logits):
        super().__init__()
        self.logits = torch.tensor(logits, dtype=torch.float32)

    def initial_state(self, batch=1, device="cpu"):
        return torch.zeros(batch, self.gru_size)

    def forward(self, obs, goal, h0, starts=None):
        B, T, _ = obs.shape
        return self.logits.expand(B, T, -1), torch.zeros(B, T), h0


class ShortLine(LineGraph):
    """The line without its last cell: nodes 0..N-2."""

    def node_features(self):
        return np.arange(N - 1, dtype=np.int64), np.stack([onehot(i) for i in range(N - 1)])


def test_stops_on_the_goal_view_past_the_goal_node(cfg):
    # the goal view (cell N-1) is no node: it is localized at its neighbour N-2; driving on
    # from there, the navigator stops where the view matches the goal image
    goal = 0.6 * onehot(N - 2) + 0.8 * onehot(N - 1)
    nav = Navigator(ShortLine(), FixedPolicy([2.0, 0.0, 0.0]),
                    dataclasses.replace(cfg.eval, stop_cos=0.75))
    pos, _ = run(nav, 3, goal, max_steps=10)
    assert nav.state.goal_node == N - 2
    assert nav.state.stopped and pos == N - 1


def test_a_move_that_changes_nothing_is_not_repeated(cfg):
    # the policy prefers "left" (1), then "right" (0); at cell 0 left is a wall
    nav = Navigator(LineGraph(), FixedPolicy([1.0, 2.0, 0.0]), cfg.eval)
    nav.reset(onehot(3))
    assert nav.step(onehot(0)) == 1          # into the wall: the view stays the same
    assert nav.step(onehot(0)) == 0          # not again: the best untried action
    assert nav.step(onehot(1)) == 1          # a new view: preferences as before


def test_localization_keeps_to_the_graph_neighbourhood(local_policy, cfg):
    # a view equally like node 1 (next to where the robot was) and node 5 (far away) is
    # localized at node 1; with no history, either may be taken
    nav = Navigator(LineGraph(), local_policy, cfg.eval)
    nav.reset(onehot(3))
    nav.step(onehot(0))
    view = (onehot(1) * 0.70 + onehot(5) * 0.71)
    view /= np.linalg.norm(view)
    assert nav._keep_local(view, 5) == 1


class _LeftLeaning(torch.nn.Module):
    """A 'policy' that prefers moving left (action 1) everywhere, 0.6 against 0.4 for right:
    greedy, it never gets past node 1 toward a goal on the right."""

    gru_size = 4

    def initial_state(self, batch=1, device="cpu"):
        return torch.zeros(batch, 4)

    def forward(self, obs, goal, h0, starts=None):
        B, T, _ = obs.shape
        logits = torch.log(torch.tensor([0.4, 0.6, 1e-6])).expand(B, T, 3)
        return logits, torch.zeros(B, T), h0


def test_beside_a_node_the_subgoal_is_the_next_node(local_policy, cfg):
    """Rule 8: the view lies between nodes 1 and 2 (nearer 1): localized at node 1, the robot
    heads for node 2 at once instead of first walking back to node 1's own view."""
    nav = Navigator(LineGraph(), local_policy, cfg.eval)
    nav.reset(onehot(5))
    beside = onehot(1) * 0.8 + onehot(2) * 0.6          # cosine 0.8 with node 1 (< reach_cos)
    nav.step(beside / np.linalg.norm(beside))
    assert nav.state.current == 1 and nav.state.subgoal == 2


def test_the_goal_view_stops_the_robot_one_edge_from_the_goal_node(local_policy, cfg):
    """Rule 5: a goal view localized at a neighbouring node is recognised on the way there
    (the robot does not walk to the neighbour and back)."""
    nav = Navigator(LineGraph(), local_policy, cfg.eval)
    nav.reset(onehot(4))
    nav.state.goal_node = 3                  # as if the goal image had localized at node 3
    assert nav.step(onehot(5)) is not None   # not the goal view
    assert nav.step(onehot(4)) is None and nav.state.stopped
    nav.reset(onehot(4))
    nav.state.goal_node = 1                  # two edges away: the view alone is not enough
    assert nav.step(onehot(4)) is not None




class BesideLine(LineGraph):
    """The line plus node N: beside node 1, joined to it alone (two nodes at one place)."""

    def node_features(self):
        ids, feats = super().node_features()
        extra = onehot(1) * 0.96 + onehot(0) * 0.28         # like node 1, not quite
        return np.append(ids, N), np.vstack([feats, extra / np.linalg.norm(extra)])

    def path(self, a, b, radius=0.0, min_cos=1.0, hops=2):
        if a == N:
            rest = super().path(1, b)
            return None if rest is None else [N, *rest]
        if b == N:
            rest = super().path(a, 1)
            return None if rest is None else [*rest, N]
        return super().path(a, b)


def test_a_subgoal_that_looks_reached_is_planned_from_not_the_neighbour(cfg):
    """Rule 4: localized at the node beside node 1 while the view already matches subgoal 2,
    the navigator plans on from 2 (subgoal 3); planning from the neighbour handed back node 1
    (then 2 again, for ever: the studio loop traced in docs/learning.md). Its plan runs back
    through node 1, a subgoal just reached: the robot is behind, not off the path."""
    nav = Navigator(BesideLine(), FixedPolicy([2.0, 0.0, 0.0]), cfg.eval)
    nav.reset(onehot(5))
    nav.step(onehot(0))
    nav.step(onehot(1))
    assert (nav.state.current, nav.state.subgoal) == (1, 2)
    nav.localize = lambda obs: N                               # type: ignore[method-assign]
    nav.step(onehot(2))                                        # sees subgoal 2, localized beside 1
    assert nav.state.current == N and nav.state.subgoal == 3
    nav.step(onehot(2))                                        # still beside 1: not off the path
    assert nav.state.subgoal == 3 and nav.state.replans == 0


def test_off_the_path_means_far_from_the_subgoal(cfg):
    """Rule 4: a localization two steps from the subgoal whose own plan runs elsewhere keeps
    the subgoal; one farther away re-plans."""
    nav = Navigator(LineGraph(), FixedPolicy([2.0, 0.0, 0.0]), cfg.eval)
    nav.reset(onehot(6))
    nav.step(onehot(2))
    assert nav.state.subgoal == 3
    nav._plans[(1, 6)] = [1, 0, 6]           # as if node 1's plan took another way
    nav.localize = lambda obs: 1              # type: ignore[method-assign]
    nav.step(onehot(1))
    assert nav.state.subgoal == 3 and nav.state.replans == 0
    nav._plans[(0, 6)] = [0, 6]
    nav.localize = lambda obs: 0              # type: ignore[method-assign]
    nav.step(onehot(0))                       # three steps from subgoal 3: lost
    assert nav.state.replans == 1 and nav.state.subgoal == 6
