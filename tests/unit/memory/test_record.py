"""The ingest path: one checked record into DGMem, one slot per actor with one eviction."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dgmem.common.config import with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.services.memory import Observation, Reading
from dgmem.services.memory.coach import Coach
from dgmem.services.memory.errors import BadFeature, BadPose, BadShape
from tests.unit.memory.conftest import feature_mem, orthogonal_features, step_obs


def _obs(seq: int, x: float, f: np.ndarray, actor: str = "a0", **kw):
    return step_obs(actor, seq, (x, 0.0, 0.0, 0.0), -1 if seq == 0 else 0, kw.pop("bump", False),
                    0, -1.0, 0.0, 0, 0, kw.pop("subgoal", -1), seq == 0, np.zeros(8, np.float32),
                    f, **kw)


def test_check_gives_a_record_observe_takes_only_that(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(2, 16)
    ob = mem.check("a", f[0] * 3.0, (1.0, 2.0, 0.5), None, truth=(0.0, 0.0, 0.0, 0.0))
    assert isinstance(ob, Observation)
    assert ob.pose.tolist() == [1.0, 2.0, 0.0, 0.5] and ob.action == -1       # (x, y, yaw)
    assert abs(float(np.linalg.norm(ob.feature)) - 1.0) < 1e-6                # unit, once
    with pytest.raises(TypeError, match="Observation"):
        mem.observe(("a", f[0], (0.0, 0.0, 0.0)))  # type: ignore[arg-type]
    assert mem.observe(ob).new_node and mem.node_truth(0) == (0.0, 0.0, 0.0, 0.0)


def test_a_bad_record_is_counted_once_whichever_way_it_came(cfg):
    """The coach checks nothing DGMem checks: a refused pose is one rejection, not two."""
    c = with_overrides(cfg, learner={"gru_size": 8})
    mem = feature_mem(c)
    coach = Coach.from_config(mem, c)
    f = orthogonal_features(3, 16)
    coach.ingest(_obs(0, 0.0, f[0]))
    with pytest.raises(BadPose):
        coach.ingest(_obs(1, 40.0, f[1]))                    # an odometry jump
    with pytest.raises(BadShape) as got:
        coach.ingest(_obs(2, 0.3, f[1][:-1]))                # not this encoder's length
    assert isinstance(got.value, BadFeature)                 # DGMem counts it as a feature
    assert mem.stats()["rejected"] == {"pose_step": 1, "pose": 1, "feature": 1}
    assert mem.stats()["observations"] == 1


def test_one_slot_holds_all_of_an_actor_and_forgetting_it_leaves_nothing(cfg):
    c = with_overrides(cfg, learner={"gru_size": 8}, memory={"edge_fail_limit": 3})
    mem = feature_mem(c, edge_fail_limit=3)
    coach = Coach.from_config(mem, c)
    f = orthogonal_features(4, 16)
    for seq in range(4):
        coach.ingest(_obs(seq, 1.5 * seq, f[seq], subgoal=0 if seq else -1, bump=seq == 3))
    slot = mem.actors.get("a0")
    assert slot is not None and slot.trail.node is not None and slot.seen is not None
    assert slot.track is not None and slot.track.goal >= 0 and slot.episode is not None
    assert coach.tracks == {"a0": slot.track} and mem.actors.episodes() == {"a0": slot.episode}
    assert coach.forget("a0") and mem.actors.get("a0") is None
    assert not coach.tracks and mem.actor_node("a0") is None and len(mem.actors) == 0
    assert not coach.forget("a0")                             # nothing left to forget


def test_the_table_evicts_the_least_recently_seen_beyond_its_capacity(cfg):
    from dgmem.services.memory.actors import ActorTable
    mem = feature_mem(cfg)
    mem.actors = ActorTable(mem.cfg.max_traj_len, capacity=2)
    f = orthogonal_features(3, 16)
    for k, a in enumerate(["a", "b", "a", "c"]):
        mem.observe(mem.check(a, f[k % 3], (3.0 * k, 0.0, 0.0)))
    assert list(mem.actors) == ["a", "c"] and mem.actors.take_evicted() == [("b", "b")]
    assert mem.actors.take_evicted() == []


def test_an_encoded_view_is_kept_as_sent_and_not_encoded_again(cfg, encoder, mcfg):
    from dgmem.services.memory import DGMem
    mem = DGMem(mcfg, encoder)
    img = np.zeros((64, 64, 3), np.uint8)
    img[:, :32] = (200, 40, 40)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    res = mem.observe(mem.check("a", jpeg, (0.0, 0.0, 0.0)))
    assert res.new_node and mem.graph.images[res.node] == jpeg


def test_a_batch_refuses_its_bad_entries_alone_by_the_single_rules(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(4, 16)
    items = [Reading("a-0", f[0], (0.0, 0.0, 0.0, 0.0)), Reading("a-1", f[1][:-1], (0, 0, 0, 0)),
             Reading("a-2", f[2], (np.nan, 0.0, 0.0, 0.0)), Reading("a-3", f[3], (6.0, 0, 0, 0),
                                                                    action=7)]
    got = mem.check_batch(items)
    singles = []
    for it in items:
        try:
            singles.append(type(feature_mem(cfg).check(*it)))
        except InvalidInput as exc:
            singles.append(type(exc))
    assert [type(g) for g in got] == singles
    assert [isinstance(g, Observation) for g in got] == [True, False, False, False]
