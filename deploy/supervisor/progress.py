"""The stack's progress as its processes report it on ``metrics`` messages: the latest values
per process, with counters kept across a process's restarts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from common import wire
from common.messages import Metrics

if TYPE_CHECKING:
    import zenoh

COUNTERS = ("env_steps", "bad_messages", "observations", "segments", "weights_applied")
"""Metrics that only grow during one process's life (summed across restarts)."""


@dataclass
class Progress:
    """Latest metrics per process; counters survive the restart of the process reporting
    them (a restarted process counts from zero again, so the last value is kept aside)."""

    latest: dict[tuple[str, str], dict[str, float]] = field(default_factory=dict)
    offsets: dict[tuple[str, str, str], float] = field(default_factory=dict)
    history: list[dict[str, float]] = field(default_factory=list)
    """Samples taken with each status line (time, steps, coverage, reward, nodes): the
    plots' curves and the steady rate of the summary."""

    def add(self, role: str, ident: str, values: dict[str, float]) -> None:
        key = (role, ident)
        old = self.latest.get(key, {})
        for name in COUNTERS:
            if name in values and values[name] < old.get(name, 0.0):
                k = (role, ident, name)
                self.offsets[k] = self.offsets.get(k, 0.0) + old[name]
        self.latest[key] = values

    def drain(self, sub: zenoh.Subscriber) -> None:
        """Take every waiting ``metrics`` message (malformed ones are ignored)."""
        s = sub.try_recv()
        while s is not None:
            try:
                m = wire.decode(Metrics, s.payload.to_bytes())
                self.add(m.role, m.id, dict(m.values))
            except wire.WireError:
                pass
            s = sub.try_recv()

    def total(self, role: str, name: str) -> float:
        """A counter summed over every process of ``role`` and all their lives."""
        return sum(v.get(name, 0.0) + self.offsets.get((k[0], k[1], name), 0.0)
                   for k, v in self.latest.items() if k[0] == role)

    def env_steps(self) -> int:
        return int(self.total("actor", "env_steps"))

    def get(self, role: str, name: str, default: float = 0.0) -> float:
        """The largest latest value of ``name`` over the processes of ``role``."""
        vals = [v[name] for k, v in self.latest.items() if k[0] == role and name in v]
        return max(vals) if vals else default
