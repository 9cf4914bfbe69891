"""Edge trust: a robot that keeps failing to walk an edge removes it (a door that closed).

The paper's Edge Iteration (§III-B) only ever adds evidence for an edge: its count c_ij
grows each time a robot's localization moves from i to j, and pruning removes weak edges
but keeps a maximum-count spanning forest, so that the graph never splits. In a house that
changes, that keeps forever the busiest edge of all, the one through a doorway that has since
been shut. Evidence *against* an edge has to come from what the robot senses: here, from
attempts to walk it.

An **attempt** at the edge i -> j is a robot localized at i with subgoal j (the coach's plan
step), a neighbour of i. It succeeds when the robot's localization moves to j (DGMem counts
the transition). It **fails** when, still localized at i and aimed at j, the robot

- bumps while facing j's pose (within ``memory.edge_bump_cone_deg``): something stands
  between it and j, or
- has spent ``memory.edge_attempt_steps`` steps on it.

With ``memory.edge_bump_any`` a bump also counts against every other edge of i whose
destination the robot faced, planned or not: a shut door is bumped into by a robot that
explores, whatever its plan. One visit to i gives at most one failure per destination (a
robot pressing against a shut door counts once, not once a step); it counts again after the
robot has been localized elsewhere and come back. A walk of the edge, in either direction,
by any robot, clears its failures: an edge that is there gets walked. Only a move ahead
that moved walks an edge: a localization that changed on a turn or a blocked move jumped
(beside a shut door, pose and view can match the node behind it). After
``memory.edge_fail_limit`` failures with no walk between them the edge is removed, even from
the spanning forest: the graph may split, and a robot reopens the edge by walking it again
(normal edge creation). 0 disables this (frozen trust, the paper's static house).

Nothing here knows the change schedule or the ground truth: only localization (from images
and the noisy pose), the collision flag the robot reports, and the plan's subgoal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dgmem.services.memory.graph import edge_key


@dataclass
class Visit:
    """One stay of an actor at node ``i``: the destination aimed at, for how long, and the
    destinations already failed during this stay."""

    i: int
    j: int = -1
    steps: int = 0
    spent: set[int] = field(default_factory=set)


class EdgeTrust:
    """Failures per edge since it was last walked; each actor's attempt in progress is its
    :class:`Visit`, kept with the rest of its state (:mod:`dgmem.services.memory.actors`)."""

    def __init__(self, fail_limit: int, attempt_steps: int, bump_cone_deg: float,
                 bump_any: bool = False) -> None:
        self.fail_limit = int(fail_limit)
        self.attempt_steps = int(attempt_steps)
        self.cone = math.radians(float(bump_cone_deg))
        self.bump_any = bool(bump_any)
        self.fails: dict[tuple[int, int], int] = {}
        self.failures = 0          # failed attempts counted, ever
        self.removed = 0           # edges removed for them, ever

    @property
    def enabled(self) -> bool:
        return self.fail_limit > 0

    def step(self, visit: Visit | None, at: int | None, aimed: int, now: int | None,
             walked: tuple[int, int] | None, collided: bool, pose: np.ndarray,
             has_edge: Callable[[int, int], bool],
             node_pose: Callable[[int], np.ndarray],
             neighbours: Callable[[int], list[int]] | None = None
             ) -> tuple[Visit | None, list[tuple[int, int]]]:
        """One observation of an actor whose attempt so far is ``visit``: it acted localized
        at ``at`` aimed at ``aimed`` (-1: no subgoal) and is now localized at ``now``;
        ``walked`` is the edge DGMem counted for that move, if any; ``collided`` the robot's
        bump flag, ``pose`` its pose. Returns the actor's visit from now on and the edges to
        remove now."""
        if walked is not None:
            self.fails.pop(edge_key(*walked), None)
        if not self.enabled or at is None:
            return None, []
        if visit is None or visit.i != at:
            visit = Visit(at)
        if now is not None and now != at:
            return None, []                      # it moved on (to j or elsewhere): no verdict
        failed: list[int] = []
        if collided and self.bump_any and neighbours is not None:
            # any edge of i the robot bumped toward, planned or not (memory.edge_bump_any)
            failed += [j for j in neighbours(at) if j not in visit.spent and j != aimed
                       and self._facing(pose, node_pose(j))]
        if aimed >= 0 and aimed != at and has_edge(at, aimed) and aimed not in visit.spent:
            if aimed != visit.j:
                visit.j, visit.steps = aimed, 0
            visit.steps += 1
            if (collided and self._facing(pose, node_pose(aimed))) or \
                    visit.steps >= self.attempt_steps:
                failed.append(aimed)
        return visit, [k for k in (self._fail(at, j, visit) for j in failed) if k is not None]

    def _fail(self, at: int, j: int, visit: Visit) -> tuple[int, int] | None:
        """One failed attempt at (at, j); the edge's key when it is to be removed."""
        visit.spent.add(j)
        self.failures += 1
        key = edge_key(at, j)
        self.fails[key] = self.fails.get(key, 0) + 1
        if self.fails[key] < self.fail_limit:
            return None
        del self.fails[key]
        self.removed += 1
        return key

    def _facing(self, pose: np.ndarray, target: np.ndarray) -> bool:
        dx, dy = float(target[0] - pose[0]), float(target[1] - pose[1])
        if math.hypot(dx, dy) < 1e-6:
            return False
        err = math.remainder(math.atan2(dy, dx) - float(pose[3]), 2 * math.pi)
        return abs(err) <= self.cone
