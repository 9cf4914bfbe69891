"""Every Zenoh key expression of dgmem, built in one place (docs/protocol.md).

All keys live under ``dgmem/<namespace>/``, so several stacks share a router without mixing
and a recorder takes everything with ``dgmem/<namespace>/**``.
"""

from __future__ import annotations

import re

from dgmem.common.errors import InvalidInput

#: one key chunk: a namespace, actor id or role (``dgmem.common.messages.ActorId`` uses it too)
CHUNK_PATTERN = r"^[A-Za-z0-9_\-]{1,64}$"
_CHUNK = re.compile(CHUNK_PATTERN)
ROOT = "dgmem"
QUERIES = ("stats", "nodes", "edges", "node", "path", "localize")


def check_name(name: str, what: str = "name") -> str:
    """A namespace, actor id or role: letters, digits, '-' and '_' (one key chunk)."""
    if not isinstance(name, str) or not _CHUNK.match(name):
        raise InvalidInput(f"invalid {what} {name!r}: use 1-64 letters, digits, '-' or '_'")
    return name


def _ns(ns: str) -> str:
    return f"{ROOT}/{check_name(ns, 'namespace')}"


def everything(ns: str) -> str:
    return f"{_ns(ns)}/**"


def obs(ns: str, actor: str) -> str:
    """Actor -> memory: one observation per step."""
    return f"{_ns(ns)}/obs/{check_name(actor, 'actor id')}"


def obs_all(ns: str) -> str:
    return f"{_ns(ns)}/obs/*"


def goal(ns: str, actor: str) -> str:
    """Memory -> actor: goal and subgoal."""
    return f"{_ns(ns)}/goal/{check_name(actor, 'actor id')}"


def goal_all(ns: str) -> str:
    return f"{_ns(ns)}/goal/*"


def rollout(ns: str) -> str:
    """Memory -> learner: rollout segments with rewards."""
    return f"{_ns(ns)}/rollout"


def imitation(ns: str) -> str:
    """Memory -> learner: imitation batches from edge trajectories."""
    return f"{_ns(ns)}/imitation"


def weights_announce(ns: str) -> str:
    """Learner -> actors: a new policy version exists (small message)."""
    return f"{_ns(ns)}/weights/announce"


def weights_chunks(ns: str) -> str:
    """Learner -> actors: the announced version's chunks, published once, fanned out."""
    return f"{_ns(ns)}/weights/chunk"


def weights_fetch(ns: str) -> str:
    """Learner queryable: replies with the chunks of the requested (or latest) version."""
    return f"{_ns(ns)}/weights/fetch"


def metrics(ns: str, role: str, ident: str) -> str:
    return f"{_ns(ns)}/metrics/{check_name(role, 'role')}/{check_name(ident, 'id')}"


def metrics_all(ns: str) -> str:
    return f"{_ns(ns)}/metrics/**"


def house(ns: str, actor: str) -> str:
    """Actor -> anyone: the changes of its simulated houses (the recorder keeps them)."""
    return f"{_ns(ns)}/house/{check_name(actor, 'actor id')}"


def house_all(ns: str) -> str:
    return f"{_ns(ns)}/house/*"


def graph_changes(ns: str) -> str:
    """Memory -> anyone: nodes and edges as they change (the recorder keeps them)."""
    return f"{_ns(ns)}/graph/changes"


def query(ns: str, name: str) -> str:
    """Memory queryables: graph stats, nodes, edges, one node, a path, localize an image."""
    if name not in QUERIES:
        raise InvalidInput(f"unknown query {name!r} (known: {', '.join(QUERIES)})")
    return f"{_ns(ns)}/query/{name}"


def alive(ns: str, role: str, ident: str) -> str:
    """Liveliness token of one process."""
    return f"{_ns(ns)}/alive/{check_name(role, 'role')}/{check_name(ident, 'id')}"


def alive_all(ns: str) -> str:
    return f"{_ns(ns)}/alive/**"


def parse_alive(key: str) -> tuple[str, str] | None:
    """(role, id) of a liveliness key, or None."""
    parts = str(key).split("/")
    if len(parts) == 5 and parts[0] == ROOT and parts[2] == "alive":
        return parts[3], parts[4]
    return None
