"""Zenoh sessions from the one config, and the Zenoh implementation of the bus (zenoh-python 1.x).

Secure by default: the embedded router listens on 127.0.0.1 only and multicast scouting is
off, so nothing leaves the machine unless the config says so. Every other process opens a
*client* session to the router (``transport.router``, or ``transport.connect`` to join a
router on another host). Use sessions as context managers: a session left open can hang the
process at exit.

Rules kept here so services need not repeat them: data that must arrive is published
reliably with congestion control BLOCK (``reliable_publisher``); a bus subscriber's callback
only appends to a queue bounded in messages and bytes (``dgmem.common.bus.BoundedQueue``) that the
service loop drains, and counts what does not fit; never a heavy callback. (Tools outside
the services use a bounded FIFO channel: ``channel_subscriber``.)
"""

from __future__ import annotations

import json
import socket
from urllib.parse import urlparse

import zenoh

from dgmem.common import security
from dgmem.common.bus import AliveEvent, BoundedQueue, Sample
from dgmem.common.config import TransportConfig
from dgmem.common.errors import ConfigError, TransportError


def _endpoint_hostport(endpoint: str) -> tuple[str, int]:
    try:
        proto, rest = endpoint.split("/", 1)
        u = urlparse(f"//{rest}")
        if proto not in ("tcp", "udp", "tls", "quic") or u.hostname is None or u.port is None:
            raise ValueError
        return u.hostname, int(u.port)
    except ValueError:
        raise ConfigError(f"invalid Zenoh endpoint {endpoint!r}: expected tcp/HOST:PORT") from None


def _secure(c: zenoh.Config, cfg: TransportConfig, identity: str | None, listen: bool) -> None:
    """TLS, user/password and (for a router) access control from the config
    (``dgmem.common.security``); nothing when they are off."""
    for path, value in security.link_settings(cfg, identity, listen).items():
        c.insert_json5(path, json.dumps(value))
    if listen and cfg.acl.enabled:
        c.insert_json5("access_control", json.dumps(security.acl(cfg)))


def router_config(cfg: TransportConfig, listen: str | None = None,
                  identity: str | None = security.ROUTER) -> zenoh.Config:
    """A router listening on ``listen`` (default ``cfg.router``) with scouting as configured;
    with ``[transport.tls]`` on TLS only (``tcp/`` read as ``tls/``), checking every
    client's certificate, with ``[transport.acl]`` enforcing each identity's rules."""
    endpoint = security.endpoint_for(cfg, listen or cfg.router)
    _endpoint_hostport(endpoint)
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(cfg.multicast_scouting)))
    if cfg.connect:
        c.insert_json5("connect/endpoints", json.dumps([security.endpoint_for(cfg, cfg.connect)]))
    _secure(c, cfg, identity, listen=True)
    return c


def client_config(cfg: TransportConfig, connect: str | None = None,
                  identity: str | None = None) -> zenoh.Config:
    """A client session to ``connect`` (default: ``cfg.connect`` or the local router),
    presenting ``identity``'s certificate and credentials when the config has them."""
    endpoint = security.endpoint_for(cfg, connect or cfg.connect or cfg.router)
    _endpoint_hostport(endpoint)
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(cfg.multicast_scouting)))
    _secure(c, cfg, identity, listen=False)
    return c


def local_endpoint(endpoint: str) -> str:
    """Where a process on the router's own host connects to a router listening on
    ``endpoint``: a wildcard address (``0.0.0.0``, ``[::]``) becomes loopback, which the
    router's certificate names (``dgmem certs``), so name verification holds."""
    proto, rest = endpoint.split("/", 1)
    for wild, loop in (("0.0.0.0:", "127.0.0.1:"), ("[::]:", "[::1]:")):
        if rest.startswith(wild):
            return f"{proto}/{loop}{rest[len(wild):]}"
    return endpoint


def port_in_use(endpoint: str) -> bool:
    host, port = _endpoint_hostport(endpoint)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def router_reachable(endpoint: str, timeout: float = 1.0) -> bool:
    host, port = _endpoint_hostport(endpoint)
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def open_client(cfg: TransportConfig, connect: str | None = None,
                identity: str | None = None) -> zenoh.Session:
    """A client session as ``identity`` (a role of ``dgmem.common.security.ROLES`` or an actor id:
    whose certificate and user it presents when TLS or auth is on); a one-line
    :class:`TransportError` when no router answers or the router refuses us (a certificate
    it does not trust, wrong credentials)."""
    endpoint = security.endpoint_for(cfg, connect or cfg.connect or cfg.router)
    zc = client_config(cfg, connect, identity)     # a missing certificate: a ConfigError first
    if not router_reachable(endpoint):
        raise TransportError(f"no Zenoh router reachable at {endpoint}")
    try:
        return zenoh.open(zc)
    except zenoh.ZError as exc:
        why = " (TLS or credentials refused?)" if security.tls_enabled(cfg) or cfg.auth.user \
            else ""
        raise TransportError(f"cannot open a Zenoh session to {endpoint}{why}: "
                             f"{str(exc).splitlines()[0] if str(exc) else exc!r}") from None


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher for data that must arrive: reliable, congestion control BLOCK."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def channel_subscriber(session: zenoh.Session, key: str, size: int) -> zenoh.Subscriber:
    """A subscriber whose samples wait in a bounded FIFO for the service loop."""
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(size))


def free_port() -> int:
    """A free loopback TCP port (tests give each stack its own)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- the Zenoh bus (common/bus.py's interface over one client session) ---------------

class _ZSub:
    """A subscriber whose Zenoh callback only appends to a :class:`BoundedQueue` (bounded in
    messages and bytes): the session's thread never blocks on a slow service loop, and what a
    full queue drops -- reliable messages included -- is counted (``dropped``), never lost
    silently (a FIFO channel blocked Zenoh's thread instead, or lost messages uncounted)."""

    def __init__(self, session: zenoh.Session, key: str, size: int,
                 max_bytes: int | None) -> None:
        self.queue = BoundedQueue(size, max_bytes)
        push = self.queue.push

        def on_sample(s: zenoh.Sample) -> None:
            push(Sample(str(s.key_expr), s.payload.to_bytes()))
        self.sub = session.declare_subscriber(key, on_sample)

    @property
    def dropped(self) -> int:
        return self.queue.dropped

    def try_recv(self) -> Sample | None:
        return self.queue.pop()

    def undeclare(self) -> None:
        self.sub.undeclare()


class _ZAlive:
    def __init__(self, sub: zenoh.Subscriber) -> None:
        self.sub = sub

    def undeclare(self) -> None:
        self.sub.undeclare()

    def try_recv(self) -> AliveEvent | None:
        s = self.sub.try_recv()
        return None if s is None else AliveEvent(str(s.key_expr), s.kind == zenoh.SampleKind.PUT)


class _ZQuery:
    def __init__(self, q: zenoh.Query) -> None:
        self.q = q
        self.key = str(q.key_expr)
        self.payload = q.payload.to_bytes() if q.payload is not None else b""

    def reply(self, payload: bytes) -> None:
        self.q.reply(self.q.key_expr, payload)

    def finish(self) -> None:
        self.q.drop()                # finalize: the asker stops waiting for more replies


class _ZQueryable:
    def __init__(self, q: zenoh.Queryable) -> None:
        self.q = q

    def try_recv(self) -> _ZQuery | None:
        q = self.q.try_recv()
        return None if q is None else _ZQuery(q)

    def undeclare(self) -> None:
        self.q.undeclare()


class _ZReplies:
    def __init__(self, handler) -> None:  # noqa: ANN001 - zenoh's Handler[Reply]
        self.handler = handler
        self._done = False

    def poll(self) -> list[bytes]:
        out: list[bytes] = []
        while not self._done:
            try:
                r = self.handler.try_recv()
            except zenoh.ZError:          # "empty and closed": every replier finished
                self._done = True
                break
            if r is None:
                break
            if r.ok is not None:
                out.append(r.ok.payload.to_bytes())
        return out

    @property
    def done(self) -> bool:
        return self._done


class ZenohBus:
    """:class:`dgmem.common.bus.Bus` over a Zenoh session: reliable publishers use congestion
    control BLOCK, subscribers and queryables bounded FIFO channels drained by the service
    loop (never a callback doing work), queries non-blocking with their replies in a channel."""

    def __init__(self, session: zenoh.Session, owned: bool = True) -> None:
        self.session = session
        self.owned = owned

    @classmethod
    def open(cls, cfg: TransportConfig, connect: str | None = None,
             identity: str | None = None) -> ZenohBus:
        return cls(open_client(cfg, connect, identity))

    def publisher(self, key: str, reliable: bool = True) -> zenoh.Publisher:
        if reliable:
            return reliable_publisher(self.session, key)
        return self.session.declare_publisher(key)

    def subscribe(self, key: str, size: int, max_bytes: int | None = None) -> _ZSub:
        return _ZSub(self.session, key, size, max_bytes)

    def queryable(self, key: str, size: int = 64) -> _ZQueryable:
        return _ZQueryable(self.session.declare_queryable(key, zenoh.handlers.FifoChannel(size)))

    def get(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> _ZReplies:
        return _ZReplies(self.session.get(key, zenoh.handlers.FifoChannel(1024),
                                          payload=payload, timeout=timeout,
                                          consolidation=zenoh.ConsolidationMode.NONE))

    def token(self, key: str) -> zenoh.LivelinessToken:
        return self.session.liveliness().declare_token(key)

    def liveliness(self, key: str, size: int = 256) -> _ZAlive:
        return _ZAlive(self.session.liveliness().declare_subscriber(
            key, zenoh.handlers.FifoChannel(size), history=True))

    def close(self) -> None:
        if self.owned:
            self.session.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
