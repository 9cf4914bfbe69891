"""The live view's channels and our Foxglove client against foxglove-sdk's subscription race,
in one process: the view over the in-process bus, real WebSocket connections on loopback."""

from __future__ import annotations

import asyncio
import json
import struct
import subprocess
import sys
import threading
from pathlib import Path

from dgmem.common.bus import LocalBus
from dgmem.ops.config import load_full_config
from dgmem.tools.live.client import FoxgloveClient
from tests.wait import wait_until


def test_the_expected_robots_channels_exist_before_any_viewer_connects():
    """foxglove-sdk 0.30 advertises a channel created while a client is connected before it
    registers it for that client; channels the view declares before listening avoid that."""
    from dgmem.tools.live.view import LiveView
    cfg = load_full_config(overrides=["sim.envs_per_actor=2", "live.map=false"])
    view = LiveView(cfg, LocalBus(), port=0, actors=["actor0"], robots=["robot0"])
    try:
        c = FoxgloveClient(f"ws://127.0.0.1:{view.port}")
        try:
            c.wait_connected(10)
            want = {"/dgmem/actor0-0/camera", "/dgmem/actor0-1/pose", "/dgmem/actor0-1/goal",
                    "/dgmem/robot0/camera", "/dgmem/metrics/actor/actor0",
                    "/dgmem/metrics/actor/robot0", "/dgmem/metrics/memory/main",
                    "/dgmem/metrics/learner/main", "/dgmem/graph/scene", "/tf"}
            got = wait_until(lambda: want <= c.advertised() and c.advertised(), 10,
                             "the declared channels")
            assert "/dgmem/actor0/camera" not in got       # K = 2: the process is no robot
            assert not c.errors
        finally:
            c.close()
    finally:
        view.close()


def test_the_view_refuses_a_bad_actor_id_in_one_line():
    r = subprocess.run([sys.executable, "-m", "dgmem.tools.live", "--actors", "actor0,../x",
                        "--port", "0"], capture_output=True, text=True, timeout=120,
                       cwd=Path(__file__).resolve().parents[2])
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ["dgmem: error: --actors/--robots: bad actor id "
                                             "'../x'"]


class _RefusingServer:
    """A WebSocket server that behaves as foxglove-sdk does in its race: it advertises a
    channel, refuses the first subscription to it as unknown, and serves the next."""

    def __init__(self) -> None:
        self.port = 0
        self.subscribes: list[dict] = []
        self.ready = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._main()), daemon=True)
        self.thread.start()
        assert self.ready.wait(10)

    async def _main(self) -> None:
        import websockets

        async def handler(ws) -> None:
            await ws.send(json.dumps({"op": "serverInfo", "name": "x", "capabilities": []}))
            await ws.send(json.dumps({"op": "advertise", "channels": [
                {"id": 5, "topic": "/t", "encoding": "json", "schemaName": "", "schema": ""}]}))
            while not self.stop.is_set():
                try:
                    msg = json.loads(await asyncio.wait_for(ws.recv(), 0.1))
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if msg.get("op") != "subscribe":
                    continue
                self.subscribes.append(msg)
                if len(self.subscribes) == 1:
                    await ws.send(json.dumps({"op": "status", "level": 2,
                                              "message": "Unknown channel ID: 5"}))
                    continue
                sub = msg["subscriptions"][0]["id"]
                for _ in range(3):
                    await ws.send(struct.pack("<BIQ", 1, sub, 0) + b'{"a": 1}')

        async with websockets.serve(handler, "127.0.0.1", 0,
                                    subprotocols=["foxglove.sdk.v1"]) as srv:  # type: ignore[list-item]
            self.port = srv.sockets[0].getsockname()[1]
            self.ready.set()
            while not self.stop.is_set():
                await asyncio.sleep(0.05)


def test_the_client_subscribes_again_when_the_server_refused_a_fresh_channel():
    srv = _RefusingServer()
    c = FoxgloveClient(f"ws://127.0.0.1:{srv.port}")
    try:
        wait_until(lambda: c.counts["/t"] >= 3, 10, "messages after the second subscription")
        assert c.resubscribed == 1 and len(srv.subscribes) == 2
        assert srv.subscribes[1]["subscriptions"][0]["channelId"] == 5
        assert c.last("/t")[-1] == {"a": 1} and not c.errors
    finally:
        c.close()
        srv.stop.set()


def test_the_house_map_is_built_again_when_an_actor_reports_a_change():
    """A ``house`` message for this run's ``sim.changes[0]`` (the studio's door shut): the
    view builds its map again with the change, and the new map differs; a change the run's
    config does not hold is counted and dropped."""

    from dgmem.common import keys, wire
    from dgmem.common.config import SimChange, with_overrides
    from dgmem.common.messages import HouseChange
    from dgmem.tools.live.view import LiveView
    shut = SimChange(0, "close_door", "door:0", x=None, y=None, yaw_deg=None, width=None,
                     offset=None, size=None)
    cfg = with_overrides(load_full_config(overrides=["sim.preset=studio"]), sim={"changes": [shut]})
    bus = LocalBus()
    view = LiveView(cfg, bus, port=0, actors=[], robots=[])
    try:
        first = view.map_builder
        assert first is not None and first.wait(120) and first.result is not None
        pub = bus.publisher(keys.house(cfg.transport.namespace, "actor0"))

        def change(index: int, kind: str = "close_door") -> bytes:
            return wire.encode(HouseChange(actor="actor0", robot=0, t=1.0, env_step=5,
                                           index=index, at_step=0, kind=kind,
                                           target="door:0"))
        pub.put(change(0, "open_door"))               # not what sim.changes[0] says
        pub.put(change(3))                            # no such change
        pub.put(change(0))
        pub.put(change(0))                            # its second env: the same change
        wait_until(lambda: view.step() or view.counts["map_rebuilds"], 10, "a rebuild")
        again = view.map_builder
        assert again is not first and again.wait(120) and again.result is not None
        for _ in range(3):
            view.step()
        assert view.counts["map_rebuilds"] == 1 and view.bad.total == 2
        before, after = first.result.pixels, again.result.pixels
        assert before.shape == after.shape and (before != after).sum() > 0
    finally:
        view.close()
