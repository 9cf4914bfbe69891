"""A minimal Foxglove WebSocket client (the tests and ``dgmem bench live``): connects with the
``foxglove.websocket.v1`` subprotocol (and ``foxglove.sdk.v1``, the name foxglove-sdk 0.30's
server requires for the same protocol; it refuses the old name alone), takes the server's
advertisements, subscribes, and decodes what arrives: protobuf messages through the schema the
server advertised (a FileDescriptorSet, read with google.protobuf's dynamic messages: no
generated code), JSON messages with ``json``.

It runs its own asyncio loop on a thread. ``stall=True`` subscribes and then never reads
again (and asks for a tiny socket receive buffer), as a viewer that froze would: the server's
outbox for it fills while the stack must keep stepping.
"""

from __future__ import annotations

import asyncio
import base64
import json
import re
import socket
import struct
import threading
import time
from collections import Counter, defaultdict, deque
from collections.abc import Callable
from typing import Any

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
_UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")
RETRY_S = 0.05            # the n-th retry waits n * RETRY_S
MAX_RETRIES = 10


def _message_class(schema_name: str, schema_b64: str) -> Any:
    """The protobuf message class of ``schema_name`` from a base64 FileDescriptorSet (how the
    WebSocket protocol carries a protobuf schema)."""
    from dgmem.ops.replay import protobuf_class
    return protobuf_class(schema_name, base64.b64decode(schema_b64))


class FoxgloveClient:
    """Connects to ``ws://host:port``, subscribes to every advertised topic that ``want``
    accepts (all by default), and keeps per topic the count and the last ``keep`` decoded
    messages. ``errors`` holds what could not be decoded (a test asserts it stays empty)."""

    def __init__(self, url: str, want: Callable[[str], bool] | None = None, keep: int = 50,
                 stall: bool = False, decode: bool = True) -> None:
        self.url, self.want, self.keep, self.stall, self.decode = url, want, keep, stall, decode
        self.channels: dict[int, dict[str, Any]] = {}
        self.topics: dict[str, dict[str, Any]] = {}
        self.counts: Counter[str] = Counter()
        self.bytes = 0
        self.messages: dict[str, deque[Any]] = defaultdict(lambda: deque(maxlen=keep))
        self.errors: list[str] = []
        self.subprotocol: str | None = None
        self.connected = threading.Event()
        self.lock = threading.Lock()
        self._subs: dict[int, int] = {}           # subscription id -> channel id
        self._retry: list[tuple[float, int]] = []  # (when, channel id) to subscribe again
        self._tries: Counter[int] = Counter()
        self.resubscribed = 0
        self.status: list[str] = []               # the server's other status messages
        self._classes: dict[int, Any] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="foxglove-client")
        self._thread.start()

    # -- thread side -----------------------------------------------------------------------

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except Exception as exc:  # noqa: BLE001 - reported to the caller, not raised on a thread
            self.errors.append(f"{type(exc).__name__}: {exc}")

    async def _main(self) -> None:
        import websockets
        sock = None
        if self.stall:
            host, port = self.url.split("//", 1)[1].rstrip("/").rsplit(":", 1)
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            sock.connect((host, int(port)))
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS,  # type: ignore[arg-type]
                                      max_size=None, sock=sock,
                                      max_queue=1 if self.stall else 4096,
                                      ping_interval=None) as ws:
            self.subprotocol = ws.subprotocol
            self.connected.set()
            next_id = 0
            while not self._stop.is_set():
                try:
                    msg = await asyncio.wait_for(ws.recv(), 0.05 if self._retry else 0.2)
                except asyncio.TimeoutError:
                    msg = None
                new = self._text(json.loads(msg)) if isinstance(msg, str) else []
                now = time.monotonic()
                due = [cid for t, cid in self._retry if t <= now and cid in self.channels]
                self._retry = [(t, cid) for t, cid in self._retry if t > now]
                new += due
                self.resubscribed += len(due)
                if new:
                    subs = []
                    for cid in new:
                        self._subs[next_id] = cid
                        subs.append({"id": next_id, "channelId": cid})
                        next_id += 1
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    if self.stall:
                        break
                if isinstance(msg, bytes):
                    self._binary(msg)
            while self.stall and not self._stop.is_set():
                await asyncio.sleep(0.1)           # connected, reading nothing

    def _text(self, d: dict[str, Any]) -> list[int]:
        """Handle a JSON op; returns the channel ids to subscribe to."""
        new = []
        if d.get("op") == "advertise":
            for c in d["channels"]:
                with self.lock:
                    self.channels[c["id"]] = c
                    self.topics[c["topic"]] = c
                if self.want is None or self.want(c["topic"]):
                    new.append(c["id"])
        elif d.get("op") == "status":
            # foxglove-sdk 0.30 sends a new channel's advertisement before it registers the
            # channel for this client: a subscription sent at once is refused. Ask again a
            # little later (an app would show that channel empty until it reconnects).
            m = _UNKNOWN_CHANNEL.search(str(d.get("message", "")))
            if m:
                cid = int(m.group(1))
                for sub in [s for s, c in self._subs.items() if c == cid]:
                    del self._subs[sub]
                self._tries[cid] += 1
                if self._tries[cid] <= MAX_RETRIES:
                    self._retry.append((time.monotonic() + RETRY_S * self._tries[cid], cid))
                else:
                    self.errors.append(f"channel {cid}: refused {MAX_RETRIES} times")
            else:
                self.status.append(str(d.get("message", "")))
        elif d.get("op") == "unadvertise":
            with self.lock:
                for cid in d.get("channelIds", []):
                    c = self.channels.pop(cid, None)
                    if c is not None:
                        self.topics.pop(c["topic"], None)
        return new

    def _binary(self, data: bytes) -> None:
        if not data or data[0] != 1:               # 1: message data
            return
        sub, _log_ns = struct.unpack_from("<IQ", data, 1)
        payload = data[13:]
        cid = self._subs.get(sub)
        c = None if cid is None else self.channels.get(cid)
        if cid is None or c is None:
            return
        topic = c["topic"]
        value: Any = None
        if self.decode:
            try:
                if c["encoding"] == "json":
                    value = json.loads(payload)
                elif c["encoding"] == "protobuf":
                    cls = self._classes.get(cid)
                    if cls is None:
                        cls = self._classes[cid] = _message_class(c["schemaName"], c["schema"])
                    value = cls.FromString(payload)
            except Exception as exc:  # noqa: BLE001 - any decode failure is a finding
                self.errors.append(f"{topic}: {type(exc).__name__}: {exc}")
                return
        with self.lock:
            self.counts[topic] += 1
            self.bytes += len(payload)
            self.messages[topic].append(value)

    # -- caller side -----------------------------------------------------------------------

    def wait_connected(self, timeout: float) -> None:
        if not self.connected.wait(timeout):
            raise TimeoutError(f"no WebSocket connection to {self.url} within {timeout} s "
                               f"({'; '.join(self.errors) or 'no error'})")

    def last(self, topic: str) -> list[Any]:
        with self.lock:
            return list(self.messages.get(topic, ()))

    def advertised(self) -> set[str]:
        with self.lock:
            return set(self.topics)

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout)


def wait_for(cond: Callable[[], Any], timeout: float, what: str) -> Any:
    """Poll ``cond`` until truthy (returned) or raise TimeoutError naming ``what``."""
    end = time.monotonic() + timeout
    while True:
        v = cond()
        if v:
            return v
        if time.monotonic() > end:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)
