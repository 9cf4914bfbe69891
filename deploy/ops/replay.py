"""``dgmem replay FILE.mcap``: rebuild a graph offline from a recording.

Reads the ``/dgmem/obs`` records of a file written by ``dgmem.ops.recorder`` (each joined with
its image on ``/dgmem/<actor>/camera``: the camera message written just before it, whose MCAP
sequence is the observation's ``seq``: a ``foxglove.CompressedImage`` in protobuf, decoded by
the schema stored in the file, or in JSON with base64 data as earlier recorders wrote it,
``tests/fixtures/v0_1_0/``), validates each one as the wire message it was (an
:class:`~dgmem.common.messages.Obs`), and feeds it to a fresh DGMem through the memory service's own
ingest path, :meth:`Coach.ingest` (the actor's feature when it sent one, scored on its image).

Order: the order the recorder received them, which is the order the memory service ingested
them. Per actor that is ``seq`` order, since each actor publishes reliably on one key and
Zenoh keeps one publisher's order; a supervisor-restarted actor starts again at seq 0, so a
sort by seq would merge its two lives (such restarts are counted, not reordered).
"""

from __future__ import annotations

import base64
import binascii
import itertools
import json
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import msgpack
from mcap.reader import make_reader

from dgmem.common import wire
from dgmem.common.config import Config, save_config
from dgmem.common.errors import InvalidInput
from dgmem.common.messages import Obs
from dgmem.common.robot import ACTION_NAMES
from dgmem.ops.recorder import OBS_TOPIC

CAMERA_SCHEMA = "foxglove.CompressedImage"
OBS_SCHEMA = "dgmem.Observation"


class InvalidRecording(InvalidInput):
    """A file that is missing, not MCAP, truncated, corrupt or not a dgmem recording."""


def _camera_actor(topic: str) -> str | None:
    parts = topic.split("/")
    if len(parts) == 4 and parts[:2] == ["", "dgmem"] and parts[3] == "camera":
        return parts[2]
    return None


def _to_wire(rec: dict[str, Any], image: bytes) -> bytes:
    """The wire ``obs`` message a ``dgmem.Observation`` record came from (for validation)."""
    m = {k: v for k, v in rec.items() if k != "image_format"}
    feat = m.get("feature")
    if isinstance(feat, dict) and isinstance(feat.get("data"), str):
        m["feature"] = {**feat, "data": base64.b64decode(feat["data"], validate=True)}
    return msgpack.packb({**m, "v": wire.VERSION, "type": "obs", "image": image},
                         use_bin_type=True)


def read_observations(path: str | Path) -> Iterator[Obs]:
    """The validated ``obs`` messages of a recording, in recorded order (``image`` is b""
    when its camera record is missing). :class:`InvalidRecording` on a file that is not a
    complete dgmem recording."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            yield from _read(path, f)
    except OSError as exc:
        raise InvalidRecording(f"cannot read recording {str(path)!r}: {exc.strerror}") from None


def _read(path: Path, f: IO[bytes]) -> Iterator[Obs]:
    try:
        reader = make_reader(f, validate_crcs=True)
    except Exception as exc:  # noqa: BLE001 - mcap raises many kinds on damaged input
        raise InvalidRecording(f"{path} is not an MCAP file ({type(exc).__name__})") from None
    try:
        summary = reader.get_summary()
    except Exception as exc:  # noqa: BLE001
        raise InvalidRecording(
            f"{path} is truncated or corrupt: its MCAP summary does not read "
            f"({type(exc).__name__}; was the recorder killed? `mcap recover` can repair "
            f"it)") from None
    if summary is None:
        raise InvalidRecording(f"{path} has no MCAP summary: not a finished dgmem recording")
    topics = {c.topic: summary.schemas.get(c.schema_id) for c in summary.channels.values()}
    obs_schema = topics.get(OBS_TOPIC)
    if obs_schema is None or obs_schema.name != OBS_SCHEMA:
        raise InvalidRecording(f"{path} is not a dgmem recording: no {OBS_TOPIC} channel "
                               f"with schema {OBS_SCHEMA}")
    cameras = [t for t, s in topics.items()
               if _camera_actor(t) and s is not None and s.name == CAMERA_SCHEMA]
    pending: dict[str, tuple[int, bytes]] = {}       # actor -> (sequence, image)
    decoders: dict[int, Any] = {}                    # protobuf camera channel -> message class
    index = -1
    try:
        for schema, channel, message in reader.iter_messages(
                topics=[OBS_TOPIC, *cameras], log_time_order=False):
            index += 1
            if channel.topic != OBS_TOPIC:
                pending[_camera_actor(channel.topic) or ""] = (
                    message.sequence, _camera_image(channel, schema, message.data, decoders))
                continue
            data = json.loads(message.data)
            if not isinstance(data, dict):
                raise InvalidRecording(f"{path}: message {index} on {OBS_TOPIC} is not "
                                       f"a JSON object")
            seq, jpeg = pending.pop(str(data.get("actor")), (-1, b""))
            image = jpeg if seq == message.sequence else b""
            try:
                yield wire.decode(Obs, _to_wire(data, image), 1 << 62)
            except wire.WireError as exc:
                raise InvalidRecording(f"{path}: message {index} on {OBS_TOPIC} is not a "
                                       f"valid observation ({exc})") from None
    except InvalidRecording:
        raise
    except (ValueError, binascii.Error) as exc:   # JSON, base64, protobuf (ValueErrors)
        raise InvalidRecording(f"{path}: message {index} is not valid JSON/base64/protobuf "
                               f"({type(exc).__name__})") from None
    except Exception as exc:  # noqa: BLE001 - CRC mismatch, bad chunk compression, cut records
        raise InvalidRecording(f"{path} is corrupt after message {index} "
                               f"({type(exc).__name__}: {exc})") from None


def _camera_image(channel: Any, schema: Any, data: bytes, decoders: dict[int, Any]) -> bytes:
    """The image bytes of one camera record: protobuf (``foxglove.CompressedImage`` as
    foxglove-sdk types it, decoded through the FileDescriptorSet the file carries: no
    generated code, nothing of the SDK needed to read) or JSON with base64 ``data`` (older
    recorders, tests/fixtures/v0_1_0/). A record that does not decode is a ValueError."""
    if channel.message_encoding == "json":
        doc = json.loads(data)
        return base64.b64decode(doc.get("data", "") if isinstance(doc, dict) else "",
                                validate=True)
    if channel.message_encoding != "protobuf" or schema is None:
        raise ValueError(f"camera channel {channel.topic} has encoding "
                         f"{channel.message_encoding!r}")
    cls = decoders.get(channel.id)
    if cls is None:
        cls = decoders[channel.id] = protobuf_class(schema.name, schema.data)
    try:
        return bytes(cls.FromString(data).data)
    except Exception as exc:  # noqa: BLE001 - protobuf's DecodeError and kin
        raise ValueError(f"bad protobuf on {channel.topic}: {exc}") from None


def protobuf_class(name: str, descriptor_set: bytes) -> Any:
    """The protobuf message class ``name`` from a serialized FileDescriptorSet (an MCAP
    schema record of encoding ``protobuf``)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def replay(path: str | Path, cfg: Config, run_dir: str | Path,
           n_actions: int = len(ACTION_NAMES)) -> dict[str, Any]:
    """Feed a recording's observations to a fresh DGMem in ``run_dir`` (its graph.db), through
    the memory service's ingest path (:meth:`Coach.ingest`, so goals, rewards and the graph
    evolve as they did in the service).

    Returns ``nodes``, ``edges``, ``observations`` (fed), ``rejected`` (by error: input DGMem
    declined, as the memory service would drop it), ``actors``, ``restarts`` (an actor's seq
    went back), ``gaps`` (seq skipped), ``recording``, ``graph`` and ``wall_s``."""
    # DGMem and its encoders are heavy imports; keep them out of the recorder's import path.
    from dgmem.services.memory.coach import Coach
    from dgmem.services.memory.runs import open_memory

    run_dir = Path(run_dir)
    db = run_dir / "graph.db"
    if db.exists():
        raise InvalidInput(f"{db} already exists; replay builds a fresh graph, so give a new "
                           f"--run-dir")
    obs = read_observations(path)
    first = next(obs, None)       # reads the summary: a bad file fails before graph.db exists
    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, run_dir / "config.toml")
    mem = open_memory(cfg, run_dir, scene=cfg.sim.preset, n_actions=n_actions)
    coach = Coach.from_config(mem, cfg)
    t0 = time.monotonic()
    fed, rejected, restarts, gaps = 0, Counter[str](), 0, 0
    last: dict[str, int] = {}
    try:
        for m in itertools.chain([first] if first is not None else [], obs):
            prev = last.get(m.actor)
            if prev is not None and m.seq <= prev:
                restarts += 1
            elif prev is not None and m.seq > prev + 1:
                gaps += 1
            last[m.actor] = m.seq
            try:
                coach.ingest(m)
                fed += 1
            except InvalidInput as exc:
                rejected[type(exc).__name__] += 1
        st = mem.stats()
    finally:
        mem.close()
    return {"recording": str(path), "graph": str(db), "nodes": st["nodes"], "edges": st["edges"],
            "observations": fed, "rejected": dict(rejected), "actors": len(last),
            "restarts": restarts, "gaps": gaps, "wall_s": round(time.monotonic() - t0, 3)}


def default_run_dir(path: str | Path) -> Path:
    """``<recording's folder>/replay``: beside DIR/recording.mcap, DIR/replay/graph.db."""
    return Path(path).resolve().parent / "replay"

