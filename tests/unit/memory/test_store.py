"""Durable storage: round trip, bounded commit delay, kill -9, and clear errors on bad files."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dgmem.services.memory import DGMem, SqliteStore
from dgmem.services.memory.errors import StoreError
from dgmem.services.memory.store import SCHEMA_VERSION
from tests.unit.memory.conftest import FeatureEncoder, memory_cfg, orthogonal_features

ROOT = Path(__file__).resolve().parents[3]
DIM = 16


def _open(cfg, path, **memory) -> DGMem:
    enc = FeatureEncoder(DIM)
    c = memory_cfg(cfg, **memory)
    return DGMem(c, enc, None, SqliteStore(path, enc.name, DIM, c.commit_interval_s))


def _build(mem: DGMem) -> None:
    """Nodes with and without images, edges with trajectories, a pruned edge, visits."""
    f = orthogonal_features(6, DIM)
    places = [(2.0 * k, 0.0, 0.0) for k in range(5)]
    for k in [0, 1, 2, 3, 4, 3, 2, 1, 0, 1]:
        mem.observe(mem.check("a", f[k], places[k], 1 if k % 2 else 0))
    mem.observe(mem.check("b", f[5], (0.0, 3.0, 0.5), None))  # a second actor's node, no edge yet
    mem.bulk_load(orthogonal_features(2, DIM, seed=3), np.array([[9.0, 9, 0, 1], [9, 11, 0, 2]]))
    mem.graph.remove_edge(0, 1)                         # as pruning does
    mem.store.delete_edge((0, 1))


def _same_graph(a: DGMem, b: DGMem) -> None:
    ga, gb = a.graph, b.graph
    assert ga.n == gb.n
    assert np.array_equal(ga.features[:ga.n], gb.features[:gb.n])
    assert np.array_equal(ga.poses[:ga.n], gb.poses[:gb.n])
    assert np.array_equal(ga.visits[:ga.n], gb.visits[:gb.n])
    assert set(ga.edges) == set(gb.edges)
    for k, e in ga.edges.items():
        o = gb.edges[k]
        assert e.count == o.count
        assert (e.traj is None) == (o.traj is None)
        if e.traj is not None:
            assert (e.traj.src, e.traj.dst) == (o.traj.src, o.traj.dst)
            for name in ("features", "actions"):
                assert np.array_equal(getattr(e.traj, name), getattr(o.traj, name))
            assert np.allclose(e.traj.poses, o.traj.poses)


def test_round_trip_keeps_nodes_edges_trajectories_and_counts(cfg, tmp_path):
    path = tmp_path / "graph.db"
    mem = _open(cfg, path)
    _build(mem)
    mem.close()
    again = _open(cfg, path)
    _same_graph(mem, again)
    assert any(e.traj is not None for e in again.graph.edges.values())
    assert (0, 1) not in again.graph.edges
    again.observe(again.check("a", orthogonal_features(7, DIM, seed=9)[6], (20.0, 0.0, 0.0), 0))
    assert again.graph.n == mem.graph.n + 1, "ids continue after reopening"
    again.close()
    third = _open(cfg, path)
    assert third.graph.n == mem.graph.n + 1
    third.close()


def test_node_images_are_stored_as_jpeg(cfg, tmp_path, encoder, scorer, mcfg):
    path = tmp_path / "img.db"
    mem = DGMem(mcfg, encoder, scorer, SqliteStore(path, encoder.name, encoder.dim))
    rng = np.random.default_rng(0)
    img = np.kron(rng.integers(0, 255, (8, 8, 3)), np.ones((8, 8, 1))).astype(np.uint8)
    res = mem.observe(mem.check("a", img, (0.0, 0.0, 0.0), score=5.0))
    assert res.new_node
    mem.close()
    back = DGMem(mcfg, encoder, scorer, SqliteStore(path, encoder.name, encoder.dim))
    got = back.node_image(res.node)
    # random colour blocks are JPEG's worst case (chroma subsampling); views fare better
    assert got.shape == img.shape and np.abs(got.astype(int) - img).mean() < 12
    assert back.graph.images[res.node][:2] == b"\xff\xd8"          # a JPEG stream
    back.close()


def test_changes_are_committed_within_the_commit_interval(cfg, tmp_path):
    path = tmp_path / "live.db"
    mem = _open(cfg, path, commit_interval_s=1.0)
    f = orthogonal_features(2, DIM)
    mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0), None))
    mem.observe(mem.check("a", f[1], (3.0, 0.0, 0.0), 0))
    t0 = time.monotonic()
    reader = sqlite3.connect(path)
    while True:
        n = reader.execute("SELECT COUNT(*) FROM nodes").fetchone()[0]
        e = reader.execute("SELECT COUNT(*) FROM edges").fetchone()[0]
        if (n, e) == (2, 1) or time.monotonic() - t0 > 3:
            break
        time.sleep(0.02)
    waited = time.monotonic() - t0
    reader.close()
    mem.close()
    assert (n, e) == (2, 1) and waited <= 1.0, f"visible after {waited:.2f} s"


def test_a_kill_9_of_the_writer_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "crash.db"
    proc = subprocess.Popen([sys.executable, "-m", "tests.unit.memory.store_writer", str(path)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    reports: list[tuple[float, int, int]] = []
    try:
        t_start = None            # from the writer's first report: start-up may be slow
        for line in proc.stdout:
            t, n, e = line.split()
            reports.append((float(t), int(n), int(e)))
            t_start = float(t) if t_start is None else t_start
            if float(t) - t_start > 3.0 and int(n) > 50:
                break
        t_kill = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    store = SqliteStore(path, "writer-test", 32)       # opens: consistent, never reset
    snap = store.load()
    store.close()
    n_db = 0 if snap is None else len(snap.features)
    n_last = reports[-1][1]
    # everything reported more than the commit bound (1 s, plus 0.1 s slack) before the
    # kill is in the database; nothing newer than the last report can be
    committed_by = [n for t, n, _ in reports if t <= t_kill - 1.0 - 0.1]
    assert committed_by, "the writer ran long enough"
    assert max(committed_by) <= n_db <= n_last, (max(committed_by), n_db, n_last)
    assert all(e.a < e.b < n_db and e.count >= 1 for e in snap.edges)
    assert n_db > 40


def _dgmem_file(cfg, path):
    mem = _open(cfg, path)
    mem.observe(mem.check("a", orthogonal_features(1, DIM)[0], (0.0, 0.0, 0.0), None))
    mem.close()


def test_a_file_that_is_not_sqlite_is_refused_and_left_alone(cfg, tmp_path):
    path = tmp_path / "junk.db"
    data = os.urandom(4096)
    path.write_bytes(data)
    with pytest.raises(StoreError, match=r"junk\.db.*not an SQLite file"):
        _open(cfg, path)
    assert path.read_bytes() == data, "never silently reset"
    empty = tmp_path / "empty.db"
    empty.touch()
    with pytest.raises(StoreError, match="empty file"):
        _open(cfg, empty)


def test_a_foreign_sqlite_database_is_refused(cfg, tmp_path):
    path = tmp_path / "other.db"
    c = sqlite3.connect(path)
    c.execute("CREATE TABLE songs (title TEXT)")
    c.commit()
    c.close()
    with pytest.raises(StoreError, match="foreign SQLite database"):
        _open(cfg, path)
    c = sqlite3.connect(path)
    assert c.execute("SELECT name FROM sqlite_master").fetchall() == [("songs",)]
    c.close()


def test_another_schema_version_or_encoder_is_refused(cfg, tmp_path):
    path = tmp_path / "g.db"
    _dgmem_file(cfg, path)
    with pytest.raises(StoreError, match=r"encoder 'test-features' \(16-d"):
        SqliteStore(path, "gradpyr", 693)
    c = sqlite3.connect(path)
    c.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    c.commit()
    c.close()
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}.*newer"):
        _open(cfg, path)


def test_a_damaged_graph_database_is_refused(cfg, tmp_path):
    path = tmp_path / "g.db"
    mem = _open(cfg, path)
    f = np.random.default_rng(0).standard_normal((300, DIM)).astype(np.float32)
    mem.bulk_load(f / np.linalg.norm(f, axis=1, keepdims=True),
                  np.column_stack([np.arange(300.0), np.zeros((300, 3))]))
    mem.close()
    data = bytearray(path.read_bytes())
    assert len(data) > 8192
    data[4096:len(data) - 100] = os.urandom(len(data) - 4196)     # keep the header page
    path.write_bytes(bytes(data))
    with pytest.raises(StoreError, match="corrupt") as exc:
        _open(cfg, path)
    assert "\n" not in str(exc.value), "one line (SQLite reports one problem a line)"


def test_failed_commits_keep_the_batch_and_a_later_commit_writes_it_all(cfg, tmp_path,
                                                                       monkeypatch):
    """Disk full injected at the SQLite layer: every change made while commits fail (nodes,
    visits, edges with and without trajectories, deletions) is written by the first commit
    that succeeds, exactly as if nothing had failed."""
    path = tmp_path / "graph.db"
    mem = _open(cfg, path, commit_interval_s=0.02)
    store = mem.store
    real = store._write
    failing = [True]

    def write(*args):
        if failing[0]:
            raise sqlite3.OperationalError("database or disk is full")
        return real(*args)
    monkeypatch.setattr(store, "_write", write)
    _build(mem)                                    # while every commit fails
    deadline = time.monotonic() + 10
    while store.stats()["commit_failures"] < 3 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert store.stats()["commit_failures"] >= 3 and store.stats()["pending_nodes"] == mem.graph.n
    with pytest.raises(StoreError, match="disk is full"):
        mem.flush()
    failing[0] = False                             # space is back
    mem.flush()
    assert store.stats()["pending_nodes"] == 0
    mem.close()
    again = _open(cfg, path)
    try:
        _same_graph(mem, again)
    finally:
        again.close()
