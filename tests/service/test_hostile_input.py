"""Hostile and malformed input against the real services over the in-process bus:
every bad message is counted by reason and dropped, the service keeps running and
what it stored is unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.config import load_config, with_overrides
from dgmem.services.memory.service import MemoryService
from tests.memory_obs import drain as _drain
from tests.memory_obs import make_obs as _obs
from tests.memory_obs import unit as _unit

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 2, "imitation_batches": 2, "steps": 1000},
                          memory={"encoder": "tiny"})


@pytest.fixture
def memory(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    yield bus, mem
    mem.close()




def test_a_finite_but_absurd_pose_is_a_counted_drop_not_a_node(memory):
    bus, mem = memory
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    pub.put(wire.encode(_obs("a0", 0, [0.0, 0.0, 0.0, 0.0], _unit(dim, 0))))
    _drain(mem)
    n0 = mem.mem.graph.n
    # outside the world bound (finite, so the wire admits it)
    pub.put(wire.encode(_obs("a0", 1, [1e308, -1e308, 0.0, 0.0], _unit(dim, 1))))
    pub.put(wire.encode(_obs("a0", 2, [0.0, 0.0, 5000.0, 0.0], _unit(dim, 2))))
    pub.put(wire.encode(_obs("a0", 3, [0.0, 0.0, 0.0, 1e300], _unit(dim, 3))))
    # inside the world but 40 m from the step before: an odometry jump
    pub.put(wire.encode(_obs("a0", 4, [40.0, 0.0, 0.0, 0.0], _unit(dim, 4))))
    # the same for the simulator's true pose, which is stored with a new node
    pub.put(wire.encode(_obs("a0", 5, [0.0, 0.0, 0.0, 0.0], _unit(dim, 5),
                             true_pose=[1e308, 0.0, 0.0, 0.0])))
    _drain(mem)
    assert mem.mem.graph.n == n0 and mem.counts["obs"] == 1
    assert mem.bad.counts["bad_pose"] == 5
    # the stream goes on: a plausible next step is admitted (a step of 1.2 m, one gap)
    pub.put(wire.encode(_obs("a0", 6, [1.2, 0.0, 0.0, 0.0], _unit(dim, 6))))
    _drain(mem)
    assert mem.counts["obs"] == 2 and mem.mem.graph.n == n0 + 1
    poses = mem.mem.graph.poses[:mem.mem.graph.n]
    assert np.all(np.abs(poses[:, :3]) <= mem.cfg.memory.world_bound_m)


def test_a_pose_jump_is_judged_against_the_pose_received_just_before(memory):
    """An odometry reset (the frame moves once) costs one observation, not the actor."""
    bus, mem = memory
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    for seq, x in enumerate([0.0, 1.2, 100.0, 101.2, 102.4]):
        pub.put(wire.encode(_obs("a0", seq, [x, 0.0, 0.0, 0.0], _unit(dim, seq))))
    _drain(mem)
    assert mem.bad.counts["bad_pose"] == 1 and mem.counts["obs"] == 4


def _jpeg(w: int, h: int, seed: int = 0) -> bytes:
    import cv2
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def _claiming(jpeg: bytes, w: int, h: int) -> bytes:
    """``jpeg`` with its start-of-frame header rewritten to claim ``w`` x ``h`` pixels."""
    i = jpeg.index(b"\xff\xc0")
    return jpeg[:i + 5] + h.to_bytes(2, "big") + w.to_bytes(2, "big") + jpeg[i + 9:]


@pytest.fixture
def no_bomb_decoding(monkeypatch):
    """cv2.imdecode refuses any buffer whose header claims more than 8192 x 8192: the test
    fails (an uncaught error) instead of allocating gigabytes when a bomb reaches a decoder."""
    import cv2
    real = cv2.imdecode

    def guarded(buf, flags):
        b = bytes(np.asarray(buf, np.uint8)[:4096])
        i = b.find(b"\xff\xc0")
        if i >= 0 and int.from_bytes(b[i + 5:i + 7], "big") * \
                int.from_bytes(b[i + 7:i + 9], "big") > 8192 * 8192:
            raise AssertionError("an image bomb reached cv2.imdecode")
        return real(buf, flags)
    monkeypatch.setattr(cv2, "imdecode", guarded)


def test_image_headers_are_checked_before_decoding(memory, no_bomb_decoding):
    bus, mem = memory
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    good = _jpeg(64, 64)
    bomb = _claiming(good, 20000, 20000)           # a few kB claiming 400 Mpx
    assert len(bomb) == len(good) < 20000
    sent = [  # (image, width, height, feature): each is dropped
        (bomb, 8000, 8000, None),                   # over memory.max_image_pixels
        (bomb, 8000, 8000, _unit(dim, 0)),          # a feature does not excuse the image
        (good, 32, 64, None),                       # width/height disagree with the header
        (good, 64, 32, _unit(dim, 1)),
        (b"GIF89a" + good[6:], 64, 64, None),       # neither JPEG nor PNG
        (good[:2] + b"\x00" * 40, 64, 64, None),    # a JPEG without a frame header
    ]
    for seq, (img, w, h, f) in enumerate(sent):
        pub.put(wire.encode(_obs("a0", seq, [0.0, 0.0, 0.0, 0.0], f, image=img, width=w,
                                 height=h)))
    _drain(mem)
    assert mem.counts["obs"] == 0 and mem.mem.graph.n == 0
    assert dict(mem.bad.counts) == {"image_too_large": 2, "size_mismatch": 2, "bad_image": 2}
    # the same image with its true size goes in, encoded by the memory
    pub.put(wire.encode(_obs("a0", 10, [0.0, 0.0, 0.0, 0.0], None, image=good, width=64,
                             height=64)))
    _drain(mem)
    assert mem.counts["obs"] == 1 and mem.mem.graph.n == 1
    # a localize query with a bomb is an ok=false reply, never a decode
    from dgmem.common.messages import LocalizeQuery, QueryError
    r = bus.get(keys.query(NS, "localize"), wire.encode(LocalizeQuery(image=bomb)))
    mem.step()
    err = wire.decode(QueryError, r.poll()[0])
    assert not err.ok and "pixels" in err.error


def test_nodes_and_edges_are_paginated(memory):
    from dgmem.common.messages import EdgesReply, NodesReply, PageQuery
    bus, mem = memory
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    for seq in range(12):                   # 1.2 m apart, distinct views: a chain of nodes
        pub.put(wire.encode(_obs("a0", seq, [1.2 * seq, 0.0, 0.0, 0.0], _unit(dim, seq))))
    _drain(mem)
    n, n_edges = mem.mem.graph.n, len(mem.mem.graph.edges)
    assert n == 12 and n_edges >= 5

    def ask(name, cls, **params):
        r = bus.get(keys.query(NS, name), wire.encode(PageQuery(**params)))
        mem.step()
        return wire.decode(cls, r.poll()[0])
    got, offset = [], 0
    while offset is not None:
        page = ask("nodes", NodesReply, offset=offset, limit=5)
        assert len(page.nodes) <= 5 and page.total == n
        got += [x.id for x in page.nodes]
        offset = page.next
    assert got == list(range(n))
    first = ask("edges", EdgesReply, limit=2)
    assert len(first.edges) == 2 and first.total == n_edges and first.next == 2
    rest = ask("edges", EdgesReply, offset=2)
    assert len(rest.edges) == n_edges - 2 and rest.next is None
    assert ask("nodes", NodesReply, offset=100).nodes == []


def test_a_long_query_queue_does_not_starve_ingest(memory):
    """Each step answers a bounded number of queries, then ingests again."""
    from dgmem.common.messages import NoParams
    from dgmem.services.memory.service import QUERIES_PER_STEP
    bus, mem = memory
    replies = [bus.get(keys.query(NS, "stats"), wire.encode(NoParams())) for _ in range(60)]
    mem.step()
    assert sum(r.done for r in replies) == QUERIES_PER_STEP < 60
    _drain(mem)
    assert all(r.done for r in replies)


def test_stats_reports_every_dropped_message_by_reason(memory):
    from dgmem.common.messages import NoParams, StatsReply
    bus, mem = memory
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    pub.put(b"\x93garbage")
    pub.put(wire.encode(_obs("a1", 0, [0.0] * 4, _unit(dim, 0))))       # id differs from key
    pub.put(wire.encode(_obs("a0", 0, [5000.0, 0.0, 0.0, 0.0], _unit(dim, 0))))
    _drain(mem)
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    st = wire.decode(StatsReply, r.poll()[0])
    assert st.dropped == {"malformed": 1, "bad_field": 1, "bad_pose": 1}
    assert st.rejected == {"pose": 1}


def test_a_forged_weights_announcement_does_not_stop_an_actor_taking_real_versions(cfg,
                                                                                 tmp_path):
    from dgmem.common.messages import Segment, WeightsAnnounce, WeightsChunk
    from dgmem.models.encoders import make_encoder
    from dgmem.models.policy import build_policy
    from dgmem.services.actor.core import ActorCore
    from dgmem.services.actor.service import ActorService
    from dgmem.services.actor.sim.gridworld import FourRooms
    from dgmem.services.learner.service import LearnerService
    bus = LocalBus()
    obs_sub = bus.subscribe(keys.obs_all(NS), 4096)
    enc = make_encoder(cfg.memory)
    robot = FourRooms(8, (1, 1), 0.5)
    core = ActorCore(enc, build_policy(enc.dim, len(robot.action_names), [16], 8), seed=0)
    actor = ActorService(cfg, bus, robot, "a0", core)
    lrn = LearnerService(cfg, bus, tmp_path, feature_dim=enc.dim,
                         n_actions=len(robot.action_names))
    try:
        actor.step()
        assert core.version == 0
        forged = bus.publisher(keys.weights_announce(NS))
        forged.put(wire.encode(WeightsAnnounce(version=2 ** 62, size=10, chunks=1,
                                               sha256="ab" * 32)))
        chunks = bus.publisher(keys.weights_chunks(NS))
        for v in range(1, 300):      # chunks of versions nobody announces
            chunks.put(wire.encode(WeightsChunk(version=v, index=0, chunks=1,
                                                data=b"\0" * 200_000)))
        forged.put(b"\x00not weights")
        actor.step()
        T = cfg.learner.nsteps
        seg = dict(obs=np.zeros((T, enc.dim)), goal=np.zeros((T, enc.dim)),
                   actions=np.zeros(T, int), logp=np.full(T, -1.1), values=np.zeros(T),
                   rewards=np.ones(T), starts=np.eye(1, T, dtype=bool)[0],
                   dones=np.zeros(T, bool), truncs=np.zeros(T, bool),
                   versions=np.zeros(T, int), h0=np.zeros(8))
        rollout = bus.publisher(keys.rollout(NS))
        for a in ("a0", "a1"):                       # one update: version 1
            rollout.put(wire.encode(Segment(actor=a, **seg)))
        lrn.step()
        assert lrn.learner.c.updates == 1
        actor.step()
        assert core.version == 1                      # the real version, after the forged one
        rx = actor.weights.rx
        assert rx.dropped["version_ahead"] == 1 and rx.buffered_bytes() <= 32 << 20
        assert rx.dropped["unannounced_overflow"] > 0
        assert actor.bad.counts["malformed"] == 1
        while obs_sub.try_recv() is not None:
            pass
    finally:
        actor.close()
        lrn.close()


def test_actor_ids_that_are_not_one_key_chunk_are_counted_drops(memory):
    """"" and "a.b" once killed the service (the key was built outside the guarded block)."""
    import msgpack
    bus, mem = memory
    dim = mem.mem.encoder.dim
    good = msgpack.unpackb(wire.encode(_obs("a0", 0, [0.0] * 4, _unit(dim, 0))))
    for actor, key in (("", "dgmem/default/obs/x"), ("a.b", "dgmem/default/obs/a.b"),
                       ("a/b", "dgmem/default/obs/a"), ("x" * 65, "dgmem/default/obs/x")):
        bus.publisher(key).put(msgpack.packb({**good, "actor": actor}, use_bin_type=True))
    _drain(mem)
    assert mem.bad.counts["bad_field"] == 4 and mem.counts["obs"] == 0
    bus.publisher(keys.obs(NS, "a0")).put(msgpack.packb(good, use_bin_type=True))
    _drain(mem)
    assert mem.counts["obs"] == 1


def test_bad_input_logging_is_bounded_in_senders():
    from dgmem.common.service import BadInput
    bad = BadInput()
    for i in range(10_000):
        bad.drop(f"dgmem/default/obs/a{i}", "bad_field", "x")
    assert bad.total == 10_000 and len(bad._logged) <= BadInput.MAX_LOGGED


def test_a_second_memory_service_on_one_graph_is_refused_and_readers_still_open_it(cfg,
                                                                                   tmp_path):
    from dgmem.services.memory.errors import StoreError
    from dgmem.services.memory.runs import open_memory
    first = MemoryService(cfg, LocalBus(), tmp_path, n_actions=3, scene="studio")
    try:
        dim = first.mem.encoder.dim
        first.bus.publisher(keys.obs(NS, "a0")).put(
            wire.encode(_obs("a0", 0, [0.0] * 4, _unit(dim, 0))))
        _drain(first)
        first.mem.flush()
        with pytest.raises(StoreError, match="in use by another memory service"):
            MemoryService(cfg, LocalBus(), tmp_path, n_actions=3, scene="studio")
        reader = open_memory(cfg, tmp_path, scene="studio", n_actions=3)   # dgmem eval's way
        try:
            assert reader.graph.n == first.mem.graph.n == 1
        finally:
            reader.close()
    finally:
        first.close()
    again = MemoryService(cfg, LocalBus(), tmp_path, n_actions=3, scene="studio")
    again.close()                                  # the lock went with the first service
