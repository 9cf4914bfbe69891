"""Reassembling broadcast weights on an actor (pure; no transport).

The learner announces each version (size, chunk count, SHA-256) and publishes its chunks once;
the router fans them out to every actor. A blob is handed over only when every chunk of the
announced version is there and its digest matches. Chunks of older versions are dropped.
"""

from __future__ import annotations

import hashlib
import time

from common.messages import WeightsAnnounce, WeightsChunk


class WeightsReceiver:
    def __init__(self) -> None:
        self.announced: WeightsAnnounce | None = None
        self.announced_at = 0.0
        self.parts: dict[int, dict[int, bytes]] = {}
        self.current = -1

    def announce(self, m: WeightsAnnounce) -> None:
        if self.announced is None or m.version > self.announced.version:
            self.announced = m
            self.announced_at = time.monotonic()
            for v in [v for v in self.parts if v < m.version]:
                del self.parts[v]

    def chunk(self, m: WeightsChunk) -> None:
        if m.version > self.current:
            self.parts.setdefault(m.version, {})[m.index] = m.data

    def ready(self) -> bytes | None:
        """The announced blob when complete and intact (once per version)."""
        a = self.announced
        if a is None or a.version <= self.current:
            return None
        got = self.parts.get(a.version, {})
        if len(got) < a.chunks:
            return None
        blob = b"".join(got.get(i, b"") for i in range(a.chunks))
        del self.parts[a.version]
        if len(blob) != a.size or hashlib.sha256(blob).hexdigest() != a.sha256:
            return None
        self.current = a.version
        return blob

    def stalled(self, after_s: float = 2.0) -> bool:
        """An announced newer version has not completed for ``after_s``: fetch it instead."""
        a = self.announced
        return a is not None and a.version > self.current and \
            time.monotonic() - self.announced_at > after_s

    def fetched(self, version: int) -> None:
        self.current = max(self.current, version)
        self.parts.pop(version, None)
