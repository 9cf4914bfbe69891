"""The ground-truth expert: the fewest robot actions to a target, planned on the occupancy grid.

Evaluation only (it reads the ground-truth map, like ``groundtruth.py``): it stands in for a
perfect local policy, so that evaluation can tell what the graph allows from what the learned
policy achieves. It plans in the robot's own discrete actions (MoveAhead ``move_step`` m along
the heading, TurnLeft / TurnRight ``turn_deg``; ``services/actor/sim/robot.py``), because a
grid path is not something the robot can execute: every heading change costs actions, and
positions lie wherever 0.25 m moves at 30-degree headings put them, not on cell centres.

The search is A* over (position, heading) states with unit action costs and an admissible
heuristic: moves still needed, at least ``max(0, dist - tol) / move_step`` (a move covers at
most one step), plus turns still needed to face the target heading (only turns change it),
so the first goal state popped is a fewest-actions plan. ``dist`` is the straight-line
distance, or, given the ground truth's geodesic distance field, that field discounted by
the most an 8-connected grid path can overstate a continuous one (x 1.0824, and two cells
for snapping both ends to cell centres): around walls the straight line is far too
optimistic and the search would flood whole rooms. States
are merged when their positions fall in the same ``quantum``-sized bucket and their headings
agree: the lattice of reachable positions is dense, and without merging the search would not
end. A move is allowed when every point of its sweep (sampled every half cell) lies on a
``free`` cell; the free mask is the ground truth's reachable area, which already keeps the
robot's radius from every obstacle. A robot that stands just off that conservative mask
(against furniture) may move as long as it does not go deeper off it.

Blocked moves re-plan: when a MoveAhead the expert chose left the robot where it was, that
(state, move) is remembered as blocked and the plan is made again around it.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Sequence
from typing import Protocol

import cv2
import numpy as np

from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, wrap_angle

ACTIONS = (MOVE_AHEAD, TURN_LEFT, TURN_RIGHT)
GRID_STRETCH = 1.0824      # an 8-connected grid path is at most this much longer than a line


class Grid(Protocol):
    """What the expert needs of ``groundtruth.GridSpec``."""

    x0: float
    y0: float
    res: float
    rows: int
    cols: int


class Unreachable(Exception):
    """No sequence of actions reaches the target from the robot's pose."""


class Expert:
    """Fewest-actions plans on a free-cell mask, followed step by step with re-planning."""

    def __init__(self, free: np.ndarray, spec: Grid, move_step: float = 0.25,
                 turn_deg: float = 30.0, quantum: float = 0.02,
                 max_states: int = 300_000,
                 field: Callable[[float, float], np.ndarray] | None = None) -> None:
        """``free``: a (rows, cols) bool mask of cells the robot's centre may occupy.
        ``quantum``: positions closer than this (in one bucket) count as one state.
        ``max_states``: the search gives up (unreachable) after expanding this many.
        ``field(x, y)``: geodesic metres from every cell to (x, y), for the heuristic."""
        self.free = np.asarray(free, bool)
        self.field = field
        self.spec = spec
        self.step = float(move_step)
        self.turn = math.radians(turn_deg)
        self.q = float(quantum)
        self.max_states = int(max_states)
        # how deep off the free mask each cell lies (0 on it), for robots starting off it
        self._off = cv2.distanceTransform((~self.free).astype(np.uint8), cv2.DIST_L2, 3)
        _, self._labels = cv2.connectedComponents(self.free.astype(np.uint8), connectivity=8)
        n = max(1, math.ceil(self.step / (spec.res / 2) - 1e-9))
        self._fractions = [k / n for k in range(1, n + 1)]
        self.blocked: set[tuple[int, int, int]] = set()
        self._plan: list[int] = []
        self._states: list[tuple[float, float, float]] = []
        self._goal: tuple | None = None
        self._last: tuple[tuple[float, float, float], int] | None = None
        self.replans = 0

    @classmethod
    def from_ground_truth(cls, gt, move_step: float = 0.25, turn_deg: float = 30.0,
                          **kw) -> Expert:
        """An expert on a :class:`groundtruth.GroundTruth`'s reachable area."""
        return cls(gt.reachable, gt.spec, move_step, turn_deg, field=gt.distance_field, **kw)

    # -- the motion model -------------------------------------------------------------
    def _cell(self, x: float, y: float) -> tuple[int, int] | None:
        s = self.spec
        i, j = int(math.floor((y - s.y0) / s.res)), int(math.floor((x - s.x0) / s.res))
        return (i, j) if 0 <= i < s.rows and 0 <= j < s.cols else None

    def _depth(self, x: float, y: float) -> float:
        c = self._cell(x, y)
        return math.inf if c is None else float(self._off[c])

    def key(self, x: float, y: float, yaw: float) -> tuple[int, int, int]:
        """The state bucket of a pose (heading to a tenth of a degree)."""
        h = int(round(math.degrees(yaw) * 10)) % 3600
        return int(round(x / self.q)), int(round(y / self.q)), h

    def _move(self, x: float, y: float, yaw: float, limit: float
              ) -> tuple[float, float] | None:
        """Where MoveAhead from (x, y, yaw) ends, or None when its sweep leaves the free
        cells (or goes deeper off them than ``limit``)."""
        dx, dy = math.cos(yaw) * self.step, math.sin(yaw) * self.step
        lim = min(limit, self._depth(x, y))
        for f in self._fractions:
            if self._depth(x + dx * f, y + dy * f) > lim:
                return None
        return x + dx, y + dy

    def _successors(self, st: tuple[float, float, float], limit: float):
        x, y, yaw = st
        if self.key(x, y, yaw) not in self.blocked:
            end = self._move(x, y, yaw, limit)
            if end is not None:
                yield MOVE_AHEAD, (end[0], end[1], yaw)
        yield TURN_LEFT, (x, y, wrap_angle(yaw + self.turn))
        yield TURN_RIGHT, (x, y, wrap_angle(yaw - self.turn))

    # -- planning ---------------------------------------------------------------------
    def _at_goal(self, st, target, tol, heading) -> bool:
        if math.hypot(st[0] - target[0], st[1] - target[1]) > tol + 1e-9:
            return False
        return heading is None or abs(wrap_angle(st[2] - heading)) <= self.turn / 2 + 1e-9

    def _surely_unreachable(self, start, target, tol) -> bool:
        """True when no free cell within ``tol`` of the target is connected to the start."""
        c = self._cell(start[0], start[1])
        if c is None:
            return True
        labels = {int(self._labels[c])} if self.free[c] else self._near_labels(c)
        s = self.spec
        r = int(math.ceil(tol / s.res)) + 1
        ti, tj = self._cell(target[0], target[1]) or (
            int(math.floor((target[1] - s.y0) / s.res)),
            int(math.floor((target[0] - s.x0) / s.res)))
        for i in range(max(0, ti - r), min(s.rows, ti + r + 1)):
            for j in range(max(0, tj - r), min(s.cols, tj + r + 1)):
                if self.free[i, j] and int(self._labels[i, j]) in labels:
                    cx, cy = s.x0 + (j + 0.5) * s.res, s.y0 + (i + 0.5) * s.res
                    if math.hypot(cx - target[0], cy - target[1]) <= tol + s.res:
                        return False
        return True

    def _near_labels(self, c: tuple[int, int]) -> set[int]:
        i, j = c
        sub = self._labels[max(0, i - 3):i + 4, max(0, j - 3):j + 4]
        return {int(v) for v in np.unique(sub[sub > 0])}

    def plan(self, pose: Sequence[float], target: Sequence[float], tol: float,
             heading: float | None = None) -> list[int] | None:
        """The fewest actions from ``pose`` (x, y, yaw) to within ``tol`` m of ``target``
        (x, y), facing ``heading`` within half a turn when one is given; None when the
        target cannot be reached."""
        return self._search((float(pose[0]), float(pose[1]), float(pose[2])),
                            (float(target[0]), float(target[1])), float(tol), heading)[0]

    def _search(self, start, target, tol, heading):
        if self._at_goal(start, target, tol, heading):
            return [], [start]
        if self._surely_unreachable(start, target, tol):
            return None, None
        limit = self._depth(start[0], start[1])

        geo = None
        if self.field is not None:
            try:
                geo = self.field(*target)
            except ValueError:           # the target is off the field's map: straight line
                geo = None
        slack = 2 * self.spec.res
        turn = self.turn

        def h(st) -> float:
            d = math.hypot(st[0] - target[0], st[1] - target[1])
            if geo is not None:
                c = self._cell(st[0], st[1])
                if c is not None and math.isfinite(geo[c]):
                    d = max(d, (float(geo[c]) - slack) / GRID_STRETCH)
            moves = max(0.0, d - tol) / self.step
            if heading is None:
                return moves
            off = abs(wrap_angle(st[2] - heading)) - turn / 2 - 1e-9
            return moves + (math.ceil(off / turn) if off > 0 else 0)

        k0 = self.key(*start)
        parent: dict[tuple, tuple | None] = {k0: None}
        state: dict[tuple, tuple[float, float, float]] = {k0: start}
        g: dict[tuple, int] = {k0: 0}
        heap = [(h(start), 0, 0, k0)]
        tick = 0
        expanded = 0
        while heap:
            _, neg_g, _, k = heapq.heappop(heap)
            gk = -neg_g
            if gk != g[k]:
                continue
            st = state[k]
            if self._at_goal(st, target, tol, heading):
                return self._unwind(parent, state, k)
            expanded += 1
            if expanded > self.max_states:
                break
            for a, nxt in self._successors(st, limit):
                kn = self.key(*nxt)
                if kn in g and g[kn] <= gk + 1:
                    continue
                g[kn] = gk + 1
                parent[kn] = (k, a)
                state[kn] = nxt
                tick += 1
                # ties on f go to the deeper state: it is nearer the goal
                heapq.heappush(heap, (gk + 1 + h(nxt), -(gk + 1), tick, kn))
        return None, None

    @staticmethod
    def _unwind(parent, state, k):
        actions, states = [], [state[k]]
        while parent[k] is not None:
            k, a = parent[k]
            actions.append(a)
            states.append(state[k])
        return actions[::-1], states[::-1]

    # -- following --------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the plan (a new episode); blocked moves stay known, the map is the same."""
        self._plan, self._states, self._goal, self._last = [], [], None, None

    def next_action(self, pose: Sequence[float], target: Sequence[float], tol: float,
                    heading: float | None = None) -> int | None:
        """The next action toward the target, or None once there. Raises
        :class:`Unreachable` when no plan exists. Re-plans when the target changes, when
        the robot is not where the plan expected it, and after a blocked move."""
        st = (float(pose[0]), float(pose[1]), float(pose[2]))
        if self._last is not None:
            prev, a = self._last
            if a == MOVE_AHEAD and math.hypot(st[0] - prev[0], st[1] - prev[1]) < 1e-9:
                self.blocked.add(self.key(*prev))        # the real robot refused this move
                self._plan = []
        goal = (float(target[0]), float(target[1]), float(tol), heading)
        if self._at_goal(st, goal[:2], tol, heading):
            self._last = None
            self._goal = goal
            self._plan, self._states = [], [st]
            return None
        if goal != self._goal or not self._plan or not self._expected(st):
            self.replans += goal == self._goal
            plan, states = self._search(st, goal[:2], tol, heading)
            self._goal = goal
            if plan is None:
                self._plan, self._last = [], None
                raise Unreachable(f"no path from ({st[0]:.2f}, {st[1]:.2f}) to "
                                  f"({goal[0]:.2f}, {goal[1]:.2f}) within {tol} m")
            self._plan, self._states = plan, states
        a = self._plan.pop(0)
        self._states.pop(0)
        self._last = (st, a)
        return a

    def _expected(self, st) -> bool:
        if not self._states:
            return False
        e = self._states[0]
        return math.hypot(st[0] - e[0], st[1] - e[1]) < 1e-6 and \
            abs(wrap_angle(st[2] - e[2])) < 1e-6
