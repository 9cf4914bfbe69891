"""``python -m dgmem.ops.recorder``: record a namespace's traffic into an MCAP file.

A bag recorder for dgmem: it subscribes to ``dgmem/<ns>/**``, validates each message with
``dgmem.common.wire`` and writes it so that Foxglove opens the file as it is: Foxglove's own message
types (typed by ``foxglove-sdk``: its classes encode the messages, its schemas describe them,
protobuf) for what Foxglove draws, and dgmem's records as JSON with JSON schemas written from
their declarations in ``dgmem.common.messages`` (what ``dgmem replay`` reads). Channels
(docs/protocol.md, "Recording and replay"):

| topic | schema | from |
|---|---|---|
| ``/dgmem/<actor>/camera`` | ``foxglove.CompressedImage`` (protobuf) | ``obs`` image |
| ``/dgmem/<actor>/pose`` | ``foxglove.PoseInFrame`` (protobuf; ``odom_<actor>``) | ``obs`` pose |
| ``/tf`` | ``foxglove.FrameTransforms``: graph -> odom_<actor> -> base_<actor> | ``obs`` pose |
| ``/dgmem/graph/scene`` | ``foxglove.SceneUpdate`` (protobuf): the whole graph | ``graph`` |
| ``/dgmem/graph/scene_changes`` | ``foxglove.SceneUpdate``: changes since then | ``graph`` |
| ``/dgmem/actors/scene`` | ``foxglove.SceneUpdate``: actor arrow, goal, subgoal | ``goal`` |
| ``/dgmem/obs`` | ``dgmem.Observation`` | ``obs`` without image and hidden state |
| ``/dgmem/<actor>/goal`` | ``dgmem.Goal`` | ``goal`` without the feature |
| ``/dgmem/graph`` | ``dgmem.GraphChange`` | ``graph`` |
| ``/dgmem/metrics/<role>/<id>`` | ``dgmem.Metrics`` | ``metrics`` |

The observation's image is stored once, on the camera channel; its MCAP message carries the
observation's ``seq`` as its ``sequence`` and is written just before the ``/dgmem/obs`` record
(same log time), which is how ``dgmem.ops.replay`` joins them. Log time is the receive time and
publish time the message's own ``t`` when it has one. The graph scene is the live view's
(``dgmem.tools.live.scene``), split for a player that seeks: the whole graph every
:data:`SNAPSHOT_S` seconds and at the end on ``/dgmem/graph/scene``, and everything changed
since the last of those on ``/dgmem/graph/scene_changes`` (see :meth:`McapRecorder._scene`).

Why the ``mcap`` writer and not foxglove-sdk's own MCAP writer (tried): the SDK numbers each
channel's messages itself and writes the log time as the publish time, so the camera record
could no longer carry the observation's ``seq`` (the join replay relies on) nor the message's
own time; it also names JSON schemas itself. The SDK's typed messages and schemas are what
the recorder takes from it. An ``obs_batch`` (an actor with K envs) is written as its K
``obs`` records, each under its env id (``<actor>-<k>``), so replay and Foxglove see K robots.

:class:`McapRecorder` is the pure part (bytes in, MCAP records out, no transport); :func:`run`
is the thin service loop around it: one bounded FIFO subscriber drained by the loop, a clean
stop on SIGINT/SIGTERM that finishes the file (summary and indexes) and closes the session.
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import IO, Any

import numpy as np
from foxglove.messages import CompressedImage, FrameTransforms, PoseInFrame, SceneUpdate
from mcap.writer import Writer

from dgmem.common import heartbeat, keys, wire
from dgmem.common.config import Config
from dgmem.common.errors import InvalidInput
from dgmem.common.imageheader import MAX_PIXELS, view_refusal
from dgmem.common.messages import MESSAGES, Message, Obs, ObsBatch, describe, env_owner
from dgmem.common.service import BadInput, run_main
from dgmem.common.signals import stop_on_signals
from dgmem.ops.config import load_full_config
from dgmem.tools.live.scene import GraphModel, marker_update, pose_in_frame, stamp, transforms

log = logging.getLogger("dgmem.recorder")

LIBRARY = "dgmem dgmem.ops.recorder"
OBS_TOPIC = "/dgmem/obs"
GRAPH_TOPIC = "/dgmem/graph"
MASK32 = 0xFFFFFFFF          # MCAP's message sequence is a uint32

# -- schemas --------------------------------------------------------------------------------
# Foxglove's own message types, typed by foxglove-sdk (protobuf; earlier recorders wrote
# hand-written JSON schemas of two of them: dgmem replay still reads those recordings)
FOXGLOVE_TYPES: dict[str, Any] = {c.get_schema().name: c for c in (
    CompressedImage, PoseInFrame, FrameTransforms, SceneUpdate)}
SCENE_TOPIC = "/dgmem/graph/scene"
SCENE_CHANGES_TOPIC = "/dgmem/graph/scene_changes"
ACTORS_TOPIC = "/dgmem/actors/scene"
SCENE_HZ = 2.0
SNAPSHOT_S = 10.0

# Array fields in JSON: the wire's own layout, with the bytes in base64.
_ARRAY_JSON = {"type": "object", "properties": {
    "dtype": {"type": "string"}, "shape": {"type": "array", "items": {"type": "integer"}},
    "data": {"type": "string", "contentEncoding": "base64",
             "description": "little-endian, C order"}}}
_KIND_JSON: dict[str, dict[str, Any]] = {
    "int": {"type": "integer"}, "float": {"type": "number"}, "bool": {"type": "boolean"},
    "str": {"type": "string"}, "bytes": {"type": "string", "contentEncoding": "base64"},
    "floats": {"type": "array", "items": {"type": "number"}},
    "map": {"type": "object", "additionalProperties": {"type": "number"}},
    "array": _ARRAY_JSON,
}

# Which wire fields each dgmem channel leaves out (the image has its own channel; the GRU
# state and a goal's feature are learner-side detail nobody replays or plots).
DGMEM_KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "obs": ("dgmem.Observation", ("image", "hidden")),
    "goal": ("dgmem.Goal", ("feature",)),
    "graph": ("dgmem.GraphChange", ()),
    "house": ("dgmem.HouseChange", ()),
    "metrics": ("dgmem.Metrics", ()),
}


def json_schema(kind: str) -> dict[str, Any]:
    """The JSON schema of one dgmem channel, written from its declaration in
    ``dgmem.common.messages``."""
    title, leave_out = DGMEM_KINDS[kind]
    cls = MESSAGES[kind]
    fields = [f for f in describe(cls) if f.name not in leave_out]
    props = {f.name: {**_KIND_JSON[f.kind], "description": f.doc} for f in fields}
    required = [f.name for f in fields if not f.optional]
    if kind == "obs":
        props["image_format"] = {"type": "string", "description": "format of the image on "
                                 "/dgmem/<actor>/camera (the message whose sequence is seq)"}
        required.append("image_format")
    return {"title": title, "description": f"dgmem wire message `{kind}` ({cls.where})",
            "type": "object", "properties": props, "required": required}


def _jsonable(kind: str, m: Message) -> dict[str, Any]:
    leave_out = DGMEM_KINDS[kind][1]
    out: dict[str, Any] = {}
    for f in describe(MESSAGES[kind]):
        v = getattr(m, f.name)
        if f.name in leave_out or v is None:
            continue
        if f.kind == "array":
            a = np.ascontiguousarray(v, dtype=np.dtype(f.dtype).newbyteorder("<"))
            v = {"dtype": f.dtype, "shape": list(a.shape),
                 "data": base64.b64encode(a.tobytes()).decode("ascii")}
        elif f.kind == "bytes":
            v = base64.b64encode(v).decode("ascii")
        elif f.kind == "map":
            v = dict(v)
        out[f.name] = v
    return out


def image_format(data: bytes) -> str:
    """``jpeg``, ``png`` or ``webp`` from the magic bytes (the wire allows JPEG or PNG)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "png"
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp"
    return "jpeg"


def _dumps(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


class McapRecorder:
    """Validated dgmem messages in, MCAP JSON records out; no transport (the loop feeds it).

    ``handle(key, payload, recv_ns)`` decodes one sample and writes its records; it returns
    False when the message was dropped (undecodable) or is not one this recorder keeps."""

    def __init__(self, out: IO[bytes], namespace: str, max_bytes: int = 16 << 20,
                 max_image_pixels: int = MAX_PIXELS) -> None:
        self.ns = keys.check_name(namespace, "namespace")
        self.prefix = f"{keys.ROOT}/{self.ns}/"
        self.max_bytes = max_bytes
        self.max_image_pixels = max_image_pixels
        self.writer = Writer(out)
        self.writer.start(profile="", library=LIBRARY)
        self.writer.add_metadata("dgmem", {"namespace": self.ns,
                                           "wire_version": str(wire.VERSION),
                                           "recorder": LIBRARY})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()      # messages written per topic
        self.skipped: Counter[str] = Counter()     # valid keys this recorder does not keep
        self.bad = BadInput()          # undecodable: counted by reason, logged once per key
        self.finished = False
        self.model = GraphModel()          # the graph scene, from the recorded changes
        self._next_delta = 0
        self._next_snapshot = 0
        self._last_ns = 0
        self._since_nodes: set[int] = set()
        self._since_edges: set[tuple[int, int]] = set()
        self._since_removed: set[str] = set()
        self._changes_due = False
        self._channel(OBS_TOPIC, "dgmem.Observation")  # always there: marks a dgmem recording

    def _schema(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            typed = FOXGLOVE_TYPES.get(name)
            if typed is not None:
                fs = typed.get_schema()
                sid = self.writer.register_schema(name=fs.name, encoding=fs.encoding,
                                                  data=bytes(fs.data))
            else:
                doc = json_schema(next(k for k, (t, _) in DGMEM_KINDS.items() if t == name))
                sid = self.writer.register_schema(name=name, encoding="jsonschema",
                                                  data=_dumps(doc))
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            encoding = "protobuf" if schema in FOXGLOVE_TYPES else "json"
            cid = self._channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=self._schema(schema))
        return cid

    def _write(self, topic: str, schema: str, obj: dict[str, Any], log_ns: int, pub_ns: int,
               sequence: int = 0) -> None:
        self._put(topic, schema, _dumps(obj), log_ns, pub_ns, sequence)

    def _typed(self, topic: str, msg: Any, log_ns: int, pub_ns: int, sequence: int = 0) -> None:
        """A Foxglove message typed by foxglove-sdk, protobuf-encoded by its own class."""
        self._put(topic, type(msg).get_schema().name, msg.encode(), log_ns, pub_ns, sequence)

    def _put(self, topic: str, schema: str, data: bytes, log_ns: int, pub_ns: int,
             sequence: int) -> None:
        self.writer.add_message(channel_id=self._channel(topic, schema), log_time=log_ns,
                                data=data, publish_time=pub_ns, sequence=sequence & MASK32)
        self.counts[topic] += 1

    def handle(self, key: str, payload: bytes, recv_ns: int) -> bool:
        key = str(key)
        parts = key[len(self.prefix):].split("/") if key.startswith(self.prefix) else []
        kind = {("obs", 2): "obs", ("goal", 2): "goal", ("graph", 2): "graph",
                ("house", 2): "house", ("metrics", 3): "metrics"}.get(
                    (parts[0], len(parts)) if parts else ("", 0))
        if kind is None:
            self.skipped[parts[0] if parts else "foreign"] += 1
            return False
        try:
            m: Any = (wire.decode_any((Obs, ObsBatch), payload, self.max_bytes) if kind == "obs"
                      else wire.decode(MESSAGES[kind], payload, self.max_bytes))
            if kind == "goal" and m.actor != parts[1] and not env_owner(m.actor, parts[1]):
                raise wire.WireError("bad_field", f"actor {m.actor!r} differs from key {key}")
            if kind in ("obs", "house") and m.actor != parts[1]:
                raise wire.WireError("bad_field", f"actor {m.actor!r} differs from key {key}")
            if kind == "metrics" and (m.role, m.id) != (parts[1], parts[2]):
                raise wire.WireError("bad_field", f"role/id differ from key {key}")
        except wire.WireError as exc:
            self.bad.drop(key, exc.reason, str(exc))
            return False
        t = getattr(m, "t", 0.0)
        pub_ns = round(t * 1e9) if t > 0 else recv_ns
        if kind == "obs":       # K envs of an obs_batch: one record per env
            written = 0
            for o in (m.obs if isinstance(m, ObsBatch) else [m]):
                if self._view_ok(key, o):
                    self._write_obs(o, recv_ns, round(o.t * 1e9) if o.t > 0 else recv_ns)
                    written += 1
            if not written:
                return False
        elif kind == "goal":
            self._write(f"/dgmem/{m.actor}/goal", "dgmem.Goal", _jsonable("goal", m),
                        recv_ns, pub_ns)
            self._typed(ACTORS_TOPIC, marker_update(m.actor, m.goal, m.subgoal, self.model,
                                                    recv_ns), recv_ns, pub_ns)
        elif kind == "house":       # a change of the simulated house: when the door shut
            self._write(f"/dgmem/{m.actor}/house_change", "dgmem.HouseChange",
                        _jsonable("house", m), recv_ns, pub_ns)
        elif kind == "graph":
            self._write(GRAPH_TOPIC, "dgmem.GraphChange", _jsonable("graph", m), recv_ns, pub_ns)
            self.model.apply(m)
            self._since(m)
        else:
            self._write(f"/dgmem/metrics/{m.role}/{m.id}", "dgmem.Metrics",
                        _jsonable("metrics", m), recv_ns, pub_ns)
        self._scene(recv_ns)
        return True

    def _since(self, ch: Any) -> None:
        """What changed since the last snapshot (the cumulative changes' content)."""
        if ch.event == "node" and ch.node >= 0:
            self._since_nodes.add(ch.node)
        elif ch.event in ("edge", "edge_removed") and ch.a >= 0 and ch.b >= 0:
            key = (min(ch.a, ch.b), max(ch.a, ch.b))
            if ch.event == "edge":
                self._since_edges.add(key)
                self._since_removed.discard(f"edge/{key[0]}-{key[1]}")
            else:
                self._since_edges.discard(key)
                self._since_removed.add(f"edge/{key[0]}-{key[1]}")

    def _scene(self, now_ns: int, final: bool = False) -> None:
        """The graph scene when due, for a player that seeks (which shows the last message of
        each topic before the seek point): the whole graph on :data:`SCENE_TOPIC` every
        :data:`SNAPSHOT_S` seconds of log time (longer for a big graph) and at the end, and on
        :data:`SCENE_CHANGES_TOPIC`, at most :data:`SCENE_HZ` times a second, everything
        changed since that snapshot: the two last messages are the graph at any point."""
        self._last_ns = max(self._last_ns, now_ns)
        if not self.model.nodes and not self.model.pending():
            return
        if final or now_ns >= self._next_snapshot:
            period = max(SNAPSHOT_S, self.model.size() / 1000)
            self._next_snapshot = now_ns + round(period * 1e9)
            self._next_delta = now_ns + round(1e9 / SCENE_HZ)
            self._typed(SCENE_TOPIC, self.model.snapshot(now_ns), now_ns, now_ns)
            self._since_nodes, self._since_edges, self._since_removed = set(), set(), set()
            self._changes_due = False
        elif self.model.pending():
            self.model.clear_pending()             # this method keeps its own account
            self._changes_due = True
        if self._changes_due and now_ns >= self._next_delta:
            self._next_delta = now_ns + round(1e9 / SCENE_HZ)
            self._changes_due = False
            self._typed(SCENE_CHANGES_TOPIC, self.model.update(
                self._since_nodes, self._since_edges, self._since_removed, now_ns),
                now_ns, now_ns)

    def _view_ok(self, key: str, o: Obs) -> bool:
        """The memory service's own header check of an observation's image (JPEG or PNG, at
        most ``memory.max_image_pixels``, the size its message declares): an observation the
        memory would refuse for its image is counted and not recorded, so a recording holds no
        image the memory refused."""
        refused = view_refusal(o.image, o.width, o.height, self.max_image_pixels)
        if refused is not None:
            self.bad.drop(key, refused.reason, str(refused))
        return refused is None

    def _write_obs(self, m: Obs, log_ns: int, pub_ns: int) -> None:
        actor, seq, t_ns = m.actor, m.seq, round(m.t * 1e9)
        fmt = image_format(m.image)
        # the camera record first: replay pairs it with the /dgmem/obs record that follows
        self._typed(f"/dgmem/{actor}/camera",
                    CompressedImage(timestamp=stamp(t_ns), frame_id=f"camera_{actor}",
                                    data=m.image, format=fmt), log_ns, pub_ns, seq)
        self._typed(f"/dgmem/{actor}/pose", pose_in_frame(actor, list(m.pose), t_ns),
                    log_ns, pub_ns, seq)
        self._typed("/tf", transforms(None, {actor: list(m.pose)}, t_ns), log_ns, pub_ns, seq)
        self._write(OBS_TOPIC, "dgmem.Observation",
                    {**_jsonable("obs", m), "image_format": fmt}, log_ns, pub_ns, seq)

    def finish(self) -> None:
        """Write the summary and indexes (the file is complete after this)."""
        if not self.finished:
            self.finished = True
            if self.model.nodes:
                self._scene(self._last_ns, final=True)    # the whole graph, last
            self.writer.finish()

    def summary(self) -> str:
        """One line: messages per channel, then the dropped and skipped counts."""
        chans = " ".join(f"{t}={n}" for t, n in sorted(self.counts.items()))
        bad = ",".join(f"{r}={n}" for r, n in sorted(self.bad.counts.items()))
        skipped = ",".join(f"{k}={n}" for k, n in sorted(self.skipped.items()))
        return (f"recorded {sum(self.counts.values())} messages: {chans or 'none'}; "
                f"dropped {self.bad.total}{f' ({bad})' if bad else ''}; "
                f"not recorded {sum(self.skipped.values())}{f' ({skipped})' if skipped else ''}")


def run(cfg: Config, out: str | Path, namespace: str | None = None, connect: str | None = None,
        stop: threading.Event | None = None) -> McapRecorder:
    """Record ``dgmem/<ns>/**`` into ``out`` until ``stop`` (SIGINT/SIGTERM by default) is set.

    Prints ``recording <key> to <out>`` on stdout once the subscriber is declared (the
    supervisor and tests wait for it) and the one-line summary on exit."""
    # imported here so that dgmem.ops.replay (which reads this module's names) needs no zenoh
    from dgmem.common.transport import channel_subscriber, open_client

    ns = namespace or cfg.transport.namespace
    keys.check_name(ns, "namespace")
    if stop is None:
        stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open_client(cfg.transport, connect, identity="recorder") as session:
        kept = keep_previous(out)
        if kept is not None:
            log.warning("%s exists; moved it to %s", out, kept)
        with out.open("wb") as f:
            rec = McapRecorder(f, ns, cfg.transport.max_message_bytes,
                               cfg.memory.max_image_pixels)
            sub = channel_subscriber(session, keys.everything(ns), cfg.transport.queue_size)
            print(f"recording {keys.everything(ns)} to {out}", flush=True)
            try:
                beat = heartbeat.current()
                while not stop.is_set():
                    # messages taken so far, recorded or dropped: what a caller can wait for
                    beat.counters["messages"] = sum(rec.counts.values()) + rec.bad.total
                    beat.beat()
                    if not _drain(sub, rec, 1024):
                        time.sleep(0.002)
                # what was queued at the stop (bounded: publishers may still be sending)
                _drain(sub, rec, cfg.transport.queue_size)
                sub.undeclare()
            finally:
                rec.finish()             # summary and indexes: the file is complete
    print(rec.summary(), flush=True)
    return rec


def keep_previous(out: Path) -> Path | None:
    """Move an existing ``out`` aside to ``<stem>.<n><suffix>``: a recorder the supervisor
    restarts must not overwrite what it wrote before. Returns where it went."""
    if not out.exists():
        return None
    n = 1
    while (dst := out.with_name(f"{out.stem}.{n}{out.suffix}")).exists():
        n += 1
    out.rename(dst)
    return dst


def _drain(sub: Any, rec: McapRecorder, limit: int | None) -> int:
    n = 0
    while limit is None or n < limit:
        sample = sub.try_recv()
        if sample is None:
            break
        n += 1
        rec.handle(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns())
    return n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.ops.recorder",
                                description="record a dgmem namespace into an MCAP file")
    p.add_argument("--out", metavar="FILE.mcap", required=True)
    p.add_argument("--namespace", metavar="NS", default=None,
                   help="namespace to record (default: transport.namespace)")
    p.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="router endpoint (default: transport.connect or transport.router)")
    p.add_argument("--config", metavar="FILE")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[])
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    cfg = load_full_config(args.config, args.set)
    if Path(args.out).is_dir():
        raise InvalidInput(f"--out {args.out!r} is a directory; give a file name")
    run(cfg, args.out, args.namespace, args.connect)
    return 0


if __name__ == "__main__":
    run_main(main)
