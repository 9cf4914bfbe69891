"""Faults injected for real into a stack of real processes on loopback:
the router killed by SIGKILL under a secured stack (TLS, user/password, access control,
listening on every interface), and a corrupt or foreign ``graph.db`` at the memory service's
start. (Disk full: tests/service/test_reliability.py; supervisor kill -9 and a killed
actor or memory service: tests/integration/test_stack.py and tests/unit/deploy/.)"""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from dgmem.common.config import load_config
from dgmem.common.transport import free_port, router_config
from dgmem.ops.certs import issue
from tests.integration.test_stack import _dgmem, _kill_all, _pids
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.integration


def _committed_nodes(db: Path) -> int:
    """Nodes committed to ``db``, read as ``dgmem eval`` reads a running stack's graph."""
    c = sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5)
    try:
        return int(c.execute("SELECT COUNT(*) FROM nodes").fetchone()[0])
    finally:
        c.close()


def _stats(sets: list[str]) -> dict | None:
    res = _dgmem("graph", "stats", "--timeout", "2", *sets)
    return json.loads(res.stdout.strip().splitlines()[-1]) if res.returncode == 0 else None


@pytest.mark.slow
def test_a_secure_stack_survives_its_router_killed(tmp_path: Path):
    """``dgmem up`` over mutual TLS with user/password and access control, its router on
    every interface: it trains (graph, weights to the actors, no bad messages), its graph
    answers ``dgmem graph`` (identity graph); the router is SIGKILLed, the supervisor restarts
    it, every service and the recorder reconnect (the graph answers again and keeps growing,
    the recording goes on), and nothing committed before the kill is lost."""
    certs = tmp_path / "certs"
    issue(certs, ["actor0", "actor1"], passwords=True)
    port = free_port()
    sets = ["--config", str(certs / "secure.toml"), "--set", f"transport.router=tcp/0.0.0.0:{port}",
            "--set", "learner.nsteps=128", "--set", f"transport.namespace=s{port}"]
    local = ["--config", str(certs / "secure.toml"), "--set",
             f"transport.router=tcp/127.0.0.1:{port}", "--set", f"transport.namespace=s{port}"]
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "2",
                             "--steps", "6000", "--run-dir", str(run_dir), "--record", *sets],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        before = wait_until(lambda: (s := _stats(local)) and s["nodes"] > 10 and s, 120,
                            "the secured graph answering with > 10 nodes", interval=1.0)
        wait_until(lambda: _committed_nodes(run_dir / "graph.db") >= before["nodes"] // 2,
                   30, "nodes committed to graph.db", interval=0.5)
        committed = _committed_nodes(run_dir / "graph.db")
        routers = _pids(f"dgmem.ops.router --listen tcp/0.0.0.0:{port}")
        assert len(routers) == 1, routers
        os.kill(routers[0], signal.SIGKILL)
        wait_until(lambda: (new := _pids(f"dgmem.ops.router --listen tcp/0.0.0.0:{port}"))
                   and new != routers, 60, "the router restarted", interval=0.5)
        after = wait_until(lambda: (s := _stats(local)) and s["nodes"] > before["nodes"]
                           and s, 120, "the graph answering and growing after the restart",
                           interval=1.0)
        assert after["observations"] > before["observations"]
        out, err = proc.communicate(timeout=400)
        assert proc.returncode == 0, err[-2000:]
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["restarts"] >= 1 and summary["env_steps"] >= 6000, summary
        assert summary["bad_messages"] == 0, summary
        assert summary["policy_version"] >= 2 and summary["weights_applied"] >= 1, summary
        assert (run_dir / "logs" / "router.log").read_text().count("--- start") >= 2
        for name in ("memory", "learner", "actor0", "actor1"):   # reconnected, not restarted
            assert (run_dir / "logs" / f"{name}.log").read_text().count("--- start") == 1, name
        assert _committed_nodes(run_dir / "graph.db") >= max(committed, summary["nodes"] - 2)
        assert summary["nodes"] >= after["nodes"]
        # the recorder (identity recorder: reads everything) reconnected too and kept going
        from mcap.reader import make_reader
        obs = 0
        with open(run_dir / "recording.mcap", "rb") as fh:
            for _schema, channel, _msg in make_reader(fh).iter_messages():
                obs += channel.topic == "/dgmem/obs"
        assert obs > after["observations"], (obs, after["observations"])
    finally:
        _kill_all(run_dir, proc)


# -- a corrupt or foreign graph.db ----------------------------------------------------------------

def _foreign(path: Path) -> None:
    c = sqlite3.connect(path)
    c.execute("CREATE TABLE songs (title TEXT)")
    c.execute("INSERT INTO songs VALUES ('la')")
    c.commit()
    c.close()


def _damaged(path: Path) -> None:
    """A real dgmem graph of this config's encoder (300 nodes), its pages past the header
    overwritten with noise."""
    import numpy as np

    from dgmem.models.encoders import make_encoder
    from dgmem.services.memory import DGMem, SqliteStore
    cfg = load_config().memory
    enc = make_encoder(cfg)
    mem = DGMem(cfg, enc, None, SqliteStore(path, enc.name, enc.dim, cfg.commit_interval_s))
    f = np.random.default_rng(0).standard_normal((300, enc.dim)).astype(np.float32)
    mem.bulk_load(f / np.linalg.norm(f, axis=1, keepdims=True),
                  np.column_stack([np.arange(300.0), np.zeros((300, 3))]))
    mem.close()
    data = bytearray(path.read_bytes())
    data[4096:len(data) - 100] = np.random.default_rng(1).bytes(len(data) - 4196)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage, why", [(_foreign, "foreign SQLite database"),
                                         (_damaged, "corrupt")])
def test_the_memory_service_refuses_a_damaged_graph_db_and_keeps_it(tmp_path: Path, damage,
                                                                     why: str):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    db = run_dir / "graph.db"
    damage(db)
    data = db.read_bytes()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = load_config()
    with zenoh.open(router_config(cfg.transport, endpoint)):
        r = subprocess.run([sys.executable, "-m", "dgmem.services.memory",
                            "--run-dir", str(run_dir),
                            "--connect", endpoint], capture_output=True, text=True, timeout=120,
                           cwd=ROOT)
    assert r.returncode == 2, r
    errors = [line for line in r.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and "graph.db" in errors[0], r.stderr[-2000:]
    assert re.search(why, errors[0]), errors[0]
    assert "Traceback" not in r.stderr
    assert db.read_bytes() == data, "the file is kept untouched"
    assert sorted(p.name for p in run_dir.iterdir() if p.name.startswith("graph.db")) in (
        ["graph.db"], ["graph.db", "graph.db.lock"])
