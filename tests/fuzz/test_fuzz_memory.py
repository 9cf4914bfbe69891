"""Fuzz the real memory service over the in-process bus: its ``obs`` subscription and every
query it answers, each with ``DGMEM_FUZZ_N`` (1,000) malformed messages (tests/fuzz/malformed.py).

Afterwards: the service is alive and answers, every message was either accepted or counted
under one reason (for a message the wire refuses, the wire's reason), the committed graph is
unchanged but for the documented acceptances, and resident memory grew by less than the bound.

Documented acceptances (docs/deploy.md, "What the services survive"): a message with an
*unknown field* is valid (forward compatibility: the field is ignored), and so is a value
within its field's documented bounds (a huge finite ``t``, ``version``, ...). The fuzz obs
all show node 0's view at node 0's pose, so an accepted one localizes there: it may add to
node 0's visits, never a node or an edge.
"""

from __future__ import annotations

import gc
from collections import Counter

import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.messages import (
    QUERIES,
    LocalizeQuery,
    NodeQuery,
    NoParams,
    Obs,
    PageQuery,
    PathQuery,
    QueryError,
    StatsReply,
)
from dgmem.services.memory.service import MemoryService
from tests.fuzz.conftest import NS
from tests.fuzz.malformed import Malformed, N, jpeg, rss_bytes, wire_verdict
from tests.memory_obs import drain as _drain
from tests.memory_obs import make_obs
from tests.memory_obs import unit as _unit

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

ACCEPTABLE = {"unknown_field", "extreme_number", "type_confusion", "missing_tag"}
"""Kinds a valid message may come from (see the module docstring; type confusion only where
the substitute is a value of the field's own type, e.g. ``False`` for a bool)."""
SERVICE_REASONS = {"bad_pose", "bad_shape", "bad_image", "image_too_large", "size_mismatch",
                   "bad_field", "bad_feature", "bad_action"}
"""The memory's own drop reasons beyond the wire's (docs/protocol.md)."""
RSS_BOUND = 16 << 20
"""Resident memory may grow by at most this over a fuzz run (after a warm-up of
:data:`WARM_UP` messages, which takes the allocator to its high-water mark: one 16 MiB
oversize payload, 200,000-element containers)."""
WARM_UP = 200




def _obs(actor: str, seq: int, pose, feature, **kw) -> Obs:
    return make_obs(actor, seq, pose, feature, **{"width": 32, "height": 32, **kw})


def _snapshot(mem: MemoryService) -> dict:
    g = mem.mem.graph
    return {"n": g.n, "features": g.features[:g.n].copy(), "poses": g.poses[:g.n].copy(),
            "visits": g.visits[:g.n].copy(),
            "edges": {k: e.count for k, e in g.edges.items()}}


@pytest.fixture
def built(cfg, tmp_path):
    """A memory service holding a committed chain of 12 nodes built by a valid actor."""
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "builder"))
    for seq in range(12):
        pub.put(wire.encode(_obs("builder", seq, [1.2 * seq, 0.0, 0.0, 0.0],
                                 _unit(dim, seq))))
    _drain(mem)
    mem.mem.flush()
    assert mem.mem.graph.n == 12
    yield bus, mem
    mem.close()


def test_fuzz_obs(built):
    bus, mem = built
    g = mem.mem.graph
    before = _snapshot(mem)
    base = _obs("fz", 0, [float(v) for v in g.poses[0]], g.features[0].copy(),
                image=jpeg(32, 32), true_pose=[0.0, 0.0, 0.0, 0.0])
    fuzz = Malformed(base, image_fields=(("image", "width", "height"),),
                     oversize=mem.cfg.transport.max_message_bytes)
    pub = bus.publisher(keys.obs(NS, "fz"))
    max_bytes = mem.cfg.transport.max_message_bytes
    outcomes: Counter[tuple[str, str]] = Counter()
    rss0 = 0
    sent = 0
    for i, v in enumerate(fuzz.variants(N)):
        if i == WARM_UP:         # the allocator's high-water mark after one of every kind
            gc.collect()
            rss0 = rss_bytes()
        obs0, bad0 = mem.counts["obs"], Counter(mem.bad.counts)
        pub.put(v.payload)
        sent += 1
        _drain(mem)
        grew = Counter(mem.bad.counts) - bad0
        accepted = mem.counts["obs"] - obs0
        # exactly one outcome per message: accepted, or one drop under one reason
        assert accepted + sum(grew.values()) == 1, (v.kind, accepted, grew)
        verdict = wire_verdict(Obs, v.payload, max_bytes)
        if verdict is not None:
            assert grew == Counter({verdict: 1}), (v.kind, verdict, grew)
        elif not accepted:
            assert set(grew) <= SERVICE_REASONS, (v.kind, grew)
        outcomes[(v.kind, "accepted" if accepted else next(iter(grew)))] += 1
    del v                                  # the last variant (maybe a 16 MiB one)
    grown = rss_bytes() - rss0
    accepted = {k for (k, o), c in outcomes.items() if o == "accepted"}
    assert accepted <= ACCEPTABLE, outcomes
    assert mem.bad.total + mem.counts["obs"] - 12 == sent
    # alive, answering, the graph as it was (an accepted view of node 0 adds to its visits)
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    st = wire.decode(StatsReply, r.poll()[0])
    assert st.nodes == 12 and sum(st.dropped.values()) == mem.bad.total
    after = _snapshot(mem)
    assert after["n"] == before["n"] and after["edges"] == before["edges"]
    assert np.array_equal(after["features"], before["features"])
    assert np.array_equal(after["poses"], before["poses"])
    extra = after["visits"] - before["visits"]
    assert extra[1:].sum() == 0 and 0 <= extra[0] <= mem.counts["obs"] - 12
    assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
    print(f"\nobs fuzz: {sent} messages, {mem.counts['obs'] - 12} accepted, "
          f"drops {dict(mem.bad.counts)}, RSS +{grown / 2**20:.1f} MiB")


def test_fuzz_obs_batch(built):
    """An actor's K-env step (``obs_batch``): the batch's own fields and, through
    ``extra``, one entry replaced by a malformed ``obs`` variant. Each message is either
    dropped whole under the wire's one reason, or each of its K entries is accepted or
    dropped under one of the memory's own reasons; nothing else changes."""
    import msgpack

    from dgmem.common.messages import ObsBatch
    from tests.fuzz.malformed import Variant
    bus, mem = built
    g = mem.mem.graph
    K = 2

    def entry(k: int) -> Obs:
        return _obs(f"fz-{k}", 0, [float(v) for v in g.poses[0]], g.features[0].copy(),
                    image=jpeg(32, 32))

    base = ObsBatch(actor="fz", obs=[entry(k) for k in range(K)])
    entries = Malformed(entry(1), image_fields=(("image", "width", "height"),), seed=7)
    inner = entries.variants(10 ** 9)

    def bad_entry(rng) -> Variant:  # noqa: ANN001 - random.Random
        v = next(inner)
        try:
            e = msgpack.unpackb(v.payload, raw=False, strict_map_key=False)
        except Exception:  # noqa: BLE001 - garbage: it travels as the entry's bytes
            e = v.payload
        d = msgpack.unpackb(wire.encode(base), raw=False)
        d["obs"][rng.randrange(K)] = e
        return Variant(f"entry_{v.kind}", msgpack.packb(d, use_bin_type=True))

    fuzz = Malformed(base, extra=[bad_entry] * 6)
    pub = bus.publisher(keys.obs(NS, "fz"))
    max_bytes = mem.cfg.transport.max_message_bytes
    before = _snapshot(mem)
    sent = dropped_whole = 0
    for v in fuzz.variants(max(50, N // 4)):
        obs0, bad0 = mem.counts["obs"], Counter(mem.bad.counts)
        pub.put(v.payload)
        sent += 1
        _drain(mem)
        grew = Counter(mem.bad.counts) - bad0
        accepted = mem.counts["obs"] - obs0
        try:
            wire.decode_any((Obs, ObsBatch), v.payload, max_bytes)
            verdict = None
        except wire.WireError as exc:
            verdict = exc.reason
        if verdict is not None:
            assert accepted == 0 and grew == Counter({verdict: 1}), (v.kind, verdict, grew)
            dropped_whole += 1
        else:
            msg = wire.decode_any((Obs, ObsBatch), v.payload, max_bytes)
            n = len(msg.obs) if isinstance(msg, ObsBatch) else 1
            assert accepted + sum(grew.values()) == n, (v.kind, accepted, grew)
            assert set(grew) <= SERVICE_REASONS, (v.kind, grew)
    after = _snapshot(mem)
    assert after["n"] == before["n"] and after["edges"] == before["edges"]
    assert np.array_equal(after["features"], before["features"])
    assert set(mem.coach.tracks) <= {"builder", "fz", "fz-0", "fz-1"}
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    assert wire.decode(StatsReply, r.poll()[0]).nodes == 12        # alive, answering
    print(f"\nobs_batch fuzz: {sent} messages, {dropped_whole} dropped whole, "
          f"drops {dict(mem.bad.counts)}")


_QUERY_BASES = {
    "stats": NoParams(), "nodes": PageQuery(offset=0, limit=5), "edges": PageQuery(limit=5),
    "node": NodeQuery(id=0), "path": PathQuery(a=0, b=5, radius=1.0, min_cos=0.5, hops=4),
    "localize": None,          # built in the test (a real image)
}


@pytest.mark.parametrize("name", list(_QUERY_BASES))
def test_fuzz_queries(built, name):
    bus, mem = built
    base = _QUERY_BASES[name] or LocalizeQuery(image=jpeg(32, 32))
    fuzz = Malformed(base, image_fields=(("image", None, None),) if name == "localize" else (),
                     oversize=1 << 20, seed=hash(name) % 1000)
    before = _snapshot(mem)
    errors, replies = Counter(), 0
    params_cls, reply_cls, _ = QUERIES[name]
    rss0 = 0
    for i, v in enumerate(fuzz.variants(N)):
        if i == WARM_UP:
            gc.collect()
            rss0 = rss_bytes()
        r = bus.get(keys.query(NS, name), v.payload)
        mem.step()
        got = r.poll()
        assert r.done and len(got) == 1, v.kind
        replies += 1
        try:
            wire.decode(reply_cls, got[0])
        except wire.WireError:
            err = wire.decode(QueryError, got[0])
            assert not err.ok and err.error
            errors[v.kind] += 1
            verdict = wire_verdict(params_cls, v.payload or b"\x80", 1 << 20)
            if verdict is not None:
                assert err.error.startswith(verdict), (v.kind, verdict, err.error)
    del v, r, got
    grown = rss_bytes() - rss0
    h = mem._handler
    assert sum(errors.values()) == sum(h.errors.values())
    unexpected = {k for k in h.errors if k not in _ERROR_REASONS}
    assert not unexpected, dict(h.errors)
    after = _snapshot(mem)
    for k in ("n", "edges"):
        assert after[k] == before[k]
    assert np.array_equal(after["visits"], before["visits"])   # queries change nothing
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    st = wire.decode(StatsReply, r.poll()[0])
    assert st.query_errors == dict(h.errors)
    assert grown < RSS_BOUND
    print(f"\n{name} fuzz: {replies} queries, {sum(errors.values())} error replies "
          f"{dict(h.errors)}, RSS +{grown / 2**20:.1f} MiB")


_ERROR_REASONS = {"malformed", "bad_version", "bad_type", "bad_field", "bad_number",
                  "bad_array", "missing_field", "oversized", "bad_image", "image_too_large",
                  "size_mismatch", "busy", "InvalidInput", "UnknownNode", "bad_shape",
                  "bad_feature"}
