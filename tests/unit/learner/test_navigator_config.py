"""The navigator's rule thresholds come from the ``[eval]`` config section (rules 5, 6, 9, 10
of navigation/navigator.py), so a run's config.toml says how it navigated."""

from __future__ import annotations

import dataclasses

import numpy as np

from dgmem.navigation.navigator import Navigator
from tests.unit.learner.test_navigator import FixedPolicy, LineGraph, _LeftLeaning, run
from tests.unit.learner.toy import onehot


def test_the_defaults_are_the_measured_values(cfg):
    e = cfg.eval
    assert (e.local_hops, e.local_margin, e.stop_hops, e.loop_visits) == (2, 0.1, 1, 3)


def test_loop_visits_decides_when_a_loop_makes_the_navigator_sample(cfg):
    """Rule 9: greedy, the left-leaning policy bounces between nodes 0 and 1 for ever; once a
    (node, subgoal) pair repeats more than eval.loop_visits times it samples and gets through."""
    reached = {}
    for loops in (3, 10 ** 9):
        ec = dataclasses.replace(cfg.eval, subgoal_budget=1000, loop_visits=loops)
        nav = Navigator(LineGraph(), _LeftLeaning(), ec)
        pos, _ = run(nav, 0, 3, max_steps=300)
        reached[loops] = pos == 3 and nav.state.stopped
    assert reached == {3: True, 10 ** 9: False}


def test_after_loop_visits_plans_fall_back_to_the_edges(cfg):
    """Rule 10: shortcuts until the episode loops (eval.loop_visits), then plain BFS."""
    radii = []

    class Recording(LineGraph):
        def path(self, a, b, radius=0.0, min_cos=1.0, hops=2):
            radii.append(radius)
            return super().path(a, b)

    ec = dataclasses.replace(cfg.eval, shortcut_radius=1.0, shortcut_cos=0.5, loop_visits=2)
    nav = Navigator(Recording(), FixedPolicy([2.0, 0.0, 0.0]), ec)
    nav.reset(onehot(5))
    for _ in range(2):                       # the robot does not move: visits 1 and 2
        nav.step(onehot(0))
    assert set(radii) == {1.0} and not nav.state.sampling
    nav.step(onehot(0))                      # the third visit is a loop
    assert radii[-1] == 0.0 and nav.state.sampling


def test_stop_hops_is_how_far_from_the_goal_node_the_goal_view_stops(cfg):
    """Rule 5: with the goal image localized at node 3, its view at node 4 stops the robot
    within eval.stop_hops = 1 edge, and not with 0 (then only at the goal node itself)."""
    stopped = {}
    for hops in (0, 1):
        nav = Navigator(LineGraph(), FixedPolicy([2.0, 0.0, 0.0]),
                        dataclasses.replace(cfg.eval, stop_hops=hops))
        nav.reset(onehot(4))
        nav.state.goal_node = 3
        stopped[hops] = nav.step(onehot(4)) is None
    assert stopped == {0: False, 1: True}


def test_local_hops_and_margin_keep_localization_near_the_last_node(cfg):
    """Rule 6: a view nearly as like node 1 (next to the last localization, node 0) as node 5
    goes to node 1 within eval.local_margin; with no margin, or a neighbourhood of 0 edges,
    the best match (node 5) stands."""
    view = onehot(1) * 0.70 + onehot(5) * 0.71
    view /= np.linalg.norm(view)
    got = {}
    for hops, margin in ((2, 0.1), (2, 0.0), (0, 0.1)):
        nav = Navigator(LineGraph(), FixedPolicy([2.0, 0.0, 0.0]),
                        dataclasses.replace(cfg.eval, local_hops=hops, local_margin=margin))
        nav.reset(onehot(3))
        nav.step(onehot(0))
        got[hops, margin] = nav._keep_local(view, 5)
    assert got == {(2, 0.1): 1, (2, 0.0): 5, (0, 0.1): 5}
