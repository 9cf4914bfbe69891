"""Reassembling broadcast weights on an actor (pure; no transport).

The learner announces each version (size, chunk count, SHA-256) and publishes its chunks once;
the router fans them out to every actor. A blob is handed over only when every chunk of an
announced version is there and its digest matches; the newest such version wins and every
older one is forgotten.

What a sender cannot do: versions are accepted only upwards from the one applied,
and at most ``window`` ahead of it, so a forged announcement of version 2^62 is dropped
rather than making every later real version look old; an announcement that never completes
(its chunks never come, its digest is wrong, the learner does not serve it) does not block an
older one that does (a wrong digest drops the version's chunks and asks the learner for them
again). At most ``max_pending`` announcements wait at once (a new lower one
evicts the highest), chunks must agree with their announcement, and chunks of versions not
(yet) announced -- they may arrive before their announcement -- are kept up to
``unannounced_chunks`` and ``unannounced_bytes``. Every drop is counted in ``dropped`` by
reason.
"""

from __future__ import annotations

import hashlib
import time
from collections import Counter

from dgmem.common.messages import WeightsAnnounce, WeightsChunk

WINDOW = 1000                      # transport.weights_window's default
MAX_BLOB_BYTES = 64 << 20          # the largest announced blob kept (a policy is ~1 MB)


class WeightsReceiver:
    def __init__(self, window: int = WINDOW, *, max_pending: int = 4,
                 max_blob_bytes: int = MAX_BLOB_BYTES, unannounced_chunks: int = 256,
                 unannounced_bytes: int = 32 << 20) -> None:
        self.window, self.max_pending = int(window), int(max_pending)
        self.max_blob_bytes = int(max_blob_bytes)
        self.unannounced_chunks, self.unannounced_bytes = unannounced_chunks, unannounced_bytes
        self.pending: dict[int, tuple[WeightsAnnounce, float]] = {}   # version -> (ann, since)
        self.parts: dict[int, dict[int, bytes]] = {}
        self.current = -1
        self.dropped: Counter[str] = Counter()

    @property
    def announced(self) -> WeightsAnnounce | None:
        """The newest announcement still waiting for its chunks, or None."""
        return self.pending[max(self.pending)][0] if self.pending else None

    def _too_far(self, version: int) -> bool:
        """Older than the applied version, or more than ``window`` ahead of it (counted)."""
        if version <= self.current:
            self.dropped["stale"] += 1
            return True
        if self.current >= 0 and version > self.current + self.window:
            self.dropped["version_ahead"] += 1
            return True
        return False

    def _forget(self, version: int) -> None:
        self.pending.pop(version, None)
        self.parts.pop(version, None)

    def announce(self, m: WeightsAnnounce) -> None:
        if self._too_far(m.version) or m.version in self.pending:
            return
        if m.size > self.max_blob_bytes:
            self.dropped["too_large"] += 1
            return
        if len(self.pending) >= self.max_pending:
            top = max(self.pending)
            self.dropped["pending_full"] += 1
            if m.version > top:
                return
            self._forget(top)
        self.pending[m.version] = (m, time.monotonic())
        early = self.parts.get(m.version)
        if early:                   # chunks that came first must agree with it too
            bad = [i for i, d in early.items() if i >= m.chunks or len(d) > m.size]
            for i in bad:
                del early[i]
            self.dropped["chunk_mismatch"] += len(bad)

    def buffered_bytes(self, announced: bool | None = None) -> int:
        """Bytes of chunks kept: of announced versions (True), unannounced ones (False), all."""
        return sum(len(d) for v, p in self.parts.items()
                   if announced is None or (v in self.pending) == announced for d in p.values())

    def chunk(self, m: WeightsChunk) -> None:
        if self._too_far(m.version):
            return
        a = self.pending.get(m.version)
        if a is not None:
            ann = a[0]
            got = self.parts.setdefault(m.version, {})
            if m.chunks != ann.chunks or sum(len(d) for i, d in got.items() if i != m.index) \
                    + len(m.data) > ann.size:
                self.dropped["chunk_mismatch"] += 1
                return
            got[m.index] = m.data
            return
        n = sum(len(p) for v, p in self.parts.items() if v not in self.pending)
        if n >= self.unannounced_chunks or \
                self.buffered_bytes(False) + len(m.data) > self.unannounced_bytes:
            self.dropped["unannounced_overflow"] += 1
            return
        self.parts.setdefault(m.version, {})[m.index] = m.data

    def ready(self) -> bytes | None:
        """The newest announced blob that is complete and intact (once per version); older
        announcements and chunks are forgotten with it."""
        for v in sorted(self.pending, reverse=True):
            a = self.pending[v][0]
            got = self.parts.get(v, {})
            if any(i not in got for i in range(a.chunks)):
                continue
            blob = b"".join(got[i] for i in range(a.chunks))
            if len(blob) != a.size or hashlib.sha256(blob).hexdigest() != a.sha256:
                # some chunk was not the learner's: drop them all and keep the announcement,
                # stalled at once, so that a fetch from the learner refills it (or, when the
                # learner does not serve it, drops it: fetch_done)
                self.dropped["bad_digest"] += 1
                self.parts.pop(v, None)
                self.pending[v] = (a, -float("inf"))
                continue
            self.current = v
            for old in [u for u in set(self.pending) | set(self.parts)
                        if u <= v or u > v + self.window]:
                self._forget(old)
            return blob
        return None

    def stalled(self, after_s: float = 2.0) -> bool:
        """An announced newer version has not completed for ``after_s``: fetch it instead."""
        now = time.monotonic()
        return any(now - t > after_s for _, t in self.pending.values())

    def fetch_done(self, served: set[int]) -> None:
        """A fetch from the learner's queryable ended, serving chunks of ``served`` versions
        (it serves its newest): announcements newer than that are not the learner's and are
        dropped (counted ``not_served``); the others are tried again later."""
        now = time.monotonic()
        for v in list(self.pending):
            if served and v > max(served):
                self.dropped["not_served"] += 1
                self._forget(v)
            else:
                self.pending[v] = (self.pending[v][0], now)
