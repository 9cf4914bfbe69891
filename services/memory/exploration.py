"""Active exploration (paper §III-C): novelty-driven goals and topological paths.

Goals: p_i = exp(-gamma c_i) / sum_j exp(-gamma c_j) (Eq. 2) over node visit counts c_i, so
rarely visited nodes are chosen more often. Paths: breadth-first search over the undirected
edges (§III-E uses BFS for the same purpose); path length |l(a, b)| is a number of edges.
The navigator's plan (:func:`planning_path`) is a shortest path over the edges plus local
shortcuts; training (subgoals, the r^d reward) keeps plain BFS over the edges.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import deque

import numpy as np

from dgmem.services.memory.errors import Busy
from dgmem.services.memory.graph import Graph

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


def sample_goal_near(graph: Graph, rng: np.random.Generator, gamma: float,
                     dist_from: np.ndarray, hops: int) -> int | None:
    """A node drawn with Eq. 2's probabilities among those 1..``hops`` edges from the actor
    (``dist_from``: hop counts from its node, :func:`bfs_distances`); None when there is none.
    Eq. 2 over a neighbourhood: still the least visited nodes first, but ones a policy that
    walks a few legs can reach (a curriculum the paper does not have; docs/learning.md)."""
    d = np.asarray(dist_from[:graph.n])
    near = np.flatnonzero((d >= 1) & (d <= hops))
    if near.size == 0:
        return None
    p = goal_probabilities(graph.visits[near], gamma)
    return int(near[rng.choice(near.size, p=p)])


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


DEADLINE_EVERY = 256
"""Searches given a deadline look at the clock once per this many expanded nodes."""


def _past(deadline: float | None, expanded: int) -> None:
    """:class:`Busy` when ``deadline`` (``time.monotonic``) has passed; checked every
    :data:`DEADLINE_EVERY` expansions."""
    if deadline is not None and expanded % DEADLINE_EVERY == 0 and time.monotonic() > deadline:
        raise Busy(f"path search cut off after {expanded} nodes by its time budget "
                   f"(memory.query_timeout_s); busy, retry")


def shortest_path(graph: Graph, a: int, b: int, deadline: float | None = None
                  ) -> list[int] | None:
    """Node ids from a to b inclusive along a fewest-edges path, or None if none exists;
    :class:`Busy` past ``deadline`` (``time.monotonic``, None: no limit)."""
    if a == b:
        return [a]
    prev = {a: a}
    q = deque([a])
    adj = graph.adj
    expanded = 0
    while q:
        expanded += 1
        _past(deadline, expanded)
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


# Plan step cost: 1 + PLAN_LENGTH_COST x (pose distance in metres): fewest steps first, and
# among as few steps the path shorter in pose (a shortcut spans at most ``radius``, so with
# radius 1 m the length term never outweighs one step). GridWorld check, 1,000 pairs on three
# trained runs, with 4-edge shortcuts: SPL 0.886 -> 0.919, 0.869 -> 0.893, 0.931 -> 0.939.
PLAN_LENGTH_COST = 0.2


def shortcut_neighbours(graph: Graph, u: int, radius: float, min_cos: float, hops: int
                        ) -> list[int]:
    """The nodes within ``hops`` edges of ``u`` (two or more: neighbours are edges already)
    that lie within ``radius`` metres of it in pose and look alike (cosine >= ``min_cos``):
    places the robot passes between directly, though its localization stepped through other
    nodes on the way.

    Why: DGMem's edges join *consecutively localized* nodes, so the walk between two nodes a
    cell or two apart is usually recorded through a third node beside the straight line, and
    a fewest-edges path zigzags from node to node (GridWorld check: paths through the nodes'
    cells 1.33x the geodesic). The pose bound keeps a shortcut local, the hop bound says a
    short walk joins the two, and the view bound keeps it on one side of a wall (two rooms
    close in pose but apart in view, the paper's "adjacent bedrooms", §III-B: without it,
    success fell from 1.00 to 0.74). Candidates come from the pose grid, so a radius beyond
    the graph's grid cell (its search radius, >= d_e) finds only some of them."""
    poses, feats, adj = graph.poses, graph.features, graph.adj
    pu = poses[u, :3]
    cand = graph.grid.near(float(pu[0]), float(pu[1]))
    if len(cand) == 0:
        return []
    e = np.linalg.norm(poses[cand, :3] - pu, axis=1)
    cos = feats[cand] @ feats[u]
    near_u = adj[u]
    want = {int(w) for w, ew, cw in zip(cand.tolist(), e, cos)
            if w != u and w not in near_u and ew <= radius and cw >= min_cos}
    out: list[int] = []
    seen = {u}
    frontier = [u]
    for _ in range(hops):
        if not want:
            break
        nxt = []
        for x in frontier:
            for w in adj[x]:
                if w not in seen:
                    seen.add(w)
                    nxt.append(w)
                    if w in want:
                        want.discard(w)
                        out.append(w)
        frontier = nxt
    return out


def planning_path(graph: Graph, a: int, b: int, radius: float, min_cos: float, hops: int,
                  deadline: float | None = None) -> list[int] | None:
    """The navigator's plan (paper §III-E: a shortest path from the localized node to the goal
    node), over the edges plus :func:`shortcut_neighbours`, each step costing
    1 + PLAN_LENGTH_COST x its pose length; ``radius <= 0`` is plain BFS over the edges (the
    paper's). Shortcuts are found as the search reaches each node; nothing is cached across
    edge changes. :class:`Busy` past ``deadline`` (``time.monotonic``; None: no limit)."""
    if radius <= 0:
        return shortest_path(graph, a, b, deadline)
    if a == b:
        return [a]
    poses = graph.poses
    dist = {a: 0.0}
    prev = {a: a}
    heap = [(0.0, a)]
    expanded = 0
    while heap:
        expanded += 1
        _past(deadline, expanded)
        d, u = heapq.heappop(heap)
        if u == b:
            path = [b]
            while path[-1] != a:
                path.append(prev[path[-1]])
            return path[::-1]
        if d > dist[u]:
            continue
        pu = poses[u, :3]
        for v in list(graph.adj[u]) + shortcut_neighbours(graph, u, radius, min_cos, hops):
            nd = d + 1.0 + PLAN_LENGTH_COST * float(np.linalg.norm(poses[v, :3] - pu))
            if nd < dist.get(v, math.inf):
                dist[v] = nd
                prev[v] = u
                heapq.heappush(heap, (nd, v))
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
