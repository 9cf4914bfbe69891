"""Fuzz the real learner service over the in-process bus: ``rollout`` and ``imitation`` with
``DGMEM_FUZZ_N`` (1,000) malformed messages each, and the ``weights/fetch`` queryable with as
many malformed queries. Afterwards: alive, every message accepted or counted by reason (the
wire's reason where the wire refuses it), the policy's weights finite, memory bounded.

Documented acceptances: unknown fields (ignored) and values within the documented bounds; an
accepted segment or batch is trained on like any other (it is valid).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.messages import ImitationBatch, Segment, WeightsChunk
from dgmem.services.learner.service import LearnerService
from tests.fuzz.conftest import NS
from tests.fuzz.malformed import Malformed, N, rss_bytes, wire_verdict

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

D, T, H, A = 768, 16, 8, 3
RSS_BOUND = 32 << 20
WARM_UP = 200
LEARNER_REASONS = {"bad_shape", "bad_number", "bad_field"}
ACCEPTABLE = {"unknown_field", "extreme_number", "type_confusion", "missing_tag"}


def _segment() -> Segment:
    rng = np.random.default_rng(0)
    f = rng.standard_normal((T, D)).astype(np.float32)
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    return Segment(actor="a0", obs=f, goal=f[::-1].copy(), actions=np.zeros(T, np.int64),
                   logp=np.full(T, -1.1, np.float32), values=np.zeros(T, np.float32),
                   rewards=np.full(T, 0.05, np.float32), starts=np.eye(1, T, dtype=bool)[0],
                   dones=np.zeros(T, bool), truncs=np.zeros(T, bool),
                   versions=np.zeros(T, np.int64), h0=np.zeros(H, np.float32), bootstrap=0.0)


def _imitation() -> ImitationBatch:
    rng = np.random.default_rng(1)
    return ImitationBatch(obs=rng.standard_normal((2, 4, D)).astype(np.float32),
                          goal=rng.standard_normal((2, D)).astype(np.float32),
                          actions=np.ones((2, 4), np.int64), mask=np.ones((2, 4), bool))


@pytest.fixture
def learner(cfg, tmp_path):
    bus = LocalBus()
    lrn = LearnerService(cfg, bus, tmp_path, feature_dim=D, n_actions=A)
    yield bus, lrn
    lrn.close()


def _finite(lrn: LearnerService) -> bool:
    return all(bool(torch.isfinite(p).all()) for p in lrn.learner.net.parameters())


@pytest.mark.parametrize("key,cls,base", [("rollout", Segment, _segment),
                                          ("imitation", ImitationBatch, _imitation)])
def test_fuzz_learner_inputs(learner, cfg, key, cls, base):
    bus, lrn = learner
    pub = bus.publisher(keys.rollout(NS) if key == "rollout" else keys.imitation(NS))
    fuzz = Malformed(base(), oversize=cfg.transport.max_message_bytes,
                     seed=1 if key == "rollout" else 2)
    max_bytes = cfg.transport.max_message_bytes
    outcomes: Counter[tuple[str, str]] = Counter()
    accepted = 0
    rss0 = 0
    for i, v in enumerate(fuzz.variants(N)):
        if i == WARM_UP:
            rss0 = rss_bytes()
        bad0 = Counter(lrn.bad.counts)
        n_seg, n_il = len(lrn.segments), len(lrn.imitation)
        upd0 = lrn.learner.c.updates
        pub.put(v.payload)
        lrn.step()
        grew = Counter(lrn.bad.counts) - bad0
        took = (len(lrn.segments) - n_seg + (lrn.learner.c.updates - upd0) * 2
                if key == "rollout" else len(lrn.imitation) - n_il) > 0 or \
            (key == "imitation" and sum(grew.values()) == 0)
        assert sum(grew.values()) + took == 1, (v.kind, grew, took)
        verdict = wire_verdict(cls, v.payload, max_bytes)
        if verdict is not None:
            assert grew == Counter({verdict: 1}), (v.kind, verdict, grew)
        elif grew:
            assert set(grew) <= LEARNER_REASONS, (v.kind, grew)
        accepted += took
        outcomes[(v.kind, "accepted" if took else next(iter(grew)))] += 1
    del v
    grown = rss_bytes() - rss0
    assert lrn.bad.total + accepted == N
    assert {k for (k, o) in outcomes if o == "accepted"} <= ACCEPTABLE, outcomes
    assert lrn.learner.c.rejected_segments == 0     # refused at receipt, never in an update
    assert _finite(lrn) and lrn.nonfinite_updates == 0
    # still learning: a valid group makes a new version
    v0 = lrn.learner.c.version
    for _ in range(2):
        bus.publisher(keys.rollout(NS)).put(wire.encode(_segment()))
    lrn.step()
    assert lrn.learner.c.version > v0 and _finite(lrn)
    assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
    print(f"\n{key} fuzz: {N} messages, {accepted} accepted, drops {dict(lrn.bad.counts)}, "
          f"{lrn.learner.c.updates} updates, RSS +{grown / 2**20:.1f} MiB")


def test_fuzz_weights_fetch(learner):
    """Malformed payloads on the fetch queryable: each is served the current version's chunks
    (the payload is not read), and the service goes on."""
    bus, lrn = learner
    fuzz = Malformed(WeightsChunk(version=0, index=0, chunks=1, data=b"x"), seed=3)
    for v in fuzz.variants(N):
        r = bus.get(keys.weights_fetch(NS), v.payload)
        lrn.step()
        got = r.poll()
        assert r.done and got
        c = wire.decode(WeightsChunk, got[0])
        assert c.version == lrn.learner.c.version


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")   # the point of it
def test_an_update_that_would_make_the_weights_non_finite_is_undone(learner):
    """Defence in depth behind the receipt bounds: a group built in-process with rewards of
    3e38 (the float32 maximum) is trained on, and the weights it would leave are not kept."""
    import msgspec
    bus, lrn = learner
    before = [p.detach().clone() for p in lrn.learner.net.parameters()]
    huge = msgspec.structs.replace(_segment(), rewards=np.full(T, 3e38, np.float32),
                               values=np.full(T, -3e38, np.float32))
    lrn.segments += [huge, huge]
    v0 = lrn.learner.c.version
    lrn.step()
    assert lrn.learner.c.version == v0 + 1 and lrn.nonfinite_updates == 1 and _finite(lrn)
    assert all(torch.equal(a, b) for a, b in zip(before, lrn.learner.net.parameters()))
