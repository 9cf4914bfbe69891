"""Secure multi-host over real Zenoh on loopback: a router with mutual TLS,
user/password and the per-role access control of ``dgmem.common.security``, refusing clients
without a certificate, with another CA's or with wrong credentials, and denying an
authenticated actor what is not its job while the stack goes on.

Each test starts its own router on its own free port and closes every session it opens;
absence of a denied message is shown by a later message of the same sender that *is* allowed
(one sender's messages reach a subscriber in order), never by a sleep."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zenoh

from dgmem.common import keys, wire
from dgmem.common.config import Config, load_config
from dgmem.common.errors import TransportError
from dgmem.common.transport import ZenohBus, free_port, open_client, router_config
from dgmem.ops.certs import issue
from tests.memory_obs import make_obs, unit
from tests.wait import wait_until

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
NS = "default"
P = f"dgmem/{NS}"


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    issue(out, ["actor0", "actor1"], passwords=True)
    return out


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A second CA with certificates of the same names: trusted by nobody here."""
    out = tmp_path_factory.mktemp("other")
    issue(out, ["actor0"], passwords=False)
    return out


def secure_cfg(certs: Path, port: int, *sets: str) -> Config:
    return load_config(certs / "secure.toml", [f"transport.router=tcp/127.0.0.1:{port}", *sets])


@contextmanager
def router(cfg: Config) -> Iterator[None]:
    with zenoh.open(router_config(cfg.transport)):
        yield


def _raw_client(port: int, tls: dict[str, object] | None = None,
                auth: dict[str, str] | None = None, proto: str = "tls") -> zenoh.Config:
    """A client config written by hand (what an outsider would try), not via dgmem's."""
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([f"{proto}/127.0.0.1:{port}"]))
    c.insert_json5("connect/timeout_ms", "1500")
    c.insert_json5("scouting/multicast/enabled", "false")
    for k, v in (tls or {}).items():
        c.insert_json5(f"transport/link/tls/{k}", json.dumps(v))
    for k, v in (auth or {}).items():
        c.insert_json5(f"transport/auth/usrpwd/{k}", json.dumps(v))
    return c


def _refused(zc: zenoh.Config) -> bool:
    try:
        s = zenoh.open(zc)
    except zenoh.ZError:
        return True
    s.close()
    return False


def _creds(certs: Path, ident: str) -> dict[str, str]:
    return {"user": ident, "password": (certs / f"{ident}.password").read_text().strip()}


def _mtls(d: Path, ident: str, ca: Path | None = None) -> dict[str, object]:
    return {"root_ca_certificate": str(ca or d / "ca.crt"), "enable_mtls": True,
            "connect_certificate": str(d / f"{ident}.crt"),
            "connect_private_key": str(d / f"{ident}.key")}


# -- who may connect ------------------------------------------------------------------------------

def test_the_right_certificate_and_credentials_connect(certs: Path):
    port = free_port()
    cfg = secure_cfg(certs, port)
    with router(cfg):
        assert not _refused(_raw_client(port, _mtls(certs, "actor0"), _creds(certs, "actor0")))
        with open_client(cfg.transport, identity="actor1"):
            pass


def test_a_client_without_a_certificate_is_refused(certs: Path):
    port = free_port()
    with router(secure_cfg(certs, port)):
        # it trusts the router's CA and knows a password, but presents no certificate
        assert _refused(_raw_client(port, {"root_ca_certificate": str(certs / "ca.crt")},
                                    _creds(certs, "actor0")))
        # plain TCP to the TLS port
        assert _refused(_raw_client(port, None, _creds(certs, "actor0"), proto="tcp"))


def test_a_client_with_a_certificate_of_another_ca_is_refused(certs: Path, other_ca: Path):
    port = free_port()
    with router(secure_cfg(certs, port)):
        # presents a certificate named actor0 signed by another CA (it trusts ours)
        assert _refused(_raw_client(port, _mtls(other_ca, "actor0", certs / "ca.crt"),
                                    _creds(certs, "actor0")))
        # trusts only the other CA: the router's certificate does not verify
        assert _refused(_raw_client(port, _mtls(other_ca, "actor0"), _creds(certs, "actor0")))


def test_wrong_credentials_are_refused(certs: Path, tmp_path: Path):
    port = free_port()
    cfg = secure_cfg(certs, port)
    with router(cfg):
        good = _mtls(certs, "actor0")
        assert _refused(_raw_client(port, good, {"user": "actor0", "password": "guess"}))
        assert _refused(_raw_client(port, good, {"user": "mallory", "password": "x"}))
        assert _refused(_raw_client(port, good, None))             # no credentials at all
        wrong = tmp_path / "wrong.password"
        wrong.write_text("not-it\n")
        bad = secure_cfg(certs, port, f"transport.auth.password_file={wrong}")
        with pytest.raises(TransportError, match="cannot open a Zenoh session"):
            open_client(bad.transport, identity="actor0")


def test_user_password_alone_on_loopback(certs: Path):
    """Without TLS the router still checks user and password (a loopback-only set-up)."""
    port = free_port()
    sets = ["transport.tls.ca=", "transport.tls.cert=", "transport.tls.key="]
    cfg = secure_cfg(certs, port, *sets)
    with router(cfg):
        with open_client(cfg.transport, identity="memory"):
            pass
        assert _refused(_raw_client(port, None, {"user": "memory", "password": "no"}, "tcp"))


# -- what an authenticated actor may do -----------------------------------------------------------

class _Tap:
    """A subscriber collecting (key, payload) of everything it is sent."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.got: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, s: zenoh.Sample) -> None:
        with self._lock:
            self.got.append((str(s.key_expr), s.payload.to_bytes()))

    def keys(self) -> list[str]:
        with self._lock:
            return [k for k, _ in self.got]

    def has(self, key: str, payload: bytes) -> bool:
        with self._lock:
            return (key, payload) in self.got


def test_only_the_learner_puts_weights_and_an_actor_puts_only_its_own_obs(certs: Path):
    port = free_port()
    cfg = secure_cfg(certs, port)
    ann, obs0, obs1 = keys.weights_announce(NS), keys.obs(NS, "actor0"), keys.obs(NS, "actor1")
    with router(cfg), open_client(cfg.transport, identity="recorder") as rec, \
            open_client(cfg.transport, identity="actor0") as honest, \
            open_client(cfg.transport, identity="actor1") as rogue, \
            open_client(cfg.transport, identity="learner") as learner:
        everything = _Tap(rec, keys.everything(NS))        # sees all that passes the router
        weights = _Tap(honest, ann)
        # the learner's weights reach the actor (the rules allow real work)
        wait_until(lambda: (learner.put(ann, b"v1") or weights.has(ann, b"v1")), 10,
                   "the learner's announcement at the actor", interval=0.2)
        # the rogue actor: weights, chunks, another's obs, goals, a rollout; then its own obs
        for key in (ann, keys.weights_chunks(NS), obs0, keys.goal(NS, "actor0"),
                    keys.rollout(NS), f"{P}/metrics/learner/main"):
            rogue.put(key, b"forged")
        wait_until(lambda: (rogue.put(obs1, b"mine") or everything.has(obs1, b"mine")), 10,
                   "the rogue actor's own obs", interval=0.2)
        assert not any(p == b"forged" for _, p in everything.got), everything.keys()
        assert not weights.has(ann, b"forged")
        # the honest actor was not spoken for, and still gets the learner's next version
        learner.put(ann, b"v2")
        wait_until(lambda: weights.has(ann, b"v2"), 10, "the next real announcement")
        assert [p for _, p in weights.got if p != b"v1"] == [b"v2"]


def test_an_actor_cannot_answer_graph_queries_and_the_memory_still_does(certs: Path,
                                                                         tmp_path: Path):
    """A real memory service; an authenticated actor declares a queryable on every graph
    query and publishes obs as another actor: ``dgmem graph`` (identity graph) still gets
    only the memory's answers, and the graph holds only the honest actor's nodes."""
    from dgmem.ops.graph_client import query
    from dgmem.services.memory.service import MemoryService
    port = free_port()
    cfg = secure_cfg(certs, port)
    stop = threading.Event()
    with router(cfg), ZenohBus.open(cfg.transport, identity="memory") as mbus, \
            open_client(cfg.transport, identity="actor0") as honest, \
            open_client(cfg.transport, identity="actor1") as rogue:
        mem = MemoryService(cfg, mbus, tmp_path, n_actions=3)
        loop = threading.Thread(target=lambda: _step_until(mem, stop), daemon=True)
        loop.start()
        try:
            fake = [rogue.declare_queryable(f"{P}/query/{q}",
                                            lambda q: q.reply(q.key_expr, b"\x81\xa1x\x01"))
                    for q in keys.QUERIES]
            dim = mem.mem.encoder.dim
            hidden = np.zeros(cfg.learner.gru_size, np.float32)
            # the rogue speaks for actor0 on actor0's key, far from anything honest
            for seq in range(5):
                rogue.put(keys.obs(NS, "actor0"), wire.encode(
                    make_obs("actor0", 100 + seq, [50.0 + seq, 50.0, 0, 0], unit(dim, 99),
                             hidden=hidden)))
            pub = honest.declare_publisher(keys.obs(NS, "actor0"))
            wait_until(lambda: pub.matching_status.matching, 10, "the memory's subscription")
            for seq in range(3):                  # three far-apart poses
                pub.put(wire.encode(make_obs("actor0", seq, [seq * 3.0, 0, 0, 0],
                                             unit(dim, seq), hidden=hidden)))
            wait_until(lambda: mem.counts["obs"] >= 3, 10, "the honest actor's 3 obs")
            st = query(cfg, "stats", connect=None, timeout=5.0)
            assert st.observations == 3 and st.nodes >= 1, st   # the forged 5 never reached it
            assert st.dropped == {}, st.dropped
            nodes = query(cfg, "nodes", connect=None, timeout=5.0)
            assert all(abs(n.pose[0]) < 10 for n in nodes.nodes), nodes
            for q in fake:
                q.undeclare()
        finally:
            stop.set()
            loop.join(10)


def _step_until(mem, stop: threading.Event) -> None:  # noqa: ANN001
    try:
        while not stop.is_set():
            if not mem.step():
                stop.wait(0.005)
    finally:
        mem.close()


# -- a router beyond loopback ---------------------------------------------------------------------

def _router_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "dgmem.ops.router", *args]


def test_a_router_beyond_loopback_without_tls_is_refused_unless_insecure():
    port = free_port()
    r = subprocess.run(_router_cmd("--listen", f"tcp/0.0.0.0:{port}"), capture_output=True,
                       text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "without TLS" in lines[0] and "--insecure" in lines[0], lines
    p = subprocess.Popen(_router_cmd("--listen", f"tcp/0.0.0.0:{port}", "--insecure"),
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        assert p.stdout is not None
        line = p.stdout.readline()
        assert line.startswith(f"router listening on tcp/0.0.0.0:{port}"), line
    finally:
        p.terminate()
        p.wait(10)


def test_dgmem_up_refuses_the_same_before_starting_anything(tmp_path: Path):
    port = free_port()
    r = subprocess.run([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1", "--steps",
                        "10", "--run-dir", str(tmp_path / "run"), "--set",
                        f"transport.router=tcp/0.0.0.0:{port}"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "without TLS" in lines[0], lines
    assert not (tmp_path / "run" / "logs").exists()


def test_dgmem_up_refuses_actors_the_acl_does_not_list(certs: Path, tmp_path: Path):
    port = free_port()
    r = subprocess.run([sys.executable, "-m", "dgmem.cli", "up", "--actors", "3", "--steps",
                        "10", "--run-dir", str(tmp_path / "run"), "--config",
                        str(certs / "secure.toml"), "--set",
                        f"transport.router=tcp/127.0.0.1:{port}"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2, r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "['actor2']" in lines[0] and "transport.acl.actors" in lines[0]


# -- robots ---------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_robot_driver_and_its_actor_work_under_the_acl_and_others_cannot(tmp_path: Path):
    """The reference driver as robot identity ``tb4`` on ``transport.acl.robot_keys``, the
    actor ``actor0`` driving it through the adapter (camera, odometry, commands, its
    liveliness token and query) over mutual TLS; a viewer's e-stop is denied, and the
    ``graph`` identity hears nothing of the robot."""
    from dgmem.common.robot import TURN_LEFT
    from dgmem.services.actor.robots.factory import make_robot
    from dgmem.services.actor.robots.spec import RobotSpec
    from tests.integration.robots.conftest import FAST_ROBOT, Driver, driver_sets
    certs = tmp_path / "certs"
    issue(certs, ["actor0"], robots=["tb4"], robot_keys=["bot/**"], passwords=True)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    cfg = load_config(certs / "secure.toml", [f"transport.router={endpoint}",
                                              *[f"robot.{k}={v}" for k, v in FAST_ROBOT.items()]])
    with router(cfg):
        driver = Driver(["--robot-key", "bot", "--connect", endpoint, "--identity", "tb4",
                         "--config", str(certs / "secure.toml"), *driver_sets()])
        try:
            driver.wait_ready()
            spec = RobotSpec.from_config("bot", cfg.robot, connect=endpoint)
            with make_robot(spec, cfg, identity="graph") as outsider:
                assert not outsider.wait_ready(1.5)            # no camera, no odometry for it
            with make_robot(spec, cfg, identity="actor0") as robot:
                first = robot.observe()
                left = robot.act(TURN_LEFT).observation
                assert abs(left.pose.yaw - first.pose.yaw) > 0.3, (first.pose, left.pose)
                with open_client(cfg.transport, identity="viewer") as viewer:
                    estop = viewer.declare_publisher("bot/estop")
                    wait_until(lambda: estop.matching_status.matching, 10,
                               "the viewer hearing of the e-stop's subscribers")
                    estop.put(b"\x80")                          # denied at the router
                    after = robot.act(TURN_LEFT).observation    # still driven
                assert abs(after.pose.yaw - left.pose.yaw) > 0.3
                assert not robot.health()["estopped"]
        finally:
            driver.stop()
