"""Fuzz the real robot adapter (services/actor/robots/adapter.py) over a real Zenoh router:
its camera, odometry and e-stop subscriptions, ``DGMEM_FUZZ_N`` (1,000) malformed messages
each (invalid, truncated and mislabelled images and bombs for the camera). Each message is
sent once the one before it was handled, so that none is superseded unseen. Afterwards: the
pump thread is alive and every message was taken or counted by reason; any e-stop message
latched the e-stop and was counted.
"""

from __future__ import annotations

import time
from collections import Counter

import pytest
import zenoh

from dgmem.common.config import load_config, with_overrides
from dgmem.common.transport import free_port, open_client, reliable_publisher, router_config
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.messages import CameraMsg, OdomMsg
from dgmem.services.actor.robots.spec import RobotSpec
from tests.fuzz.malformed import Malformed, N, jpeg, rss_bytes

pytestmark = [pytest.mark.slow, pytest.mark.integration, pytest.mark.timeout(300)]

TAKEN = {"camera": ("camera_frames",), "odom": ("odom_messages",)}
NOTES = {"camera_resized", "camera_restart", "camera_format_mismatch", "camera_size_mismatch",
         "odom_restart", "odom_reset", "clock_skewed"}
"""Counted beside an accepted message (fixed up, not dropped)."""


@pytest.fixture
def robot():
    cfg = with_overrides(load_config(), robot={"watchdog_s": 30.0, "startup_timeout_s": 30.0})
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(cfg.transport, endpoint)):
        spec = RobotSpec.from_config("fuzz/bot", cfg.robot, connect=endpoint, mode="native",
                                     command="discrete")
        with make_robot(spec, cfg) as r, open_client(cfg.transport, endpoint) as tx:
            time.sleep(0.3)                       # declarations propagate
            yield r, tx, spec.keys()


def _handled(state, stream: str) -> int:  # noqa: ANN001
    return sum(v for k, v in state.counters.items()
               if k.startswith(f"{stream}_") and k not in NOTES)


def _fuzz(robot, stream: str, base, plain: dict, image: bool) -> Counter:  # noqa: ANN001
    r, tx, k = robot
    key = k.camera if stream == "camera" else k.odom
    pub = reliable_publisher(tx, key)     # BLOCK: a 16 MiB variant is never dropped unsent
    def fresh(d: dict, i: int) -> None:       # each variant a new message in order
        d["seq"], d["t"] = 10 + i, time.time()

    fuzz = Malformed(base, plain=plain, seed=7 if image else 8, fresh=fresh,
                     image_fields=(("data", "width", "height"),) if image else (),
                     oversize=r.cfg.transport.max_message_bytes)
    st = r.state
    before = Counter(st.counters)
    rss0 = 0
    for i, v in enumerate(fuzz.variants(N)):
        if i == 200:
            rss0 = rss_bytes()
        n0 = _handled(st, stream)
        pub.put(v.payload)
        deadline = time.monotonic() + 30.0
        while _handled(st, stream) == n0 and time.monotonic() < deadline:
            time.sleep(0.0005)
        assert _handled(st, stream) == n0 + 1, (i, v.kind, dict(st.counters))
    del v
    grown = rss_bytes() - rss0
    counts = Counter(st.counters) - before
    handled = sum(c for name, c in counts.items() if name.startswith(f"{stream}_")
                  and name not in NOTES)
    assert handled == N and r._thread.is_alive()
    assert st.counters["pump_errors"] == 0
    assert grown < 32 << 20, f"resident memory grew {grown / 2**20:.1f} MiB"
    print(f"\n{stream} fuzz: {N} messages, {dict(counts)}, RSS +{grown / 2**20:.1f} MiB")
    return counts


def test_fuzz_camera(robot):
    img = jpeg(64, 64)
    base = CameraMsg(seq=5, t=time.time(), format="jpeg", width=64, height=64, data=img)
    _fuzz(robot, "camera", base, {"v": 1, "seq": 5, "t": base.t, "format": "jpeg",
                                  "width": 64, "height": 64, "data": img}, image=True)


def test_fuzz_odom(robot):
    base = OdomMsg(seq=5, t=time.time(), x=0.0, y=0.0, z=0.0, yaw=0.0)
    _fuzz(robot, "odom", base, {"v": 1, "seq": 5, "t": base.t, "x": 0.0, "y": 0.0, "z": 0.0,
                                "yaw": 0.0}, image=False)


def test_fuzz_estop(robot):
    """Any message on the e-stop key halts the robot: every one is counted and latches it."""
    r, tx, k = robot
    pub = reliable_publisher(tx, k.estop)
    fuzz = Malformed(OdomMsg(seq=0, t=0.0, x=0.0, y=0.0, z=0.0, yaw=0.0), seed=9)
    for v in fuzz.variants(N):
        n0 = r.state.counters["estops"]
        r.clear_estop()
        pub.put(v.payload)
        deadline = time.monotonic() + 30.0
        while r.state.counters["estops"] == n0 and time.monotonic() < deadline:
            time.sleep(0.0005)
        assert r.state.counters["estops"] == n0 + 1 and r.state.estopped, v.kind
    assert r._thread.is_alive() and r.state.counters["pump_errors"] == 0
