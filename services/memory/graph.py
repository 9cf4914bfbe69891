"""The graph's data: nodes, edges and their trajectories (paper §III-B).

A node is v_i = (I_i, P_i, c_i, Phi(I_i)): JPEG image, noisy pose, visit count, feature. An
undirected edge e_ij = (i, j, tau_ij) also carries a visit count c_ij; tau_ij is the shortest
trajectory (features, actions, poses) an actor took from one end to the other. Node ids are
dense (0, 1, ...) in admission order, so features and poses live in growing numpy arrays
indexed by id; nodes are never deleted (the paper deletes only edges).

This module holds data and bookkeeping only; the decisions (admission, localization, edge
iteration, pruning) live in their own modules and call it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmem.services.memory.spatial import PoseGrid


@dataclass(frozen=True)
class Trajectory:
    """What an actor saw and did from node ``src`` to node ``dst`` (an edge's tau_ij).

    ``features[k]`` and ``poses[k]`` are the k-th observation; ``actions[k]`` was executed at
    observation k and led to observation k + 1, so ``len(features) == len(actions) + 1``.
    """

    src: int
    dst: int
    features: np.ndarray    # (T + 1, D) float32
    actions: np.ndarray     # (T,) int8
    poses: np.ndarray       # (T + 1, 4) float32: x, y, z, yaw (noisy, as observed)

    def __post_init__(self) -> None:
        assert len(self.features) == len(self.actions) + 1 == len(self.poses), \
            "a trajectory has one more observation than actions"

    @property
    def length(self) -> int:
        """Number of actions: the paper's 'transition steps' (§III-B, shorter is better)."""
        return len(self.actions)


@dataclass
class Edge:
    """Undirected edge (a, b) with a < b, its count c_ab and best trajectory (either way)."""

    a: int
    b: int
    count: int = 1
    traj: Trajectory | None = None

    @property
    def key(self) -> tuple[int, int]:
        return (self.a, self.b)


def edge_key(i: int, j: int) -> tuple[int, int]:
    return (i, j) if i < j else (j, i)


@dataclass
class Graph:
    """Nodes in arrays, edges in an adjacency map; ``version`` changes with the edge set."""

    dim: int
    grid_cell: float
    n: int = 0
    features: np.ndarray = field(init=False)
    poses: np.ndarray = field(init=False)
    visits: np.ndarray = field(init=False)
    images: list[bytes | None] = field(default_factory=list)
    adj: list[dict[int, Edge]] = field(default_factory=list)
    edges: dict[tuple[int, int], Edge] = field(default_factory=dict)
    version: int = 0

    def __post_init__(self) -> None:
        self.features = np.zeros((64, self.dim), np.float32)
        self.poses = np.zeros((64, 4), np.float64)
        self.visits = np.zeros(64, np.int64)
        self.grid = PoseGrid(self.grid_cell)

    def _reserve(self, n: int) -> None:
        cap = len(self.features)
        if n <= cap:
            return
        new = max(n, 2 * cap)
        for name in ("features", "poses", "visits"):
            old = getattr(self, name)
            arr = np.zeros((new,) + old.shape[1:], old.dtype)
            arr[:cap] = old
            setattr(self, name, arr)

    # -- nodes --------------------------------------------------------------------------
    def add_node(self, feature: np.ndarray, pose: np.ndarray, image: bytes | None,
                 visits: int = 1) -> int:
        i = self.n
        self._reserve(i + 1)
        self.features[i] = feature
        self.poses[i] = pose
        self.visits[i] = visits
        self.images.append(image)
        self.adj.append({})
        self.grid.add(i, float(pose[0]), float(pose[1]))
        self.n = i + 1
        return i

    def add_nodes(self, features: np.ndarray, poses: np.ndarray, visits: np.ndarray,
                  images: list[bytes | None] | None = None) -> np.ndarray:
        """Append many nodes at once (loading a store, bulk benchmarks); returns their ids."""
        k = len(features)
        ids = np.arange(self.n, self.n + k)
        self._reserve(self.n + k)
        self.features[ids] = features
        self.poses[ids] = poses
        self.visits[ids] = visits
        self.images.extend(images if images is not None else [None] * k)
        self.adj.extend({} for _ in range(k))
        self.grid.add_many(ids, poses[:, :2])
        self.n += k
        return ids

    def __contains__(self, node: object) -> bool:
        return isinstance(node, (int, np.integer)) and 0 <= int(node) < self.n

    # -- edges --------------------------------------------------------------------------
    def edge(self, i: int, j: int) -> Edge | None:
        return self.adj[i].get(j)

    def add_edge(self, edge: Edge) -> None:
        self.edges[edge.key] = edge
        self.adj[edge.a][edge.b] = edge
        self.adj[edge.b][edge.a] = edge
        self.version += 1

    def remove_edge(self, a: int, b: int) -> None:
        e = self.edges.pop(edge_key(a, b))
        del self.adj[e.a][e.b]
        del self.adj[e.b][e.a]
        self.version += 1

    def neighbours(self, i: int) -> list[int]:
        return list(self.adj[i])

    def components(self) -> list[list[int]]:
        """Connected components (lists of node ids), largest first."""
        seen = np.zeros(self.n, bool)
        comps = []
        for s in range(self.n):
            if seen[s]:
                continue
            seen[s] = True
            stack, comp = [s], []
            while stack:
                u = stack.pop()
                comp.append(u)
                for v in self.adj[u]:
                    if not seen[v]:
                        seen[v] = True
                        stack.append(v)
            comps.append(comp)
        return sorted(comps, key=len, reverse=True)
