"""The recorder as a real process on loopback, then replay of what it wrote.

A router of the test's own on a free port, ``python -m dgmem.ops.recorder`` as a subprocess, a
known number of ``obs`` (real JPEGs from the simulator), ``goal``, ``graph`` and ``metrics``
messages plus one garbage payload; SIGINT; then the MCAP file is read back with the mcap
reader (channels, schema names, exact counts) and replayed into a graph that must match
feeding the same observations to a DGMem directly. Every process and session is cleaned up
in ``finally``.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from dgmem.common import heartbeat, keys, wire
from dgmem.common.config import Config, load_config
from dgmem.common.errors import InvalidInput
from dgmem.common.messages import Goal, GraphChange, Metrics, Obs
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.common.transport import free_port, open_client, reliable_publisher, router_config
from dgmem.models.encoders import make_encoder
from dgmem.ops.recorder import SCENE_CHANGES_TOPIC, SCENE_TOPIC, McapRecorder
from dgmem.ops.replay import InvalidRecording, protobuf_class, replay
from dgmem.services.actor.sim.world import make_robot
from dgmem.services.memory.dgmem import DGMem
from dgmem.services.memory.scorers import make_scorer
from tests.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]
NS = "rectest"
STEPS = 40            # observations per actor
N_GOALS, N_GRAPH, N_METRICS = 3, 4, 5


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


def _walk(cfg: Config, seed: int) -> list[dict]:
    """One actor's steps in the simulator: mostly ahead, some turns (a few nodes' worth)."""
    rng = np.random.default_rng(seed)
    robot = make_robot(cfg.sim)
    obs, prev, out = robot.observe(), -1, []
    for seq in range(STEPS):
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(obs.image, cv2.COLOR_RGB2BGR))
        assert ok
        a = int(rng.choice([MOVE_AHEAD, MOVE_AHEAD, MOVE_AHEAD, TURN_LEFT, TURN_RIGHT]))
        p = obs.pose
        out.append({"seq": seq, "image": jpg.tobytes(), "rgb": obs.image,
                    "pose": [p.x, p.y, p.z, p.yaw], "prev_action": prev, "action": a})
        obs, prev = robot.act(a).observation, a
    return out


def _obs_message(actor: str, s: dict, feature: np.ndarray | None) -> bytes:
    return wire.encode(Obs(actor=actor, seq=s["seq"], t=time.time(), image=s["image"],
                           width=64, height=64, pose=s["pose"], prev_action=s["prev_action"],
                           collided=False, action=s["action"], logp=-1.1, value=0.0, version=0,
                           episode=0, subgoal=-1, start=s["seq"] == 0, feature=feature))


class _Lines:
    """A subprocess's stdout lines, read by a thread so the test can wait with a timeout."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue[str] = queue.Queue()
        self.lines: list[str] = []
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            self.q.put(line.rstrip("\n"))

    def wait_for(self, prefix: str, timeout: float) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            self.lines.append(line)
            if line.startswith(prefix):
                return line
        raise AssertionError(f"no line starting {prefix!r} within {timeout}s: {self.lines}")


def _start_recorder(out: Path, endpoint: str, log: Path,
                    beat: Path | None = None) -> subprocess.Popen:
    env = None if beat is None else {**os.environ, heartbeat.ENV: str(beat)}
    return subprocess.Popen(
        [sys.executable, "-m", "dgmem.ops.recorder", "--out", str(out), "--namespace", NS,
         "--connect", endpoint], cwd=ROOT, stdout=subprocess.PIPE, stderr=log.open("w"),
        text=True, env=env)


def _taken(beat: Path) -> float:
    """Messages the recorder took so far (its heartbeat's counter), -1 before its first."""
    got = heartbeat.read(beat)
    return -1.0 if got is None else float(got[1].get("messages", -1.0))


def _stop(proc: subprocess.Popen, sig: int) -> int:
    proc.send_signal(sig)
    return proc.wait(timeout=20)


def _wait_matching(pubs: list[zenoh.Publisher], timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not all(p.matching_status.matching for p in pubs):
        assert time.monotonic() < end, "the recorder's subscription never reached the publisher"
        time.sleep(0.02)


def test_recorder_writes_foxglove_mcap_and_replay_rebuilds_the_graph(cfg, tmp_path):
    walks = {"a0": _walk(cfg, 0), "a1": _walk(cfg, 1)}
    enc = make_encoder(cfg.memory)
    # a1 computes its features on the actor, as the real actor does; a0 sends images only
    feats = {"a0": [None] * STEPS,
             "a1": [f.astype(np.float32) for f in enc.encode([s["rgb"] for s in walks["a1"]])]}
    out, port = tmp_path / "rec.mcap", free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = None
    with zenoh.open(router_config(cfg.transport, endpoint)):
        try:
            beat = tmp_path / "recorder.beat"
            proc = _start_recorder(out, endpoint, tmp_path / "recorder.log", beat)
            lines = _Lines(proc)
            lines.wait_for("recording ", 30)
            with open_client(cfg.transport, endpoint) as session:
                obs_pubs = {a: reliable_publisher(session, keys.obs(NS, a)) for a in walks}
                goal_pubs = {a: reliable_publisher(session, keys.goal(NS, a)) for a in walks}
                graph_pub = reliable_publisher(session, keys.graph_changes(NS))
                met_pubs = [reliable_publisher(session, keys.metrics(NS, "actor", "a0")),
                            reliable_publisher(session, keys.metrics(NS, "memory", "main"))]
                _wait_matching([*obs_pubs.values(), *goal_pubs.values(), graph_pub, *met_pubs])
                order = []
                for i in range(STEPS):                      # the two actors interleaved
                    for a in walks:
                        obs_pubs[a].put(_obs_message(a, walks[a][i], feats[a][i]))
                        order.append((a, i))
                    if i == 5:
                        obs_pubs["a0"].put(b"\x93not a dgmem message")
                for i in range(N_GOALS):
                    a = "a0" if i % 2 == 0 else "a1"
                    goal_pubs[a].put(wire.encode(Goal(actor=a, episode=i + 1, goal=i,
                                                      subgoal=i, feature=np.ones(enc.dim))))
                for i in range(N_GRAPH):
                    graph_pub.put(wire.encode(GraphChange(
                        event="node", t=time.time(), node=i, pose=[float(i), 0.0, 0.0, 0.0],
                        a=-1, b=-1, count=0, nodes=i + 1, edges=0)))
                for i in range(N_METRICS):
                    m = met_pubs[i % 2]
                    role, ident = ("actor", "a0") if i % 2 == 0 else ("memory", "main")
                    m.put(wire.encode(Metrics(role=role, id=ident, t=time.time(),
                                              values={"steps": float(i)})))
                sent = 2 * STEPS + 1 + N_GOALS + N_GRAPH + N_METRICS
                wait_until(lambda: _taken(beat) >= sent, 30, f"the recorder taking {sent}")
            assert _stop(proc, signal.SIGINT) == 0, (tmp_path / "recorder.log").read_text()
            summary = lines.wait_for("recorded ", 5)
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert "dropped 1 (malformed=1)" in summary, summary

    # -- the file, as any MCAP reader sees it ------------------------------------------
    with out.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        s = reader.get_summary()
        assert s is not None and s.statistics is not None
        chans = {c.topic: c for c in s.channels.values()}
        schema_of = {t: s.schemas[c.schema_id].name for t, c in chans.items()}
        expected = {"/dgmem/obs": ("dgmem.Observation", 2 * STEPS),
                    "/dgmem/a0/camera": ("foxglove.CompressedImage", STEPS),
                    "/dgmem/a1/camera": ("foxglove.CompressedImage", STEPS),
                    "/dgmem/a0/pose": ("foxglove.PoseInFrame", STEPS),
                    "/dgmem/a1/pose": ("foxglove.PoseInFrame", STEPS),
                    "/tf": ("foxglove.FrameTransforms", 2 * STEPS),
                    "/dgmem/a0/goal": ("dgmem.Goal", 2), "/dgmem/a1/goal": ("dgmem.Goal", 1),
                    "/dgmem/actors/scene": ("foxglove.SceneUpdate", N_GOALS),
                    "/dgmem/graph": ("dgmem.GraphChange", N_GRAPH),
                    "/dgmem/metrics/actor/a0": ("dgmem.Metrics", 3),
                    "/dgmem/metrics/memory/main": ("dgmem.Metrics", 2)}
        # the graph scene: a snapshot at the first change, maybe changes, the whole graph last
        assert schema_of.pop(SCENE_TOPIC) == "foxglove.SceneUpdate"
        assert schema_of.pop(SCENE_CHANGES_TOPIC, "foxglove.SceneUpdate") == \
            "foxglove.SceneUpdate"
        assert schema_of == {t: name for t, (name, _) in expected.items()}
        for t, c in chans.items():       # Foxglove's types by foxglove-sdk, dgmem's in JSON
            typed = s.schemas[c.schema_id].name.startswith("foxglove.")
            assert (c.message_encoding, s.schemas[c.schema_id].encoding) == (
                ("protobuf", "protobuf") if typed else ("json", "jsonschema")), t
        counted: dict[str, int] = {}
        recorded_order, first_images, a0_pose, scenes = [], {}, [], []
        classes = {sid: protobuf_class(sc.name, sc.data) for sid, sc in s.schemas.items()
                   if sc.encoding == "protobuf"}
        for sc, ch, msg in reader.iter_messages(log_time_order=False):
            counted[ch.topic] = counted.get(ch.topic, 0) + 1
            data = (classes[sc.id].FromString(msg.data) if sc.id in classes
                    else json.loads(msg.data))
            if ch.topic == SCENE_TOPIC:
                scenes.append(data)
            elif ch.topic == "/dgmem/obs":
                recorded_order.append((data["actor"], data["seq"]))
                assert "image" not in data and data["image_format"] == "jpeg"
            elif ch.topic.endswith("/camera") and msg.sequence == 0:
                first_images[ch.topic] = data
            elif ch.topic == "/dgmem/a0/pose":
                a0_pose.append(data)
            elif ch.topic.endswith("/goal"):
                assert "feature" not in data
            assert msg.publish_time > 0 and msg.log_time > 0
        n_scenes = counted.pop(SCENE_TOPIC) + counted.pop(SCENE_CHANGES_TOPIC, 0)
        assert counted == {t: n for t, (_, n) in expected.items()}
        assert s.statistics.message_count == sum(n for _, n in expected.values()) + n_scenes
    assert recorded_order == order
    assert n_scenes >= 2 and [e.id for e in scenes[-1].entities] == [
        f"node/{i}" for i in range(N_GRAPH)]            # the last scene: the whole graph
    cam = first_images["/dgmem/a0/camera"]
    assert cam.format == "jpeg" and cam.frame_id == "camera_a0"
    assert cam.data == walks["a0"][0]["image"]
    assert len(a0_pose) == STEPS
    for d, st in zip(a0_pose, walks["a0"]):
        assert d.frame_id == "odom_a0"
        yaw = st["pose"][3]
        q = d.pose.orientation
        assert (q.x, q.y) == (0.0, 0.0)
        assert math.isclose(q.z, math.sin(yaw / 2), abs_tol=1e-12)
        assert math.isclose(q.w, math.cos(yaw / 2), abs_tol=1e-12)
        assert [getattr(d.pose.position, k) for k in "xyz"] == st["pose"][:3]

    # -- replay against a direct feed of the same observations -------------------------
    stats = replay(out, cfg, tmp_path / "replay")
    direct = DGMem(cfg.memory, enc, make_scorer(cfg.memory))
    for a, i in order:
        st, f = walks[a][i], feats[a][i]
        prev = None if st["prev_action"] < 0 else st["prev_action"]
        if f is None:
            direct.observe(direct.check(a, st["image"], st["pose"], prev))
        else:       # as the memory service scores an actor-computed feature
            direct.observe(direct.check(a, f, st["pose"], prev,
                           score=float(direct.scorer.score([st["rgb"]])[0])))
    want = direct.stats()
    assert want["nodes"] > 2, want
    assert (stats["nodes"], stats["edges"]) == (want["nodes"], want["edges"])
    assert stats["observations"] == 2 * STEPS and stats["rejected"] == {}
    assert stats["actors"] == 2 and stats["restarts"] == 0 and stats["gaps"] == 0
    assert (tmp_path / "replay" / "graph.db").exists()
    with pytest.raises(InvalidInput, match="already exists"):
        replay(out, cfg, tmp_path / "replay")    # never adds to an existing graph


def test_recorder_stops_on_sigterm_with_a_complete_empty_file(cfg, tmp_path):
    out, endpoint = tmp_path / "empty.mcap", f"tcp/127.0.0.1:{free_port()}"
    out.write_bytes(b"an earlier recording")      # a restarted recorder keeps it aside
    proc = None
    with zenoh.open(router_config(cfg.transport, endpoint)):
        try:
            proc = _start_recorder(out, endpoint, tmp_path / "recorder.log")
            lines = _Lines(proc)
            lines.wait_for("recording ", 30)
            assert _stop(proc, signal.SIGTERM) == 0, (tmp_path / "recorder.log").read_text()
            assert lines.wait_for("recorded ", 5).startswith("recorded 0 messages")
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert (tmp_path / "empty.1.mcap").read_bytes() == b"an earlier recording"
    stats = replay(out, cfg, tmp_path / "replay")
    assert (stats["nodes"], stats["edges"], stats["observations"]) == (0, 0, 0)


def test_recorder_exits_2_when_no_router_answers(tmp_path):
    r = subprocess.run([sys.executable, "-m", "dgmem.ops.recorder", "--out",
                        str(tmp_path / "x.mcap"), "--connect",
                        f"tcp/127.0.0.1:{free_port()}"], cwd=ROOT, capture_output=True,
                       text=True, timeout=30, check=False)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("dgmem: error: no Zenoh router")


def _small_recording(cfg: Config, path: Path) -> None:
    walk = _walk(cfg, 2)[:8]
    with path.open("wb") as f:
        rec = McapRecorder(f, NS)
        for s in walk:
            assert rec.handle(keys.obs(NS, "a0"), _obs_message("a0", s, None), time.time_ns())
        rec.finish()


@pytest.mark.parametrize("damage, message", [
    ("truncate", "is truncated or corrupt"),
    ("garbage", "is not an MCAP file"),
    ("foreign", "not a dgmem recording"),
    ("missing", "cannot read recording"),
])
def test_replay_of_a_bad_file_is_one_clear_error(cfg, tmp_path, damage, message):
    path = tmp_path / "bad.mcap"
    if damage == "truncate":
        _small_recording(cfg, path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(b"this is not an MCAP file at all\n" * 10)
    elif damage == "foreign":
        from mcap.writer import Writer
        with path.open("wb") as f:
            w = Writer(f)
            w.start()
            sid = w.register_schema("other.Thing", "jsonschema", b"{}")
            cid = w.register_channel("/other", "json", sid)
            w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
            w.finish()
    with pytest.raises(InvalidRecording, match=message) as info:
        replay(path, cfg, tmp_path / "replay")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "replay" / "graph.db").exists()
