"""The coach is built from one config: ``Coach.from_config`` and the ``[coach]`` section."""

from __future__ import annotations

import numpy as np

from common.config import with_overrides
from services.memory.coach import Coach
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
