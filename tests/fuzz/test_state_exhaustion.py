"""State exhaustion against the real memory service: 10,000 distinct actor
ids, and one actor that never stops starting new goal episodes. Afterwards the per-actor
state is within ``memory.max_actors``, the service answers, the committed graph is as it was
(every actor shows node 0's view at node 0's pose), and resident memory grew by less than
:data:`RSS_BOUND`."""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.config import with_overrides
from dgmem.common.messages import NoParams, StatsReply
from dgmem.services.memory.service import MemoryService
from tests.fuzz.conftest import NS
from tests.fuzz.malformed import rss_bytes
from tests.fuzz.test_fuzz_memory import _drain, _obs, _snapshot, _unit

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

RSS_BOUND = 32 << 20


def _stats(bus: LocalBus, mem: MemoryService) -> StatsReply:
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    return wire.decode(StatsReply, r.poll()[0])


def test_ten_thousand_actor_ids(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        dim = mem.mem.encoder.dim
        pub = bus.publisher(keys.obs(NS, "builder"))
        for seq in range(6):
            pub.put(wire.encode(_obs("builder", seq, [1.2 * seq, 0.0, 0.0, 0.0],
                                     _unit(dim, seq))))
        _drain(mem)
        g = mem.mem.graph
        before = _snapshot(mem)
        pose, feat = [float(v) for v in g.poses[0]], g.features[0].copy()
        rss0 = 0
        for i in range(10_000):
            if i == 1000:
                rss0 = rss_bytes()
            a = f"made-up-{i}"
            for seq in range(2):           # two steps each: a transition, a pending record
                bus.publisher(keys.obs(NS, a)).put(wire.encode(_obs(a, seq, pose, feat)))
            if i % 64 == 0:
                _drain(mem)
        _drain(mem)
        grown = rss_bytes() - rss0
        m = mem.cfg.memory.max_actors
        assert len(mem.coach.tracks) <= m and len(mem.mem.actors) <= m
        assert len(mem.mem.actors.episodes()) <= m and len(mem._goals) <= m
        st = _stats(bus, mem)
        assert st.evicted["lru"] == 10_001 - m and st.nodes == before["n"]
        after = _snapshot(mem)
        assert after["n"] == before["n"] and after["edges"] == before["edges"]
        assert np.array_equal(after["poses"], before["poses"])
        assert (after["visits"] - before["visits"])[1:].sum() == 0
        assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
        print(f"\n10,000 actor ids: {st.evicted}, RSS +{grown / 2**20:.1f} MiB")
    finally:
        mem.close()


def test_an_actor_that_never_stops_starting_goal_episodes(cfg, tmp_path):
    """train.goal_timeout = 1: every transition ends its goal episode and the coach starts
    another (about 10,000 of them); the actor walks to and fro along 6 nodes meanwhile."""
    cfg = with_overrides(cfg, train={"goal_timeout": 1})
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        dim = mem.mem.encoder.dim
        feats = [_unit(dim, k) for k in range(6)]
        pub = bus.publisher(keys.obs(NS, "a0"))
        rss0 = 0
        for seq in range(10_000):
            if seq == 1000:
                rss0 = rss_bytes()
            k = (0, 1, 2, 3, 4, 5, 4, 3, 2, 1)[seq % 10]      # back and forth
            pub.put(wire.encode(_obs("a0", seq, [1.2 * k, 0.0, 0.0, 0.0], feats[k],
                                     episode=seq, start=True, prev_action=0 if seq else -1)))
            if seq % 32 == 0:
                _drain(mem)
        _drain(mem)
        grown = rss_bytes() - rss0
        tr = mem.coach.tracks["a0"]
        assert tr.episode >= 9_000 and len(mem.mem.actors.episodes()) == 1
        assert len(tr.buf) < mem.cfg.learner.nsteps and len(mem.coach.recent_success) <= 50
        assert mem.mem.graph.n <= 12 and len(mem.coach.steps) <= mem.cfg.coach.step_demos
        assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
        print(f"\n10,000 goal episodes: {tr.episode} episodes, {mem.counts['segments']} "
              f"segments, RSS +{grown / 2**20:.1f} MiB")
    finally:
        mem.close()
