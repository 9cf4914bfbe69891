"""The service tier: each service object stepped in one process over the in-process bus.

The bytes are the wire's (the same codec and validation as over Zenoh); there are no
subprocesses, so these run in seconds and reach every branch of the service loops.
"""

from __future__ import annotations

import json

import msgpack
import msgspec
import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import BusOverflow, LocalBus, key_matches
from dgmem.common.config import load_config, with_overrides
from dgmem.common.messages import (
    Goal,
    GraphChange,
    ImitationBatch,
    NoParams,
    Obs,
    PathQuery,
    PathReply,
    QueryError,
    Segment,
    StatsReply,
    WeightsAnnounce,
    WeightsChunk,
)
from dgmem.models.policy import build_policy
from dgmem.services.actor.core import ActorCore
from dgmem.services.actor.service import ActorService
from dgmem.services.learner.service import LearnerService
from dgmem.services.memory.service import MemoryService

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 2, "imitation_batches": 2, "steps": 1000},
                          memory={"encoder": "tiny"})


def _grid_obs(actor: str, seq: int, x: float, feature: np.ndarray, prev: int = 0) -> Obs:
    return Obs(actor=actor, seq=seq, t=1.0, image=b"", width=8, height=8, pose=[x, 0.0, 0.0, 0.0],
               prev_action=-1 if seq == 0 else prev, collided=False, action=0, logp=-1.0,
               value=0.0, version=0, episode=0, subgoal=-1, start=seq == 0,
               hidden=np.zeros(8, np.float32), feature=feature)


def _features(n: int, dim: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    f = rng.standard_normal((n, dim)).astype(np.float32)
    return f / np.linalg.norm(f, axis=1, keepdims=True)


def test_bus_key_expressions_follow_zenoh_wildcards():
    assert key_matches("dgmem/ns/obs/*", "dgmem/ns/obs/a0")
    assert not key_matches("dgmem/ns/obs/*", "dgmem/ns/obs/a0/x")
    assert key_matches("dgmem/ns/**", "dgmem/ns/metrics/actor/a0")
    assert key_matches("dgmem/ns/**", "dgmem/ns")
    assert not key_matches("dgmem/ns/goal/a0", "dgmem/ns/goal/a1")


def test_local_bus_refuses_to_drop_a_reliable_message():
    bus = LocalBus()
    sub = bus.subscribe("k", 2)
    pub, lossy = bus.publisher("k"), bus.publisher("k", reliable=False)
    pub.put(b"1")
    pub.put(b"2")
    lossy.put(b"3")
    assert bus.dropped == 1
    with pytest.raises(BusOverflow):
        pub.put(b"4")
    assert [sub.try_recv().payload, sub.try_recv().payload, sub.try_recv()] == [b"1", b"2", None]


def test_memory_service_ingests_answers_and_drops_bad_input(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        goals = bus.subscribe(keys.goal(NS, "a0"), 64)
        graph = bus.subscribe(keys.graph_changes(NS), 256)
        rollouts = bus.subscribe(keys.rollout(NS), 64)
        pub = bus.publisher(keys.obs(NS, "a0"))
        feats = _features(40, mem.mem.encoder.dim)
        for seq in range(40):
            pub.put(wire.encode(_grid_obs("a0", seq, 1.2 * seq, feats[seq])))
        # hostile input: garbage, an id that differs from its key, a NaN feature
        pub.put(b"\x93garbage")
        pub.put(wire.encode(_grid_obs("a1", 40, 0.0, feats[0])))
        raw = msgpack.unpackb(wire.encode(_grid_obs("a0", 41, 0.0, feats[0])))
        raw["feature"]["data"] = np.full(len(feats[0]), np.nan, np.float32).tobytes()
        pub.put(msgpack.packb(raw, use_bin_type=True))
        pub.put(wire.encode(msgspec.structs.replace(_grid_obs("a0", 42, 0.0, feats[0]),
                                                    hidden=np.zeros(5, np.float32))))  # GRU size
        pub.put(wire.encode(_grid_obs("a0", 43, 0.0, feats[0][:-1])))   # nor its encoder's
        while mem.step():
            pass
        assert mem.counts["obs"] == 40 and mem.bad.total == 5
        assert dict(mem.bad.counts) == {"malformed": 1, "bad_field": 1, "bad_number": 1,
                                        "bad_shape": 2}
        assert mem.mem.graph.n > 5                     # features 1.2 m apart: new nodes
        changes = []
        while (s := graph.try_recv()) is not None:
            changes.append(wire.decode(GraphChange, s.payload))
        assert sum(c.event == "node" for c in changes) == mem.mem.graph.n
        g = goals.try_recv()
        assert g is not None and wire.decode(Goal, g.payload).actor == "a0"
        seg = rollouts.try_recv()          # 40 steps, nsteps 16: two segments of a0
        assert seg is not None and len(wire.decode(Segment, seg.payload)) == 16
        # queries: typed replies through the bus; a bad one is an ok=false reply
        stats = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
        bad = bus.get(keys.query(NS, "path"), wire.encode(PathQuery(a=0, b=10 ** 6)))
        path = bus.get(keys.query(NS, "path"), wire.encode(PathQuery(a=0, b=1)))
        mem.step()
        assert stats.done and path.done and bad.done
        st = wire.decode(StatsReply, stats.poll()[0])
        assert st.nodes == mem.mem.graph.n and st.observations == 40
        assert wire.decode(PathReply, path.poll()[0]).path[0] == 0
        err = wire.decode(QueryError, bad.poll()[0])
        assert not err.ok and err.error
    finally:
        mem.close()


def test_an_observation_without_a_feature_is_encoded_by_the_memory(cfg, tmp_path):
    """A valid ``obs`` may leave out ``feature``: the memory encodes the JPEG itself, also
    when the actor's segment forms (it used to crash there)."""
    import cv2
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        rollouts = bus.subscribe(keys.rollout(NS), 64)
        pub = bus.publisher(keys.obs(NS, "a0"))
        rng = np.random.default_rng(1)
        for seq in range(20):
            img = rng.integers(0, 255, (64, 64, 3), np.uint8)
            jpg = cv2.imencode(".jpg", img)[1].tobytes()
            o = _grid_obs("a0", seq, 0.5 * seq, None)
            o.image, o.width, o.height = jpg, 64, 64
            pub.put(wire.encode(o))
        while mem.step():
            pass
        assert mem.counts["obs"] == 20 and mem.bad.total == 0
        assert rollouts.try_recv() is not None
    finally:
        mem.close()


def _segment(dim: int, actor: str, T: int = 16) -> Segment:
    return Segment(actor=actor, obs=np.zeros((T, dim)), goal=np.zeros((T, dim)),
                   actions=np.zeros(T, int), logp=np.full(T, -1.1), values=np.zeros(T),
                   rewards=np.ones(T), starts=np.eye(1, T, dtype=bool)[0], dones=np.zeros(T, bool),
                   truncs=np.zeros(T, bool), versions=np.zeros(T, int), h0=np.zeros(8))


def test_learner_service_updates_per_group_and_serves_weights(cfg, tmp_path):
    bus = LocalBus()
    ann = bus.subscribe(keys.weights_announce(NS), 64)
    lrn = LearnerService(cfg, bus, tmp_path, feature_dim=4, n_actions=3)
    try:
        first = wire.decode(WeightsAnnounce, ann.try_recv().payload)
        assert first.version == 0
        seg_pub, il_pub = bus.publisher(keys.rollout(NS)), bus.publisher(keys.imitation(NS))
        il = ImitationBatch(obs=np.zeros((2, 3, 4)), goal=np.zeros((2, 4)),
                            actions=np.zeros((2, 3), int), mask=np.ones((2, 3), bool))
        for _ in range(3):                         # the newest train.imitation_batches = 2 kept
            il_pub.put(wire.encode(il))
        seg_pub.put(wire.encode(_segment(4, "a0")))
        lrn.step()
        assert lrn.learner.c.updates == 0          # one segment of the two a group needs
        seg_pub.put(wire.encode(_segment(4, "a1")))
        seg_pub.put(wire.encode(_segment(5, "a1")))        # wrong feature size: refused
        seg_pub.put(b"\x00")                               # not a message: counted, dropped
        lrn.step()
        assert lrn.learner.c.updates == 1 and lrn.imitation_per_update == [2]
        # both counted at receipt (the misfit segment never takes a place in a group)
        assert dict(lrn.bad.counts) == {"bad_shape": 1, "malformed": 1}
        rows = [json.loads(x) for x in (tmp_path / "learner_log.jsonl").read_text().splitlines()]
        assert rows[-1]["imitation_batches"] == 2 and rows[-1]["segments"] == 2
        # a late joiner fetches the current version's chunks
        replies = bus.get(keys.weights_fetch(NS))
        lrn.step()
        chunks = [wire.decode(WeightsChunk, p) for p in replies.poll()]
        assert replies.done and {c.version for c in chunks} == {1}
        assert len(chunks) == chunks[0].chunks
    finally:
        lrn.close()
    assert (tmp_path / "checkpoint.pt").exists() and (tmp_path / "policy.safetensors").exists()


def test_actor_service_acts_applies_weights_and_takes_goals(cfg, tmp_path):
    from dgmem.models.encoders import make_encoder
    from dgmem.services.actor.sim.gridworld import FourRooms
    bus = LocalBus()
    obs_sub = bus.subscribe(keys.obs_all(NS), 256)
    enc = make_encoder(cfg.memory)
    robot = FourRooms(8, (1, 1), 0.5)
    n_actions = len(robot.action_names)
    core = ActorCore(enc, build_policy(enc.dim, n_actions, [16], 8), seed=0)
    actor = ActorService(cfg, bus, robot, "a0", core)
    lrn = LearnerService(cfg, bus, tmp_path, feature_dim=enc.dim, n_actions=n_actions)
    try:
        assert actor.step()
        assert core.version == 0 and actor.applied == 1         # the learner's first broadcast
        goal = bus.publisher(keys.goal(NS, "a0"))
        goal.put(wire.encode(Goal(actor="a0", episode=1, goal=3, subgoal=2,
                                  feature=np.ones(enc.dim))))
        goal.put(wire.encode(Goal(actor="a0", episode=2, goal=3, subgoal=2,
                                  feature=np.ones(enc.dim + 1))))   # wrong size: ignored
        actor.step()
        assert (core.episode, core.subgoal) == (1, 2)
        got = []
        while (s := obs_sub.try_recv()) is not None:
            got.append(wire.decode(Obs, s.payload))
        assert [o.seq for o in got] == [0, 1] and got[1].prev_action == got[0].action
        assert got[1].subgoal == 2 and got[1].feature.shape == (enc.dim,)
        actor.rename("a0-e1")                   # a fresh identity: seq restarts, no prev
        actor.step()
        o = wire.decode(Obs, obs_sub.try_recv().payload)
        assert (o.actor, o.seq, o.prev_action) == ("a0-e1", 0, -1)
    finally:
        actor.close()
        lrn.close()


def test_an_edge_the_memory_prunes_is_published_as_removed(cfg, tmp_path):
    """Edge Iteration's pruning reaches the bus: the live view and the recorder drop the edge
    (GraphChange ``edge_removed``) instead of drawing it forever."""
    cfg = with_overrides(cfg, memory={"prune_every": 1, "prune_ratio": 0.5})
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        graph = bus.subscribe(keys.graph_changes(NS), 256)
        pub = bus.publisher(keys.obs(NS, "a0"))
        feats = _features(3, mem.mem.encoder.dim)
        # a <-> b and b <-> c walked often, then one jump c -> a: the weak edge outside the
        # spanning forest is pruned as soon as it exists
        walk = [0, 1, 0, 1, 0, 1, 2, 1, 2, 1, 2, 0]
        for seq, i in enumerate(walk):
            pub.put(wire.encode(_grid_obs("a0", seq, 1.2 * i, feats[i])))
            while mem.step():
                pass
        changes = []
        while (s := graph.try_recv()) is not None:
            changes.append(wire.decode(GraphChange, s.payload))
        removed = [(c.a, c.b) for c in changes if c.event == "edge_removed"]
        assert [tuple(sorted(e)) for e in removed] == [(0, 2)]
        assert mem.mem.edge(0, 2) is None and mem.mem.edge(0, 1) is not None
        assert mem.mem.stats()["pruned"] == 1
    finally:
        mem.close()
