"""The DGMem API the learner and navigator use: localization queries, node access, HNSW."""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common.graphview import GraphView
from dgmem.services.memory.errors import UnknownNode
from dgmem.services.memory.record import Reading
from tests.unit.memory.conftest import feature_mem, orthogonal_features


def test_localize_with_and_without_a_pose_changes_nothing(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(4, 16)
    for k in range(3):
        mem.observe(mem.check("a", f[k], (2.0 * k, 0.0, 0.0), 0))
    n, edges = mem.graph.n, dict(mem.graph.edges)
    noisy = f[1] + 0.05 * orthogonal_features(5, 16)[4]
    noisy /= np.linalg.norm(noisy)
    loc = mem.localize_image(noisy, (2.1, 0.1, 0.0))
    assert loc.node == 1 and loc.distance < mem.cfg.d_locate and loc.cos > 0.99
    assert mem.localize_image(noisy, (40.0, 0.0, 0.0)).node is None     # nothing near in pose
    assert mem.localize_image(noisy).node == 1                          # visual only
    assert mem.localize_image(f[3]).node is None                        # looks like no node
    assert mem.graph.n == n and dict(mem.graph.edges) == edges and mem.actor_node("a") == 2


def test_node_access_and_graph_view(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(2, 16)
    mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0)))
    mem.observe(mem.check("a", f[1], (3.0, 1.0, 0.5), 0))
    assert isinstance(mem, GraphView)
    ids, feats = mem.node_features()
    assert ids.tolist() == [0, 1] and np.array_equal(feats, f)
    assert mem.node_pose(1).tolist() == [3.0, 1.0, 0.0, 0.5]
    assert mem.node_image(0) is None                       # added from a feature
    assert mem.edge(0, 1).count == 1 and mem.edge(1, 0) is mem.edge(0, 1)
    with pytest.raises(UnknownNode):
        mem.node_feature(2)
    st = mem.stats()
    assert st["nodes"] == 2 and st["edges"] == 1 and st["observations"] == 2
    assert st["visual_index"] == "exact"


def test_visual_search_switches_to_hnsw_beyond_the_threshold(cfg):
    mem = feature_mem(cfg, dim=32, ann_threshold=500)
    rng = np.random.default_rng(0)
    f = rng.standard_normal((2000, 32)).astype(np.float32)
    f /= np.linalg.norm(f, axis=1, keepdims=True)
    mem.bulk_load(f, np.column_stack([rng.uniform(0, 100, (2000, 2)), np.zeros((2000, 2))]))
    q = f[:200] + 0.05 * rng.standard_normal((200, 32)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    got = [mem.localize_image(x).node for x in q]
    assert mem.stats()["visual_index"] == "hnsw"
    exact = np.argmax(q @ f.T, axis=1)
    assert np.mean(np.array(got) == exact) >= 0.95
    # nodes admitted after the index was built are found too
    new = orthogonal_features(1, 32, seed=7)[0]
    mem.observe(mem.check("a", new, (500.0, 0.0, 0.0)))
    assert mem.localize_image(new).node == 2000


def test_a_node_keeps_the_view_its_actor_sent_beside_the_feature(cfg):
    """An actor sends its feature and its JPEG: the node keeps the JPEG (what ``dgmem graph
    node --out`` serves); an undecodable one is not kept and is counted; a batch does the same."""
    import cv2
    mem = feature_mem(cfg)
    f = orthogonal_features(4, 16)
    view = np.zeros((32, 48, 3), np.uint8)
    view[:, :24] = (200, 30, 30)
    ok, enc = cv2.imencode(".jpg", view)
    jpeg = enc.tobytes()
    mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0), image=jpeg))
    mem.observe(mem.check("a", f[1], (3.0, 0.0, 0.0), 0, image=b"\xff\xd8 not a jpeg"))
    assert mem.graph.images[0] == jpeg
    got = mem.node_image(0)
    assert got is not None and got.shape == (32, 48, 3)
    assert mem.node_image(1) is None and mem.counts["node_images_refused"] == 1
    out = [mem.observe(o) for o in mem.check_batch([  # type: ignore[arg-type]
        Reading("b-0", f[2], (6.0, 0.0, 0.0, 0.0), image=jpeg),
        Reading("b-1", f[3], (9.0, 0.0, 0.0, 0.0))])]
    assert [r.node for r in out] == [2, 3]                            # type: ignore[union-attr]
    assert mem.graph.images[2] == jpeg and mem.graph.images[3] is None
