"""Durable graph storage: an embedded SQLite database in WAL mode.

Why SQLite: one file, transactional, in the standard library, and its WAL journal survives a
``kill -9`` of the writer: after a crash the database holds exactly the last committed
transaction. Writes are batched: the graph records each change here, and a writer thread
commits everything pending at most ``commit_interval_s / 2`` seconds later (so a change waits
well under ``commit_interval_s`` <= 1 s). A crash loses at most that last uncommitted batch,
and since every batch is one transaction the database is always a consistent prefix of the
graph's history (nodes are written before the edges that name them, in the same or an
earlier transaction).

Schema (version 1, ``PRAGMA user_version``; the file is marked ``PRAGMA application_id`` =
0x44474D31, "DGM1"):

    meta(key TEXT PRIMARY KEY, value TEXT)           schema, encoder, feature_dim, created
    nodes(id INTEGER PRIMARY KEY, x, y, z, yaw REAL, visits INTEGER, feature BLOB f32,
          image BLOB jpeg NULL, created REAL)
    edges(a INTEGER, b INTEGER, count INTEGER, traj BLOB msgpack NULL, PRIMARY KEY (a, b))
    node_truth(id INTEGER PRIMARY KEY, x, y, z, yaw REAL)   optional, simulation only

``node_truth`` holds the simulator's true pose of a node when it was admitted: evaluation
metadata, so that a graph built at any odometry noise can be scored against the map. Nothing
that learns or navigates reads it. It is an additive table within schema version 1: graphs
written before it existed have none and still open (the table is created with the first
truth row, never by opening), and a graph from a real robot simply has no rows.

Opening never resets: a file that is not SQLite, another application's database, another
schema version, another encoder, or one failing SQLite's quick_check raises
:class:`StoreError` naming the file and the reason.
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Protocol

import msgpack
import numpy as np

from dgmem.services.memory.errors import StoreError
from dgmem.services.memory.graph import Edge, Graph, Trajectory

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
APPLICATION_ID = 0x44474D31        # "DGM1"
SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE nodes (
    id INTEGER PRIMARY KEY, x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
    yaw REAL NOT NULL, visits INTEGER NOT NULL, feature BLOB NOT NULL, image BLOB,
    created REAL NOT NULL);
CREATE TABLE edges (
    a INTEGER NOT NULL REFERENCES nodes(id), b INTEGER NOT NULL REFERENCES nodes(id),
    count INTEGER NOT NULL, traj BLOB, PRIMARY KEY (a, b), CHECK (a < b));
"""

_TRUTH_SCHEMA = """
CREATE TABLE IF NOT EXISTS node_truth (
    id INTEGER PRIMARY KEY REFERENCES nodes(id), x REAL NOT NULL, y REAL NOT NULL,
    z REAL NOT NULL, yaw REAL NOT NULL);
"""


@dataclass
class GraphSnapshot:
    """Everything a store holds, ready to load into a :class:`Graph`."""

    features: np.ndarray
    poses: np.ndarray
    visits: np.ndarray
    images: list[bytes | None]
    edges: list[Edge]
    truth: dict[int, tuple[float, float, float, float]] = field(default_factory=dict)


class GraphStore(Protocol):
    """Where the graph's changes go; :class:`NullStore` (memory only) or :class:`SqliteStore`."""

    def load(self) -> GraphSnapshot | None:
        """The stored graph, or None for a new store."""
        ...

    def add_node(self, graph: Graph, i: int) -> None: ...

    def add_truth(self, i: int, truth: tuple[float, float, float, float]) -> None:
        """Node ``i``'s true pose (evaluation metadata; see the module docstring)."""
        ...

    def set_visits(self, graph: Graph, i: int) -> None: ...

    def put_edge(self, edge: Edge, traj_changed: bool) -> None: ...

    def delete_edge(self, key: tuple[int, int]) -> None: ...

    def flush(self) -> None:
        """Commit everything recorded so far, now."""
        ...

    def stats(self) -> dict[str, int]:
        """Commits, failed commits and what waits to be committed (``stats.store``)."""
        ...

    def close(self) -> None: ...


class NullStore:
    """Keeps nothing: a graph that lives only in memory (tests, benchmarks)."""

    def load(self) -> GraphSnapshot | None:
        return None

    def add_node(self, graph: Graph, i: int) -> None:
        pass

    def add_truth(self, i: int, truth: tuple[float, float, float, float]) -> None:
        pass

    def set_visits(self, graph: Graph, i: int) -> None:
        pass

    def put_edge(self, edge: Edge, traj_changed: bool) -> None:
        pass

    def delete_edge(self, key: tuple[int, int]) -> None:
        pass

    def flush(self) -> None:
        pass

    def stats(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass


RETRY_MAX_S = 5.0
"""A failing commit (disk full, I/O error) is retried with a doubling wait up to this."""


def _retryable(exc: BaseException) -> bool:
    """A commit failure that may go away (disk full, I/O error, locked): keep the batch and
    retry. Anything else (a constraint violated: a bug) stops the writer."""
    return isinstance(exc, (sqlite3.OperationalError, OSError))


def encode_trajectory(t: Trajectory) -> bytes:
    return msgpack.packb({"v": 1, "src": t.src, "dst": t.dst, "T": t.length,
                          "D": int(t.features.shape[1]),
                          "f": np.ascontiguousarray(t.features, np.float32).tobytes(),
                          "a": np.ascontiguousarray(t.actions, np.int8).tobytes(),
                          "p": np.ascontiguousarray(t.poses, np.float32).tobytes()})


def decode_trajectory(blob: bytes) -> Trajectory:
    d = msgpack.unpackb(blob)
    T, D = int(d["T"]), int(d["D"])
    return Trajectory(int(d["src"]), int(d["dst"]),
                      np.frombuffer(d["f"], np.float32).reshape(T + 1, D).copy(),
                      np.frombuffer(d["a"], np.int8).reshape(T).copy(),
                      np.frombuffer(d["p"], np.float32).reshape(T + 1, 4).copy())


def _check_header(path: Path) -> None:
    """Reject a file that is not an SQLite database of ours before SQLite touches it."""
    with open(path, "rb") as fh:
        head = fh.read(100)
    if len(head) == 0:
        raise StoreError(f"graph database {str(path)!r} is an empty file, not a dgmem graph "
                         f"(remove it to start a new graph)")
    if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
        raise StoreError(f"graph database {str(path)!r} is not an SQLite file (corrupt or "
                         f"foreign; first bytes {head[:16]!r}); refusing to overwrite it")
    app = int.from_bytes(head[68:72], "big")
    if app != APPLICATION_ID:
        raise StoreError(f"graph database {str(path)!r} is a foreign SQLite database "
                         f"(application_id {app:#x}, a dgmem graph has {APPLICATION_ID:#x})")


class WriterLock:
    """The one writer of a graph database: an exclusive ``flock`` on ``graph.db.lock`` beside it,
    held for the writer's life. The memory service takes it; readers (``dgmem eval``, plots,
    replay into another run) open the database without it, as SQLite's WAL allows. The kernel
    releases it when the holder dies, even by ``kill -9``, so a restarted service finds it
    free; a second live writer gets :class:`StoreError` naming the holder's pid."""

    def __init__(self, db_path: str | Path) -> None:
        import fcntl
        self.path = Path(f"{db_path}.lock")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # a file object, so that a holder dropped without release() (an exception mid-way)
        # closes it, and with it the lock, when it is collected
        fh = open(self.path, "a+b")  # noqa: SIM115 - held for the writer's life
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read(32).decode(errors="replace").strip() or "?"
            fh.close()
            raise StoreError(f"graph database {str(db_path)!r} is in use by another memory "
                             f"service (pid {holder}); stop it, or use another --run-dir") \
                from None
        fh.truncate(0)
        fh.write(f"{os.getpid()}\n".encode())
        fh.flush()
        self._fh: IO[bytes] | None = fh

    def release(self) -> None:
        if self._fh is not None:
            self._fh.close()             # closing the file drops the flock
            self._fh = None


class SqliteStore:
    """The graph in one SQLite file, written by a background thread in batched transactions."""

    def __init__(self, path: str | Path, encoder: str, dim: int,
                 commit_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.encoder, self.dim = encoder, dim
        self.period = max(0.01, commit_interval_s / 2)
        self.commits = 0
        self._pending_nodes: list[tuple] = []
        self._pending_truth: list[tuple] = []
        self._pending_visits: dict[int, int] = {}
        self._pending_edges: dict[tuple[int, int], list | None] = {}
        self._lock = threading.Lock()        # guards the pending batch
        self._db_lock = threading.Lock()     # guards the connection
        self._error: BaseException | None = None
        self.failures = 0                    # failed commits (retried; the batch is kept)
        self.last_error = ""
        self._failing_since = 0.0
        if not self.path.exists():
            self._create()
        self.conn = self._open()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"dgmem-store:{self.path.name}",
                                        daemon=True)
        self._thread.start()

    # -- opening ------------------------------------------------------------------------
    def _create(self) -> None:
        """Build the empty schema beside the target and rename it in: no half-made graph."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".creating")
        for p in (tmp, Path(f"{tmp}-wal"), Path(f"{tmp}-shm")):
            p.unlink(missing_ok=True)
        conn = sqlite3.connect(tmp)
        try:
            conn.executescript(_SCHEMA + _TRUTH_SCHEMA)
            conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            conn.executemany("INSERT INTO meta VALUES (?, ?)", [
                ("schema_version", str(SCHEMA_VERSION)), ("encoder", self.encoder),
                ("feature_dim", str(self.dim)), ("created", repr(time.time()))])
            conn.commit()
            conn.execute("PRAGMA journal_mode = WAL")
        finally:
            conn.close()
        os.replace(tmp, self.path)

    def _open(self) -> sqlite3.Connection:
        p = str(self.path)
        _check_header(self.path)
        try:
            conn = sqlite3.connect(p, check_same_thread=False, isolation_level=None)
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version != SCHEMA_VERSION:
                conn.close()
                newer = "a newer" if version > SCHEMA_VERSION else "an older"
                raise StoreError(f"graph database {p!r} has schema version {version}, written "
                                 f"by {newer} dgmem; this one reads version {SCHEMA_VERSION}")
            check = conn.execute("PRAGMA quick_check").fetchone()[0]
            if check != "ok":
                conn.close()
                # SQLite lists one problem a line: the error stays one line (the first two)
                found = [line.strip() for line in str(check).splitlines() if line.strip()]
                more = f"; {len(found) - 2} more" if len(found) > 2 else ""
                raise StoreError(f"graph database {p!r} is corrupt (quick_check: "
                                 f"{'; '.join(found[:2])}{more})")
            meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA synchronous = FULL")
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"graph database {p!r} is corrupt or unreadable: {exc}") from None
        if meta.get("encoder") != self.encoder or meta.get("feature_dim") != str(self.dim):
            conn.close()
            raise StoreError(f"graph database {p!r} was built with encoder "
                             f"{meta.get('encoder')!r} ({meta.get('feature_dim')}-d features); "
                             f"the configured encoder is {self.encoder!r} ({self.dim}-d)")
        return conn

    def load(self) -> GraphSnapshot | None:
        """Read and check the whole graph; None when it has no node yet."""
        p = str(self.path)
        try:
            with self._db_lock:
                rows = self.conn.execute("SELECT id, x, y, z, yaw, visits, feature, image "
                                         "FROM nodes ORDER BY id").fetchall()
                erows = self.conn.execute("SELECT a, b, count, traj FROM edges").fetchall()
                trows = self.conn.execute("SELECT id, x, y, z, yaw FROM node_truth").fetchall() \
                    if self._has_truth_table() else []
        except sqlite3.DatabaseError as exc:
            raise StoreError(f"graph database {p!r} is corrupt or unreadable: {exc}") from None
        if not rows:
            return None
        n = len(rows)
        if rows[-1][0] != n - 1:
            raise StoreError(f"graph database {p!r} is inconsistent: node ids are not 0..{n - 1}")
        feats = np.empty((n, self.dim), np.float32)
        poses = np.empty((n, 4), np.float64)
        visits = np.empty(n, np.int64)
        images = []
        for k, (_, x, y, z, yaw, v, f, img) in enumerate(rows):
            if len(f) != 4 * self.dim:
                raise StoreError(f"graph database {p!r}: node {k} has a {len(f)}-byte feature, "
                                 f"expected {4 * self.dim}")
            feats[k] = np.frombuffer(f, np.float32)
            poses[k] = (x, y, z, yaw)
            visits[k] = v
            images.append(img)
        edges = []
        for a, b, count, blob in erows:
            if not (0 <= a < b < n) or count < 1:
                raise StoreError(f"graph database {p!r}: invalid edge ({a}, {b}) count {count}")
            traj = None
            if blob is not None:
                try:
                    traj = decode_trajectory(blob)
                except Exception as exc:  # noqa: BLE001 - any decode failure means corrupt
                    raise StoreError(f"graph database {p!r}: edge ({a}, {b}) has an undecodable "
                                     f"trajectory ({exc})") from None
                if {traj.src, traj.dst} != {a, b} or traj.features.shape[1] != self.dim:
                    raise StoreError(f"graph database {p!r}: edge ({a}, {b}) holds a trajectory "
                                     f"of ({traj.src}, {traj.dst})")
            edges.append(Edge(a, b, count, traj))
        truth = {int(i): (float(x), float(y), float(z), float(yaw))
                 for i, x, y, z, yaw in trows if 0 <= i < n}
        return GraphSnapshot(feats, poses, visits, images, edges, truth)

    def _has_truth_table(self) -> bool:
        return self.conn.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND "
                                 "name = 'node_truth'").fetchone() is not None

    # -- recording (called by the graph's owner thread) ---------------------------------
    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise StoreError(f"writing graph database {str(self.path)!r} failed: "
                             f"{self._error}") from self._error

    def add_node(self, graph: Graph, i: int) -> None:
        self._raise_if_failed()
        x, y, z, yaw = (float(v) for v in graph.poses[i])
        row = (i, x, y, z, yaw, int(graph.visits[i]), graph.features[i].tobytes(),
               graph.images[i], time.time())
        with self._lock:
            self._pending_nodes.append(row)

    def add_truth(self, i: int, truth: tuple[float, float, float, float]) -> None:
        self._raise_if_failed()
        row = (int(i), *(float(v) for v in truth))
        with self._lock:
            self._pending_truth.append(row)

    def set_visits(self, graph: Graph, i: int) -> None:
        with self._lock:
            self._pending_visits[i] = int(graph.visits[i])

    def put_edge(self, edge: Edge, traj_changed: bool) -> None:
        self._raise_if_failed()
        with self._lock:
            prev = self._pending_edges.get(edge.key, ())
            # deleted earlier in this batch, or its trajectory already changed: write it all
            if prev is None or (prev and prev[2]):
                traj_changed = True
            self._pending_edges[edge.key] = [edge.count, edge.traj, traj_changed]

    def delete_edge(self, key: tuple[int, int]) -> None:
        with self._lock:
            self._pending_edges[key] = None

    # -- committing (writer thread, or flush()) -----------------------------------------
    def _take(self) -> tuple[list, dict, dict, list]:
        with self._lock:
            batch = (self._pending_nodes, self._pending_visits, self._pending_edges,
                     self._pending_truth)
            self._pending_nodes, self._pending_visits, self._pending_edges = [], {}, {}
            self._pending_truth = []
        return batch

    def _put_back(self, batch: tuple[list, dict, dict, list]) -> None:
        """A batch whose commit failed goes back in front of what was recorded since, so the
        next commit writes both; a newer change of the same row wins."""
        nodes, visits, edges, truth = batch
        with self._lock:
            self._pending_nodes = nodes + self._pending_nodes
            self._pending_truth = truth + self._pending_truth
            self._pending_visits = {**visits, **self._pending_visits}
            merged = dict(edges)
            for key, st in self._pending_edges.items():
                old = merged.get(key, ())
                if st is not None and (old is None or (old and old[2])):
                    st = [st[0], st[1], True]       # the failed batch's trajectory is unwritten
                merged[key] = st
            self._pending_edges = merged

    def _commit_pending(self) -> None:
        batch = self._take()
        nodes, visits, edges, truth = batch
        if not (nodes or visits or edges or truth):
            return
        try:
            self._write(nodes, visits, edges, truth)
        except BaseException:
            self._put_back(batch)            # never dropped before it is committed
            raise
        self.commits += 1
        if self.failures and self._failing_since:
            log.warning("graph database %s: committing again after %d failed commit(s); "
                        "nothing was lost", self.path, self.failures)
            self._failing_since = 0.0

    def _write(self, nodes: list, visits: dict, edges: dict, truth: list) -> None:
        with self._db_lock:
            c = self.conn
            c.execute("BEGIN IMMEDIATE")
            try:
                c.executemany("INSERT INTO nodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", nodes)
                if truth:                   # a graph written before node_truth existed
                    c.execute(_TRUTH_SCHEMA)
                    c.executemany("INSERT OR REPLACE INTO node_truth VALUES (?, ?, ?, ?, ?)",
                                  truth)
                c.executemany("UPDATE nodes SET visits = ? WHERE id = ?",
                              [(v, i) for i, v in visits.items()])
                for (a, b), st in edges.items():
                    if st is None:
                        c.execute("DELETE FROM edges WHERE a = ? AND b = ?", (a, b))
                    elif st[2]:
                        blob = None if st[1] is None else encode_trajectory(st[1])
                        c.execute("INSERT INTO edges VALUES (?, ?, ?, ?) ON CONFLICT (a, b) DO "
                                  "UPDATE SET count = excluded.count, traj = excluded.traj",
                                  (a, b, st[0], blob))
                    else:
                        c.execute("INSERT INTO edges (a, b, count) VALUES (?, ?, ?) ON CONFLICT "
                                  "(a, b) DO UPDATE SET count = excluded.count", (a, b, st[0]))
                c.execute("COMMIT")
            except BaseException:
                try:                        # SQLite may have rolled back already (disk full)
                    if c.in_transaction:
                        c.execute("ROLLBACK")
                except sqlite3.Error:
                    pass
                raise

    def _failed(self, exc: BaseException) -> None:
        """Count and report one failed commit (the first of a run of failures, then every
        minute); the batch is already back in the pending one."""
        self.failures += 1
        self.last_error = f"{type(exc).__name__}: {exc}"[:400]
        now = time.monotonic()
        if not self._failing_since or now - self._failing_since >= 60.0:
            pending = self.stats()
            log.error("graph database %s: commit failed (%s); keeping %d node(s) and %d edge "
                      "change(s) pending and retrying (failures so far: %d). The graph is "
                      "served from memory meanwhile; free space under the run directory.",
                      self.path, self.last_error, pending["pending_nodes"],
                      pending["pending_edges"], self.failures)
            self._failing_since = now

    def _run(self) -> None:
        wait = self.period
        while not self._stop.is_set():
            self._wake.wait(wait)
            self._wake.clear()
            try:
                self._commit_pending()
                wait = self.period
            except Exception as exc:  # noqa: BLE001 - surfaced in stats, or to the owner
                if not _retryable(exc):
                    log.error("graph database %s: commit failed: %s", self.path, exc)
                    self._error = exc
                    return
                self._failed(exc)
                wait = min(RETRY_MAX_S, max(self.period, wait * 2))

    def stats(self) -> dict[str, int]:
        with self._lock:
            return {"commits": self.commits, "commit_failures": self.failures,
                    "pending_nodes": len(self._pending_nodes),
                    "pending_edges": len(self._pending_edges),
                    "pending_visits": len(self._pending_visits)}

    def flush(self) -> None:
        """Commit now; :class:`StoreError` when that fails (the batch stays pending and the
        writer keeps retrying)."""
        self._raise_if_failed()
        try:
            self._commit_pending()
        except Exception as exc:
            if not _retryable(exc):
                raise
            self._failed(exc)
            raise StoreError(f"writing graph database {str(self.path)!r} failed: "
                             f"{self.last_error}; the changes stay pending") from None

    def close(self) -> None:
        """Stop the writer and commit what is pending; :class:`StoreError` (after closing)
        when that last commit fails, naming what was not written."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.set()
        self._thread.join()
        try:
            if self._error is None:
                try:
                    self._commit_pending()
                except Exception as exc:
                    if not _retryable(exc):
                        raise
                    self._failed(exc)
                    st = self.stats()
                    raise StoreError(f"graph database {str(self.path)!r}: the last "
                                     f"{st['pending_nodes']} node(s) and {st['pending_edges']} "
                                     f"edge change(s) could not be committed at close "
                                     f"({self.last_error}); everything committed before is "
                                     f"intact") from None
        finally:
            with self._db_lock:
                self.conn.close()
