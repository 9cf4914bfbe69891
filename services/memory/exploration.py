"""Active exploration (paper §III-C): novelty-driven goals and topological paths.

Goals: p_i = exp(-gamma c_i) / sum_j exp(-gamma c_j) (Eq. 2) over node visit counts c_i, so
rarely visited nodes are chosen more often. Paths: breadth-first search over the undirected
edges (§III-E uses BFS for the same purpose); path length |l(a, b)| is a number of edges.
The navigator's plan (:func:`planning_path`) is BFS over the edges plus local two-edge
shortcuts; training (subgoals, the r^d reward) keeps plain BFS over the edges.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from services.memory.graph import Graph

UNREACHABLE = -1


def goal_probabilities(visits: np.ndarray, gamma: float) -> np.ndarray:
    """Eq. 2, computed stably (shifted by the smallest count before exponentiating)."""
    c = np.asarray(visits, dtype=np.float64)
    if c.size == 0:
        return c
    w = np.exp(-gamma * (c - c.min()))
    return w / w.sum()


def sample_goal(graph: Graph, rng: np.random.Generator, gamma: float) -> int | None:
    """A node drawn with Eq. 2's probabilities, or None for an empty graph."""
    if graph.n == 0:
        return None
    return int(rng.choice(graph.n, p=goal_probabilities(graph.visits[:graph.n], gamma)))


def bfs_distances(graph: Graph, source: int) -> np.ndarray:
    """Hop count from ``source`` to every node; UNREACHABLE (-1) where there is no path."""
    dist = np.full(graph.n, UNREACHABLE, dtype=np.int64)
    dist[source] = 0
    q = deque([source])
    adj = graph.adj
    while q:
        u = q.popleft()
        du = dist[u] + 1
        for v in adj[u]:
            if dist[v] == UNREACHABLE:
                dist[v] = du
                q.append(v)
    return dist


def shortest_path(graph: Graph, a: int, b: int) -> list[int] | None:
    """Node ids from a to b inclusive along a fewest-edges path, or None if none exists."""
    if a == b:
        return [a]
    prev = {a: a}
    q = deque([a])
    adj = graph.adj
    while q:
        u = q.popleft()
        for v in adj[u]:
            if v not in prev:
                prev[v] = u
                if v == b:
                    path = [b]
                    while path[-1] != a:
                        path.append(prev[path[-1]])
                    return path[::-1]
                q.append(v)
    return None


def shortcut_neighbours(graph: Graph, u: int, radius: float, min_cos: float) -> list[int]:
    """The nodes two edges from ``u`` (through a common neighbour) that lie within ``radius``
    metres of it in pose and look alike (cosine >= ``min_cos``): places the robot passes
    between directly, though its localization happened to step through a third node.

    Why: DGMem's edges join *consecutively localized* nodes, so between two nodes a cell or
    two apart the robot's walk is usually recorded through a third node beside the straight
    line, and a fewest-edges path zigzags from node to node (GridWorld check: paths through
    the nodes' cells 1.33x the geodesic). The pose bound keeps a shortcut local; the view
    bound keeps it on one side of a wall (two rooms close in pose but apart in view, the
    paper's "adjacent bedrooms", §III-B: without it, success fell from 1.00 to 0.74)."""
    adj, poses, feats = graph.adj, graph.poses, graph.features
    pu, fu = poses[u, :3], feats[u]
    out = []
    for c in adj[u]:
        for w in adj[c]:
            if w != u and w not in adj[u] and w not in out \
                    and float(np.linalg.norm(poses[w, :3] - pu)) <= radius \
                    and float(feats[w] @ fu) >= min_cos:
                out.append(w)
    return out


def planning_path(graph: Graph, a: int, b: int, radius: float, min_cos: float
                  ) -> list[int] | None:
    """The navigator's plan (paper §III-E: BFS from the localized node to the goal node), over
    the edges plus :func:`shortcut_neighbours`; ``radius <= 0`` is plain BFS over the edges.
    The shortcuts are computed as BFS reaches each node, so a plan costs O(visited x degree^2)
    and nothing is cached across edge changes."""
    if radius <= 0:
        return shortest_path(graph, a, b)
    if a == b:
        return [a]
    prev = {a: a}
    q = deque([a])
    adj = graph.adj
    while q:
        u = q.popleft()
        for v in list(adj[u]) + shortcut_neighbours(graph, u, radius, min_cos):
            if v not in prev:
                prev[v] = u
                if v == b:
                    path = [b]
                    while path[-1] != a:
                        path.append(prev[path[-1]])
                    return path[::-1]
                q.append(v)
    return None


def edge_betweenness(graph: Graph, sources: list[int] | np.ndarray) -> dict[tuple[int, int], float]:
    """Directed edge betweenness from ``sources`` (Brandes 2001, unweighted): for each directed
    edge u -> v, the share of the fewest-edges paths from the sources to every node that run
    through it. With sampled sources it is the usual unbiased estimate (Brandes & Pich 2007).
    Edges between rooms (doorways) carry most paths: the coach weighs imitation by it."""
    adj = graph.adj
    out: dict[tuple[int, int], float] = {}
    for s in sources:
        s = int(s)
        sigma = {s: 1.0}
        dist = {s: 0}
        preds: dict[int, list[int]] = {s: []}
        order = []
        q = deque([s])
        while q:
            u = q.popleft()
            order.append(u)
            for v in adj[u]:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    sigma[v] = 0.0
                    preds[v] = []
                    q.append(v)
                if dist[v] == dist[u] + 1:
                    sigma[v] += sigma[u]
                    preds[v].append(u)
        delta = dict.fromkeys(order, 0.0)
        for w in reversed(order):
            for u in preds[w]:
                c = sigma[u] / sigma[w] * (1.0 + delta[w])
                out[(u, w)] = out.get((u, w), 0.0) + c
                delta[u] += c
    return out
