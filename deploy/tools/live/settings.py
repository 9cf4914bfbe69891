"""[live]: the Foxglove live view, a section only the top floor reads
(:class:`dgmem.ops.config.FullConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc


@dataclass(frozen=True)
class LiveConfig:
    """The live Foxglove view (``dgmem up --live``, ``dgmem view``; deploy/tools/live/): what it
    serves and how much it may cost. A slow viewer is dropped from, never waited for."""

    host: str = doc("address the Foxglove WebSocket listens on: loopback only (it has no "
                    "authentication; use an SSH tunnel from another machine)")
    port: int = doc("its TCP port (Foxglove's usual 8765); 0 picks a free one")
    camera_hz: float = doc("camera frames, poses and transforms sent per actor per second at "
                           "most (the rest are skipped, counted); 0 sends every one")
    scene_hz: float = doc("graph scene updates (the entities changed since the last one) per "
                          "second at most")
    snapshot_s: float = doc("the graph refreshed from the memory service (its nodes and edges "
                            "queries) every this many seconds, and re-sent whole at most as "
                            "often (and whenever a viewer subscribes)")
    backlog: int = doc("messages queued per connected viewer; when full the oldest is dropped "
                       "(foxglove-sdk's outbox)")
    map: bool = doc("serve the house's top-down map (simulation ground truth, [sim] preset)")

    def problems(self) -> list[str]:
        """[live]: the Foxglove view."""
        c = Checks("live", self)
        if not 0 <= self.port <= 65535:
            c.fail(f"live.port must be in 0..65535, got {self.port}")
        if self.host not in ("127.0.0.1", "localhost", "::1") and not self.host.startswith("127."):
            c.fail(f"live.host must be a loopback address (the view has no authentication or "
                   f"TLS; reach it from elsewhere through an SSH tunnel), got {self.host!r}")
        c.at_least(0.0, "camera_hz")
        c.positive("scene_hz", "snapshot_s")
        c.at_least(1, "backlog")
        return c.errs
