"""K envs in one actor process over the in-process bus: the actor service, the
memory service's obs_batch ingest and its checks, and a one-env (robot) actor unchanged."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.config import load_config, with_overrides
from dgmem.common.messages import Goal, Obs, ObsBatch, Segment
from dgmem.models.policy import build_policy
from dgmem.services.actor.core import ActorCore
from dgmem.services.actor.service import ActorService
from dgmem.services.memory.service import MemoryService
from tests.memory_obs import drain, make_obs, unit

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 1, "imitation_batches": 1, "steps": 1000},
                          memory={"encoder": "tiny"})


# noqa: ANN001, ANN202
def _actor(cfg, bus: LocalBus, envs: int, ident: str = "a0", budget: int = 0):
    from dgmem.models.encoders import make_encoder
    from dgmem.services.actor.sim.gridworld import FourRooms
    enc = make_encoder(cfg.memory)
    grids = [FourRooms(8, (1, 1), 0.5) for _ in range(envs)]
    core = ActorCore(enc, build_policy(enc.dim, 4, [16], 8), seed=0, envs=envs)
    visited: list[int] = []
    svc = ActorService(cfg, bus, grids if envs > 1 else grids[0], ident, core,
                       after_step=visited.append, budget=budget)
    return svc, core, grids, visited


def test_k_envs_of_one_actor_are_k_independent_tracks_in_dgmem(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=4)
    rollouts = bus.subscribe(keys.rollout(NS), 256)
    actor, core, grids, visited = _actor(cfg, bus, 3)
    try:
        steps = 40
        for _ in range(steps):
            assert actor.step()
            drain(mem)
        assert actor.steps == 3 * steps and visited[:3] == [0, 1, 2]
        envs = ["a0-0", "a0-1", "a0-2"]
        coach = mem.coach
        # localization, goal episodes and the stream of each env are its own
        assert set(coach.tracks) == set(envs) and set(mem.mem.actors) == set(envs)
        assert all(coach.tracks[e].last_seq == steps - 1 for e in envs)
        assert mem.counts["obs"] == 3 * steps and mem.bad.total == 0
        actor._drain_goals()                  # the goals of the last step, as its next would
        for k, e in enumerate(envs):
            tr = coach.tracks[e]
            # each env acts on the goal the memory gave it, not another env's
            assert (core.episodes[k], core.goals[k], core.subgoals[k]) == \
                   (tr.episode, tr.goal, tr.subgoal)
        assert len({coach.tracks[e].episode for e in envs}) >= 1
        segs = []
        while (s := rollouts.try_recv()) is not None:
            segs.append(wire.decode(Segment, s.payload))
        # 40 steps per env, nsteps 16: two segments of each env, each from its own stream
        assert sorted(s.actor for s in segs) == sorted(envs * 2)
        assert mem.mem.actors.owners() == dict.fromkeys(envs, "a0")
    finally:
        actor.close()
        mem.close()
        for g in grids:
            g.close()


def test_the_actor_publishes_one_batch_per_step_and_takes_goals_per_env(cfg):
    bus = LocalBus()
    obs_sub = bus.subscribe(keys.obs_all(NS), 256)
    actor, core, grids, _ = _actor(cfg, bus, 2)
    dim = core.encoder.dim
    try:
        actor.step()
        goal = bus.publisher(keys.goal(NS, "a0"))          # the process's key, every env
        goal.put(wire.encode(Goal(actor="a0-1", episode=4, goal=3, subgoal=2,
                                  feature=np.ones(dim))))
        goal.put(wire.encode(Goal(actor="a0-7", episode=1, goal=3, subgoal=2,
                                  feature=np.ones(dim))))   # not one of its envs: counted
        goal.put(wire.encode(Goal(actor="a0", episode=1, goal=3, subgoal=2,
                                  feature=np.ones(dim))))   # nor is the process itself
        actor.step()
        assert core.episodes == [0, 4] and core.starts == [False, False]
        assert actor.bad.counts["bad_field"] == 2
        got = []
        while (s := obs_sub.try_recv()) is not None:
            assert s.key == keys.obs(NS, "a0")
            got.append(wire.decode(ObsBatch, s.payload))
        assert len(got) == 2 and all(len(b.obs) == 2 for b in got)
        assert [[o.actor for o in b.obs] for b in got] == [["a0-0", "a0-1"]] * 2
        second = got[1].obs
        assert [o.seq for o in second] == [1, 1] and [o.episode for o in second] == [0, 4]
        assert second[1].start and not second[0].start      # only env 1's state was reset
        assert [o.prev_action for o in second] == [o.action for o in got[0].obs]
    finally:
        actor.close()
        for g in grids:
            g.close()


def test_a_budget_ends_an_actor_on_its_quota_exactly(cfg):
    bus = LocalBus()
    obs_sub = bus.subscribe(keys.obs_all(NS), 256)
    actor, _, grids, _ = _actor(cfg, bus, 3, budget=7)
    try:
        while not actor.done:
            assert actor.step()
        assert actor.steps == 7 and not actor.step()
        sizes = []
        while (s := obs_sub.try_recv()) is not None:
            sizes.append(len(wire.decode(ObsBatch, s.payload).obs))
        assert sizes == [3, 3, 1]
    finally:
        actor.close()
        for g in grids:
            g.close()


def test_a_robot_actor_is_one_env_and_sends_obs_as_before(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=4)
    obs_sub = bus.subscribe(keys.obs_all(NS), 256)
    actor, core, grids, visited = _actor(cfg, bus, 1, ident="robot0")
    try:
        for _ in range(20):
            actor.step()
            drain(mem)
        s = obs_sub.try_recv()
        o = wire.decode(Obs, s.payload)                     # a plain obs, its own id
        assert (o.actor, o.seq, s.key) == ("robot0", 0, keys.obs(NS, "robot0"))
        assert set(mem.coach.tracks) == {"robot0"} and visited == [0] * 20
        assert core.episode == mem.coach.tracks["robot0"].episode
        assert mem.counts["obs"] == 20 and mem.bad.total == 0
    finally:
        actor.close()
        mem.close()
        grids[0].close()


def _batch(actor: str, seq: int, dim: int, envs: int = 2, **entry) -> ObsBatch:
    return ObsBatch(actor=actor, obs=[
        make_obs(f"{actor}-{k}", seq, [0.1 * seq, float(k), 0.0, 0.0], unit(dim, 10 * seq + k),
                 **entry) for k in range(envs)])


def test_a_batch_is_validated_like_single_observations_and_bad_ones_are_dropped(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3)
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    try:
        pub.put(wire.encode(_batch("a0", 0, dim)))
        drain(mem)
        assert mem.counts["obs"] == 2 and mem.bad.total == 0
        # round trip: what the memory decodes is what was sent
        b = _batch("a0", 1, dim, envs=3)
        assert wire.encode(wire.decode_any((Obs, ObsBatch), wire.encode(b))) == wire.encode(b)

        def raw(batch: ObsBatch) -> dict:
            return msgpack.unpackb(wire.encode(batch))

        bad = raw(_batch("a0", 1, dim))
        bad["obs"][1]["feature"]["data"] = np.full(dim, np.nan, np.float32).tobytes()
        pub.put(msgpack.packb(bad))                                   # bad_number
        bad = raw(_batch("a0", 1, dim))
        bad["obs"][0]["pose"] = [0.0, 0.0]
        pub.put(msgpack.packb(bad))                                   # bad_number (as obs)
        bad = raw(_batch("a0", 1, dim))
        bad["obs"][1]["actor"] = "a1-1"
        pub.put(msgpack.packb(bad))                                   # foreign env: bad_field
        bad = raw(_batch("a0", 1, dim))
        bad["obs"][1]["actor"] = "a0-0"
        pub.put(msgpack.packb(bad))                                   # env twice: bad_field
        pub.put(wire.encode(_batch("a1", 1, dim)))                    # not its key: bad_field
        bad = raw(_batch("a0", 1, dim))
        bad["obs"] = []
        pub.put(msgpack.packb(bad))                                   # empty: bad_field
        bad = raw(_batch("a0", 1, dim))
        bad["obs"][1]["v"] = 9
        pub.put(msgpack.packb(bad))                                   # bad_version
        pub.put(wire.encode(_batch("a0", 1, dim, hidden=np.zeros(5, np.float32))))  # bad_shape x2
        drain(mem)
        assert mem.counts["obs"] == 2                    # nothing of those reached the graph
        assert dict(mem.bad.counts) == {"bad_number": 2, "bad_field": 4, "bad_version": 1,
                                        "bad_shape": 2}
        # one bad entry the memory refuses (an odometry jump) drops that entry only
        b = _batch("a0", 1, dim)
        b.obs[1].pose = [500.0, 0.0, 0.0, 0.0]
        pub.put(wire.encode(b))
        drain(mem)
        assert mem.counts["obs"] == 3 and mem.bad.counts["bad_pose"] == 1
        # the service is alive: a good batch after all that is ingested
        bus.publisher(keys.obs(NS, "a5")).put(wire.encode(_batch("a5", 0, dim)))
        drain(mem)
        assert mem.counts["obs"] == 5
    finally:
        mem.close()


def test_an_env_id_held_by_another_actor_is_refused(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3)
    dim = mem.mem.encoder.dim
    try:
        bus.publisher(keys.obs(NS, "a")).put(wire.encode(_batch("a", 0, dim)))
        # a one-env actor that happens to be named like actor a's env 1
        bus.publisher(keys.obs(NS, "a-1")).put(wire.encode(make_obs("a-1", 0, [0, 0, 0, 0],
                                                                    unit(dim, 3))))
        drain(mem)
        assert mem.counts["obs"] == 2 and mem.bad.counts["bad_field"] == 1
        assert mem.mem.actors.owners() == {"a-0": "a", "a-1": "a"}
        mem._forget("a", "gone")                      # its liveliness went: both envs go
        assert mem.mem.actors.owners() == {} and not mem.coach.tracks and mem.evicted["gone"] == 2
    finally:
        mem.close()


def test_a_recorded_batch_replays_as_one_robot_per_env(tmp_path):
    import time

    from dgmem.ops.recorder import McapRecorder
    from dgmem.ops.replay import read_observations
    path = tmp_path / "k.mcap"
    with path.open("wb") as f:
        rec = McapRecorder(f, NS)
        for seq in range(3):
            assert rec.handle(keys.obs(NS, "a0"), wire.encode(_batch("a0", seq, 8, envs=3)),
                              time.time_ns())
        assert not rec.handle(keys.obs(NS, "a1"), wire.encode(_batch("a0", 3, 8)),
                              time.time_ns())                   # not its key: dropped
        rec.finish()
    got = list(read_observations(path))
    assert [(o.actor, o.seq) for o in got] == [(f"a0-{k}", s) for s in range(3) for k in range(3)]


def test_the_learner_keeps_the_imitation_batches_of_k_groups_arriving_at_once(cfg, tmp_path):
    """K envs finish their segments together, so K groups' imitation batches arrive at once:
    every update still trains on train.imitation_batches of them (a bound of 4 groups once
    left the later updates of a K = 8 round without any)."""
    from dgmem.common.messages import ImitationBatch
    from dgmem.services.learner.service import LearnerService
    from tests.service.test_services import _segment
    cfg = with_overrides(cfg, sim={"envs_per_actor": 8}, train={"actors": 1})
    bus = LocalBus()
    lrn = LearnerService(cfg, bus, tmp_path, feature_dim=4, n_actions=3)
    try:
        seg_pub, il_pub = bus.publisher(keys.rollout(NS)), bus.publisher(keys.imitation(NS))
        il = ImitationBatch(obs=np.zeros((2, 3, 4)), goal=np.zeros((2, 4)),
                            actions=np.zeros((2, 3), int), mask=np.ones((2, 3), bool))
        for k in range(8):                  # as the memory sends them: batches, then segment
            il_pub.put(wire.encode(il))
            seg_pub.put(wire.encode(_segment(4, f"a0-{k}")))
        lrn.step()
        assert lrn.learner.c.updates == 8 and lrn.imitation_per_update == [1] * 8
    finally:
        lrn.close()
