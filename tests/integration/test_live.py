"""``dgmem up --live``: the Foxglove view of a running stack, seen by real WebSocket clients.

One stack (one actor, its own router and WebSocket ports, until stopped) serves every check
here, so the module costs one stack start-up: a client with the ``foxglove.websocket.v1``
subprotocol gets the advertised camera, pose, graph scene and metrics channels with messages
that decode by their advertised schemas; the scene follows the memory's graph; a late joiner
gets the whole graph at once; a viewer that stops reading fills its bounded outbox, which
drops and is counted while the stack keeps stepping. Everything started is stopped in the
fixture's ``finally``; waits are deadlines, never fixed sleeps.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dgmem.common.transport import free_port
from dgmem.ops.config import load_full_config
from dgmem.ops.graph_client import query
from dgmem.tools.live.client import FoxgloveClient
from tests.wait import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]
# the default sim.envs_per_actor (4): actor0's steps arrive as obs_batch messages and each env
# actor0-<k> is drawn as its own robot
CAMERA, POSE, GOAL = "/dgmem/actor0-0/camera", "/dgmem/actor0-0/pose", "/dgmem/actor0-0/goal"
CAMERA3 = "/dgmem/actor0-3/camera"
SCENE, TRAINING, STATS = "/dgmem/graph/scene", "/dgmem/training", "/dgmem/live/stats"
MEMORY_METRICS = "/dgmem/metrics/memory/main"


class Stack:
    def __init__(self, proc: subprocess.Popen, url: str, sets: list[str], endpoint: str,
                 run_dir: Path) -> None:
        self.proc, self.url, self.sets, self.endpoint, self.run_dir = (proc, url, sets,
                                                                       endpoint, run_dir)
        self.cfg = load_full_config(overrides=sets[1::2])

    def node_ids(self) -> set[int]:
        """The memory's nodes now, asked over Zenoh as ``dgmem graph nodes`` does."""
        reply = query(self.cfg, "nodes", connect=self.endpoint, timeout=5.0)
        return {n.id for n in reply.nodes}  # type: ignore[attr-defined]


def _kill(run_dir: Path, proc: subprocess.Popen) -> None:
    """Stop the supervisor (SIGINT: its ordered stop), then kill anything of its stack left."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    out = subprocess.run(["pgrep", "-f", f"--run-dir {run_dir}"], capture_output=True,
                         text=True).stdout
    out += subprocess.run(["pgrep", "-f", f"--config {run_dir}/config.toml"],
                          capture_output=True, text=True).stdout
    for pid in {int(p) for p in out.split()}:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("live") / "run"
    port, ws = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    # a small outbox and every camera frame sent: a viewer that stops reading fills it fast
    sets = ["--set", f"transport.router={endpoint}", "--set", f"transport.namespace=l{port}",
            "--set", "learner.nsteps=128", "--set", "live.camera_hz=0",
            "--set", "live.backlog=8", "--set", "live.snapshot_s=2"]
    proc = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                             "--steps", "0", "--run-dir", str(run_dir), "--live", str(ws), *sets],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    clients: list[FoxgloveClient] = []
    try:
        s = Stack(proc, f"ws://127.0.0.1:{ws}", sets, endpoint, run_dir)
        s.clients = clients  # type: ignore[attr-defined]
        yield s
    finally:
        for c in clients:
            c.close()
        _kill(run_dir, proc)


def _client(stack: Stack, **kw) -> FoxgloveClient:
    """A client connected to the stack's view (retried until the view listens)."""
    def connect() -> FoxgloveClient | None:
        if stack.proc.poll() is not None:
            raise AssertionError(f"dgmem up exited: {stack.proc.stderr.read()[-2000:]}")
        c = FoxgloveClient(stack.url, **kw)
        try:
            c.wait_connected(2.0)
        except TimeoutError:
            c.close()
            return None
        return c
    c = wait_until(connect, 90, "the live view to accept a WebSocket connection", 0.5)
    stack.clients.append(c)  # type: ignore[attr-defined]
    return c


def _node_entities(updates) -> set[int]:
    return {int(e.id.split("/")[1]) for u in updates for e in u.entities
            if e.id.startswith("node/")}


def test_a_viewer_gets_camera_pose_scene_and_metrics(stack):
    c = _client(stack)
    assert c.subprotocol in ("foxglove.websocket.v1", "foxglove.sdk.v1")
    wanted = {CAMERA, CAMERA3, POSE, GOAL, SCENE, TRAINING, STATS, MEMORY_METRICS, "/tf"}
    wait_until(lambda: wanted <= c.advertised(), 90, f"the channels {sorted(wanted)}")
    assert c.topics[CAMERA]["schemaName"] == "foxglove.CompressedImage"
    assert c.topics[POSE]["schemaName"] == "foxglove.PoseInFrame"
    assert c.topics[SCENE]["schemaName"] == "foxglove.SceneUpdate"
    wait_until(lambda: all(c.last(t) for t in wanted), 60, "a message on every channel")
    img = c.last(CAMERA)[-1]
    assert img.format == "jpeg"
    rgb = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
    assert rgb is not None and rgb.shape == (64, 64, 3)
    pose = c.last(POSE)[-1]
    assert pose.frame_id == "odom_actor0-0"
    q = pose.pose.orientation
    assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, rel_tol=1e-6)
    frames = {(t.parent_frame_id, t.child_frame_id) for m in c.last("/tf") for t in m.transforms}
    assert {("map", "graph"), ("graph", "odom_actor0-0"), ("odom_actor0-0", "base_actor0-0"),
            ("graph", "odom_actor0-3")} <= frames
    assert not any("odom_actor0" == child for _, child in frames)   # the process is no robot
    assert "/dgmem/actor0/camera" not in c.advertised()            # and has no channels
    assert not c.errors, c.errors
    wait_until(lambda: _node_entities(c.last(SCENE)), 60, "a node in the graph scene")
    training = c.last(TRAINING)[-1]
    assert {"reward", "success", "nodes", "steps_per_s", "version"} <= set(training)
    assert c.last(MEMORY_METRICS)[-1]["nodes"] >= 0
    assert not c.errors


def test_the_scene_follows_the_graph_and_a_late_joiner_gets_all_of_it(stack):
    c = _client(stack, want=lambda t: t == SCENE, keep=100000)
    wait_until(lambda: len(stack.node_ids()) >= 8, 120, "8 nodes in the memory's graph")
    known = stack.node_ids()
    wait_until(lambda: known <= _node_entities(c.last(SCENE)), 30,
               f"the scene to hold the memory's {len(known)} nodes")
    # nodes added later reach the scene too
    wait_until(lambda: len(stack.node_ids()) > len(known), 120, "a node added")
    later = stack.node_ids()
    wait_until(lambda: later <= _node_entities(c.last(SCENE)), 30, "the added nodes in the scene")
    # a late joiner gets the whole graph in its first update, not only what changes next
    before = stack.node_ids()
    late = _client(stack, want=lambda t: t == SCENE, keep=100000)
    first = wait_until(lambda: late.last(SCENE), 10, "the late joiner's first scene update")
    assert before <= _node_entities(first[:1]), "the first update is not the whole graph"
    edges = [e for e in first[0].entities if e.id.startswith("edge/")]
    assert edges and all(len(e.lines[0].points) == 2 for e in edges)
    assert not c.errors and not late.errors


def test_a_stalled_viewer_is_dropped_from_while_the_stack_steps(stack):
    watcher = _client(stack, want=lambda t: t in (STATS, TRAINING))
    wait_until(lambda: watcher.last(STATS) and watcher.last(TRAINING), 60, "stats and training")
    before = watcher.last(STATS)[-1].get("outbox_full", 0)
    frozen = _client(stack, stall=True)
    assert frozen.connected.is_set()
    # foxglove-sdk logs a full outbox at most every 30 s (the view counts those lines)
    full = wait_until(lambda: [s for s in watcher.last(STATS)
                               if s.get("outbox_full", 0) > before],
                      60, "the stalled viewer's outbox to fill and drop (outbox_full)")
    steps = watcher.last(TRAINING)[-1]["env_steps"]
    wait_until(lambda: watcher.last(TRAINING)[-1]["env_steps"] >= steps + 200, 60,
               "200 more env steps with a stalled viewer connected")
    # the view itself keeps serving: its stats keep coming, camera frames keep being sent
    sent = full[-1].get("camera_sent", 0)
    wait_until(lambda: watcher.last(STATS)[-1].get("camera_sent", 0) > sent, 30,
               "camera frames sent after the stall")
    assert stack.proc.poll() is None
    assert not watcher.errors


def test_dgmem_view_joins_a_running_stack_read_only(stack):
    """``dgmem view --connect``: a second view, a client of the stack's router, serves the
    same graph (its first scene update after a subscription holds the memory's nodes)."""
    ws = free_port()
    view = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "view", "--connect",
                             stack.endpoint, "--port", str(ws), "--set",
                             f"transport.namespace={stack.cfg.transport.namespace}",
                             "--set", "live.map=false"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    c = None
    try:
        before = stack.node_ids()

        def connect() -> FoxgloveClient | None:
            assert view.poll() is None, view.stderr.read()
            cl = FoxgloveClient(f"ws://127.0.0.1:{ws}", want=lambda t: t == SCENE, keep=100000)
            try:
                cl.wait_connected(2.0)
            except TimeoutError:
                cl.close()
                return None
            return cl
        c = wait_until(connect, 60, "dgmem view to accept a connection", 0.5)
        wait_until(lambda: before <= _node_entities(c.last(SCENE)), 30,
                   "dgmem view's scene to hold the memory's nodes")
        assert "/dgmem/map/grid" not in c.advertised()          # live.map=false
        assert not c.errors
    finally:
        if c is not None:
            c.close()
        if view.poll() is None:
            view.send_signal(signal.SIGINT)
            try:
                out, _ = view.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(view.pid, signal.SIGKILL)
                view.wait(5)
                out = ""
        else:
            out = view.stdout.read()
    assert view.returncode == 0
    assert '"live"' in out.strip().splitlines()[-1]              # its counts, on exit
