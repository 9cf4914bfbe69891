"""The stack's progress as its processes report it on ``metrics`` messages: the latest values
per process, with counters kept across a process's restarts."""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

from dgmem.common import wire
from dgmem.common.messages import Metrics

if TYPE_CHECKING:
    import zenoh

COUNTERS = ("env_steps", "bad_messages", "observations", "segments", "weights_applied")
"""Metrics that only grow during one process's life (summed across restarts)."""


@dataclass
class Progress:
    """Latest metrics per process; counters survive the restart of the process reporting
    them (a restarted process counts from zero again, so the last value is kept aside).

    What ends a run, the actors' ``env_steps``, is only trusted as far as it can be checked
    (a metrics message is one anyone on the bus can forge):

    - the supervisor's own actor children (``own``): their heartbeat files' counts
      (:meth:`verified`, written by the process it started); their metrics' ``env_steps`` is
      ignored;
    - any other actor (another host's): monotone within one life, and each report may add at
      most what ``max_step_rate`` steps/s allow since the last one (a token bucket holding one
      second's worth): a forged 10^12 adds one second of a fast actor, not the run;
    - at most ``max_senders`` distinct (role, id) senders are tracked; non-finite or negative
      counters are ignored. What was refused is counted in ``refused`` by reason."""

    latest: dict[tuple[str, str], dict[str, float]] = field(default_factory=dict)
    offsets: dict[tuple[str, str, str], float] = field(default_factory=dict)
    history: list[dict[str, float]] = field(default_factory=list)
    """Samples taken with each status line (time, steps, coverage, reward, nodes): the
    plots' curves and the steady rate of the summary."""
    own: frozenset[str] = frozenset()
    """This supervisor's actor children: their env_steps come from their heartbeats."""
    max_step_rate: float = 5000.0
    max_senders: int = 4096
    clock: Callable[[], float] = time.monotonic
    refused: Counter[str] = field(default_factory=Counter)
    _bucket: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)

    def add(self, role: str, ident: str, values: dict[str, float]) -> None:
        key = (role, ident)
        if key not in self.latest and len(self.latest) >= self.max_senders:
            self.refused["too_many_senders"] += 1
            return
        old = self.latest.get(key, {})
        values = {k: float(v) for k, v in values.items()}
        for name in COUNTERS:
            if name in values and not (math.isfinite(values[name]) and values[name] >= 0):
                self.refused["bad_counter"] += 1
                values[name] = old.get(name, 0.0)
        if role == "actor":
            if ident in self.own:                 # the heartbeat's count, not the message's
                values["env_steps"] = old.get("env_steps", 0.0)
            elif "env_steps" in values:
                values["env_steps"] = self._bounded(key, old.get("env_steps", 0.0),
                                                    values["env_steps"])
        self._store(key, old, values)

    def verified(self, ident: str, env_steps: float) -> None:
        """An own actor's ``env_steps`` as its heartbeat file has it."""
        key = ("actor", ident)
        if not (math.isfinite(env_steps) and env_steps >= 0):
            return
        old = self.latest.get(key, {})
        self._store(key, old, {**old, "env_steps": float(env_steps)})

    def _store(self, key: tuple[str, str], old: dict[str, float],
               values: dict[str, float]) -> None:
        for name in COUNTERS:
            if name in values and values[name] < old.get(name, 0.0):
                k = (key[0], key[1], name)
                self.offsets[k] = self.offsets.get(k, 0.0) + old[name]
        self.latest[key] = values

    def _bounded(self, key: tuple[str, str], old: float, new: float) -> float:
        """``new`` clamped to what the sender's step-rate bucket allows (counted)."""
        now = self.clock()
        tokens, last = self._bucket.get(key, (self.max_step_rate, now))
        tokens = min(self.max_step_rate, tokens + self.max_step_rate * max(0.0, now - last))
        base = 0.0 if new < old else old          # fewer: a restart, counting from zero
        inc = new - base
        if inc > tokens:
            self.refused["env_steps_clamped"] += 1
            inc = tokens
        self._bucket[key] = (tokens - inc, now)
        return base + inc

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
