"""Evaluation oracles and failure causes on hand-built maps and constructed episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import TURN_LEFT, TURN_RIGHT
from dgmem.models.policy import PolicyNet
from dgmem.navigation.navigator import Navigator
from dgmem.navigation.oracle import (
    EpisodeTrace,
    ExpertDriver,
    NodeTruth,
    OracleNavigator,
    failure_cause,
    node_positions,
    parse_oracles,
)
from dgmem.services.actor.sim.expert import Expert
from dgmem.services.actor.sim.groundtruth import FLOOR, OBSTACLE, GridSpec, GroundTruth

RES = 0.1


def _two_rooms() -> GroundTruth:
    """3 x 2 m; a wall at x = 1.5 m from the bottom up to y = 1.6 m, open above it."""
    c = np.full((20, 30), FLOOR, np.uint8)
    c[0, :] = c[-1, :] = c[:, 0] = c[:, -1] = OBSTACLE
    c[:16, 14:16] = OBSTACLE
    return GroundTruth(None, RES, 0.1, 1.2, classes=c, spec=GridSpec(0, 0, RES, 20, 30),
                       spawn_xy=(0.5, 0.5))


def test_oracle_localization_is_the_geodesically_nearest_node():
    gt = _two_rooms()
    nodes = np.array([[1.95, 0.45, 0.0],     # 0: 0.7 m away in a straight line, behind the wall
                      [0.45, 1.25, 0.0],     # 1: 1.0 m away, same room
                      [0.45, 1.25, 3.0],     # 2: the same place facing the other way
                      [2.6, 1.8, 0.0]])      # 3: far
    truth = NodeTruth(gt, nodes)
    d = truth.distances(1.25, 0.45)
    assert d[0] > 2.0 and d[1] == pytest.approx(1.06, abs=0.15)
    assert truth.nearest(1.25, 0.45, 0.2) == 1
    assert truth.nearest(1.25, 0.45, 2.9) == 2          # the tie goes to the node facing alike
    assert truth.nearest(2.5, 0.45, 0.0) == 0           # from the other room it is node 0
    assert truth.nearest(9.0, 9.0) is None              # off the map: no answer


def test_node_positions_fall_back_to_estimates_through_the_start_pose():
    est = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, math.pi / 2]])
    start = (5.0, 5.0, math.pi / 2)
    pos, source, k = node_positions({}, est, start)
    assert source == "estimate" and k == 0
    assert pos[0] == pytest.approx([5.0, 6.0, math.pi / 2])
    assert pos[1] == pytest.approx([3.0, 5.0, math.pi])
    pos, source, k = node_positions({1: (7.0, 8.0, 0.0, 0.5)}, est, start)
    assert source == "mixed" and k == 1 and pos[1] == pytest.approx([7.0, 8.0, 0.5])
    assert node_positions({0: (0, 0, 0, 0), 1: (1, 1, 0, 0)}, est, start)[1] == "node_truth"


class _View:
    def __init__(self, feats):
        self.feats = feats

    def node_features(self):
        return np.arange(len(self.feats)), self.feats

    def path(self, a, b, radius=0.0, min_cos=1.0, hops=2):
        return [a, b] if a != b else [a]


def test_the_oracle_navigator_localizes_by_truth_not_by_view(cfg):
    gt = _two_rooms()
    feats = np.eye(4, dtype=np.float32)
    nodes = np.array([[0.5, 0.5, 0.0], [2.5, 0.5, 0.0], [0.5, 1.5, 0.0], [2.5, 1.5, 0.0]])
    policy = PolicyNet(4, 3, [8], 8)
    visual = Navigator(_View(feats), policy, cfg.eval)
    oracle = OracleNavigator(_View(feats), policy, cfg.eval, NodeTruth(gt, nodes))
    oracle.pose = (2.4, 1.4, 0.0)
    assert visual.localize(feats[0]) == 0
    assert oracle.localize(feats[0]) == 3             # the view says 0, the truth says 3
    oracle.true_goal = (0.6, 1.4, 0.0)
    oracle.reset(feats[3])
    assert oracle.state.goal_node == 2


def test_the_expert_driver_holds_at_the_subgoal_and_leaves_unreachable_ones_to_the_policy():
    gt = _two_rooms()
    nodes = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [9.0, 9.0, 0.0]])
    drv = ExpertDriver(Expert.from_ground_truth(gt), nodes)
    drv.reset((2.5, 0.5, 0.0))
    a1 = drv.action((0.5, 0.5, 0.0), 0, learned=0)
    a2 = drv.action((0.5, 0.5, 0.0), 1, learned=0)
    assert {a1, a2} == {TURN_LEFT, TURN_RIGHT} and drv.hold_steps == 2
    assert drv.action((0.5, 0.5, 0.0), 2, learned=2) == 2 and drv.unreachable_steps == 1


def _trace(**kw) -> EpisodeTrace:
    t = EpisodeTrace(success=False, stopped=False, goal_node_error=0.0,
                     loc_ok=[True] * 500, no_plan=[False] * 500,
                     dist_to_goal=list(np.linspace(5.0, 2.0, 500)))
    for k, v in kw.items():
        setattr(t, k, v)
    return t


def test_failure_causes_of_constructed_episodes():
    assert failure_cause(_trace(success=True)) is None
    assert failure_cause(_trace(goal_node_error=2.5)) == "wrong goal node"
    assert failure_cause(_trace(goal_node_error=2.5, loc_ok=[False] * 500)) == "wrong goal node"
    assert failure_cause(_trace(loc_ok=[False] * 500)) == "never localized"
    assert failure_cause(_trace(loc_ok=[False] * 499 + [True])) != "never localized"
    assert failure_cause(_trace(no_plan=[True] * 300 + [False] * 200)) == "plan failed"
    assert failure_cause(_trace(no_plan=[True] * 100 + [False] * 400)) == "timeout"
    short = dict(loc_ok=[True] * 40, no_plan=[False] * 40, dist_to_goal=[3.0] * 40)
    assert failure_cause(_trace(stopped=True, **short)) == "stopped off goal"
    # closest approach long ago, then circling at 3-4 m: stuck or looping
    circling = [5.0 - 0.01 * k for k in range(200)] + \
        [3.5 + 0.5 * math.sin(k / 5) for k in range(300)]
    assert failure_cause(_trace(dist_to_goal=circling)) == "policy stuck or looping"
    assert failure_cause(_trace(dist_to_goal=circling, expert=True)) == "subgoals looping"
    # still getting closer when time ran out
    assert failure_cause(_trace()) == "timeout"


def test_oracle_names_are_checked():
    assert parse_oracles("localize,policy") == {"localize", "policy"}
    assert parse_oracles("") == frozenset()
    with pytest.raises(InvalidInput, match="teleport"):
        parse_oracles("localize,teleport")


def test_a_robot_standing_on_its_subgoal_is_localized_there(cfg):
    gt = _two_rooms()
    feats = np.eye(3, dtype=np.float32)
    nodes = np.array([[0.5, 0.5, 0.0], [0.62, 0.5, 0.0], [2.5, 1.5, 0.0]])
    nav = OracleNavigator(_View(feats), PolicyNet(3, 3, [8], 8), cfg.eval, NodeTruth(gt, nodes))
    nav.pose = (0.64, 0.5, 0.1)
    assert nav.localize(feats[0]) == 1               # nearest by position
    nav.state.subgoal = 0
    assert nav.localize(feats[0]) == 0               # within 0.15 m and 15 degrees of node 0
    nav.pose = (0.64, 0.5, 0.5)
    assert nav.localize(feats[0]) == 1               # facing too far away from node 0's view


class _PosedView(_View):
    """_View with node poses and view frames: the odometry navigator's graph."""

    def __init__(self, feats, poses):
        super().__init__(feats)
        self.poses = poses

    def node_poses(self):
        return self.poses

    def view_frames(self):
        return self.feats, self.poses

    def edge_waypoints(self, a, b):
        return None


def test_with_odometry_the_oracle_tracks_and_aims_at_the_truth(cfg):
    """The tracked pose is the true pose in the graph's frame (origin: the spawn) and the
    goal's pose is the true goal node's, not the view the goal image looks most like."""
    gt = _two_rooms()
    feats = np.eye(4, dtype=np.float32)
    world = np.array([[0.5, 0.5, 0.0], [2.5, 0.5, 0.0], [0.5, 1.5, 0.0], [2.5, 1.5, 0.0]])
    origin = (0.5, 0.5, math.pi / 2)                    # the graph's frame: spawn, facing +y
    graph = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, -2.0, 0.0, -math.pi / 2],
                      [1.0, 0.0, 0.0, -math.pi / 2], [1.0, -2.0, 0.0, -math.pi / 2]])
    policy = PolicyNet(4, 3, [8], 8)
    oracle = OracleNavigator(_PosedView(feats, graph), policy, cfg.eval, NodeTruth(gt, world),
                             origin=origin)
    oracle.true_goal = (2.4, 1.4, 0.0)
    oracle.reset(feats[0])                              # the image looks like node 0
    oracle.pose = (2.5, 0.5, 0.0)
    oracle.step(feats[1], (9.0, 9.0, 1.0), False)       # whatever the odometry says
    assert oracle.state.goal_node == 3
    assert oracle.goal_pose == pytest.approx((1.0, -2.0, -math.pi / 2))
    assert oracle.where == pytest.approx((0.0, -2.0, -math.pi / 2))
