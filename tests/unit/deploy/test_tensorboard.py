"""TensorBoard scalars (common/scalars.py): the learner's, dgmem train's and the stack's
event files hold the scalars docs/learning.md lists, read back with the protobuf classes
tensorboardX ships."""

from __future__ import annotations

import math

from dgmem.common import keys
from dgmem.common.config import with_overrides
from dgmem.common.scalars import Scalars, read_scalars, tb_dir
from dgmem.ops.stack_scalars import StackScalars
from dgmem.ops.supervisor.progress import Progress
from dgmem.ops.train import Trainer, _loop, make_world


def test_a_training_run_writes_the_listed_scalars(cfg, tmp_path):
    c = with_overrides(cfg, learner={"nsteps": 16}, train={"actors": 2, "steps": 96},
                       sim={"envs_per_actor": 1})           # 96 steps: 3 segments per env
    world = make_world(c, "gridworld", 2, 0)
    tr = Trainer(c, tmp_path, world, "gridworld")
    try:
        bad = tr.bus.publisher(keys.rollout(c.transport.namespace))
        bad.put(b"\x00 not a segment")             # dropped and counted by reason
        _loop(c, tmp_path, tr, 96, lambda m: None, 0)
    finally:
        tr.close()
    learner = read_scalars(tb_dir(tmp_path, "learner"))
    for tag in ("policy_loss", "value_loss", "entropy", "approx_kl", "clipfrac", "lr",
                "value_mean", "reward_mean", "policy_lag_mean", "policy_lag_max",
                "dropped_stale", "dropped_stale_total", "segments", "version", "bad_messages"):
        assert f"learner/{tag}" in learner, (tag, sorted(learner))
    reasons = [t for t in learner if t.startswith("learner/bad_messages/")]
    assert reasons and learner[reasons[0]][-1][1] == 1.0
    steps = [s for s, _ in learner["learner/version"]]
    assert len(steps) >= 2 and steps == sorted(steps) and steps[-1] <= 96   # x: env steps
    assert [v for _, v in learner["learner/version"]] == [float(k + 1) for k in range(len(steps))]
    train = read_scalars(tb_dir(tmp_path, "train"))
    for tag in ("nodes", "edges", "coverage", "success_rate", "reward_mean", "steps_per_s",
                "reward_distance", "reward_novelty", "reward_success", "bad_messages",
                "dropped_stale_total"):
        assert f"train/{tag}" in train, (tag, sorted(train))
    assert "train/policy_loss" not in train          # the learner's own, written once
    assert train["train/bad_messages"][-1][1] == 1.0
    assert 0 < train["train/coverage"][-1][1] <= 1


def test_the_stack_writes_every_process_metric(tmp_path):
    p = Progress()
    p.add("actor", "actor0", {"env_steps": 40, "coverage": 0.25, "bad_messages": 0})
    p.add("memory", "main", {"nodes": 7, "success_rate": 0.5, "reward_mean": 0.1,
                             "bad_messages/too_big": 2})
    p.add("learner", "main", {"version": 3, "dropped_stale": 1})
    s = StackScalars(tmp_path, period=1.0)
    s.update(p, 10.0, restarts=0)
    s.update(p, 10.5, restarts=0)                    # within the period: nothing
    p.add("actor", "actor0", {"env_steps": 80, "coverage": 0.5})
    s.update(p, 10.6, restarts=1, force=True)
    s.close()
    got = read_scalars(tb_dir(tmp_path, "stack"))
    assert got["actor/actor0/coverage"] == [(40, 0.25), (80, 0.5)]
    assert got["memory/main/nodes"] == [(40, 7.0), (80, 7.0)]
    assert got["memory/main/bad_messages/too_big"][-1] == (80, 2.0)
    assert got["learner/main/dropped_stale"][-1] == (80, 1.0)
    assert got["stack/env_steps"] == [(40, 40.0), (80, 80.0)]
    assert got["stack/restarts"][-1] == (80, 1.0)


def test_scalars_skip_what_is_not_a_finite_number(tmp_path):
    s = Scalars(tmp_path / "w")
    assert not (tmp_path / "w").exists()             # nothing written, no file
    n = s.add({"a": 1, "b": math.nan, "c": math.inf, "d": "text", "e": True, "f": None}, 5, "x")
    s.close()
    s.close()
    assert n == 2 and s.add({"a": 2}, 6) == 0        # closed: ignored
    assert read_scalars(tmp_path / "w") == {"x/a": [(5, 1.0)], "x/e": [(5, 1.0)]}
