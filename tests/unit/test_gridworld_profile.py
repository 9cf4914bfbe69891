"""``dgmem gridworld``'s profile (deploy/research/config/gridworld.toml) lies under the user's
values."""

from __future__ import annotations

import tomllib
from pathlib import Path

from dgmem.common.config import load_config
from dgmem.research.gridworld_check import GRIDWORLD_PROFILE, load_gridworld_config


def test_the_profile_sets_the_didactic_values():
    cfg = load_gridworld_config()
    assert (cfg.train.imitation_batches, cfg.learner.il_every, cfg.learner.il_epochs,
            cfg.learner.lr) == (8, 1, 4, 3e-4)
    e = cfg.eval
    assert (e.reach_cos, e.stop_cos, e.sim_margin, e.subgoal_budget, e.max_steps) == \
        (0.999, 0.999, 0.0, 8, 4 * cfg.gridworld.size)


def test_every_profile_value_differs_from_the_default():
    """A profile key equal to the default would be dead weight that hides what the check
    changes."""
    base = load_config()
    profile = tomllib.loads(GRIDWORLD_PROFILE.read_text())
    for section, values in profile.items():
        for key, value in values.items():
            assert getattr(getattr(base, section), key) != value, f"{section}.{key}"


def test_a_user_value_wins_even_when_it_equals_the_default(tmp_path: Path):
    default = load_config()
    cfg = load_gridworld_config(None, [f"learner.lr={default.learner.lr}",
                                       f"eval.subgoal_budget={default.eval.subgoal_budget}"])
    assert cfg.learner.lr == default.learner.lr
    assert cfg.eval.subgoal_budget == default.eval.subgoal_budget
    assert cfg.learner.il_every == 1                       # the rest of the profile stays
    user = tmp_path / "mine.toml"
    user.write_text(f"[train]\nimitation_batches = {default.train.imitation_batches}\n")
    assert load_gridworld_config(user).train.imitation_batches == \
        default.train.imitation_batches
