"""Edge iteration and pruning (paper §III-B, Edge Iteration; Fig. 6).

When an actor's localization moves from node i to node j the edge (i, j) is created or its
count c_ij raised, and its trajectory tau_ij is replaced by the new one when that is shorter
("we optimize tau_ij by retaining the most efficient trajectory").

Pruning removes the mistaken early edges of Fig. 6 - a jump of localization that happened
once, beside edges walked many times - but must never cut the graph apart. Our rule: an edge
is *weak* when c_ij < ratio * max(count of the other edges at i or j). Weak edges are deleted
except those in a maximum-count spanning forest (Kruskal over counts, highest first): every
bridge is in every spanning forest, and keeping one forest keeps every connected component
connected, even when several weak edges together were the only link.
"""

from __future__ import annotations

from dgmem.services.memory.graph import Edge, Graph, Trajectory, edge_key


def record_transition(graph: Graph, i: int, j: int, traj: Trajectory | None
                      ) -> tuple[Edge, bool, bool]:
    """Count the move i -> j; returns (edge, created, trajectory replaced)."""
    e = graph.edge(i, j)
    if e is None:
        a, b = edge_key(i, j)
        e = Edge(a, b, 1, traj)
        graph.add_edge(e)
        return e, True, traj is not None
    e.count += 1
    if traj is not None and (e.traj is None or traj.length < e.traj.length):
        e.traj = traj
        return e, False, True
    return e, False, False


class _UnionFind:
    def __init__(self) -> None:
        self.parent: dict[int, int] = {}

    def find(self, x: int) -> int:
        p = self.parent.setdefault(x, x)
        while p != self.parent.setdefault(p, p):
            self.parent[x] = self.parent[p]
            x, p = p, self.parent[p]
        return p

    def union(self, a: int, b: int) -> bool:
        ra, rb = self.find(a), self.find(b)
        if ra == rb:
            return False
        self.parent[ra] = rb
        return True


def weak_edges(graph: Graph, ratio: float) -> list[Edge]:
    """Edges whose count is below ``ratio`` times the largest other count at either end."""
    out = []
    for e in graph.edges.values():
        ref = 0
        for end, other in ((e.a, e.b), (e.b, e.a)):
            for nb, f in graph.adj[end].items():
                if nb != other and f.count > ref:
                    ref = f.count
        if e.count < ratio * ref:
            out.append(e)
    return out


def spanning_forest(graph: Graph) -> set[tuple[int, int]]:
    """Keys of a maximum-count spanning forest (ties broken by key, so it is deterministic)."""
    uf = _UnionFind()
    keep = set()
    for e in sorted(graph.edges.values(), key=lambda e: (-e.count, e.a, e.b)):
        if uf.union(e.a, e.b):
            keep.add(e.key)
    return keep


def prune(graph: Graph, ratio: float) -> list[tuple[int, int]]:
    """Delete weak edges outside the maximum-count spanning forest; returns deleted keys."""
    weak = weak_edges(graph, ratio)
    if not weak:
        return []
    forest = spanning_forest(graph)
    removed = [e.key for e in weak if e.key not in forest]
    for a, b in removed:
        graph.remove_edge(a, b)
    return removed
