"""Start order: which endpoint the stack uses, then the router (waited for until it accepts
connections), then the recorder, memory and learner (waited for until the memory and learner
have declared their liveliness tokens, so no early actor step is lost), then the actors."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import zenoh

from dgmem.common import keys, security
from dgmem.common.errors import ConfigError, StackError, TransportError
from dgmem.common.security import check_listen
from dgmem.common.transport import port_in_use, router_reachable
from dgmem.ops.config import FullConfig
from dgmem.ops.supervisor.children import Child
from dgmem.ops.supervisor.options import UpOptions

log = logging.getLogger("dgmem.up")

ROUTER_WAIT_S = 15.0
"""How long a started router may take to accept connections."""
READY_WAIT_S = 60.0
"""How long the actors wait for the memory and learner; then they start regardless."""
POLL_S = 0.1


def resolve_endpoint(cfg: FullConfig, opts: UpOptions) -> tuple[str, frozenset[str]]:
    """The router endpoint and the roles this host really starts (no router when joining
    one with ``connect``). A router that is not there, or a port that is taken, is a
    one-line :class:`TransportError` before anything starts."""
    roles = set(opts.roles)
    if opts.connect:
        roles.discard("router")
        endpoint = opts.connect
        if not router_reachable(endpoint):
            raise TransportError(f"no Zenoh router reachable at {endpoint}")
    else:
        endpoint = cfg.transport.router
        if "router" in roles:
            check_listen(cfg.transport, endpoint, opts.insecure)
        if "router" in roles and port_in_use(endpoint):
            raise TransportError(f"cannot start the router on {endpoint}: the port is in use "
                                 f"(another stack? pass --connect {endpoint} to join it)")
        if "router" not in roles and not router_reachable(endpoint):
            raise TransportError(f"no Zenoh router reachable at {endpoint}")
    if opts.live and not tcp_port_free(cfg.live.host, opts.live):
        raise TransportError(f"cannot serve the live view on {cfg.live.host}:{opts.live}: the "
                             f"port is in use (another view? pass --live with another port)")
    return endpoint, frozenset(roles)


def check_identities(cfg: FullConfig, kids: list[Child], roles: frozenset[str]) -> None:
    """With TLS or auth on, every child's certificate, key and password must be readable, and
    with this host's router enforcing access control its actors must be listed in
    ``transport.acl.actors``: one line each now, not a child that crash-loops or an actor
    whose every message the router silently denies."""
    tr = cfg.transport
    if tr.acl.enabled and "router" in roles:
        missing = [k.name for k in kids if k.role == "actor" and k.name not in tr.acl.actors]
        if missing:
            raise ConfigError(f"transport.acl.enabled: actors {missing} are not in "
                              f"transport.acl.actors, so the router would deny them (dgmem "
                              f"certs --actors ... lists them)")
    for k in kids:
        identity = security.ROUTER if k.role == "router" else k.name if k.role == "actor" \
            else k.role
        security.link_settings(tr, identity, listen=k.role == "router")


def tcp_port_free(host: str, port: int) -> bool:
    """Whether a TCP server could listen on ``host:port`` now (the live view's port, checked
    before anything starts: a view that cannot bind would only crash and be restarted)."""
    import socket
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def start_router(routers: list[Child], endpoint: str) -> None:
    """Start the router (if this host runs one) and wait until it accepts connections."""
    for k in routers:
        k.start()
        deadline = time.time() + ROUTER_WAIT_S
        while not router_reachable(endpoint, 0.2):
            if time.time() > deadline or not k.alive():
                raise StackError(f"the router did not come up on {endpoint} (see {k.log_path})")
            time.sleep(POLL_S)


def start_services(services: list[Child], everyone: list[Child], alive: zenoh.Subscriber,
                   roles: frozenset[str], stopping: Callable[[], bool]) -> None:
    """Start the recorder, memory and learner (``services``, in that order), then wait for
    the memory's and learner's liveliness tokens (those of ``roles``), for at most
    :data:`READY_WAIT_S` or until ``stopping()``. A child of ``everyone`` that exits
    meanwhile is a :class:`StackError` naming its log."""
    for k in services:
        k.start()
    need = {f"{role}/main" for role in ("memory", "learner") if role in roles}
    deadline = time.time() + READY_WAIT_S
    while need and time.time() < deadline and not stopping():
        ev = alive.try_recv()
        while ev is not None:
            parsed = keys.parse_alive(str(ev.key_expr))
            if parsed and ev.kind == zenoh.SampleKind.PUT:
                need.discard("/".join(parsed))
            ev = alive.try_recv()
        for k in everyone:
            if k.proc is not None and not k.alive():
                raise StackError(f"{k.name} exited at start-up (see {k.log_path})")
        time.sleep(POLL_S)
    if need and not stopping():
        log.info("starting the actors without %s (not up within %.0f s)", sorted(need),
                 READY_WAIT_S)


def start_actors(actors: list[Child]) -> None:
    """Start the actors (last: the services they feed are up)."""
    for k in actors:
        k.start()

