"""The ground-truth expert: fewest robot actions on a hand-built map, unreachable targets,
re-planning around a move the map did not predict would be blocked."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, wrap_angle
from dgmem.services.actor.sim.expert import Expert, Unreachable
from dgmem.services.actor.sim.groundtruth import FLOOR, OBSTACLE, GridSpec, GroundTruth

RES, STEP, TURN = 0.1, 0.25, math.radians(30)


def _map() -> GroundTruth:
    """2.6 x 2.6 m: a wall across the middle with a 0.6 m gap on the right, and a sealed
    closet in the top-left corner."""
    c = np.full((26, 26), FLOOR, np.uint8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = OBSTACLE
    c[12:14, :17] = OBSTACLE                   # the wall; the gap is columns 17..24
    c[18:26, 0:7] = OBSTACLE
    c[19:25, 1:6] = FLOOR                      # the closet: floor, walled all round
    return GroundTruth(None, RES, 0.1, 1.2, classes=c, spec=GridSpec(0, 0, RES, 26, 26),
                       spawn_xy=(0.5, 0.5))


def _free(gt, x, y) -> bool:
    i, j = int(math.floor(y / RES)), int(math.floor(x / RES))
    return 0 <= i < 26 and 0 <= j < 26 and bool(gt.reachable[i, j])


def _move(gt, st, hidden=()):
    x, y, yaw = st
    dx, dy = math.cos(yaw) * STEP, math.sin(yaw) * STEP
    for k in range(1, 6):                       # every half cell along the sweep
        px, py = x + dx * k / 5, y + dy * k / 5
        if not _free(gt, px, py) or any(math.dist((px, py), h) < 0.15 for h in hidden):
            return None
    return x + dx, y + dy, yaw


def _step(gt, st, a, hidden=()):
    if a == MOVE_AHEAD:
        return _move(gt, st, hidden) or st
    return st[0], st[1], wrap_angle(st[2] + (TURN if a == TURN_LEFT else -TURN))


def _done(st, target, tol, heading):
    return math.dist(st[:2], target) <= tol + 1e-9 and (
        heading is None or abs(wrap_angle(st[2] - heading)) <= TURN / 2 + 1e-9)


def _brute_force(gt, start, target, tol, heading, depth=14) -> int | None:
    """Fewest actions by plain BFS over exact poses (no buckets, no heuristic)."""
    key = lambda s: (round(s[0], 6), round(s[1], 6), round(math.degrees(s[2]) % 360, 4))  # noqa: E731
    seen = {key(start)}
    q = deque([(start, 0)])
    while q:
        st, d = q.popleft()
        if _done(st, target, tol, heading):
            return d
        if d == depth:
            continue
        for a in (0, 1, 2):
            nxt = _step(gt, st, a)
            if key(nxt) not in seen:
                seen.add(key(nxt))
                q.append((nxt, d + 1))
    return None


CASES = [((0.5, 0.5, 0.0), (1.5, 0.5), 0.15, None),
         ((0.5, 0.5, 0.0), (0.5, 1.0), 0.15, math.pi),
         ((0.5, 0.5, math.pi / 2), (1.0, 1.0), 0.12, 0.0),
         ((0.7, 1.0, 0.0), (2.0, 1.6), 0.2, None),      # through the gap in the wall
         ((2.1, 0.6, 2.0), (1.4, 0.4), 0.1, -1.5)]


@pytest.mark.parametrize("start,target,tol,heading", CASES)
def test_the_expert_reaches_a_reachable_pose_in_the_fewest_actions(start, target, tol, heading):
    gt = _map()
    ex = Expert.from_ground_truth(gt, STEP, 30.0)
    best = _brute_force(gt, start, target, tol, heading)
    assert best is not None
    plan = ex.plan(start, target, tol, heading)
    assert plan is not None and len(plan) == best
    st = start
    for a in plan:                                  # the plan is executable and arrives
        nxt = _step(gt, st, a)
        assert a != MOVE_AHEAD or nxt != st, "the plan walks into a wall"
        st = nxt
    assert _done(st, target, tol, heading)


def test_following_step_by_step_arrives_and_then_says_so():
    gt = _map()
    ex = Expert.from_ground_truth(gt)
    st, n = (0.7, 1.0, 0.0), 0
    while (a := ex.next_action(st, (2.0, 1.6), 0.2)) is not None:
        st = _step(gt, st, a)
        n += 1
        assert n < 100
    assert n == _brute_force(gt, (0.7, 1.0, 0.0), (2.0, 1.6), 0.2, None)
    assert math.dist(st[:2], (2.0, 1.6)) <= 0.2


def test_unreachable_targets_are_reported():
    gt = _map()
    ex = Expert.from_ground_truth(gt)
    assert ex.plan((0.5, 0.5, 0.0), (0.3, 2.2), 0.15) is None          # inside the closet
    assert ex.plan((0.5, 0.5, 0.0), (9.0, 9.0), 0.15) is None          # off the map
    with pytest.raises(Unreachable):
        ex.next_action((0.5, 0.5, 0.0), (0.3, 2.2), 0.15)


def test_a_move_blocked_by_something_off_the_map_is_planned_around():
    gt = _map()
    ex = Expert.from_ground_truth(gt)
    hidden = [(1.0, 0.5)]              # a box the occupancy grid does not know about
    st, n, blocked = (0.5, 0.5, 0.0), 0, 0
    while (a := ex.next_action(st, (1.5, 0.5), 0.15)) is not None:
        nxt = _step(gt, st, a, hidden)
        blocked += a == MOVE_AHEAD and nxt == st
        st = nxt
        n += 1
        assert n < 100
    assert blocked >= 1 and ex.replans >= 1
    assert math.dist(st[:2], (1.5, 0.5)) <= 0.15
