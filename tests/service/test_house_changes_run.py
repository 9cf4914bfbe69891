"""A changing house in a training run: ``[[sim.changes]]`` applied at the run's global step,
once, kept across a resume, and reported in the summary (in one process, real pybullet)."""

from __future__ import annotations

import json

import pytest

from dgmem.common.config import SimChange, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.ops.train import train
from dgmem.services.actor.house_changes import actor_file
from dgmem.services.actor.sim.presets import scene_config

pytestmark = pytest.mark.slow

AT = 40


def _change(at_step: int, kind: str, target: str) -> SimChange:
    return SimChange(at_step, kind, target, x=None, y=None, yaw_deg=None, width=None,
                     offset=None, size=None)


def _cfg(cfg, changes):  # noqa: ANN001, ANN202
    c = scene_config(cfg, "bungalow", None)
    return with_overrides(c, sim={"changes": changes, "width": 32, "height": 32,
                                  "envs_per_actor": 1},
                          learner={"nsteps": 16}, train={"actors": 1})


def test_a_door_closes_at_its_step_once_and_stays_closed_after_a_resume(cfg, tmp_path):
    run = tmp_path / "run"
    c = _cfg(cfg, [_change(AT, "close_door", "door:0")])
    seen: list[set[int]] = []
    lines: list[str] = []

    def doors(world) -> None:  # noqa: ANN001
        seen.append(set(world.robots[0].scene.closed_doors))

    first = train(c, run, "bungalow", 2 * AT, log=lines.append, on_world=doors)
    (event,) = first["house_changes"]
    assert (event["index"], event["kind"], event["target"]) == (0, "close_door", "door:0")
    assert AT <= event["env_step"] <= AT + 1          # the round in which the step came
    assert seen == [{0}]
    state = json.loads((run / actor_file("actor0")).read_text())
    assert state["applied"] == [[0]] and event["actor"] == "actor0"
    assert any("house change at step" in ln for ln in lines)

    # resumed: the rebuilt house gets the door closed again before its first step, and the
    # change is not applied a second time
    lines.clear()
    again = train(c, run, "bungalow", AT, log=lines.append, on_world=doors)
    assert again["house_changes"] == first["house_changes"]
    assert seen[-1] == {0}
    assert any("rebuilt 1" in ln for ln in lines)
    assert not any("house change at step" in ln for ln in lines)


def test_a_house_without_changes_writes_no_state_and_reports_none(cfg, tmp_path):
    summary = train(_cfg(cfg, []), tmp_path / "run", "bungalow", 20, log=lambda m: None)
    assert "house_changes" not in summary
    assert not list((tmp_path / "run").glob(actor_file("*")))


def test_a_bad_change_is_refused_before_the_run_starts(cfg, tmp_path):
    bad = _cfg(cfg, [_change(5, "close_door", "door:99")])
    with pytest.raises(InvalidInput, match="door:99"):
        train(bad, tmp_path / "run", "bungalow", 20, log=lambda m: None)
    assert not (tmp_path / "run" / "checkpoint.pt").exists()
    with pytest.raises(InvalidInput, match="GridWorld"):
        train(with_overrides(cfg, sim={"changes": [_change(5, "close_door", "door:0")]}),
              tmp_path / "gw", "gridworld", 20, log=lambda m: None)


def test_a_corrupt_state_file_is_one_clear_error(cfg, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / actor_file("actor0")).write_text('{"applied": [["x"]]}')
    c = _cfg(cfg, [_change(AT, "close_door", "door:0")])
    with pytest.raises(InvalidInput, match="not a house-changes state file"):
        train(c, run, "bungalow", 20, log=lambda m: None)


def test_the_memory_and_learner_refuse_a_config_with_the_schedule(cfg, tmp_path):
    """What they learn of a change they learn from observations: the services refuse the
    schedule at run time, and their processes drop it from the config they load."""
    from dgmem.common.bus import LocalBus
    from dgmem.common.config import without_house_changes
    from dgmem.services.learner.service import LearnerService
    from dgmem.services.memory.service import MemoryService
    c = _cfg(cfg, [_change(AT, "close_door", "door:0")])
    with pytest.raises(ValueError, match="must not know the house's change schedule"):
        MemoryService(c, LocalBus(), tmp_path / "m", n_actions=3)
    with pytest.raises(ValueError, match="must not know the house's change schedule"):
        LearnerService(c, LocalBus(), tmp_path / "l", feature_dim=8, n_actions=3)
    assert without_house_changes(c).sim.changes == [] and c.sim.changes
    assert without_house_changes(cfg) is cfg


def test_a_stack_actor_keeps_the_runs_count_from_the_weights_it_applies(cfg):
    """The clock a ``dgmem up`` actor applies changes on: the ``env_steps`` the learner wrote
    into the weights' metadata, moved only by weights actually applied, never back."""
    from dgmem.models.encoders import make_encoder
    from dgmem.models.policy import build_policy
    from dgmem.models.weights import encode_weights
    from dgmem.services.actor.core import ActorCore
    enc = make_encoder(cfg.memory)
    net = build_policy(enc.dim, 3, [16], 8)
    core = ActorCore(enc, build_policy(enc.dim, 3, [16], 8), seed=0)
    assert core.run_steps == 0
    core.apply_weights(encode_weights(net, 3, env_steps=1280))
    assert (core.version, core.run_steps) == (3, 1280)
    core.apply_weights(encode_weights(net, 4, env_steps=640))      # never back
    assert core.run_steps == 1280
    core.apply_weights(encode_weights(net, 5))                      # an older learner's: none
    assert (core.version, core.run_steps) == (5, 1280)
