"""``python -m deploy.recorder``: record a namespace's traffic into an MCAP file.

A bag recorder for dgmem: it subscribes to ``dgmem/<ns>/**``, validates each message with
``common.wire`` and writes it as JSON (with JSON schemas) so that Foxglove opens the file as it
is. Channels (docs/protocol.md, "Recording and replay"):

| topic | schema | from |
|---|---|---|
| ``/dgmem/<actor>/camera`` | ``foxglove.CompressedImage`` | ``obs`` image |
| ``/dgmem/<actor>/pose`` | ``foxglove.PoseInFrame`` (frame ``odom_<actor>``) | ``obs`` pose |
| ``/dgmem/obs`` | ``dgmem.Observation`` | ``obs`` without image and hidden state |
| ``/dgmem/<actor>/goal`` | ``dgmem.Goal`` | ``goal`` without the feature |
| ``/dgmem/graph`` | ``dgmem.GraphChange`` | ``graph`` |
| ``/dgmem/metrics/<role>/<id>`` | ``dgmem.Metrics`` | ``metrics`` |

The observation's image is stored once, on the camera channel; its MCAP message carries the
observation's ``seq`` as its ``sequence`` and is written just before the ``/dgmem/obs`` record
(same log time), which is how ``deploy.replay`` joins them. Log time is the receive time and
publish time the message's own ``t`` when it has one. An ``obs_batch`` (an actor with K envs)
is written as its K ``obs`` records, each under its env id (``<actor>-<k>``), so replay and
Foxglove see K robots.

:class:`McapRecorder` is the pure part (bytes in, MCAP records out, no transport); :func:`run`
is the thin service loop around it: one bounded FIFO subscriber drained by the loop, a clean
stop on SIGINT/SIGTERM that finishes the file (summary and indexes) and closes the session.
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import math
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import Writer

from common import heartbeat, keys, wire
from common.config import Config, load_config
from common.errors import InvalidInput
from common.messages import MESSAGES, Message, Obs, ObsBatch, describe, env_owner
from common.service import BadInput, run_main, stop_on_signals

log = logging.getLogger("dgmem.recorder")

LIBRARY = "dgmem deploy.recorder"
OBS_TOPIC = "/dgmem/obs"
GRAPH_TOPIC = "/dgmem/graph"
MASK32 = 0xFFFFFFFF          # MCAP's message sequence is a uint32

# -- JSON schemas ---------------------------------------------------------------------------
_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VEC = {n: {"type": "number"} for n in "xyz"}

# The Foxglove schemas (github.com/foxglove/schemas, schemas/jsonschema/), written out here
# rather than taken from a package: two small documents do not justify a dependency.
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.CompressedImage": {
        "title": "foxglove.CompressedImage", "description": "A compressed image",
        "type": "object",
        "properties": {
            "timestamp": {**_TIME, "description": "Timestamp of image"},
            "frame_id": {"type": "string", "description": "Frame of reference for the image"},
            "data": {"type": "string", "contentEncoding": "base64",
                     "description": "Compressed image data"},
            "format": {"type": "string", "description": "Image format (jpeg, png, webp)"},
        },
    },
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "description": "A timestamped pose for an object or reference frame in 3D space",
        "type": "object",
        "properties": {
            "timestamp": {**_TIME, "description": "Timestamp of pose"},
            "frame_id": {"type": "string",
                         "description": "Frame of reference for pose position and orientation"},
            "pose": {"title": "foxglove.Pose", "type": "object", "properties": {
                "position": {"title": "foxglove.Vector3", "type": "object", "properties": _VEC},
                "orientation": {"title": "foxglove.Quaternion", "type": "object",
                                "properties": {**_VEC, "w": {"type": "number"}}},
            }},
        },
    },
}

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
    "metrics": ("dgmem.Metrics", ()),
}


def json_schema(kind: str) -> dict[str, Any]:
    """The JSON schema of one dgmem channel, written from its declaration in
    ``common.messages``."""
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


def _stamp(t: float) -> dict[str, int]:
    ns = max(0, round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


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

    def __init__(self, out: IO[bytes], namespace: str, max_bytes: int = 16 << 20) -> None:
        self.ns = keys.check_name(namespace, "namespace")
        self.prefix = f"{keys.ROOT}/{self.ns}/"
        self.max_bytes = max_bytes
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
        self._channel(OBS_TOPIC, "dgmem.Observation")  # always there: marks a dgmem recording

    def _schema(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            doc = FOXGLOVE_SCHEMAS.get(name)
            if doc is None:
                doc = json_schema(next(k for k, (t, _) in DGMEM_KINDS.items() if t == name))
            sid = self._schemas[name] = self.writer.register_schema(
                name=name, encoding="jsonschema", data=_dumps(doc))
        return sid

    def _channel(self, topic: str, schema: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding="json", schema_id=self._schema(schema))
        return cid

    def _write(self, topic: str, schema: str, obj: dict[str, Any], log_ns: int, pub_ns: int,
               sequence: int = 0) -> None:
        self.writer.add_message(channel_id=self._channel(topic, schema), log_time=log_ns,
                                data=_dumps(obj), publish_time=pub_ns,
                                sequence=sequence & MASK32)
        self.counts[topic] += 1

    def handle(self, key: str, payload: bytes, recv_ns: int) -> bool:
        key = str(key)
        parts = key[len(self.prefix):].split("/") if key.startswith(self.prefix) else []
        kind = {("obs", 2): "obs", ("goal", 2): "goal", ("graph", 2): "graph",
                ("metrics", 3): "metrics"}.get((parts[0], len(parts)) if parts else ("", 0))
        if kind is None:
            self.skipped[parts[0] if parts else "foreign"] += 1
            return False
        try:
            m: Any = (wire.decode_any((Obs, ObsBatch), payload, self.max_bytes) if kind == "obs"
                      else wire.decode(MESSAGES[kind], payload, self.max_bytes))
            if kind == "goal" and m.actor != parts[1] and not env_owner(m.actor, parts[1]):
                raise wire.WireError("bad_field", f"actor {m.actor!r} differs from key {key}")
            if kind == "obs" and m.actor != parts[1]:
                raise wire.WireError("bad_field", f"actor {m.actor!r} differs from key {key}")
            if kind == "metrics" and (m.role, m.id) != (parts[1], parts[2]):
                raise wire.WireError("bad_field", f"role/id differ from key {key}")
        except wire.WireError as exc:
            self.bad.drop(key, exc.reason, str(exc))
            return False
        t = getattr(m, "t", 0.0)
        pub_ns = round(t * 1e9) if t > 0 else recv_ns
        if kind == "obs" and isinstance(m, ObsBatch):     # K envs: one record per env
            for o in m.obs:
                self._write_obs(o, recv_ns, round(o.t * 1e9) if o.t > 0 else recv_ns)
        elif kind == "obs":
            self._write_obs(m, recv_ns, pub_ns)
        elif kind == "goal":
            self._write(f"/dgmem/{m.actor}/goal", "dgmem.Goal", _jsonable("goal", m),
                        recv_ns, pub_ns)
        elif kind == "graph":
            self._write(GRAPH_TOPIC, "dgmem.GraphChange", _jsonable("graph", m), recv_ns, pub_ns)
        else:
            self._write(f"/dgmem/metrics/{m.role}/{m.id}", "dgmem.Metrics",
                        _jsonable("metrics", m), recv_ns, pub_ns)
        return True

    def _write_obs(self, m: Obs, log_ns: int, pub_ns: int) -> None:
        actor, seq, stamp = m.actor, m.seq, _stamp(m.t)
        fmt = image_format(m.image)
        # the camera record first: replay pairs it with the /dgmem/obs record that follows
        self._write(f"/dgmem/{actor}/camera", "foxglove.CompressedImage",
                    {"timestamp": stamp, "frame_id": f"camera_{actor}",
                     "data": base64.b64encode(m.image).decode("ascii"), "format": fmt},
                    log_ns, pub_ns, seq)
        x, y, z, yaw = m.pose
        self._write(f"/dgmem/{actor}/pose", "foxglove.PoseInFrame",
                    {"timestamp": stamp, "frame_id": f"odom_{actor}",
                     "pose": {"position": {"x": x, "y": y, "z": z},
                              # yaw about +z: q = (0, 0, sin(yaw/2), cos(yaw/2))
                              "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2),
                                              "w": math.cos(yaw / 2)}}},
                    log_ns, pub_ns, seq)
        self._write(OBS_TOPIC, "dgmem.Observation",
                    {**_jsonable("obs", m), "image_format": fmt}, log_ns, pub_ns, seq)

    def finish(self) -> None:
        """Write the summary and indexes (the file is complete after this)."""
        if not self.finished:
            self.finished = True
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
    # imported here so that deploy.replay (which reads this module's names) needs no zenoh
    from common.transport import channel_subscriber, open_client

    ns = namespace or cfg.transport.namespace
    keys.check_name(ns, "namespace")
    stop = stop if stop is not None else stop_on_signals(threading.Event())
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open_client(cfg.transport, connect) as session:
        kept = keep_previous(out)
        if kept is not None:
            log.warning("%s exists; moved it to %s", out, kept)
        with out.open("wb") as f:
            rec = McapRecorder(f, ns, cfg.transport.max_message_bytes)
            sub = channel_subscriber(session, keys.everything(ns), cfg.transport.queue_size)
            print(f"recording {keys.everything(ns)} to {out}", flush=True)
            try:
                while not stop.is_set():
                    heartbeat.beat()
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
    p = argparse.ArgumentParser(prog="python -m deploy.recorder",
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
    cfg = load_config(args.config, args.set)
    if Path(args.out).is_dir():
        raise InvalidInput(f"--out {args.out!r} is a directory; give a file name")
    run(cfg, args.out, args.namespace, args.connect)
    return 0


if __name__ == "__main__":
    run_main(main)
