"""The whole stack on loopback: dgmem up with real processes, queries, a crash, garbage."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from dgmem.common import wire
from dgmem.common.config import load_config
from dgmem.common.messages import Obs
from dgmem.common.transport import client_config, free_port
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.integration


def _dgmem(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dgmem.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT)


def _pids(pattern: str) -> list[int]:
    out = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _kill_all(run_dir: Path, *procs: subprocess.Popen | None) -> None:
    """Kill what a test started and every child of its stack (they run in own sessions)."""
    for p in procs:
        if p is not None and p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    for pid in _pids(f"--run-dir {run_dir}"):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    for p in procs:
        if p is not None:
            p.wait(10)


@pytest.fixture
def stack(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sets = ["--set", f"transport.router={endpoint}", "--set", "learner.nsteps=128",
            "--set", f"transport.namespace=t{port}",
            "--set", "sim.envs_per_actor=1"]   # per-actor channels and counts below
    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "2",
                             "--steps", "2500", "--run-dir", str(run_dir), "--record", *sets],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        yield proc, run_dir, endpoint, sets, port
    finally:
        _kill_all(run_dir, proc)


def test_the_stack_trains_survives_a_crash_and_garbage(stack):
    proc, run_dir, endpoint, sets, port = stack
    # graph stats answers while the stack runs
    deadline = time.time() + 90
    stats = None
    while time.time() < deadline:
        res = _dgmem("graph", "stats", "--timeout", "2", *sets)
        if res.returncode == 0:
            stats = json.loads(res.stdout.strip().splitlines()[-1])
            if stats["nodes"] > 0:
                break
        time.sleep(1)
    assert stats is not None and stats["nodes"] > 0, "graph stats never answered"
    # a node's view comes back as the JPEG its actor sent
    view = run_dir.parent / "node0.jpg"
    res = _dgmem("graph", "node", "0", "--out", str(view), "--timeout", "5", *sets)
    assert res.returncode == 0, res.stderr
    import cv2
    import numpy as np
    img = cv2.imdecode(np.frombuffer(view.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[2] == 3 and img.shape[0] > 8
    # a publisher of garbage on the observation key
    cfg = load_config(overrides=sets[1::2])
    with zenoh.open(client_config(cfg.transport, endpoint)) as s:
        key = f"dgmem/t{port}/obs/intruder"
        for payload in (b"\x00garbage", b"\x93\x01\x02\x03", b"{}" * 10):
            s.put(key, payload)
        # well-formed observations whose images the memory refuses (an outside sender's fuzz):
        # none may reach the recording
        for seq, image, width in ((0, b"\x00garbage", 16), (1, _png_bomb_header(), 16),
                                  (2, _jpeg(16), 32)):
            s.put(key, wire.encode(Obs(actor="intruder", seq=seq, t=1.0, image=image,
                                       width=width, height=16, pose=[0.0, 0.0, 0.0, 0.0],
                                       prev_action=-1, collided=False, action=0, logp=-1.1,
                                       value=0.0, version=0, episode=0, subgoal=-1,
                                       start=seq == 0)))
    # an actor is SIGKILLed; the supervisor restarts it
    victims = _pids(f"dgmem.services.actor .*--run-dir {run_dir} .*--id actor0")
    assert victims, "actor0 not found"
    os.kill(victims[0], signal.SIGKILL)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-2000:]
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["env_steps"] >= 2500
    assert summary["nodes"] > 10 and summary["edges"] > 10
    assert summary["policy_version"] >= 2
    assert summary["weights_applied"] >= 2          # actors applied new versions
    assert summary["restarts"] >= 1
    assert summary["bad_messages"] >= 6
    for name in ("summary.json", "graph.db", "checkpoint.pt", "policy.safetensors"):
        assert (run_dir / name).is_file(), name
    with sqlite3.connect(run_dir / "graph.db") as db:
        n, with_view = db.execute("SELECT count(*), count(image) FROM nodes").fetchone()
    assert n > 10 and with_view == n                       # every node keeps its view
    for name in ("graph.png", "coverage.png", "reward.png"):
        assert (run_dir / "plots" / name).is_file(), name
    assert (run_dir / "logs" / "actor0.log").read_text().count("--- start") >= 2
    # the recording reads back with the expected channels and counts, and replays
    from mcap.reader import make_reader

    from dgmem.ops.replay import protobuf_class
    counts: dict[str, int] = {}
    schemas: dict[str, str] = {}
    with open(run_dir / "recording.mcap", "rb") as fh:
        for schema, channel, msg in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas[channel.topic] = schema.name
            if schema.name == "foxglove.CompressedImage":   # Foxglove's schema, its image
                frame = protobuf_class(schema.name, schema.data).FromString(msg.data)
                pixels = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR)
                assert frame.format == "jpeg" and pixels is not None, channel.topic
    assert not [t for t in counts if "intruder" in t]      # nothing the memory refused
    assert schemas["/dgmem/actor1/camera"] == "foxglove.CompressedImage"
    assert schemas["/dgmem/actor1/pose"] == "foxglove.PoseInFrame"
    assert counts["/dgmem/obs"] >= 2500 - 100          # every step, bar the last second's
    assert counts["/dgmem/actor1/camera"] == counts["/dgmem/actor1/pose"]
    assert counts.get("/dgmem/graph", 0) >= summary["nodes"]
    res = _dgmem("replay", str(run_dir / "recording.mcap"), "--run-dir", str(run_dir / "re"),
                 timeout=300)
    assert res.returncode == 0, res.stderr
    rebuilt = json.loads(res.stdout.strip().splitlines()[-1])
    assert abs(rebuilt["nodes"] - summary["nodes"]) <= max(2, summary["nodes"] // 20)
    # after the stack is gone, queries fail with one clear line and exit 1
    res = _dgmem("graph", "stats", "--timeout", "1", *sets)
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1


def _jpeg(side: int) -> bytes:
    import cv2
    import numpy as np
    ok, enc = cv2.imencode(".jpg", np.full((side, side, 3), 90, np.uint8))
    assert ok
    return enc.tobytes()


def _png_bomb_header() -> bytes:
    """A PNG whose header claims 30000 x 30000 pixels: refused before anything decodes it."""
    import struct
    import zlib
    ihdr = struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
            + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)))


def _committed_nodes(db: Path) -> int:
    """Nodes the memory service has committed to ``db`` (0 before the file exists)."""
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as conn:
            return int(conn.execute("SELECT COUNT(*) FROM nodes").fetchone()[0])
    except sqlite3.Error:
        return 0


def test_a_killed_memory_service_restarts_and_reopens_its_graph(tmp_path):
    port = free_port()
    sets = ["--set", f"transport.router=tcp/127.0.0.1:{port}", "--set", "learner.nsteps=128",
            "--set", f"transport.namespace=k{port}"]
    run_dir = tmp_path / "run"
    # a budget that outlasts the polling below on a loaded machine: the kill must land while
    # the run is still stepping (with 1,500 steps it once finished first: no restart to see)
    proc = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                             "--steps", "5000", "--run-dir", str(run_dir), *sets],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.time() + 90
        while time.time() < deadline:
            res = _dgmem("graph", "stats", "--timeout", "2", *sets)
            if res.returncode == 0 and json.loads(res.stdout.splitlines()[-1])["nodes"] > 5:
                break
            time.sleep(1)
        # the kill must come after a commit: the restarted service must find nodes on disk
        wait_until(lambda: _committed_nodes(run_dir / "graph.db") > 5, 60,
                   "more than 5 nodes committed to graph.db", interval=0.2)
        mem = _pids(f"dgmem.services.memory .*--run-dir {run_dir}")
        assert mem, "memory service not found"
        os.kill(mem[0], signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-2000:]
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["restarts"] >= 1 and summary["env_steps"] >= 5000
        log = (run_dir / "logs" / "memory.log").read_text()
        assert log.count("--- start") >= 2
        reloaded = int(log.rsplit("memory service up: ", 1)[1].split()[0])
        assert reloaded > 5, "the restarted memory service reopened the committed graph"
        assert summary["nodes"] >= reloaded
    finally:
        _kill_all(run_dir, proc)


def test_up_refuses_a_port_in_use_and_an_unreachable_router(tmp_path):
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = _dgmem("up", "--steps", "10", "--run-dir", str(tmp_path),
                     "--set", f"transport.router=tcp/127.0.0.1:{port}")
        assert res.returncode == 2 and "port is in use" in res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
    free = free_port()
    res = _dgmem("up", "--only", "actors", "--connect", f"tcp/127.0.0.1:{free}",
                 "--run-dir", str(tmp_path))
    assert res.returncode == 2 and "no Zenoh router reachable" in res.stderr
    res = _dgmem("up", "--only", "wizards", "--run-dir", str(tmp_path))
    assert res.returncode == 2 and "unknown role" in res.stderr


@pytest.mark.parametrize("mode", ["native", "ros2dds"])
def test_a_mixed_run_with_the_reference_robot_driver(tmp_path, mode):
    """One sim actor and one robot actor (the pybullet driver over the robot topics)."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sets = ["--set", f"transport.router={endpoint}", "--set", "learner.nsteps=64",
            "--set", f"transport.namespace=m{port}",
            "--set", "sim.envs_per_actor=1"]   # 2 tracks: one sim env, one robot
    run_dir = tmp_path / "run"
    up = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                           "--robot", "bot" if mode == "native" else "bot,mode=ros2dds",
                           "--steps", "500", "--run-dir", str(run_dir), "--record", *sets],
                          cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True)
    driver = None
    try:
        from dgmem.common.transport import router_reachable
        deadline = time.time() + 30
        while not router_reachable(endpoint, 0.2) and time.time() < deadline:
            time.sleep(0.2)
        extra = [] if mode == "native" else ["--ros2", "--bridge", "ros2dds"]
        driver = subprocess.Popen([sys.executable, "-m", "dgmem.ops.robot_sim",
                                   "--robot-key", "bot",
                                   "--connect", endpoint, *extra], cwd=ROOT,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  start_new_session=True)
        out, err = up.communicate(timeout=300)
        assert up.returncode == 0, err[-2000:]
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["env_steps"] >= 500 and summary["nodes"] > 3
        log = (run_dir / "logs" / "robot0.log").read_text()
        assert "stopped after" in log
        robot_steps = int(log.rsplit("stopped after", 1)[1].split()[0])
        # a velocity-commanded robot takes about a second an action; the sim actor is far faster
        assert robot_steps >= (5 if mode == "native" else 2), "the robot actor drove the driver"
        # the robot's steps are in the recording, and replay learns from them like any actor's
        res = _dgmem("replay", str(run_dir / "recording.mcap"), "--run-dir",
                     str(run_dir / "re"), timeout=300)
        assert res.returncode == 0, res.stderr
        rebuilt = json.loads(res.stdout.strip().splitlines()[-1])
        assert rebuilt["actors"] == 2, rebuilt            # the sim actor and the robot actor
        assert rebuilt["nodes"] > 3
        from mcap.reader import make_reader
        with open(run_dir / "recording.mcap", "rb") as fh:
            topics = {c.topic for c in make_reader(fh).get_summary().channels.values()}
        assert "/dgmem/robot0/camera" in topics and "/dgmem/robot0/pose" in topics
    finally:
        _kill_all(run_dir, up, driver)


def test_a_stack_closes_a_door_on_the_runs_clock_and_a_resumed_stack_keeps_it_closed(
        tmp_path):
    """``[[sim.changes]]`` under ``dgmem up``. A run trained in the unchanged house is resumed
    in a house whose door was shut while it was stopped (``at_step = 0``): the actor applies
    the change at its first step, once, and keeps it in its state file (a later ``at_step``
    waits for the count in the weights it applies); resumed once more, the stack
    rebuilds the changed house without applying the change again. The summary reports it."""
    changes = tmp_path / "changes.toml"
    changes.write_text('[[sim.changes]]\nat_step = 0\nkind = "close_door"\n'
                       'target = "door:0"\n')
    port = free_port()
    sets = ["--set", f"transport.router=tcp/127.0.0.1:{port}",
            "--set", "learner.nsteps=128", "--set", f"transport.namespace=h{port}",
            "--set", "sim.envs_per_actor=1"]
    run_dir = tmp_path / "run"
    procs: list[subprocess.Popen] = []
    try:
        for steps, extra in (("600", []), ("600", ["--config", str(changes), "--record"]),
                             ("300", ["--config", str(changes)])):
            proc = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                                     "--steps", steps, "--run-dir", str(run_dir), *extra,
                                     *sets],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, start_new_session=True)
            procs.append(proc)
            out, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err[-2000:]
            summary = json.loads(out.strip().splitlines()[-1])
            if not extra:
                assert "house_changes" not in summary
                first_steps = int(summary["env_steps"])
                continue
            (event,) = summary["house_changes"]
            assert (event["actor"], event["kind"], event["target"]) == (
                "actor0", "close_door", "door:0")
            # at_step 0 is due whatever the clock: applied at the resumed actor's first step,
            # before its first weights told it the run's count (so the event says 0)
            assert event["env_step"] == 0 and first_steps > 0
            if "--record" in extra:          # the recording says when and what changed
                from mcap.reader import make_reader
                with open(run_dir / "recording.mcap", "rb") as fh:
                    got = [json.loads(m.data) for _s, c, m in make_reader(fh).iter_messages()
                           if c.topic == "/dgmem/actor0/house_change"]
                assert [(g["kind"], g["target"], g["robot"]) for g in got] == [
                    ("close_door", "door:0", 0)]
        log = (run_dir / "logs" / "actor0.log").read_text()
        assert log.count("house change at step") == 1
        assert "rebuilt 1 applied before the restart" in log
        state = json.loads((run_dir / "house_changes_actor0.json").read_text())
        assert state["applied"] == [[0]]
    finally:
        _kill_all(run_dir, *procs)
