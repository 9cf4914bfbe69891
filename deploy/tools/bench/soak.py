"""``dgmem bench soak``: the stack under chaos -- a random child killed every ~30 s.

``dgmem up`` runs with a few actors on its own loopback port; every ``kill_every_s`` (with
±30 % jitter, seeded) one of the supervisor's children -- router, memory, learner, recorder or
an actor -- gets SIGKILL. Before every kill the ids of the nodes committed to ``graph.db`` are
read (read-only SQLite). At the end the stack is stopped with SIGINT and the graph is checked:
it loads through the store's own full check (every edge's nodes exist, ids 0..n-1, counts
positive, every trajectory decodes and joins its edge's nodes), no node id committed before
a kill is missing (*committed nodes lost*, target 0), and visit counts are non-negative.

Reported: kills by role, the supervisor's restarts, env steps the actors reported and the
observations the memory ingested (their difference: *lost steps*, observations in flight when
a process died or sent while the router was down; dropped by design, docs/deploy.md), nodes
and edges, and whether the supervisor stopped cleanly. Network cuts are the partition test's
business (tests/integration/test_partition.py), not the soak's.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from dgmem.common.config import Config
from dgmem.common.transport import free_port

ROLES = ("router", "memory", "learner", "recorder", "actor")


def children(pid: int) -> list[int]:
    """Direct child processes of ``pid`` (Linux /proc)."""
    out: list[int] = []
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                out += [int(x) for x in f.read().split()]
    except OSError:
        pass
    return out


def role_of(pid: int) -> str | None:
    """Which part of the stack a child process is, from its command line."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return None
    for token, role in (("dgmem.ops.router", "router"), ("dgmem.services.memory", "memory"),
                        ("dgmem.services.learner", "learner"), ("recorder", "recorder"),
                        ("dgmem.services.actor", "actor"), (" actor ", "actor")):
        if token in cmd:
            return role
    return None


def committed_ids(db: Path) -> set[int]:
    """Node ids in ``graph.db`` now (read-only; empty while it does not exist yet)."""
    if not db.is_file():
        return set()
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
        try:
            return {r[0] for r in con.execute("SELECT id FROM nodes")}
        finally:
            con.close()
    except sqlite3.Error:
        return set()


def check_graph(cfg: Config, run_dir: Path) -> dict[str, object]:
    """Load the graph through the store's full consistency check."""
    from dgmem.models.encoders import make_encoder
    from dgmem.services.memory.store import SqliteStore
    enc = make_encoder(cfg.memory)
    store = SqliteStore(run_dir / "graph.db", enc.name, enc.dim, cfg.memory.commit_interval_s)
    try:
        snap = store.load()
    finally:
        store.close()
    if snap is None:
        return {"consistent": True, "nodes": 0, "edges": 0, "negative_visits": 0}
    return {"consistent": True, "nodes": int(len(snap.visits)),
            "edges": int(len(snap.edges)),
            "negative_visits": int((snap.visits < 0).sum()),
            "trajectories": int(sum(e.traj is not None for e in snap.edges))}


def soak(cfg: Config, minutes: float, actors: int = 3, kill_every_s: float = 30.0,
         seed: int = 0, run_dir: Path | None = None, log: Callable[[str], None] = print
         ) -> dict[str, object]:
    rng = random.Random(seed)
    tmp = None
    if run_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="dgmem-soak-")
        run_dir = Path(tmp.name) / "run"
    port = free_port()
    db = run_dir / "graph.db"
    proc = subprocess.Popen(
        [sys.executable, "-P", "-m", "dgmem.cli", "up", "--actors", str(actors), "--steps", "0",
         "--run-dir", str(run_dir), "--set", f"transport.router=tcp/127.0.0.1:{port}"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "DGMEM_PROGRESS": "0"}, start_new_session=True)
    kills: dict[str, int] = dict.fromkeys(ROLES, 0)
    seen: set[int] = set()
    lost_ids: set[int] = set()
    t0 = time.monotonic()
    end = t0 + 60.0 * minutes
    try:
        while not committed_ids(db):                      # the stack is up and learning
            if proc.poll() is not None or time.monotonic() > t0 + 300:
                raise RuntimeError("the stack did not start: " + (proc.stderr.read()
                                                                  if proc.stderr else ""))
            time.sleep(1.0)
        while time.monotonic() < end:
            time.sleep(min(max(0.0, end - time.monotonic()),
                           kill_every_s * rng.uniform(0.7, 1.3)))
            if proc.poll() is not None:
                break
            now = committed_ids(db)
            lost_ids |= seen - now
            seen |= now
            kids = [(p, r) for p in children(proc.pid) if (r := role_of(p)) is not None]
            if not kids or time.monotonic() >= end:
                continue
            pid, role = rng.choice(kids)
            try:
                os.kill(pid, signal.SIGKILL)
                kills[role] += 1
                log(f"soak: {time.monotonic() - t0:6.0f} s  killed {role} (pid {pid}); "
                    f"{len(now)} nodes committed")
            except ProcessLookupError:
                pass
        alive = proc.poll() is None
        now = committed_ids(db)
        lost_ids |= seen - now
        seen |= now
        if alive:
            proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(180)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            code = proc.wait()
        final = committed_ids(db)
        lost_ids |= seen - final
        summary = json.loads((run_dir / "summary.json").read_text()) \
            if (run_dir / "summary.json").is_file() else {}
        graph = check_graph(cfg, run_dir)
        steps = int(summary.get("env_steps", 0))
        obs = int(summary.get("observations", 0))
        out: dict[str, object] = {
            "minutes": minutes, "actors": actors, "kill_every_s": kill_every_s, "seed": seed,
            "kills": kills, "kills_total": sum(kills.values()),
            "restarts": summary.get("restarts"), "stack_alive_to_the_end": alive,
            "exit_code": code, "env_steps": steps, "observations_ingested": obs,
            "lost_steps": max(0, steps - obs) if obs else None,
            "committed_nodes_seen": len(seen), "committed_nodes_lost": len(lost_ids),
            **{f"graph_{k}": v for k, v in graph.items()}}
        return out
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if tmp is not None:
            tmp.cleanup()
