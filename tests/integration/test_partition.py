"""A network partition for real: an actor in its own network namespace,
joined to the stack's router (on every interface, mutual TLS, user/password, access control)
by a veth pair, loses its link for 30 s and gets it back.

A second test puts the reference driver beside the actor driving it (both cut off): the robot
stops within ``robot.watchdog_s`` and both rejoin.

What the first shows: the actor's loop never wedges (its heartbeat and step count go on through the
outage), the learner goes on updating without it, the actor rejoins on its own and its
observations reach the memory again, and what it observed during the outage is dropped
deliberately and counted at both ends (the actor's ``obs_unrouted``, the memory's
``obs_gaps``), never buffered or counted twice. Needs root and ``ip netns``: skipped with
the reason where either is missing."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dgmem.common import heartbeat, keys, wire
from dgmem.common.config import load_config
from dgmem.common.messages import Metrics
from dgmem.common.transport import free_port, open_client
from dgmem.ops.certs import issue
from tests.integration.test_stack import _kill_all
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]
OUTAGE_S = float(os.environ.get("DGMEM_PARTITION_S", "30"))
pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _why_not() -> str | None:
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"dgprobe{os.getpid()}"
    r = _ip("netns", "add", probe)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    _ip("netns", "del", probe)
    return None


@pytest.fixture
def netns():
    """A namespace and a veth pair 10.77.N.1 (here) <-> 10.77.N.2 (there); always removed."""
    why = _why_not()
    if why:
        pytest.skip(why)
    n = os.getpid() % 200 + 20
    ns, here, there = f"dgpart{n}", f"dgh{n}", f"dgn{n}"
    cmds = [("netns", "add", ns), ("link", "add", here, "type", "veth", "peer", "name", there),
            ("link", "set", there, "netns", ns), ("addr", "add", f"10.77.{n}.1/30", "dev", here),
            ("link", "set", here, "up"),
            ("-n", ns, "addr", "add", f"10.77.{n}.2/30", "dev", there),
            ("-n", ns, "link", "set", there, "up"), ("-n", ns, "link", "set", "lo", "up")]
    try:
        for c in cmds:
            r = _ip(*c)
            if r.returncode != 0:
                pytest.skip(f"cannot set up the veth pair (ip {' '.join(c)}: {r.stderr.strip()})")
        yield ns, here, f"10.77.{n}.1"
    finally:
        _ip("link", "del", here)            # also removes its peer
        _ip("netns", "del", ns)


class _Viewer:
    """The stack as a viewer sees it (identity viewer: read-only): the partitioned actor's
    observations and everyone's latest metrics."""

    def __init__(self, session, ns: str, actor: str) -> None:  # noqa: ANN001
        self.lock = threading.Lock()
        self.seqs: list[int] = []
        self.metrics: dict[str, dict[str, float]] = {}
        self._subs = [session.declare_subscriber(keys.obs(ns, actor), self._on_obs),
                      session.declare_subscriber(keys.metrics_all(ns), self._on_metrics)]

    def _on_obs(self, s) -> None:  # noqa: ANN001
        from dgmem.common.messages import Obs
        rec = wire.decode(Obs, s.payload.to_bytes())
        with self.lock:
            self.seqs.append(rec.seq)

    def _on_metrics(self, s) -> None:  # noqa: ANN001
        m = wire.decode(Metrics, s.payload.to_bytes())
        with self.lock:
            self.metrics[f"{m.role}/{m.id}"] = dict(m.values)

    def value(self, who: str, name: str) -> float:
        with self.lock:
            return float(self.metrics.get(who, {}).get(name, -1.0))

    def n_obs(self) -> int:
        with self.lock:
            return len(self.seqs)

    def last_seq(self) -> int:
        with self.lock:
            return self.seqs[-1] if self.seqs else -1


def test_an_actor_partitioned_for_30_s_rejoins_and_what_it_lost_is_counted(netns, tmp_path):
    ns_name, here, host_ip = netns
    certs = tmp_path / "certs"
    issue(certs, ["actor0", "part0"], hosts=[host_ip], passwords=True)
    port = free_port()
    namespace = f"p{port}"
    sets = ["--config", str(certs / "secure.toml"), "--set", f"transport.namespace={namespace}",
            "--set", "learner.nsteps=128", "--set", "learner.segment_wait_s=5",
            "--set", "sim.envs_per_actor=1"]        # the far actor's obs are read one by one
    run_dir, far_dir = tmp_path / "run", tmp_path / "far"
    stack = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                              "--steps", "0", "--run-dir", str(run_dir), *sets, "--set",
                              f"transport.router=tcp/0.0.0.0:{port}", "--set", "train.actors=2"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    far: subprocess.Popen | None = None
    cfg = load_config(certs / "secure.toml", [f"transport.router=tcp/127.0.0.1:{port}"])
    try:
        wait_until(lambda: (run_dir / "heartbeat" / "memory").exists(), 120, "the memory up")
        session = wait_until(lambda: _try_open(cfg), 60, "a viewer session", interval=0.5)
        with session:
            view = _Viewer(session, namespace, "part0")
            wait_until(lambda: view.value("memory/main", "observations") >= 0, 120,
                       "the memory's metrics")
            far_dir.mkdir()
            beat_file = far_dir / "heartbeat"
            with open(far_dir / "actor.log", "w") as log:
                far = subprocess.Popen(
                    ["ip", "netns", "exec", ns_name, sys.executable, "-m", "dgmem.cli",
                     "actor", "--id", "part0", "--connect", f"tcp/{host_ip}:{port}",
                     "--run-dir", str(far_dir), *sets], cwd=ROOT, stdout=subprocess.DEVNULL,
                    stderr=log, start_new_session=True,
                    env={**os.environ, heartbeat.ENV: str(beat_file)})
            wait_until(lambda: view.n_obs() >= 50, 120, "the far actor's observations")

            # -- the link goes ------------------------------------------------------------
            assert _ip("link", "set", here, "down").returncode == 0
            cut = time.monotonic()
            version_at_cut = view.value("learner/main", "version")
            steps_at_cut = _steps(beat_file)
            # past the session's lease (~10 s) the actor knows it has no route; its loop goes on
            wait_until(lambda: time.monotonic() - cut > 15 and _steps(beat_file) >
                       steps_at_cut + 100, 60, "the far actor stepping through the outage",
                       interval=0.5)
            seen_in_outage = view.n_obs()
            wait_until(lambda: time.monotonic() - cut >= OUTAGE_S, OUTAGE_S + 5,
                       "the end of the outage", interval=0.5)
            beat = heartbeat.read(beat_file)
            assert beat is not None and time.time() - beat[0] < 5, "the loop never wedged"
            assert view.value("learner/main", "version") > version_at_cut, \
                "the learner went on updating without the far actor"
            last_before = view.last_seq()
            assert view.n_obs() == seen_in_outage or view.n_obs() - seen_in_outage < 5

            # -- the link returns -----------------------------------------------------------
            assert _ip("link", "set", here, "up").returncode == 0
            obs_at_restore = view.value("memory/main", "observations")
            wait_until(lambda: view.last_seq() > last_before + 50, 90,
                       "the far actor's observations after the link returned", interval=0.5)
            # counted in its own heartbeat file (no bus in between), then in its metrics
            try:
                wait_until(lambda: _counter(beat_file, "obs_unrouted") > 0, 10,
                           "the far actor counting what it sent with no route", interval=0.5)
            except AssertionError as exc:
                raise AssertionError((str(exc), heartbeat.read(beat_file),
                                      (far_dir / "actor.log").read_text()[-3000:])) from None
            wait_until(lambda: view.value("actor/part0", "obs_unrouted") > 0, 30,
                       "the far actor's metrics with what it sent with no route", interval=0.5)
            wait_until(lambda: view.value("memory/main", "obs_gaps") > 0, 30,
                       "the memory counting the gap", interval=0.5)
            wait_until(lambda: view.value("memory/main", "observations") > obs_at_restore
                       + 50, 60, "the graph's ingest going on", interval=0.5)
            lost = view.value("memory/main", "obs_gaps")
            unrouted = view.value("actor/part0", "obs_unrouted")
            # what the actor knew it could not send is part of what the memory never got
            assert 0 < unrouted <= lost, (unrouted, lost)
            steps_far = _steps(beat_file)
        far.send_signal(signal.SIGTERM)
        far.wait(60)
        stack.send_signal(signal.SIGTERM)
        out, err = stack.communicate(timeout=120)
        assert stack.returncode == 0, err[-2000:]
        import json
        summary = json.loads(out.strip().splitlines()[-1])
        own = _steps(run_dir / "heartbeat" / "actor0")
        # the far actor's steps are counted once: the run never counts more than was stepped
        assert summary["env_steps"] <= own + _steps(beat_file) + 1, (summary, own, steps_far)
        assert summary["bad_messages"] == 0, summary
    finally:
        _kill_all(run_dir, stack, far)


def _steps(beat_file: Path) -> float:
    return _counter(beat_file, "env_steps")


def _counter(beat_file: Path, name: str) -> float:
    got = heartbeat.read(beat_file)
    return -1.0 if got is None else float(got[1].get(name, -1.0))


def _try_open(cfg):  # noqa: ANN001, ANN202
    try:
        return open_client(cfg.transport, identity="viewer")
    except Exception:  # noqa: BLE001 - not up yet
        return None


def _trace(path: Path) -> list[tuple[float, float, float, float]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 4:
            out.append(tuple(float(v) for v in parts))  # type: ignore[arg-type]
    return out


def test_a_robot_partitioned_with_its_actor_stops_within_the_watchdog_and_rejoins(netns,
                                                                                 tmp_path):
    """The reference driver (robot identity tb4, velocity commands) and the actor driving it
    on the far side of the veth: when the link goes the robot stops moving within
    ``robot.watchdog_s`` (its last command lapses; no command can reach it), the actor's loop
    waits for the robot without wedging, and when the link returns both rejoin: the robot
    moves again and the actor's observations reach the stack."""
    ns_name, here, host_ip = netns
    certs = tmp_path / "certs"
    issue(certs, ["part0"], robots=["tb4"], robot_keys=["bot/**"], hosts=[host_ip],
          passwords=True)
    port = free_port()
    namespace = f"r{port}"
    sets = ["--config", str(certs / "secure.toml"), "--set", f"transport.namespace={namespace}"]
    run_dir, far_dir = tmp_path / "run", tmp_path / "far"
    far_dir.mkdir()
    stack = subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "0",
                              "--steps", "0", "--run-dir", str(run_dir), *sets, "--set",
                              f"transport.router=tcp/0.0.0.0:{port}"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    procs: list[subprocess.Popen] = []
    cfg = load_config(certs / "secure.toml", [f"transport.router=tcp/127.0.0.1:{port}"])
    watchdog = cfg.robot.watchdog_s
    trace, beat_file = far_dir / "trace.txt", far_dir / "heartbeat"
    far = f"tcp/{host_ip}:{port}"

    def in_ns(log: str, *argv: str, env: dict | None = None) -> None:
        with open(far_dir / log, "w") as fh:      # the child keeps its own descriptor
            procs.append(subprocess.Popen(
                ["ip", "netns", "exec", ns_name, sys.executable, *argv], cwd=ROOT,
                stdout=subprocess.DEVNULL, stderr=fh, start_new_session=True,
                env={**os.environ, **(env or {})}))
    try:
        wait_until(lambda: (run_dir / "heartbeat" / "memory").exists(), 120, "the memory up")
        session = wait_until(lambda: _try_open(cfg), 60, "a viewer session", interval=0.5)
        with session:
            view = _Viewer(session, namespace, "part0")
            in_ns("driver.log", "-m", "dgmem.ops.robot_sim", "--robot-key", "bot", "--identity",
                  "tb4", "--connect", far, "--trace", str(trace), *sets)
            in_ns("actor.log", "-m", "dgmem.cli", "actor", "--robot", "zenoh", "--robot-key",
                  "bot,command=velocity", "--id", "part0", "--connect", far, "--run-dir",
                  str(far_dir), *sets, env={heartbeat.ENV: str(beat_file)})
            wait_until(lambda: view.n_obs() >= 10 and len(_trace(trace)) > 20, 120,
                       "the far actor driving its robot")

            assert _ip("link", "set", here, "down").returncode == 0
            cut = time.time()
            wait_until(lambda: time.time() - cut >= OUTAGE_S, OUTAGE_S + 5,
                       "the end of the outage", interval=0.5)
            moved = [t for t, *_ in _trace(trace) if t > cut]
            # a command under way lapses (its duration is at most the watchdog's); none follows
            assert not moved or max(moved) <= cut + watchdog + 0.5, (cut, moved[-5:])
            beat = heartbeat.read(beat_file)
            assert beat is not None and time.time() - beat[0] < 5, "the actor's loop wedged"
            last_before = view.last_seq()

            assert _ip("link", "set", here, "up").returncode == 0
            back = time.time()
            wait_until(lambda: view.last_seq() > last_before + 10, 90,
                       "the far actor's observations after the link returned", interval=0.5)
            wait_until(lambda: any(t > back for t, *_ in _trace(trace)), 60,
                       "the robot driven again", interval=0.5)
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            p.wait(60)
        stack.send_signal(signal.SIGTERM)
        _out, err = stack.communicate(timeout=120)
        assert stack.returncode == 0, err[-2000:]
    finally:
        _kill_all(run_dir, stack, *procs)
