"""Reliability against the real services over the in-process bus: bounded
per-actor state, bounded queues that count what they drop, query work budgeted in time,
a forged metrics counter, a full disk and a stuck child.
"""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common import keys, wire
from dgmem.common.bus import LocalBus
from dgmem.common.config import load_config, with_overrides
from dgmem.common.messages import NoParams, StatsReply, WeightsAnnounce
from dgmem.services.memory.service import MemoryService
from tests.memory_obs import drain as _drain
from tests.memory_obs import make_obs as _obs
from tests.memory_obs import unit as _unit

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 2, "imitation_batches": 2, "steps": 1000},
                          memory={"encoder": "tiny", "max_actors": 8})


@pytest.fixture
def memory(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    yield bus, mem
    mem.close()




def _stats(bus: LocalBus, mem: MemoryService) -> StatsReply:
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    return wire.decode(StatsReply, r.poll()[0])


def _per_actor(mem: MemoryService) -> dict[str, int]:
    return {"tracks": len(mem.coach.tracks), "actors": len(mem.mem.actors),
            "episodes": len(mem.mem.actors.episodes()), "goal_publishers": len(mem._goals)}


# -- per-actor state ------------------------------------------------------------------------------

def test_per_actor_state_goes_with_the_actors_liveliness_token(memory):
    bus, mem = memory
    dim = mem.mem.encoder.dim
    tokens = {}
    for i, a in enumerate(("a0", "a1", "a2")):
        tokens[a] = bus.token(keys.alive(NS, "actor", a))
        pub = bus.publisher(keys.obs(NS, a))
        for seq in range(3):
            pub.put(wire.encode(_obs(a, seq, [1.2 * seq, 3.0 * i, 0.0, 0.0],
                                     _unit(dim, 10 * i + seq))))
    _drain(mem)
    assert _per_actor(mem)["tracks"] == 3 and _per_actor(mem)["actors"] == 3
    nodes = mem.mem.graph.n
    tokens["a1"].undeclare()                 # a1 left (its process died or it was stopped)
    _drain(mem)
    assert "a1" not in mem.coach.tracks and "a1" not in mem.mem.actors
    assert "a1" not in mem.mem.actors.episodes() and "a1" not in mem._goals
    assert set(mem.coach.tracks) == {"a0", "a2"}
    assert mem.evicted["gone"] == 1 and mem.mem.graph.n == nodes   # the graph keeps its nodes
    assert _stats(bus, mem).evicted == {"gone": 1}


def test_observations_that_never_arrived_are_counted_once_even_across_a_forgotten_actor(memory):
    """A partition: the actor's token goes (its state is forgotten), it comes back with a
    higher seq. The gap is counted (obs_gaps), once; a restarted actor (seq from 0) is not."""
    bus, mem = memory
    dim = mem.mem.encoder.dim
    token = bus.token(keys.alive(NS, "actor", "a0"))
    pub = bus.publisher(keys.obs(NS, "a0"))

    def send(*seqs: int) -> None:
        for s in seqs:
            pub.put(wire.encode(_obs("a0", s, [0.01 * s, 0.0, 0.0, 0.0], _unit(dim, s))))
        _drain(mem)
    send(0, 1, 2, 5)                          # 3 and 4 lost on the way
    assert mem.coach.obs_gaps == 2
    token.undeclare()                         # cut off: forgotten
    _drain(mem)
    assert "a0" not in mem.coach.tracks
    token = bus.token(keys.alive(NS, "actor", "a0"))
    send(40, 41)                              # back: 6..39 never arrived
    assert mem.coach.obs_gaps == 2 + 34
    send(0, 1)                                # a restarted actor
    assert mem.coach.obs_gaps == 36
    # a forged seq far ahead is no gap and never overflows the metrics counter; seq stops at
    # 2^53, the largest integer JSON readers keep exact: beyond it the message is dropped
    pub.put(wire.encode(_obs("a0", 2**53, [0.03, 0.0, 0.0, 0.0], _unit(dim, 3))))
    _drain(mem)
    assert mem.coach.obs_gaps == 36
    bad = mem.bad.total
    pub.put(wire.encode(_obs("a0", 2**53 + 1, [0.03, 0.0, 0.0, 0.0], _unit(dim, 4))))
    _drain(mem)
    assert mem.bad.total == bad + 1 and mem.coach.obs_gaps == 36
    mem._publish_metrics()                    # encodes: no OverflowError
    token.undeclare()


def test_per_actor_state_is_bounded_by_memory_max_actors(memory):
    """A flood of made-up actor ids evicts the least recently seen (memory.max_actors = 8 here):
    the state stays bounded, and an actor still sending is never the one evicted."""
    bus, mem = memory
    dim = mem.mem.encoder.dim
    real = bus.publisher(keys.obs(NS, "real"))
    real_seq = 0
    for i in range(200):
        a = f"made-up-{i}"
        bus.publisher(keys.obs(NS, a)).put(wire.encode(_obs(a, 0, [0.0] * 4, _unit(dim, i))))
        if i % 4 == 0:
            real.put(wire.encode(_obs("real", real_seq, [0.0] * 4, _unit(dim, 1000))))
            real_seq += 1
        _drain(mem)
        assert max(_per_actor(mem).values()) <= 8
    assert "real" in mem.coach.tracks and mem.coach.tracks["real"].last_seq == real_seq - 1
    assert mem.evicted["lru"] == 201 - 8
    assert _stats(bus, mem).evicted == {"lru": 201 - 8}


# -- receive queues -------------------------------------------------------------------------------

def test_receive_queues_are_bounded_in_bytes_and_count_what_they_drop():
    from dgmem.common.bus import BusOverflow
    bus = LocalBus()
    sub = bus.subscribe("k", 100, max_bytes=1000)
    pub = bus.publisher("k", reliable=False)
    for _ in range(10):
        pub.put(b"x" * 300)
    assert sub.dropped == 7 and sub.queue.dropped_bytes == 2100 and bus.dropped == 7
    got = [sub.try_recv() for _ in range(4)]
    assert [len(s.payload) for s in got if s is not None] == [300] * 3
    assert sub.queue.bytes == 0
    with pytest.raises(BusOverflow, match="1000 bytes"):       # in process: a cadence bug
        rel = bus.publisher("k")
        for _ in range(4):
            rel.put(b"x" * 300)


def test_the_memory_service_reports_what_its_full_queue_dropped(cfg, tmp_path):
    cfg = with_overrides(cfg, transport={"queue_size": 8})
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        dim = mem.mem.encoder.dim
        pub = bus.publisher(keys.obs(NS, "a0"), reliable=False)
        for seq in range(20):                       # the service is not stepped meanwhile
            pub.put(wire.encode(_obs("a0", seq, [0.0] * 4, _unit(dim, seq))))
        _drain(mem)
        assert mem.counts["obs"] == 8
        assert _stats(bus, mem).dropped == {"queue_full": 12}
        assert mem.bad.total == 12
    finally:
        mem.close()


@pytest.mark.integration
def test_a_zenoh_subscriber_that_stops_draining_counts_every_reliable_message_it_lost():
    """Before, 532 of 1,097 "reliable" messages were lost without a word; now every one
    is either received or counted (and the session's thread is never blocked by the queue)."""
    import zenoh

    from dgmem.common.transport import ZenohBus, free_port, router_config
    cfg = load_config()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(cfg.transport, endpoint)):
        with ZenohBus.open(cfg.transport, endpoint) as rx, \
                ZenohBus.open(cfg.transport, endpoint) as tx:
            sub = rx.subscribe("dgmem/test/q", 100, max_bytes=64 << 10)
            probe = rx.subscribe("dgmem/test/done", 4)
            import time
            pub = tx.publisher("dgmem/test/q")             # reliable, congestion BLOCK
            done = tx.publisher("dgmem/test/done")
            deadline = time.monotonic() + 10               # both subscriptions reach them
            while not (pub.matching_status.matching and done.matching_status.matching):
                assert time.monotonic() < deadline, "the subscriptions never matched"
                time.sleep(0.01)
            for i in range(1097):
                pub.put(i.to_bytes(4, "big") + b"\0" * 1020)     # 1 KiB each
            done.put(b"end")
            deadline = time.monotonic() + 10
            while probe.try_recv() is None and time.monotonic() < deadline:
                time.sleep(0.01)
            received = []
            while (s := sub.try_recv()) is not None:
                received.append(int.from_bytes(s.payload[:4], "big"))
            assert len(received) == 64                     # 64 KiB of 1,024-byte payloads
            assert received == list(range(64))            # in order, the oldest kept
            assert len(received) + sub.dropped == 1097
            assert sub.queue.dropped_bytes == (1097 - 64) * 1024


# -- query work -----------------------------------------------------------------------------------

def _big_grid(mem: MemoryService, side: int) -> None:
    """A side x side lattice of nodes 0.5 m apart joined by edges (no store writes matter)."""
    from dgmem.services.memory.graph import Edge
    dim = mem.mem.encoder.dim
    xs, ys = np.meshgrid(np.arange(side) * 0.5, np.arange(side) * 0.5)
    poses = np.stack([xs.ravel(), ys.ravel(), np.zeros(side * side), np.zeros(side * side)], 1)
    feats = np.tile(_unit(dim, 0), (side * side, 1))
    mem.mem.bulk_load(feats, poses)
    g = mem.mem.graph
    for i in range(side * side):
        r, c = divmod(i, side)
        if c + 1 < side:
            g.add_edge(Edge(i, i + 1, 1, None))
        if r + 1 < side:
            g.add_edge(Edge(i, i + side, 1, None))


def test_path_queries_on_a_huge_graph_do_not_starve_ingest(cfg, tmp_path):
    """A path query once ran unbounded inside the ingest loop; now one step spends at most
    memory.query_budget_s on queries (plus the one under way), a search is cut off at
    memory.query_timeout_s with a "busy, retry" reply, and ingest goes on between."""
    import time

    from dgmem.common.messages import PathQuery, PathReply, QueryError
    cfg = with_overrides(cfg, memory={"query_budget_s": 0.05, "query_timeout_s": 0.1})
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    try:
        _big_grid(mem, 120)                             # 14,400 nodes, 28,560 edges
        n = mem.mem.graph.n
        far = PathQuery(a=0, b=n - 1, radius=1.0, min_cos=-1.0, hops=64)
        with pytest.raises(Exception, match="busy, retry"):     # cut off, not run to the end
            mem.mem.plan(0, n - 1, 1.0, -1.0, 64, deadline=time.monotonic() + 0.1)
        replies = [bus.get(keys.query(NS, "path"), wire.encode(far)) for _ in range(12)]
        dim = mem.mem.encoder.dim
        pub = bus.publisher(keys.obs(NS, "a0"))
        for seq in range(6):
            pub.put(wire.encode(_obs("a0", seq, [1.2 * seq, -5.0, 0.0, 0.0],
                                     _unit(dim, 100 + seq))))
            mem.step()
            assert mem.counts["obs"] == seq + 1       # every step ingests, queries pending
        # (how long a step takes is a benchmark's business, not a test's: under load the
        # wall clock says nothing; the cut-off searches and busy replies below are the bound)
        _drain(mem)
        got = [r.poll() for r in replies]
        assert all(len(x) == 1 for x in got)
        errs = [wire.decode(QueryError, x[0]) for x in got]
        assert all(not e.ok and "busy, retry" in e.error for e in errs)
        assert mem._handler.busy == 12
        # a near path is still answered in time on the same graph
        r = bus.get(keys.query(NS, "path"), wire.encode(PathQuery(a=0, b=3 * 120 + 3,
                                                                    radius=1.0, min_cos=-1.0)))
        mem.step()
        assert wire.decode(PathReply, r.poll()[0]).path[-1] == 3 * 120 + 3
    finally:
        mem.close()


# -- the supervisor: forged counts, stuck children ----------------------------------------------

def test_a_forged_env_steps_cannot_end_a_run():
    """The supervisor ended a run at progress.env_steps() >= --steps, summing whatever the
    metrics said. Its own actors now count by their heartbeat files; others only as fast as an
    actor can step."""
    from dgmem.ops.supervisor.progress import Progress
    now = [100.0]
    p = Progress(own=frozenset({"actor0", "actor1"}), max_step_rate=1000.0,
                 clock=lambda: now[0])
    p.add("actor", "actor0", {"env_steps": 1e12})          # forged under an own actor's id
    assert p.env_steps() == 0
    p.verified("actor0", 40)
    p.verified("actor1", 2)
    p.add("actor", "actor0", {"env_steps": 5e11, "coverage": 0.5})
    assert p.env_steps() == 42 and p.get("actor", "coverage") == 0.5
    p.add("actor", "made-up", {"env_steps": 1e12})         # another host's id: one second's
    assert p.env_steps() == 42 + 1000
    now[0] += 2.0
    p.add("actor", "made-up", {"env_steps": 1e12})
    assert p.env_steps() == 42 + 2000                    # the bucket holds one second at most
    for _ in range(100):                                  # "restarts" add nothing without time
        p.add("actor", "made-up", {"env_steps": 0})
        p.add("actor", "made-up", {"env_steps": 1e12})
    assert p.env_steps() == 42 + 2000
    assert p.refused["env_steps_clamped"] == 102
    for i in range(5000):
        p.add("actor", f"x{i}", {"env_steps": 1.0})
    assert len(p.latest) == p.max_senders and p.refused["too_many_senders"] > 0
    p.verified("actor1", 10)                              # the real ones still count
    assert p.env_steps() == 42 - 2 + 10 + 2000 + p.max_senders - 3


def test_an_honest_remote_actor_is_counted_in_full():
    from dgmem.ops.supervisor.progress import Progress
    now = [0.0]
    p = Progress(max_step_rate=1000.0, clock=lambda: now[0])
    for t in range(1, 11):
        now[0] = float(t)
        p.add("actor", "hostB-0", {"env_steps": 900.0 * t})      # 900 steps/s, reported 1/s
    assert p.env_steps() == 9000 and not p.refused
    p.add("actor", "hostB-0", {"env_steps": 10.0})               # restarted
    assert p.env_steps() == 9010


_STUCK = """
import sys, time, threading
from dgmem.common import heartbeat
from dgmem.common.service import run_service
class S:
    n = 0
    def step(self):
        self.n += 1
        if self.n == 5:
            with heartbeat.long_operation("a long but healthy operation"):
                time.sleep(3.5)                       # beyond the deadline, beating
        if self.n == 10 and sys.argv[1] == "stuck":
            time.sleep(3600)                          # alive, stuck, silent
        time.sleep(0.05)
        return True
    def close(self):
        pass
run_service(S(), threading.Event(), max_steps=10 if sys.argv[1] == "ok" else 0)
"""


def test_a_stuck_child_is_restarted_and_a_long_operation_is_not(tmp_path):
    import sys
    import time
    from pathlib import Path

    from dgmem.ops.supervisor.children import Child, watch_heartbeats
    from dgmem.ops.supervisor.restart import Restarter
    root = Path(__file__).resolve().parents[2]
    env_argv = [sys.executable, "-c", f"import sys; sys.path.insert(0, {str(root)!r})\n{_STUCK}"]
    stuck = Child("stuck", "memory", env_argv + ["stuck"], tmp_path / "logs" / "stuck.log")
    ok = Child("ok", "learner", env_argv + ["ok"], tmp_path / "logs" / "ok.log")
    watch_heartbeats([stuck, ok], tmp_path)
    r = Restarter(heartbeat_deadline_s=2.0)
    try:
        stuck.start()
        ok.start()
        deadline = time.time() + 30
        while time.time() < deadline and not (stuck.restarts and ok.proc.poll() is not None):
            assert r.tend([stuck, ok], time.time()) is None
            time.sleep(0.1)
        assert stuck.stuck_kills == 1 and stuck.restarts == 1 and r.stuck == 1
        assert ok.stuck_kills == 0 and ok.proc.returncode == 0     # 3.5 s inside the deadline
        assert "is stuck" not in (tmp_path / "logs" / "ok.log").read_text()
    finally:
        for k in (stuck, ok):
            if k.alive():
                k.proc.kill()
                k.proc.wait(5)


# -- a full disk ----------------------------------------------------------------------------------

def _jpeg(seed: int, side: int = 64) -> bytes:
    import cv2
    img = np.random.default_rng(seed).integers(0, 255, (side, side, 3), np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs (root only; skipped elsewhere), always unmounted."""
    import subprocess
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode})")

    def resize(size: str) -> None:
        subprocess.run(["mount", "-o", f"remount,size={size}", str(mnt)], check=True)
    try:
        yield mnt, resize
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_keeps_the_pending_batch_reports_it_and_recovers(cfg, small_disk):
    """Once, the pending batch was dropped before commit, the rollback hid the error, the
    writer thread exited and the service crash-looped. Now the memory keeps serving, counts and
    logs the failures, retries, and commits everything once space returns; what was committed
    before is never lost."""
    import time

    from dgmem.services.memory.runs import open_memory
    run, resize = small_disk
    cfg = with_overrides(cfg, memory={"commit_interval_s": 0.1})
    bus = LocalBus()
    mem = MemoryService(cfg, bus, run, n_actions=3, scene="studio")
    dim = mem.mem.encoder.dim
    pub = bus.publisher(keys.obs(NS, "a0"))
    seq = 0
    try:
        def feed(n: int) -> None:
            nonlocal seq
            for _ in range(n):
                x = 1.2 * (seq % 400)
                pub.put(wire.encode(_obs("a0", seq, [x, 1.2 * (seq // 400), 0.0, 0.0],
                                         _unit(dim, seq), image=_jpeg(seq, 128),
                                         width=128, height=128)))
                seq += 1
                _drain(mem)
        feed(10)
        mem.mem.flush()
        committed = mem.mem.graph.n
        deadline = time.monotonic() + 60
        while mem.mem.store.stats()["commit_failures"] == 0 and time.monotonic() < deadline:
            feed(20)
            time.sleep(0.15)
        st = _stats(bus, mem)
        assert st.store["commit_failures"] >= 1 and st.store["pending_nodes"] > 0
        assert "full" in mem.mem.store.last_error
        feed(20)                                   # still ingesting, still answering
        assert _stats(bus, mem).nodes == mem.mem.graph.n > committed
        # a reader sees everything committed before the disk filled
        reader = open_memory(cfg, run, scene="studio", n_actions=3)
        try:
            assert reader.graph.n >= committed
        finally:
            reader.close()
        resize("64m")                               # space returns: the writer catches up
        deadline = time.monotonic() + 20
        while mem.mem.store.stats()["pending_nodes"] and time.monotonic() < deadline:
            time.sleep(0.1)
        assert mem.mem.store.stats()["pending_nodes"] == 0
        n = mem.mem.graph.n
        poses = mem.mem.graph.poses[:n].copy()
    finally:
        mem.close()
    again = open_memory(cfg, run, scene="studio", n_actions=3)
    try:
        assert again.graph.n == n
        assert np.allclose(again.graph.poses[:n], poses)
    finally:
        again.close()


def _fill(disk):  # noqa: ANN001, ANN202
    """Fill the tmpfs to the last byte; the filler file (delete it to free the space)."""
    import os
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
    try:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    return filler


def test_a_full_disk_keeps_the_learners_checkpoint_whole_and_the_learner_running(cfg,
                                                                               small_disk):
    """Disk full under the learner's run directory: an update still happens and is
    broadcast, the checkpoint on disk stays the last whole one (no half-written file, no
    temporary left), the failures are counted and logged; when space returns the next
    checkpoint is written."""
    from dgmem.services.learner.checkpoint import load_checkpoint
    from dgmem.services.learner.service import LearnerService
    from tests.service.test_services import _segment
    run, _resize = small_disk
    cfg = with_overrides(cfg, train={"checkpoint_every": 1})
    bus = LocalBus()
    ann = bus.subscribe(keys.weights_announce(NS), 64)
    lrn = LearnerService(cfg, bus, run, feature_dim=4, n_actions=3)
    seg = bus.publisher(keys.rollout(NS))

    def update() -> None:
        before = lrn.learner.c.updates
        for a in ("a0", "a1"):
            seg.put(wire.encode(_segment(4, a)))
        lrn.step()
        assert lrn.learner.c.updates == before + 1
    try:
        update()
        assert load_checkpoint(run / "checkpoint.pt")["counters"]["version"] == 1
        filler = _fill(run)
        update()                                   # no exception: the learner goes on
        update()
        assert lrn.checkpoint_failures >= 2
        # the last whole checkpoint stays
        assert load_checkpoint(run / "checkpoint.pt")["counters"]["version"] == 1
        assert not [p for p in run.iterdir() if p.name.startswith(".checkpoint.pt.")]
        versions = []
        while (s := ann.try_recv()) is not None:
            versions.append(wire.decode(WeightsAnnounce, s.payload).version)
        assert versions[-1] == 3                   # the actors still got every version
        filler.unlink()
        update()
        assert load_checkpoint(run / "checkpoint.pt")["counters"]["version"] == 4
    finally:
        lrn.close()
