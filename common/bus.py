"""The bus the services talk over: publish, subscribe (bounded queues), query, liveliness.

Two implementations carry the same encoded bytes through the same codec (``dgmem.common.wire``):

- :class:`~dgmem.common.transport.ZenohBus`, a Zenoh client session (the stack, ``dgmem up``);
- :class:`LocalBus`, queues in one Python process (``dgmem train`` and the service tests).

A service never waits on the bus: it drains its queues in ``step()`` and a query's replies
arrive in a :class:`Replies` it polls. That is what lets ``dgmem train`` step the actor,
memory and learner services in turn in one thread over a :class:`LocalBus`, and the stack run
each of them in its own process over Zenoh, with one code path for the learning cadence.

Key expressions follow Zenoh's rules for the two wildcards used here: ``*`` is one chunk,
``**`` any number of chunks (``common/keys.py`` builds every key).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Protocol

from dgmem.common.errors import DgmemError


class BusOverflow(DgmemError):
    """A reliable message met a full in-process queue: the loop stepping the services is not
    draining a subscriber (a cadence bug, never silently dropped)."""


@dataclass(frozen=True)
class Sample:
    key: str
    payload: bytes


@dataclass(frozen=True)
class AliveEvent:
    key: str
    alive: bool          # True: the token appeared; False: it went away


DEFAULT_QUEUE_BYTES = 256 << 20
"""A receive queue's bound in payload bytes when the caller gives none
(``transport.queue_bytes``)."""


class BoundedQueue:
    """A FIFO bounded in items *and* payload bytes that drops (and counts) what does not fit,
    newest first out: the receive queue of every subscription, filled by the transport (a
    Zenoh callback thread, or :class:`LocalBus`) and drained by the service loop. The
    transport never blocks on it, and nothing is lost without a count: ``dropped`` and
    ``dropped_bytes`` say how many messages (reliable ones included) never reached the
    service."""

    def __init__(self, size: int, max_bytes: int | None = None) -> None:
        self.size = max(1, int(size))
        self.max_bytes = DEFAULT_QUEUE_BYTES if max_bytes is None else max(1, int(max_bytes))
        self.items: deque = deque()
        self.bytes = 0
        self.dropped = 0
        self.dropped_bytes = 0
        self.lock = threading.Lock()

    def fits(self, n: int) -> bool:
        return len(self.items) < self.size and self.bytes + n <= self.max_bytes

    def push(self, item: Sample) -> bool:
        """Queue ``item``; False (counted) when either bound would be exceeded."""
        n = len(item.payload)
        with self.lock:
            if not self.fits(n):
                self.dropped += 1
                self.dropped_bytes += n
                return False
            self.items.append(item)
            self.bytes += n
            return True

    def pop(self) -> Sample | None:
        with self.lock:
            if not self.items:
                return None
            item = self.items.popleft()
            self.bytes -= len(item.payload)
            return item


class Publisher(Protocol):
    def put(self, payload: bytes) -> None: ...


def routed(pub: Publisher) -> bool:
    """Whether ``pub`` knows of a subscriber its messages can reach: False over Zenoh once a
    client's session has lost its router (a partition, after the session's lease of ~10 s),
    so a caller can count what it sends into the void; True where the bus cannot tell."""
    status = getattr(pub, "matching_status", None)
    return True if status is None else bool(status.matching)


class Subscription(Protocol):
    @property
    def dropped(self) -> int:
        """Messages the full queue dropped (by count or bytes), ever."""
        ...

    def try_recv(self) -> Sample | None: ...
    def undeclare(self) -> None: ...


class Liveliness(Protocol):
    def try_recv(self) -> AliveEvent | None: ...
    def undeclare(self) -> None: ...


class Query(Protocol):
    key: str
    payload: bytes

    def reply(self, payload: bytes) -> None: ...
    def finish(self) -> None: ...


class Queryable(Protocol):
    def try_recv(self) -> Query | None: ...
    def undeclare(self) -> None: ...


class Replies(Protocol):
    """The replies to one ``get``; ``poll`` returns those that arrived since the last call."""

    def poll(self) -> list[bytes]: ...
    @property
    def done(self) -> bool: ...


class Token(Protocol):
    def undeclare(self) -> None: ...


class Bus(Protocol):
    """What a service needs from its transport."""

    def publisher(self, key: str, reliable: bool = True) -> Publisher: ...
    def subscribe(self, key: str, size: int, max_bytes: int | None = None
                  ) -> Subscription: ...
    def queryable(self, key: str, size: int = 64) -> Queryable: ...
    def get(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> Replies: ...
    def token(self, key: str) -> Token: ...
    def liveliness(self, key: str, size: int = 256) -> Liveliness: ...
    def close(self) -> None: ...


def wait_replies(replies: Replies, timeout: float, poll_s: float = 0.002) -> list[bytes]:
    """Every reply of a query, waiting until it is done or ``timeout`` passes (for callers
    outside a service loop, such as the CLI; over a :class:`LocalBus` the queryable's service
    must be stepped by another thread)."""
    out: list[bytes] = []
    deadline = time.monotonic() + timeout
    while True:
        out += replies.poll()
        if replies.done or time.monotonic() > deadline:
            return out + replies.poll()
        time.sleep(poll_s)


# -- key expressions ------------------------------------------------------------------------------

def _match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    head = pat[0]
    if head == "**":
        return any(_match(pat[1:], key[i:]) for i in range(len(key) + 1))
    return bool(key) and (head == "*" or head == key[0]) and _match(pat[1:], key[1:])


def key_matches(pattern: str, key: str) -> bool:
    """Does the concrete ``key`` fall under ``pattern`` (``*`` one chunk, ``**`` any)?"""
    return _match(pattern.split("/"), key.split("/"))


def keys_intersect(a: str, b: str) -> bool:
    """Do two key expressions share a key? (Exact for the patterns dgmem declares: at most one
    side holds wildcards.)"""
    return key_matches(a, b) or key_matches(b, a)


# -- the in-process bus ---------------------------------------------------------------------------

class _LocalQueue:
    def __init__(self, bus: LocalBus, pattern: str, size: int) -> None:
        self.bus, self.pattern, self.size = bus, pattern, size
        self.items: deque = deque()

    def try_recv(self):  # noqa: ANN201 - a Sample, AliveEvent or query, by queue
        with self.bus.lock:
            return self.items.popleft() if self.items else None

    def undeclare(self) -> None:
        self.bus._remove(self)


class _LocalSubscription:
    """A subscriber's :class:`BoundedQueue` on a :class:`LocalBus`."""

    def __init__(self, bus: LocalBus, pattern: str, size: int, max_bytes: int | None) -> None:
        self.bus, self.pattern = bus, pattern
        self.queue = BoundedQueue(size, max_bytes)

    @property
    def dropped(self) -> int:
        return self.queue.dropped

    def try_recv(self) -> Sample | None:
        return self.queue.pop()

    def undeclare(self) -> None:
        self.bus._remove(self)


class _LocalPublisher:
    def __init__(self, bus: LocalBus, key: str, reliable: bool) -> None:
        self.bus, self.key, self.reliable = bus, key, reliable

    def put(self, payload: bytes) -> None:
        self.bus._deliver(self.key, bytes(payload), self.reliable)


class _LocalReplies:
    def __init__(self, pending: int, deadline: float) -> None:
        self.items: list[bytes] = []
        self.pending = pending
        self.deadline = deadline
        self.lock = threading.Lock()

    def poll(self) -> list[bytes]:
        with self.lock:
            out, self.items = self.items, []
        return out

    @property
    def done(self) -> bool:
        return self.pending <= 0 or time.monotonic() > self.deadline


class _LocalQuery:
    def __init__(self, key: str, payload: bytes, replies: _LocalReplies) -> None:
        self.key, self.payload, self._replies = key, payload, replies
        self._finished = False

    def reply(self, payload: bytes) -> None:
        with self._replies.lock:
            self._replies.items.append(bytes(payload))

    def finish(self) -> None:
        if not self._finished:
            self._finished = True
            with self._replies.lock:
                self._replies.pending -= 1


class _LocalToken:
    def __init__(self, bus: LocalBus, key: str) -> None:
        self.bus, self.key = bus, key

    def undeclare(self) -> None:
        self.bus._untoken(self.key)


class LocalBus:
    """Queues in one process, with Zenoh's semantics where the services rely on them: a
    subscriber sees what is published after it subscribed, in order; a liveliness subscriber
    also sees the tokens that exist already; a query goes to every matching queryable and is
    done when each has finished (or at its timeout). Best-effort messages to a full queue (by
    count or bytes) are dropped and counted (``dropped``, and the subscription's own
    ``dropped``); reliable ones raise :class:`BusOverflow`.

    Thread-safe, so services may also run in threads of one process."""

    def __init__(self) -> None:
        self.lock = threading.RLock()
        self._subs: list[_LocalSubscription] = []
        self._alive: list[_LocalQueue] = []
        self._queryables: list[_LocalQueue] = []
        self._tokens: dict[str, int] = {}
        self.dropped = 0
        self.closed = False

    def publisher(self, key: str, reliable: bool = True) -> _LocalPublisher:
        return _LocalPublisher(self, key, reliable)

    def subscribe(self, key: str, size: int, max_bytes: int | None = None
                  ) -> _LocalSubscription:
        q = _LocalSubscription(self, key, size, max_bytes)
        with self.lock:
            self._subs.append(q)
        return q

    def queryable(self, key: str, size: int = 64) -> _LocalQueue:
        q = _LocalQueue(self, key, size)
        with self.lock:
            self._queryables.append(q)
        return q

    def get(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> _LocalReplies:
        with self.lock:
            targets = [q for q in self._queryables if keys_intersect(key, q.pattern)]
            replies = _LocalReplies(len(targets), time.monotonic() + timeout)
            for q in targets:
                if len(q.items) >= q.size:
                    replies.pending -= 1            # as Zenoh: a full queryable misses it
                    continue
                q.items.append(_LocalQuery(q.pattern, bytes(payload), replies))
        return replies

    def token(self, key: str) -> _LocalToken:
        with self.lock:
            self._tokens[key] = self._tokens.get(key, 0) + 1
            if self._tokens[key] == 1:
                self._alive_event(key, True)
        return _LocalToken(self, key)

    def liveliness(self, key: str, size: int = 256) -> _LocalQueue:
        q = _LocalQueue(self, key, size)
        with self.lock:
            self._alive.append(q)
            for k in self._tokens:
                if key_matches(key, k) and len(q.items) < size:
                    q.items.append(AliveEvent(k, True))
        return q

    def close(self) -> None:
        self.closed = True

    # -- internals ----------------------------------------------------------------------------
    def _deliver(self, key: str, payload: bytes, reliable: bool) -> None:
        with self.lock:
            for q in self._subs:
                if not key_matches(q.pattern, key):
                    continue
                if reliable and not q.queue.fits(len(payload)):
                    raise BusOverflow(f"in-process queue for {q.pattern} is full "
                                      f"({q.queue.size} messages, {q.queue.max_bytes} bytes): "
                                      f"a subscriber is not drained")
                if not q.queue.push(Sample(key, payload)):
                    self.dropped += 1

    def _alive_event(self, key: str, alive: bool) -> None:
        for q in self._alive:
            if key_matches(q.pattern, key) and len(q.items) < q.size:
                q.items.append(AliveEvent(key, alive))

    def _untoken(self, key: str) -> None:
        with self.lock:
            n = self._tokens.get(key, 0) - 1
            if n <= 0:
                self._tokens.pop(key, None)
                self._alive_event(key, False)
            else:
                self._tokens[key] = n

    def _remove(self, q: _LocalQueue | _LocalSubscription) -> None:
        with self.lock:
            groups: tuple[list, ...] = (self._subs, self._alive, self._queryables)
            for group in groups:
                if q in group:
                    group.remove(q)
