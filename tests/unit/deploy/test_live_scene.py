"""The live view's pure parts: the graph model and its Foxglove scene updates (decoded back by
their own protobuf schema, as a viewer would), frames, and the shipped layout."""

from __future__ import annotations

import base64
import json

from foxglove.messages import Color, FrameTransforms, SceneUpdate

from dgmem.common.messages import EdgeInfo, GraphChange, NodeInfo
from dgmem.tools.live.client import _message_class
from dgmem.tools.live.layout import SHIPPED, layout_json
from dgmem.tools.live.scene import GraphModel, marker_update, transforms, visit_color


def _decode(msg, cls):
    schema = cls.get_schema()
    return _message_class(schema.name, base64.b64encode(schema.data).decode()).FromString(
        msg.encode())


def _node(i: int, x: float = 0.0, y: float = 0.0) -> GraphChange:
    return GraphChange(event="node", t=1.0, node=i, pose=[x, y, 0.0, 0.3], a=-1, b=-1, count=0,
                       nodes=i + 1, edges=0)


def _edge(a: int, b: int, count: int = 1, event: str = "edge") -> GraphChange:
    return GraphChange(event=event, t=1.0, node=-1, pose=[0.0] * 4, a=a, b=b, count=count,
                       nodes=0, edges=0)


def test_changes_become_small_deltas_and_a_pruned_edge_is_deleted():
    m = GraphModel()
    for i in range(3):
        m.apply(_node(i, x=float(i)))
    m.apply(_edge(1, 0))
    m.apply(_edge(1, 2, count=4))
    d = _decode(m.take_delta(5_000_000_000), SceneUpdate)
    assert [e.id for e in d.entities] == ["node/0", "node/1", "node/2", "edge/0-1", "edge/1-2"]
    line = d.entities[3].lines[0]
    assert [(p.x, p.y) for p in line.points] == [(0.0, 0.0), (1.0, 0.0)]
    assert d.entities[0].frame_id == "graph" and d.entities[0].timestamp.seconds == 5
    assert m.take_delta(6_000_000_000) is None                     # nothing new
    m.apply(_edge(2, 1, count=5))                                  # counted again: one entity
    assert [e.id for e in _decode(m.take_delta(7), SceneUpdate).entities] == ["edge/1-2"]
    m.apply(_edge(0, 1, event="edge_removed"))
    d = _decode(m.take_delta(8), SceneUpdate)
    assert not d.entities and [x.id for x in d.deletions] == ["edge/0-1"]
    assert (0, 1) not in m.edges


def test_a_snapshot_holds_everything_and_deletes_what_the_memory_lost():
    m = GraphModel()
    for i in range(4):
        m.apply(_node(i, y=float(i)))
    m.apply(_edge(0, 1))
    m.apply(_edge(2, 3))
    m.take_delta(1)
    # the memory's answer: node 3 and edge 2-3 gone, node 1 visited most
    m.replace([NodeInfo(id=i, pose=[0.0, float(i), 0.0, 0.0], visits=v)
               for i, v in ((0, 1), (1, 9), (2, 0))],
              [EdgeInfo(a=0, b=1, count=3, trajectory=2), EdgeInfo(a=1, b=2, count=1,
                                                                   trajectory=0)])
    s = _decode(m.snapshot(2), SceneUpdate)
    assert [e.id for e in s.entities] == ["node/0", "node/1", "node/2", "edge/0-1", "edge/1-2"]
    assert {x.id for x in s.deletions} == {"node/3", "edge/2-3"}
    colors = {e.id: e.spheres[0].color for e in s.entities if e.spheres}
    assert colors["node/1"].r > colors["node/0"].r > colors["node/2"].r      # by visits
    assert _decode(visit_color(0, 0), Color).r == _decode(visit_color(0, 9), Color).r
    # a later snapshot re-sends every entity (a late joiner's whole graph), no deletions
    again = _decode(m.snapshot(3), SceneUpdate)
    assert len(again.entities) == 5 and not again.deletions


def test_markers_and_frames():
    m = GraphModel()
    m.apply(_node(7, x=2.0, y=1.0))
    u = _decode(marker_update("a0", goal=7, subgoal=-1, model=m, t_ns=1), SceneUpdate)
    ids = {e.id: e for e in u.entities}
    assert ids["actor/a0"].frame_id == "base_a0" and ids["actor/a0"].frame_locked
    assert ids["goal/a0"].spheres[0].pose.position.x == 2.0
    assert [d.id for d in u.deletions] == ["subgoal/a0"]
    tf = _decode(transforms((1.0, 2.0, 0.5), {"a0": [0.5, 0.0, 0.0, 1.0]}, 1), FrameTransforms)
    pairs = [(t.parent_frame_id, t.child_frame_id) for t in tf.transforms]
    assert pairs == [("map", "graph"), ("graph", "odom_a0"), ("odom_a0", "base_a0")]
    assert [t.child_frame_id for t in _decode(transforms(None, {"a0": [0.0] * 4}, 1),
                                              FrameTransforms).transforms] == ["odom_a0",
                                                                               "base_a0"]
    assert tf.transforms[0].translation.x == 1.0 and tf.transforms[2].translation.x == 0.5


def test_the_shipped_layout_is_the_generated_one():
    assert SHIPPED.read_text() == layout_json(), \
        "deploy/tools/live/foxglove_layout.json is stale: run python -m dgmem.tools.live.layout"
    doc = json.loads(SHIPPED.read_text())
    text = json.dumps(doc)
    for topic in ("/dgmem/graph/scene", "/dgmem/actor0-0/camera", "/dgmem/actor1-3/pose",
                  "/dgmem/map/image",
                  "/dgmem/training.nodes", "/dgmem/live/stats"):
        assert topic in text


def test_a_refresh_from_the_memory_sends_only_what_changed():
    m = GraphModel()
    nodes = [NodeInfo(id=i, pose=[float(i), 0.0, 0.0, 0.0], visits=1) for i in range(3)]
    edges = [EdgeInfo(a=0, b=1, count=1, trajectory=0)]
    m.replace(nodes, edges)
    m.snapshot(1)                                   # sent whole
    nodes[2] = NodeInfo(id=2, pose=[2.0, 0.0, 0.0, 0.0], visits=0)    # the most stays 1
    m.replace(nodes, edges + [EdgeInfo(a=1, b=2, count=1, trajectory=0)])
    d = _decode(m.take_delta(2), SceneUpdate)
    assert [e.id for e in d.entities] == ["node/2", "edge/1-2"] and not d.deletions
    nodes[0] = NodeInfo(id=0, pose=[0.0, 0.0, 0.0, 0.0], visits=5)    # colours are relative
    m.replace(nodes, edges)
    d = _decode(m.take_delta(3), SceneUpdate)
    assert [e.id for e in d.entities] == ["node/0", "node/1", "node/2"]
    assert [x.id for x in d.deletions] == ["edge/1-2"]
    assert m.size() == 4
