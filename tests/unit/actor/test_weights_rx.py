"""An actor's weights reassembly against forged and unannounced versions."""

from __future__ import annotations

import hashlib

from dgmem.common.messages import WeightsAnnounce, WeightsChunk
from dgmem.services.actor.weights_rx import WeightsReceiver


def _version(v: int, blob: bytes, n: int = 2) -> tuple[WeightsAnnounce, list[WeightsChunk]]:
    step = -(-len(blob) // n)
    parts = [blob[i * step:(i + 1) * step] for i in range(n)]
    return (WeightsAnnounce(version=v, size=len(blob), chunks=n,
                            sha256=hashlib.sha256(blob).hexdigest()),
            [WeightsChunk(version=v, index=i, chunks=n, data=p) for i, p in enumerate(parts)])


def _deliver(rx: WeightsReceiver, ann: WeightsAnnounce, chunks: list[WeightsChunk]) -> bytes | None:
    rx.announce(ann)
    for c in chunks:
        rx.chunk(c)
    return rx.ready()


def test_a_forged_far_ahead_version_does_not_block_the_real_ones():
    rx = WeightsReceiver(window=100)
    forged, _ = _version(2 ** 62, b"x" * 64)
    rx.announce(forged)                        # announced, its chunks never come
    assert _deliver(rx, *_version(0, b"zero" * 16)) == b"zero" * 16
    assert rx.current == 0
    assert not rx.stalled(after_s=0.0)         # the forged one went with the real version
    rx.announce(forged)                        # now far ahead of the current: dropped
    assert rx.dropped["version_ahead"] == 1
    assert _deliver(rx, *_version(1, b"one!" * 16)) == b"one!" * 16
    ahead, chunks = _version(1 + 101, b"far" * 10)
    assert _deliver(rx, ahead, chunks) is None and rx.current == 1
    assert rx.dropped["version_ahead"] == 1 + 1 + len(chunks)


def test_a_version_with_a_bad_digest_gives_way_to_an_older_good_one():
    rx = WeightsReceiver()
    ann, chunks = _version(5, b"good" * 8)
    bad = WeightsAnnounce(version=6, size=32, chunks=2, sha256="00" * 32)
    rx.announce(bad)
    for c in _version(6, b"evil" * 8)[1]:
        rx.chunk(c)
    assert _deliver(rx, ann, chunks) == b"good" * 8
    assert rx.dropped["bad_digest"] == 1


def test_unannounced_chunks_are_bounded_in_count_and_bytes():
    rx = WeightsReceiver(unannounced_chunks=8, unannounced_bytes=100_000)
    for v in range(1, 200):
        rx.chunk(WeightsChunk(version=v, index=0, chunks=1, data=b"\0" * 30_000))
    assert rx.buffered_bytes() <= 100_000
    assert sum(len(p) for p in rx.parts.values()) <= 8
    assert rx.dropped["unannounced_overflow"] == 199 - 3
    # an announced version still reassembles (its chunks are not unannounced)
    assert _deliver(rx, *_version(500, b"real" * 10_000)) == b"real" * 10_000


def test_chunks_that_disagree_with_their_announcement_are_dropped():
    rx = WeightsReceiver()
    ann, chunks = _version(3, b"abcd" * 8)
    rx.announce(ann)
    rx.chunk(WeightsChunk(version=3, index=0, chunks=5, data=b"x"))      # chunk count differs
    rx.chunk(WeightsChunk(version=3, index=1, chunks=2, data=b"x" * 1000))   # beyond size
    assert rx.dropped["chunk_mismatch"] == 2
    for c in chunks:
        rx.chunk(c)
    assert rx.ready() == b"abcd" * 8
