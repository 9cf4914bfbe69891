"""Node truth: the simulator's true pose of each admitted node, kept as evaluation metadata."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

from dgmem.services.memory import DGMem, SqliteStore
from tests.unit.memory.conftest import FeatureEncoder, memory_cfg, orthogonal_features

DIM = 16
FIXTURE = Path(__file__).resolve().parents[2] / "fixtures" / "v0_1_0" / "run" / "graph.db"


def _open(cfg, path) -> DGMem:
    enc = FeatureEncoder(DIM)
    c = memory_cfg(cfg)
    return DGMem(c, enc, None, SqliteStore(path, enc.name, DIM, c.commit_interval_s))


def test_truth_is_kept_for_new_nodes_only_and_survives_reopening(cfg, tmp_path):
    f = orthogonal_features(3, DIM)
    mem = _open(cfg, tmp_path / "g.db")
    r0 = mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0), truth=(5.0, 6.0, 0.0, 1.0)))
    # same place
    r1 = mem.observe(mem.check("a", f[0], (0.1, 0.0, 0.0), 0, truth=(9.0, 9.0, 0.0, 0.0)))
    r2 = mem.observe(mem.check("a", f[1], (3.0, 0.0, 0.0), 0, truth=(8.0, 6.0, 0.0, -1.0)))
    r3 = mem.observe(mem.check("a", f[2], (6.0, 0.0, 0.0), 0))  # no truth
    assert r0.new_node and not r1.new_node and r2.new_node and r3.new_node
    assert mem.node_truth(r0.node) == (5.0, 6.0, 0.0, 1.0)     # not overwritten by r1
    assert mem.node_truth(r2.node) == (8.0, 6.0, 0.0, -1.0)
    assert mem.node_truth(r3.node) is None
    # the truth never leaks into the graph's own poses
    assert tuple(mem.node_pose(r0.node)[:2]) == (0.0, 0.0)
    mem.close()
    again = _open(cfg, tmp_path / "g.db")
    assert again.nodes_truth() == {r0.node: (5.0, 6.0, 0.0, 1.0), r2.node: (8.0, 6.0, 0.0, -1.0)}
    again.close()


def test_a_graph_written_before_node_truth_opens_and_takes_truth(cfg, tmp_path):
    db = tmp_path / "old.db"
    shutil.copy(FIXTURE, db)
    with sqlite3.connect(db) as conn:
        assert not conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'node_truth'"
                                ).fetchone()
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
    enc = FeatureEncoder(int(meta["feature_dim"]))
    enc.name = meta["encoder"]
    c = memory_cfg(cfg)
    mem = DGMem(c, enc, None, SqliteStore(db, enc.name, enc.dim, c.commit_interval_s))
    n = mem.graph.n
    assert n > 0 and mem.nodes_truth() == {}
    mem.close()
    with sqlite3.connect(db) as conn:          # opening alone does not change the old file
        assert not conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'node_truth'"
                                ).fetchone()
    mem = DGMem(c, enc, None, SqliteStore(db, enc.name, enc.dim, c.commit_interval_s))
    f = orthogonal_features(1, enc.dim, seed=7)[0]
    r = mem.observe(mem.check("z", f, (500.0, 500.0, 0.0), truth=(1.0, 2.0, 0.0, 0.5)))
    assert r.new_node and r.node == n
    mem.close()
    mem = DGMem(c, enc, None, SqliteStore(db, enc.name, enc.dim, c.commit_interval_s))
    assert mem.nodes_truth() == {n: (1.0, 2.0, 0.0, 0.5)}
    mem.close()
