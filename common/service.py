"""What every service shares: argument parsing, the stop-on-signal loop that steps a service,
per-sender bad-input accounting and a once-a-period timer. No learning logic lives here."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Protocol

from dgmem.common import heartbeat
from dgmem.common.config import Config, load_config
from dgmem.common.errors import DgmemError

log = logging.getLogger("dgmem.service")


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--config", metavar="FILE")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[])
    p.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="router endpoint (default: transport.connect or transport.router)")
    p.add_argument("--run-dir", metavar="DIR", default="runs/stack")
    p.add_argument("--id", default="main", help="this process's id within its role")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def setup(args: argparse.Namespace) -> Config:
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    cfg = load_config(args.config, args.set)
    Path(args.run_dir).mkdir(parents=True, exist_ok=True)
    heartbeat.beat(force=True)            # alive from the start (a supervisor may be watching)
    return cfg


class Service(Protocol):
    def step(self) -> bool: ...
    def close(self) -> None: ...


def run_service(service: Service, stop: threading.Event, idle_s: float = 0.002,
                max_steps: int = 0) -> int:
    """Step ``service`` until ``stop`` is set (or ``max_steps`` busy steps, when > 0, or the
    service says it is ``done``: an actor that ran its env-step budget), sleeping ``idle_s``
    when a step found no work; always closes it. Returns 0. Each loop beats the process's
    heartbeat (``dgmem.common.heartbeat``: a stuck loop is restarted)."""
    steps = 0
    try:
        while (not stop.is_set() and (max_steps <= 0 or steps < max_steps)
               and not getattr(service, "done", False)):
            heartbeat.beat()
            if service.step():
                steps += 1
            else:
                stop.wait(idle_s)
    finally:
        service.close()
    return 0


class BadInput:
    """Counts dropped messages by reason and logs the first one of each sender (of the first
    ``MAX_LOGGED`` senders: a flood of made-up sender keys must not grow the set)."""

    MAX_LOGGED = 1024

    def __init__(self) -> None:
        self.counts: Counter[str] = Counter()
        self._logged: set[str] = set()
        self._full = False

    def drop(self, sender: str, reason: str, detail: str, n: int = 1) -> None:
        self.counts[reason] += n
        if sender in self._logged or self._full:
            return
        if len(self._logged) >= self.MAX_LOGGED:
            self._full = True
            log.warning("bad messages from more than %d senders: the others are only counted",
                        self.MAX_LOGGED)
            return
        self._logged.add(sender)
        log.warning("dropping bad message from %s: %s (further ones are only counted)",
                    sender, detail)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


class QueueDrops:
    """Turns what full receive queues dropped (``Subscription.dropped``, counted by the bus)
    into ``queue_full`` drops of a :class:`BadInput`, so a service's bad-message counts (the
    memory's ``stats.dropped``, every service's ``bad_messages`` metric) include the messages
    it never saw; :meth:`sync` once per step."""

    def __init__(self, bad: BadInput) -> None:
        self.bad = bad
        self._subs: dict[str, tuple[str, object, list[int]]] = {}

    def watch(self, name: str, sub: object, slot: str | None = None) -> object:
        """Watch ``sub`` (named ``name`` in the counts); one of a ``slot`` replaces the last
        one of that slot (a re-declared subscription), so the watch list never grows."""
        old = self._subs.get(slot or name)
        if old is not None:
            self.sync()                  # the replaced one's last drops still count
        self._subs[slot or name] = (name, sub, [0])
        return sub

    def sync(self) -> int:
        """Count the drops since the last call; returns how many there were."""
        new = 0
        for name, sub, seen in self._subs.values():
            d = int(getattr(sub, "dropped", 0)) - seen[0]
            if d > 0:
                seen[0] += d
                new += d
                self.bad.drop(name, "queue_full", f"the receive queue of {name} is full: {d} "
                              f"message(s) dropped (the loop is not keeping up)", d)
        return new


class Every:
    """True once per ``period`` seconds."""

    def __init__(self, period: float) -> None:
        self.period = period
        self.last = 0.0

    def __call__(self) -> bool:
        now = time.monotonic()
        if now - self.last >= self.period:
            self.last = now
            return True
        return False


def run_main(main) -> None:
    """Run a service ``main()``: a DgmemError is one line on stderr and exit code 2."""
    try:
        sys.exit(main())
    except DgmemError as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        sys.exit(2)
