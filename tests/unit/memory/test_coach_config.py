"""The coach is built from one config: ``Coach.from_config`` and the ``[coach]`` section."""

from __future__ import annotations

import numpy as np

from dgmem.common.config import with_overrides
from dgmem.services.memory.coach import Coach
from tests.unit.memory.conftest import feature_mem, orthogonal_features, step_obs


def _walk(coach: Coach, views: int) -> set[tuple[int, int]]:
    """Feed a walk through ``views`` distinct views (each move changes the view); the hindsight
    demonstrations kept, as (start view, goal view)."""
    F = orthogonal_features(views, 16)
    for seq in range(views):
        coach.ingest(step_obs("a0", seq, (0.3 * seq, 0.0, 0.0, 0.0), -1 if seq == 0 else 0,
                                False, 0, -1.0, 0.0, 0, 0, -1, seq == 0,
                                np.zeros(coach.hidden, np.float32), F[seq]))
    return {(int(np.argmax(F @ f0)), int(np.argmax(F @ f1))) for f0, _, f1 in coach.steps}


def test_from_config_reads_every_value_from_the_config(cfg):
    c = with_overrides(cfg, learner={"nsteps": 32, "gru_size": 8}, train={"goal_timeout": 7},
                       coach={"step_demos": 10, "hindsight_k": 2, "step_share": 0.25,
                              "betweenness_sources": 3, "betweenness_every": 5})
    coach = Coach.from_config(feature_mem(cfg), c)
    assert (coach.nsteps, coach.hidden, coach.goal_timeout) == (32, 8, 7)
    assert (coach.step_demos, coach.hindsight_k, coach.step_share, coach.betweenness_sources,
            coach.betweenness_every) == (10, 2, 0.25, 3, 5)
    assert coach.steps.maxlen == 10


def test_the_positional_constructor_keeps_the_config_defaults(cfg):
    coach = Coach(feature_mem(cfg), 8, 50, 4, seed=0)
    co = cfg.coach
    assert (coach.step_demos, coach.hindsight_k, coach.step_share, coach.betweenness_sources,
            coach.betweenness_every) == (co.step_demos, co.hindsight_k, co.step_share,
                                         co.betweenness_sources, co.betweenness_every)


def test_hindsight_k_is_how_far_ahead_a_demonstration_aims(cfg):
    """Four views A B C D: with k = 1 only the one-move steps; with the default every view
    ahead on the walk (k = 5 > 3)."""
    one = _walk(Coach.from_config(feature_mem(cfg), with_overrides(cfg, coach={"hindsight_k": 1})),
                4)
    assert one == {(0, 1), (1, 2), (2, 3)}
    full = _walk(Coach.from_config(feature_mem(cfg), cfg), 4)
    assert full == {(0, 1), (1, 2), (0, 2), (2, 3), (1, 3), (0, 3)}


def test_step_demos_bounds_the_ring_of_hindsight_demonstrations(cfg):
    coach = Coach.from_config(feature_mem(cfg), with_overrides(cfg, coach={"step_demos": 2}))
    _walk(coach, 4)
    assert len(coach.steps) == 2


def test_loop_erasure_cuts_blocked_moves_reversals_and_wanders():
    from dgmem.services.memory.coach import erase_loops
    F = orthogonal_features(6, 16)
    # views 0 -> 1, a blocked move at 1 (view 1 again), a left-right reversal 1 -> 2 -> 1,
    # then on 1 -> 3 -> 4; and a wander 4 -> 5 -> 3 -> 4 back to view 3
    walk = [(F[0], 0), (F[1], 0), (F[1], 1), (F[2], 2), (F[1], 0), (F[3], 0), (F[4], 1),
            (F[5], 0), (F[3], 0)]
    out = erase_loops(walk)
    views = [int(np.argmax(F @ f)) for f, _ in out]
    assert views == [0, 1, 3]
    assert [a for _, a in out] == [0, 0, 0]      # each view keeps the action taken last there
    kept = erase_loops([(F[0], 1), (F[1], 2)])
    assert [a for _, a in kept] == [1, 2] and np.array_equal(kept[1][0], F[1])


def test_demo_rank_length_keeps_the_shortest_walk(cfg):
    from dgmem.services.memory.coach import Coach
    mem = feature_mem(cfg)
    F = orthogonal_features(8, 16)
    for rank, want in (("distance", 5), ("length", 2)):
        coach = Coach.from_config(mem, with_overrides(cfg, coach={"demo_rank": rank}))
        here = np.zeros(4)
        coach._keep_demo((0, 1), [(F[k], 0, here) for k in range(5)], 0.1, here)  # long, closer
        coach._keep_demo((0, 1), [(F[k], 0, here) for k in range(2)], 0.3, here)  # short, farther
        assert len(coach.demos[(0, 1)][1]) == want, rank


def test_action_toward_turns_to_the_target_then_moves_and_stops_there():
    from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, action_toward
    turn, near = np.radians(30), 0.125
    at = np.array([0.0, 0.0, 0.0, 0.0])                          # facing +x
    assert action_toward(at, np.array([1.0, 0.1, 0, 0]), turn, near) == MOVE_AHEAD   # ~6 deg
    assert action_toward(at, np.array([0.0, 1.0, 0, 0]), turn, near) == TURN_LEFT    # +90 deg
    assert action_toward(at, np.array([0.0, -1.0, 0, 0]), turn, near) == TURN_RIGHT
    assert action_toward(at, np.array([-1.0, -0.01, 0, 0]), turn, near) == TURN_RIGHT  # behind
    # on the target's position: turn to its heading, None once within half a turn of it
    assert action_toward(at, np.array([0.05, 0.0, 0, np.radians(60)]), turn, near) == TURN_LEFT
    assert action_toward(at, np.array([0.05, 0.0, 0, np.radians(10)]), turn, near) is None
    # headings wrap: 350 degrees is 10 to the right
    assert action_toward(np.array([0, 0, 0, np.radians(350)]),
                         np.array([0, 0, 0, np.radians(-60)]), turn, near) == TURN_RIGHT


def test_odometry_labels_replace_a_random_walks_actions_with_progress_toward_its_end(cfg):
    """A walk that dithered (turned left, then right, then moved) toward a target straight
    ahead is taught as moves; the last step, on the target, is dropped."""
    from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
    from dgmem.services.memory.coach import Coach
    mem = feature_mem(cfg)
    F = orthogonal_features(5, 16)
    poses = [np.array([x, 0.0, 0.0, 0.0]) for x in (0.0, 0.0, 0.0, 0.25, 0.5)]
    walk = [(F[0], TURN_LEFT, poses[0]), (F[1], TURN_RIGHT, poses[1]),
            (F[2], MOVE_AHEAD, poses[2]), (F[3], MOVE_AHEAD, poses[3]),
            (F[4], MOVE_AHEAD, poses[4])]
    for labels, want in (("taken", [1, 2, 0, 0, 0]), ("odometry", [0, 0, 0, 0])):
        coach = Coach.from_config(mem, with_overrides(cfg, coach={"demo_labels": labels}))
        coach._keep_demo((0, 1), walk, 0.1, poses[4])
        assert coach.demos[(0, 1)][1].tolist() == want, labels


def test_a_kept_subgoal_holds_until_reached_timed_out_or_the_goal_changes(cfg):
    from types import SimpleNamespace

    from dgmem.services.memory.actors import CoachTrack
    coach = Coach.from_config(feature_mem(cfg), with_overrides(cfg, coach={"subgoal_timeout": 5}))
    _walk(coach, 4)                                   # nodes to aim at
    node = next(iter(coach.mem.graph.edges.values())).b
    tr = CoachTrack(cfg.coach.hindsight_k)
    tr.subgoal, tr.steps_on_subgoal = node, 2
    elsewhere = SimpleNamespace(node=-1)
    assert coach._keep_subgoal(tr, elsewhere, changed=False)
    assert not coach._keep_subgoal(tr, SimpleNamespace(node=node), changed=False)   # reached
    assert not coach._keep_subgoal(tr, elsewhere, changed=True)                     # new goal
    tr.steps_on_subgoal = 5
    assert not coach._keep_subgoal(tr, elsewhere, changed=False)                    # timed out
    every_step = Coach.from_config(coach.mem, cfg)                                  # the default
    tr.steps_on_subgoal = 0
    assert not every_step._keep_subgoal(tr, elsewhere, changed=False)


def test_relabelled_steps_aim_a_pose_controller_at_the_subgoal_node(cfg):
    """coach.relabel_share: each step an actor takes toward a subgoal is labelled with the
    action a pose controller takes from its own pose toward that node's stored pose; none
    after a bump, none at the subgoal, and they fill their share of an imitation batch."""
    from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
    c = with_overrides(cfg, learner={"gru_size": 8},
                       coach={"relabel_share": 0.5, "step_share": 0.0})
    coach = Coach.from_config(feature_mem(c), c)
    F = orthogonal_features(8, 16)
    h = np.zeros(8, np.float32)
    coach.ingest(step_obs("a0", 0, (0.0, 0.0, 0.0, 0.0), -1, False, 0, -1.0, 0.0, 0, 0, -1,
                          True, h, F[0]))                   # node 0 at the origin, no subgoal
    coach.ingest(step_obs("a0", 1, (2.0, 0.0, 0.0, 0.0), 0, False, 0, -1.0, 0.0, 0, 0, -1,
                          False, h, F[1]))                  # node 1, 2 m on
    assert not coach.relabeled                              # no subgoal yet: nothing
    at = {0: np.array([2.0, 0.0, 0.0, np.pi]),              # facing node 0: move ahead
          1: np.array([2.0, 0.0, 0.0, np.pi / 2]),          # node 0 to its left: turn left
          2: np.array([2.0, 0.0, 0.0, -np.pi / 2]),         # to its right: turn right
          3: np.array([2.0, 0.0, 0.0, np.pi])}              # ... but it just bumped
    for k, pose in at.items():
        coach.ingest(step_obs("a0", 2 + k, tuple(pose), 0, k == 3, 0, -1.0, 0.0, 0, 0, 0, False,
                              h, F[1]))
    assert [a for _, a, _ in coach.relabeled] == [MOVE_AHEAD, TURN_LEFT, TURN_RIGHT]
    assert all(np.allclose(g, coach.mem.node_feature(0)) for _, _, g in coach.relabeled)
    coach.ingest(step_obs("a0", 6, (0.0, 0.0, 0.0, 0.0), 0, False, 0, -1.0, 0.0, 0, 0, 0, False,
                          h, F[0]))                         # at the subgoal: no label
    assert len(coach.relabeled) == 3
    coach.demos = {(0, 1): (F[0:1], np.array([MOVE_AHEAD]), (0.0, 1))}   # toward node 1
    batch = coach.imitation(8)
    assert batch is not None
    to_node0 = np.isclose(batch.goal @ coach.mem.node_feature(0), 1.0)
    assert int(to_node0.sum()) == 4                         # half the batch: relabelled steps


def test_the_goal_curriculum_draws_goals_near_the_actor(cfg):
    """coach.goal_hops: Eq. 2 among the nodes 1..hops edges from the actor's node; the whole
    graph with the curriculum off (the paper's)."""
    c = with_overrides(cfg, coach={"goal_hops": 2})
    coach = Coach.from_config(feature_mem(c), c)
    _walk(coach, 7)                                        # a chain of views, the actor at its end
    here = coach.mem.actor_node("a0")
    assert here is not None
    dist = coach.mem.distances_to(here)
    assert int(dist.max()) >= 4                            # far nodes exist
    near = {coach.mem.sample_goal_near(coach.rng, "a0", 2) for _ in range(200)}
    assert near and all(1 <= dist[g] <= 2 for g in near)   # type: ignore[index]
    assert len(near) >= 2                                  # both rings drawn
    tr = coach.track("a0")
    assert tr is not None
    for _ in range(50):                                    # what the coach gives its actor
        assert coach._new_goal("a0", tr, ended=True)
        assert 1 <= dist[tr.goal] <= 2
    anywhere = {coach.mem.sample_goal(coach.rng) for _ in range(200)}
    assert any(dist[g] > 2 for g in anywhere)              # type: ignore[index]
    assert coach.mem.sample_goal_near(coach.rng, "nobody", 2) is None   # not localized


def test_the_goal_curriculum_widens_as_goals_are_reached_and_narrows_as_they_are_not(cfg):
    c = with_overrides(cfg, coach={"goal_hops": 2, "goal_hops_max": 3, "goal_window": 4,
                                   "goal_widen_at": 0.5, "goal_narrow_at": 0.25})
    coach = Coach.from_config(feature_mem(c), c)
    for arrived in (True, False, True, False):             # 0.5 of a window: one hop wider
        coach._adapt_goal_hops(arrived)
    assert coach.goal_hops == 3
    for _ in range(4):
        coach._adapt_goal_hops(True)
    assert coach.goal_hops == 3                            # never past goal_hops_max
    for arrived in (True, False, False, False):            # 0.25: one narrower
        coach._adapt_goal_hops(arrived)
    assert coach.goal_hops == 2
    for arrived in (True, True, False, False, False):      # a window is counted whole, once
        coach._adapt_goal_hops(arrived)
    assert coach.goal_hops == 3
    for _ in range(12):
        coach._adapt_goal_hops(False)
    assert coach.goal_hops == 1                            # never below one hop
    off = Coach.from_config(feature_mem(cfg), cfg)         # the default: off, and stays off
    for _ in range(40):
        off._adapt_goal_hops(True)
    assert off.goal_hops == 0


def test_curriculum_values_are_checked(cfg):
    import pytest

    from dgmem.common.errors import ConfigError
    with pytest.raises(ConfigError, match="goal_hops_max"):
        with_overrides(cfg, coach={"goal_hops": 5, "goal_hops_max": 4})
    with pytest.raises(ConfigError, match="goal_narrow_at"):
        with_overrides(cfg, coach={"goal_widen_at": 0.3, "goal_narrow_at": 0.3})
