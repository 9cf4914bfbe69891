"""Rules 11-13 of the navigator on a hand-built map: track by odometry, steer, find the goal.

The world is an open floor with views that are one-hot per (0.5 m cell, 30 degree heading):
a view matches a node exactly when the robot stands within a quarter metre of the node facing
its way, and nothing otherwise. The robot's odometry is exact but in its own frame (rotated
and shifted against the graph's), as at evaluation where the robot starts anywhere.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.models.policy import PolicyNet
from dgmem.navigation.navigator import Navigator

STEP, TURN = 0.25, math.radians(30)
CELL = 0.5
D = 512


def _state(x: float, y: float, yaw: float) -> tuple[int, int, int]:
    return (round(x / CELL), round(y / CELL), round(yaw / TURN) % 12)


class Views:
    """One-hot features per quantized pose, allocated on first sight."""

    def __init__(self) -> None:
        self.index: dict[tuple[int, int, int], int] = {}

    def __call__(self, x: float, y: float, yaw: float) -> np.ndarray:
        k = self.index.setdefault(_state(x, y, yaw), len(self.index))
        v = np.zeros(D, np.float32)
        v[k % D] = 1.0
        return v


class PlaceGraph:
    """Nodes at a few places, each with all 12 headings; the headings of one place are joined
    (turning in place), and each place to the next along ``places`` by a straight trajectory."""

    def __init__(self, places: list[tuple[float, float]], views: Views) -> None:
        self.places = places
        self.pose = np.array([(x, y, 0.0, math.remainder(h * TURN, 2 * math.pi))
                              for x, y in places for h in range(12)])
        self.feats = np.stack([views(p[0], p[1], p[3]) for p in self.pose])
        self.adj: dict[int, set[int]] = {i: set() for i in range(len(self.pose))}
        for k in range(len(places)):
            ring = range(12 * k, 12 * k + 12)
            for i in ring:
                self.adj[i].update(j for j in ring if j != i)
                if k + 1 < len(places):
                    self.adj[i].add(i + 12)
                    self.adj[i + 12].add(i)

    def node_features(self):
        return np.arange(len(self.pose), dtype=np.int64), self.feats

    def node_poses(self):
        return self.pose

    def view_frames(self):
        return self.feats, self.pose

    def edge_waypoints(self, a, b):
        if b not in self.adj[a]:
            return None
        return np.linspace(self.pose[a, :2], self.pose[b, :2], 5)

    def path(self, a, b, radius=0.0, min_cos=1.0, hops=2):
        prev, frontier = {a: -1}, [a]
        while frontier:
            nxt = []
            for n in frontier:
                for m in sorted(self.adj[n]):
                    if m not in prev:
                        prev[m] = n
                        nxt.append(m)
            frontier = nxt
        if b not in prev:
            return None
        out = [b]
        while prev[out[-1]] >= 0:
            out.append(prev[out[-1]])
        return out[::-1]


class Robot:
    """Exact kinematics on an open floor; odometry in a frame of its own."""

    def __init__(self, x: float, y: float, yaw: float, views: Views) -> None:
        self.x, self.y, self.yaw = x, y, yaw
        self.views = views
        self.odom_rot, self.odom_t = 1.0, (7.0, -4.0)    # where its odometry thinks it began
        self.path = 0.0

    def odom(self) -> tuple[float, float, float]:
        c, s = math.cos(-self.odom_rot), math.sin(-self.odom_rot)
        dx, dy = self.x - self.odom_t[0], self.y - self.odom_t[1]
        return (c * dx - s * dy, s * dx + c * dy, math.remainder(self.yaw - self.odom_rot,
                                                               2 * math.pi))

    def view(self) -> np.ndarray:
        return self.views(self.x, self.y, self.yaw)

    def act(self, a: int) -> None:
        if a == MOVE_AHEAD:
            self.x += STEP * math.cos(self.yaw)
            self.y += STEP * math.sin(self.yaw)
            self.path += STEP
        else:
            self.yaw = math.remainder(self.yaw + (TURN if a == TURN_LEFT else -TURN),
                                      2 * math.pi)


@pytest.fixture
def world(cfg):
    views = Views()
    graph = PlaceGraph([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (2.0, 1.0)], views)
    policy = PolicyNet(D, 3, cfg.learner.fc_sizes, cfg.learner.gru_size)
    params = dataclasses.replace(cfg.eval, odometry=True, controller="pose")
    return views, graph, policy, params


def _drive(nav: Navigator, robot: Robot, goal: np.ndarray, max_steps: int = 120):
    nav.reset(goal)
    actions = []
    for _ in range(max_steps):
        a = nav.step(robot.view(), robot.odom(), False)
        if a is None:
            return actions, True
        actions.append(a)
        robot.act(a)
    return actions, False


def test_opens_with_a_full_turn_then_knows_where_it_is(world):
    views, graph, policy, params = world
    nav = Navigator(graph, policy, params, turn_deg=30.0)
    robot = Robot(0.0, 0.0, math.radians(90), views)
    nav.reset(views(2.0, 1.0, 0.0))
    for _ in range(12):
        yaw = robot.yaw
        assert nav.step(robot.view(), robot.odom(), False) == TURN_LEFT
        robot.act(TURN_LEFT)
    assert nav.where is not None                      # the frame is known after the circle
    assert nav.where[:2] == pytest.approx((0.0, 0.0), abs=1e-6)
    assert math.remainder(nav.where[2] - yaw, 2 * math.pi) == pytest.approx(0, abs=1e-6)


def test_steers_to_the_goal_pose_along_the_plan_and_stops_there(world):
    views, graph, policy, params = world
    nav = Navigator(graph, policy, params, turn_deg=30.0)
    robot = Robot(0.0, 0.0, math.radians(90), views)
    goal = views(2.0, 1.0, 0.0)                       # at the last place, facing +x
    actions, stopped = _drive(nav, robot, goal)
    assert stopped
    assert math.hypot(robot.x - 2.0, robot.y - 1.0) <= params.reach_m + STEP   # one approach move
    assert robot.path <= 3.0 + 2 * STEP               # 1 + 1 + 1 m of plan, a step of slack
    assert TURN_RIGHT in actions or TURN_LEFT in actions


def test_a_goal_view_that_is_not_there_is_given_up_for_the_next(world, cfg):
    """Rule 13: standing at the matched goal pose, a view unlike the goal image sends the
    robot to the next most similar view; with none left to try it stops."""
    views, graph, policy, params = world
    params = dataclasses.replace(params, goal_tries=2)
    nav = Navigator(graph, policy, params, turn_deg=30.0)
    robot = Robot(0.0, 0.0, 0.0, views)
    goal = views(9.0, 9.0, 0.0)                       # a view the graph has never seen
    actions, stopped = _drive(nav, robot, goal, max_steps=200)
    assert stopped
    assert nav.state.goal_tries == 2


def test_without_odometry_the_navigator_uses_images_only(world):
    views, graph, policy, params = world
    nav = Navigator(graph, policy, params, turn_deg=30.0)
    robot = Robot(0.0, 0.0, 0.0, views)
    nav.reset(views(2.0, 1.0, 0.0))
    nav.step(robot.view())                            # no odometry given
    assert nav.where is None and not nav.state.tracked


def test_the_goal_comes_from_the_views_only_once_odometry_does(world):
    """Rule 13 re-localizes the goal by its finest view only for a robot with odometry; the
    images-only navigator keeps rule 1's goal node."""
    views, graph, policy, params = world
    nav = Navigator(graph, policy, params, turn_deg=30.0)
    nav.reset(views(2.0, 1.0, 0.0))
    rule1 = nav.state.goal_node
    nav.step(views(0.0, 0.0, 0.0))                    # no odometry: nothing changes
    assert nav.goal_pose is None and nav.state.goal_node == rule1
    nav.step(views(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
    assert nav.goal_pose == pytest.approx((2.0, 1.0, 0.0))
