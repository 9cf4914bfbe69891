"""``dgmem graph ...``: ask a running memory service about its graph over Zenoh.

Parameters and replies are the declared records of ``dgmem.common.messages.QUERIES``: the asker
encodes typed parameters and decodes a typed reply (or a :class:`QueryError`), so a third
party can write the same client from docs/protocol.md.
"""

from __future__ import annotations

from typing import Any, Callable

import msgspec

from dgmem.common import keys, wire
from dgmem.common.bus import wait_replies
from dgmem.common.config import Config
from dgmem.common.errors import DgmemError, InvalidInput, TransportError
from dgmem.common.messages import QUERIES, QueryError, Reply


class NoStack(DgmemError):
    """No memory service answered within the timeout (the CLI exits 1)."""


#: the paginated queries and the reply field holding a page's items
PAGED = {"nodes": "nodes", "edges": "edges"}


def query(cfg: Config, name: str, params: dict[str, Any] | None = None,
          connect: str | None = None, timeout: float = 5.0) -> Reply:
    """One query to the memory service; its typed reply. ``nodes`` and ``edges`` without an
    ``offset`` are asked page by page and the pages joined into one reply (every item)."""
    from dgmem.common.transport import ZenohBus
    if name not in QUERIES:
        raise InvalidInput(f"unknown query {name!r} (known: {', '.join(QUERIES)})")
    params_cls, reply_cls, _ = QUERIES[name]
    params = dict(params or {})
    try:
        msgspec.convert(params, params_cls)
    except msgspec.ValidationError as exc:
        raise InvalidInput(f"bad parameters for {name!r}: {exc}") from None
    try:
        bus = ZenohBus.open(cfg.transport, connect, identity="graph")
    except TransportError as exc:        # a config error (a missing certificate) stays exit 2
        raise NoStack(str(exc)) from None

    def once(p: dict[str, Any]) -> Reply:
        for payload in wait_replies(bus.get(keys.query(cfg.transport.namespace, name),
                                            wire.encode(msgspec.convert(p, params_cls)),
                                            timeout), timeout + 0.5):
            try:
                return wire.decode(reply_cls, payload, 64 << 20)
            except wire.WireError:
                err = wire.decode(QueryError, payload)
                raise DgmemError(f"the memory service refused the query: {err.error}") from None
        raise NoStack(f"no memory service answered '{name}' within {timeout:g} s in namespace "
                      f"{cfg.transport.namespace!r}")
    with bus:
        if name in PAGED and "offset" not in params:
            return all_pages(once, params, PAGED[name])
        return once(params)


def all_pages(once: Callable[[dict[str, Any]], Reply], params: dict[str, Any], field: str
              ) -> Reply:
    """Every page of a paginated query joined into the first reply's ``field`` (each page is
    a snapshot: a graph that changes between pages may repeat or skip an edge)."""
    first = once({**params, "offset": 0})
    items = list(getattr(first, field))
    nxt = first.next  # type: ignore[attr-defined]
    while nxt is not None:
        page = once({**params, "offset": nxt})
        got = getattr(page, field)
        if not got:
            break
        items += got
        nxt = page.next  # type: ignore[attr-defined]
    return msgspec.structs.replace(first, **{field: items, "next": None})


def ask(cfg: Config, name: str, params: dict[str, Any] | None = None,
        connect: str | None = None, timeout: float = 5.0) -> dict[str, Any]:
    """:func:`query` as a plain dict (what ``dgmem graph`` prints), without ``ok``."""
    answer = msgspec.to_builtins(query(cfg, name, params, connect, timeout),
                                 builtin_types=(bytes,))
    answer.pop("ok", None)
    return answer
