"""The graph as Foxglove sees it: a model of nodes and edges kept from the memory's graph
changes and snapshots, turned into ``foxglove.SceneUpdate`` messages (pure: no transport, no
server; the live view and the recorder both build their scene here).

Entities, one per node (``node/<id>``: a small sphere coloured by visit count) and one per
edge (``edge/<a>-<b>``, a < b: a line, darker with more traversals), all in the ``graph`` frame.
One entity per item is what lets a change be small -- a new node or a counted edge is one
entity -- and a pruned edge be removed by id (a ``SceneEntityDeletion`` of that id). A full
snapshot re-sends every entity (Foxglove replaces entities by id, so a viewer that already
has them sees no change) and deletes those the memory no longer has: that is how a late
joiner, or a seek in a recording, gets the whole graph.

Frames: ``map`` (the house; the top-down map lives there), ``graph`` (the memory's poses:
the actors' pose estimates from their common start), placed in the map by the spawn in
simulation (every simulated actor starts at the preset's spawn) and by the identity
elsewhere; ``odom_<actor>`` (one actor's pose-estimate frame: the graph's, so the identity
below it) and ``base_<actor>``, the actor itself.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from dgmem.common.messages import EdgeInfo, GraphChange, NodeInfo
from dgmem.tools.palette import edge_rgb, visit_rgb

GRAPH_FRAME = "graph"
MAP_FRAME = "map"
NODE_SIZE = 0.12          # m: visible in a house of 12 rooms, small beside a 0.25 m step
NODE_Z = 0.05
EDGE_WIDTH = 0.02


def stamp(t_ns: int) -> Timestamp:
    """A Foxglove timestamp of nanoseconds since the epoch."""
    t_ns = max(0, int(t_ns))
    return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


def yaw_quaternion(yaw: float) -> Quaternion:
    """Rotation about +z by ``yaw``: (0, 0, sin(yaw/2), cos(yaw/2))."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def visit_color(visits: int, most: int) -> Color:
    """A node's colour by visit count (``dgmem.tools.palette.visit_rgb``, as the PNG plots)."""
    r, g, b = visit_rgb(visits, most)
    return Color(r=r, g=g, b=b, a=1.0)


def edge_color(count: int) -> Color:
    """An edge's colour by traversals (``dgmem.tools.palette.edge_rgb``)."""
    r, g, b = edge_rgb(count)
    return Color(r=r, g=g, b=b, a=0.9)


def node_id(n: int) -> str:
    return f"node/{n}"


def edge_id(a: int, b: int) -> str:
    a, b = min(a, b), max(a, b)
    return f"edge/{a}-{b}"


@dataclass
class GraphModel:
    """Nodes (pose, visits) and undirected edges (traversal count) as last heard of, with the
    entity ids changed since :meth:`take_delta` last ran (``dirty``) and those to delete."""

    nodes: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    visits: dict[int, int] = field(default_factory=dict)
    edges: dict[tuple[int, int], int] = field(default_factory=dict)
    dirty_nodes: set[int] = field(default_factory=set)
    dirty_edges: set[tuple[int, int]] = field(default_factory=set)
    removed: set[str] = field(default_factory=set)
    most_visits: int = 0

    def apply(self, ch: GraphChange) -> None:
        """One change from ``graph/changes``: a node admitted, an edge created or counted, an
        edge pruned."""
        if ch.event == "node" and ch.node >= 0:
            self.nodes[ch.node] = (ch.pose[0], ch.pose[1], ch.pose[3])
            self.visits.setdefault(ch.node, 0)
            self.dirty_nodes.add(ch.node)
            self.removed.discard(node_id(ch.node))
        elif ch.event in ("edge", "edge_removed") and ch.a >= 0 and ch.b >= 0:
            key = (min(ch.a, ch.b), max(ch.a, ch.b))
            if ch.event == "edge":
                self.edges[key] = ch.count
                self.dirty_edges.add(key)
                self.removed.discard(edge_id(*key))
            else:
                self.edges.pop(key, None)
                self.dirty_edges.discard(key)
                self.removed.add(edge_id(*key))

    def replace(self, nodes: Iterable[NodeInfo], edges: Iterable[EdgeInfo]) -> None:
        """A full snapshot from the memory's ``nodes`` and ``edges`` queries: it becomes the
        model. What the model had and the snapshot lacks is to be deleted; what is new or
        changed (pose, visits, traversals; every node when the most-visited count moved,
        since colours are relative to it) goes in the next delta."""
        nodes = list(nodes)
        new_nodes = {n.id: (n.pose[0], n.pose[1], n.pose[3]) for n in nodes}
        new_visits = {n.id: n.visits for n in nodes}
        new_edges = {(min(e.a, e.b), max(e.a, e.b)): e.count for e in edges}
        most = max(new_visits.values(), default=0)
        self.removed |= {node_id(i) for i in self.nodes.keys() - new_nodes.keys()}
        self.removed |= {edge_id(*k) for k in self.edges.keys() - new_edges.keys()}
        if most != self.most_visits:
            self.dirty_nodes |= set(new_nodes)
        else:
            self.dirty_nodes |= {i for i, p in new_nodes.items() if self.nodes.get(i) != p
                                 or self.visits.get(i) != new_visits[i]}
        self.dirty_edges |= {k for k, c in new_edges.items() if self.edges.get(k) != c}
        moved = {i for i, p in new_nodes.items() if i in self.nodes and self.nodes[i] != p}
        if moved:
            self.dirty_edges |= {k for k in new_edges if k[0] in moved or k[1] in moved}
        self.nodes, self.edges = new_nodes, new_edges
        self.visits = new_visits
        self.most_visits = most

    def size(self) -> int:
        """Entities a snapshot holds."""
        return len(self.nodes) + len(self.edges)

    def _node(self, i: int, t: Timestamp) -> SceneEntity:
        x, y, _yaw = self.nodes[i]
        return SceneEntity(
            timestamp=t, frame_id=GRAPH_FRAME, id=node_id(i),
            spheres=[SpherePrimitive(
                pose=Pose(position=Vector3(x=x, y=y, z=NODE_Z), orientation=yaw_quaternion(0)),
                size=Vector3(x=NODE_SIZE, y=NODE_SIZE, z=NODE_SIZE),
                color=visit_color(self.visits.get(i, 0), self.most_visits))])

    def _edge(self, key: tuple[int, int], t: Timestamp) -> SceneEntity | None:
        a, b = key
        if a not in self.nodes or b not in self.nodes:
            return None
        (xa, ya, _), (xb, yb, _) = self.nodes[a], self.nodes[b]
        return SceneEntity(
            timestamp=t, frame_id=GRAPH_FRAME, id=edge_id(a, b),
            lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineList, thickness=EDGE_WIDTH,
                points=[Point3(x=xa, y=ya, z=NODE_Z), Point3(x=xb, y=yb, z=NODE_Z)],
                color=edge_color(self.edges[key]))])

    def pending(self) -> bool:
        return bool(self.dirty_nodes or self.dirty_edges or self.removed)

    def clear_pending(self) -> None:
        """Forget what changed (a caller that keeps its own account of it)."""
        self.dirty_nodes.clear()
        self.dirty_edges.clear()
        self.removed.clear()

    def update(self, nodes: Iterable[int], edges: Iterable[tuple[int, int]],
               removed: Iterable[str], t_ns: int) -> SceneUpdate:
        """The current entities of ``nodes`` and ``edges`` (those still in the graph) and the
        deletions of the ids ``removed``."""
        t = stamp(t_ns)
        ents = [self._node(i, t) for i in sorted(nodes) if i in self.nodes]
        ents += [e for k in sorted(edges) if k in self.edges
                 for e in [self._edge(k, t)] if e is not None]
        dels = [SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId, id=i)
                for i in sorted(removed)]
        return SceneUpdate(deletions=dels, entities=ents)

    def take_delta(self, t_ns: int) -> SceneUpdate | None:
        """The entities changed and deleted since the last delta or snapshot; None if none."""
        if not self.pending():
            return None
        out = self.update(self.dirty_nodes, self.dirty_edges, self.removed, t_ns)
        self.dirty_nodes.clear()
        self.dirty_edges.clear()
        self.removed.clear()
        return out

    def snapshot(self, t_ns: int) -> SceneUpdate:
        """Every entity, plus the deletions still pending: what a late joiner needs."""
        t = stamp(t_ns)
        ents = [self._node(i, t) for i in sorted(self.nodes)]
        ents += [e for k in sorted(self.edges) for e in [self._edge(k, t)] if e is not None]
        dels = [SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId, id=i)
                for i in sorted(self.removed)]
        self.dirty_nodes.clear()
        self.dirty_edges.clear()
        self.removed.clear()
        return SceneUpdate(deletions=dels, entities=ents)


def marker_update(actor: str, goal: int, subgoal: int, model: GraphModel,
                  t_ns: int) -> SceneUpdate:
    """An actor's arrow (locked to its ``base_<actor>`` frame) and its goal and subgoal nodes
    as larger translucent spheres (deleted when it has none)."""
    t = stamp(t_ns)
    ents = [SceneEntity(
        timestamp=t, frame_id=f"base_{actor}", id=f"actor/{actor}", frame_locked=True,
        arrows=[ArrowPrimitive(
            pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.1), orientation=yaw_quaternion(0)),
            shaft_length=0.25, shaft_diameter=0.05, head_length=0.12, head_diameter=0.12,
            color=Color(r=0.1, g=0.7, b=0.2, a=1.0))])]
    dels = []
    for kind, n, size, color in (("goal", goal, 0.35, Color(r=1.0, g=0.8, b=0.0, a=0.6)),
                                 ("subgoal", subgoal, 0.22, Color(r=0.1, g=0.8, b=0.3, a=0.6))):
        ident = f"{kind}/{actor}"
        if n in model.nodes:
            x, y, _ = model.nodes[n]
            ents.append(SceneEntity(
                timestamp=t, frame_id=GRAPH_FRAME, id=ident,
                spheres=[SpherePrimitive(
                    pose=Pose(position=Vector3(x=x, y=y, z=NODE_Z),
                              orientation=yaw_quaternion(0)),
                    size=Vector3(x=size, y=size, z=size), color=color)]))
        else:
            dels.append(SceneEntityDeletion(timestamp=t, type=SceneEntityDeletionType.MatchingId,
                                            id=ident))
    return SceneUpdate(deletions=dels, entities=ents)


def pose_in_frame(actor: str, pose: list[float], t_ns: int) -> PoseInFrame:
    """An actor's pose estimate [x, y, z, yaw] in its ``odom_<actor>`` frame."""
    x, y, z, yaw = pose
    return PoseInFrame(timestamp=stamp(t_ns), frame_id=f"odom_{actor}",
                       pose=Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw_quaternion(yaw)))


def transforms(origin: tuple[float, float, float] | None, actors: dict[str, list[float]],
               t_ns: int) -> FrameTransforms:
    """map -> graph (the start pose ``origin`` = x, y, yaw in the map; left out when None: no
    map), graph -> odom_<actor> (the identity: the memory's node poses are the actors' own
    pose estimates from their common start) and odom_<actor> -> base_<actor> (the actor's
    pose estimate)."""
    t = stamp(t_ns)
    out = []
    if origin is not None:
        ox, oy, oyaw = origin
        out.append(FrameTransform(timestamp=t, parent_frame_id=MAP_FRAME,
                                  child_frame_id=GRAPH_FRAME,
                                  translation=Vector3(x=ox, y=oy, z=0.0),
                                  rotation=yaw_quaternion(oyaw)))
    for actor, (x, y, z, yaw) in sorted(actors.items()):
        out.append(FrameTransform(timestamp=t, parent_frame_id=GRAPH_FRAME,
                                  child_frame_id=f"odom_{actor}",
                                  translation=Vector3(x=0.0, y=0.0, z=0.0),
                                  rotation=yaw_quaternion(0.0)))
        out.append(FrameTransform(timestamp=t, parent_frame_id=f"odom_{actor}",
                                  child_frame_id=f"base_{actor}",
                                  translation=Vector3(x=x, y=y, z=z),
                                  rotation=yaw_quaternion(yaw)))
    return FrameTransforms(transforms=out)
