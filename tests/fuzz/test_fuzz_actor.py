"""Fuzz the real actor service over the in-process bus: its ``goal``, ``weights/announce`` and
``weights/chunk`` subscriptions with ``DGMEM_FUZZ_N`` (1,000) malformed messages each, weights
blobs with a wrong digest and blobs of another network (mismatched tensors), and an endless
stream of new goal episodes. Afterwards: alive and acting, every message accepted or counted
by reason, the policy untouched by anything but a valid version, memory bounded.

Documented acceptances: unknown fields; values within their bounds (a goal episode number,
an announced version within ``transport.weights_window``); a valid announcement waits for its
chunks (at most 4), an unannounced chunk is kept within 256 chunks / 32 MiB.
"""

from __future__ import annotations

import hashlib
from collections import Counter

import numpy as np
import pytest
import torch

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.messages import Goal, WeightsAnnounce, WeightsChunk
from tests.fuzz.conftest import NS
from tests.fuzz.malformed import Malformed, N, rss_bytes, wire_verdict

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]

RSS_BOUND = 32 << 20
WARM_UP = 200
ACCEPTABLE = {"unknown_field", "extreme_number", "type_confusion", "missing_tag"}
ACTOR_REASONS = {"bad_shape", "bad_field"}


@pytest.fixture
def actor(cfg):
    from dgmem.models.encoders import make_encoder
    from dgmem.models.policy import build_policy
    from dgmem.services.actor.core import ActorCore
    from dgmem.services.actor.service import ActorService
    from dgmem.services.actor.sim.gridworld import FourRooms
    bus = LocalBus()
    enc = make_encoder(cfg.memory)
    robot = FourRooms(8, (1, 1), 0.5)
    core = ActorCore(enc, build_policy(enc.dim, len(robot.action_names), [16], 8), seed=0)
    svc = ActorService(cfg, bus, robot, "a0", core)
    yield bus, svc, core
    svc.close()


def _blob(core, version: int, fc=(16,), gru: int = 8) -> bytes:  # noqa: ANN001
    from dgmem.models.policy import build_policy
    from dgmem.models.weights import encode_weights
    dim = core.encoder.dim
    net = build_policy(dim, 4, list(fc), gru)
    return encode_weights(net, version, half=True, feature_dim=dim, n_actions=4,
                          gru_size=gru)


def _params(core) -> list[torch.Tensor]:  # noqa: ANN001
    return [p.detach().clone() for p in core.policy.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b))


def _run(bus, svc, key: str, cls: type, base, seed: int) -> tuple[Counter, int]:  # noqa: ANN001
    """Send the variants; (outcomes, resident memory growth after the warm-up)."""
    pub = bus.publisher(key)
    fuzz = Malformed(base, seed=seed, oversize=32 << 20)
    outcomes: Counter[tuple[str, str]] = Counter()
    rss0 = 0
    for i, v in enumerate(fuzz.variants(N)):
        if i == WARM_UP:
            rss0 = rss_bytes()
        bad0 = Counter(svc.bad.counts)
        pub.put(v.payload)
        assert svc.step()
        grew = Counter(svc.bad.counts) - bad0
        assert sum(grew.values()) <= 1, (v.kind, grew)
        verdict = wire_verdict(cls, v.payload, 32 << 20)
        if verdict is not None:
            assert grew == Counter({verdict: 1}), (v.kind, verdict, grew)
        else:
            assert set(grew) <= ACTOR_REASONS, (v.kind, grew)
        outcomes[(v.kind, next(iter(grew)) if grew else "accepted")] += 1
    del v
    assert {k for (k, o) in outcomes if o == "accepted"} <= ACCEPTABLE, outcomes
    return outcomes, rss_bytes() - rss0


def test_fuzz_goals(actor):
    bus, svc, core = actor
    dim = core.encoder.dim
    f = np.ones(dim, np.float32) / np.sqrt(dim)
    w0 = _params(core)
    out, grown = _run(bus, svc, keys.goal(NS, "a0"), Goal,
                      Goal(actor="a0", episode=1, goal=0, subgoal=0, feature=f), seed=4)
    assert _same(w0, _params(core)) and core.goal_feature.shape == (dim,)
    assert svc.steps == N and grown < RSS_BOUND
    print(f"\ngoal fuzz: {N} messages, drops {dict(svc.bad.counts)}, "
          f"accepted {sum(c for (k, o), c in out.items() if o == 'accepted')}, "
          f"RSS +{grown / 2**20:.1f} MiB")


def test_fuzz_weights(actor):
    bus, svc, core = actor
    blob = _blob(core, 3)
    sha = hashlib.sha256(blob).hexdigest()
    w0 = _params(core)
    _, grown_a = _run(bus, svc, keys.weights_announce(NS), WeightsAnnounce,
                      WeightsAnnounce(version=3, size=len(blob), chunks=1, sha256=sha), seed=5)
    _, grown_c = _run(bus, svc, keys.weights_chunks(NS), WeightsChunk,
                      WeightsChunk(version=900, index=0, chunks=1, data=blob), seed=6)
    rx = svc.weights.rx
    # the one valid version among them (announced 3 with its digest; a chunk variant whose
    # version became 3) is applied, and nothing else
    assert core.version in (0, 3)
    if core.version == 3:
        assert not _same(w0, _params(core))
        w0 = _params(core)
    else:
        assert _same(w0, _params(core))
    rss0 = rss_bytes()
    assert rx.buffered_bytes(False) <= 32 << 20 and len(rx.pending) <= 4
    # wrong digests and mismatched tensors, each a complete, announced version
    ann, chunks = bus.publisher(keys.weights_announce(NS)), bus.publisher(keys.weights_chunks(NS))
    other = _blob(core, 0, fc=(8,), gru=4)
    v = rx.current + 1 if rx.current >= 0 else 10
    for i in range(200):
        good = _blob(core, v) if i % 50 == 0 else blob
        if i % 2 == 0:              # the digest announced is not the chunks'
            data, digest = good, hashlib.sha256(good + b"x").hexdigest()
        else:                       # intact, but another network's tensors
            data, digest = other, hashlib.sha256(other).hexdigest()
        ann.put(wire.encode(WeightsAnnounce(version=v, size=len(data), chunks=1,
                                            sha256=digest)))
        chunks.put(wire.encode(WeightsChunk(version=v, index=0, chunks=1, data=data)))
        svc.step()
        v += 1
    assert rx.dropped["bad_digest"] >= 100 and rx.dropped["refused"] >= 100
    assert _same(w0, _params(core))       # nothing but a valid version changes the policy
    grown = max(grown_a, grown_c, rss_bytes() - rss0)
    # a real version is still taken
    real = _blob(core, v)
    ann.put(wire.encode(WeightsAnnounce(version=v, size=len(real), chunks=1,
                                        sha256=hashlib.sha256(real).hexdigest())))
    chunks.put(wire.encode(WeightsChunk(version=v, index=0, chunks=1, data=real)))
    svc.step()
    assert core.version == v and not _same(w0, _params(core))
    assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
    print(f"\nweights fuzz: {2 * N + 400} messages, drops {dict(svc.bad.counts)}, "
          f"receiver {dict(rx.dropped)}, RSS +{grown / 2**20:.1f} MiB")


def test_an_endless_stream_of_goal_episodes_keeps_the_actor_bounded(actor):
    """State exhaustion: 10,000 goal messages, each a new episode with a new subgoal."""
    bus, svc, core = actor
    dim = core.encoder.dim
    pub = bus.publisher(keys.goal(NS, "a0"))
    rng = np.random.default_rng(0)
    rss0 = 0
    for ep in range(10_000):
        if ep == 500:
            rss0 = rss_bytes()
        f = rng.standard_normal(dim).astype(np.float32)
        pub.put(wire.encode(Goal(actor="a0", episode=ep, goal=ep, subgoal=ep, feature=f)))
        if ep % 10 == 0:
            svc.step()
    svc.step()
    grown = rss_bytes() - rss0
    assert core.episode == 9_999 and svc.bad.total == 0
    assert grown < RSS_BOUND, f"resident memory grew {grown / 2**20:.1f} MiB"
