"""The wire protocol: MessagePack messages, each validated on receipt (docs/protocol.md).

Every message is a MessagePack map with ``"v"`` (schema version, now 1) and ``"type"``.
Arrays travel as ``{"dtype": "float32", "shape": [..], "data": <raw little-endian bytes>}``;
nothing is ever unpickled. :func:`decode` checks types, dtypes, shapes, sizes and that numbers
are finite, and raises :class:`WireError` (with a short ``reason`` for counting) on anything
else, so a service can log, count and drop it and carry on.

The schemas below are also the source of docs/protocol.md (``dgmem protocol`` prints the
tables; a test keeps the page in step).
"""

from __future__ import annotations

import math
import re
import sys
import warnings
from dataclasses import dataclass
from typing import Annotated, Any

import msgpack
import msgspec
import numpy as np

from common.errors import InvalidInput

VERSION = 1
MAX_DIM = 1 << 20
_DTYPES = {name: np.dtype(name).newbyteorder("<") for name in ("float32", "int64", "bool")}


class WireError(InvalidInput):
    """A message that fails validation; ``reason`` is a short label for metrics."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class Field:
    """One field: ``kind`` is int, float, bool, str, bytes, array, floats (list of numbers),
    map or list; arrays name their dtype and rank."""

    name: str
    kind: str
    doc: str
    optional: bool = False
    dtype: str = ""
    rank: int = 0
    lo: float = -math.inf
    hi: float = math.inf
    max_len: int = 0


def _f(name, kind, doc, **kw) -> Field:
    return Field(name, kind, doc, **kw)


ACTOR = _f("actor", "str", "actor id (one key chunk: letters, digits, '-', '_')", max_len=64)

SCHEMAS: dict[str, tuple[str, list[Field]]] = {
    "obs": ("actor -> memory, `dgmem/<ns>/obs/<actor>`, one per step, reliable", [
        ACTOR,
        _f("seq", "int", "step number of this actor, from 0, +1 per message", lo=0),
        _f("t", "float", "time of the observation, seconds since the epoch"),
        _f("image", "bytes", "the camera image, JPEG (or PNG)", max_len=8 << 20),
        _f("width", "int", "image width in pixels", lo=1, hi=8192),
        _f("height", "int", "image height in pixels", lo=1, hi=8192),
        _f("pose", "floats", "pose estimate [x, y, z, yaw] in m and rad, relative to the "
           "actor's start (paper §III-A)", max_len=4),
        _f("prev_action", "int", "action executed just before this observation; -1 for the "
           "first", lo=-1, hi=15),
        _f("collided", "bool", "that action was blocked and the robot did not move"),
        _f("action", "int", "action the policy chose at this observation (executed next)",
           lo=0, hi=15),
        _f("logp", "float", "behaviour log-probability of `action`", hi=0.0),
        _f("value", "float", "behaviour value V(o, subgoal)"),
        _f("version", "int", "policy version that chose `action`", lo=0),
        _f("episode", "int", "goal episode the actor acted in (from the last goal message; "
           "0 before any)", lo=0),
        _f("subgoal", "int", "node id the policy was conditioned on; -1 none", lo=-1),
        _f("start", "bool", "the policy's GRU state was reset before choosing `action`"),
        _f("hidden", "array", "GRU state before choosing `action` [H]", optional=True,
           dtype="float32", rank=1),
        _f("feature", "array", "frozen-encoder feature of the image [D], when the actor "
           "computed it", optional=True, dtype="float32", rank=1),
    ]),
    "goal": ("memory -> actor, `dgmem/<ns>/goal/<actor>`, reliable", [
        ACTOR,
        _f("episode", "int", "goal episode number for this actor, +1 per new goal", lo=0),
        _f("goal", "int", "goal node id; -1 while the graph is empty", lo=-1),
        _f("subgoal", "int", "next node on the BFS path to the goal; -1 none", lo=-1),
        _f("feature", "array", "feature of the subgoal node [D] (zeros when none)",
           dtype="float32", rank=1),
    ]),
    "rollout": ("memory -> learner, `dgmem/<ns>/rollout`, reliable: one segment of one actor", [
        ACTOR,
        _f("obs", "array", "observation features [T, D]", dtype="float32", rank=2),
        _f("goal", "array", "subgoal features [T, D]", dtype="float32", rank=2),
        _f("actions", "array", "actions [T]", dtype="int64", rank=1),
        _f("logp", "array", "behaviour log-probabilities [T]", dtype="float32", rank=1),
        _f("values", "array", "behaviour values [T]", dtype="float32", rank=1),
        _f("rewards", "array", "DGMem rewards r^d + r^n + r^s [T] (paper Eq. 5)",
           dtype="float32", rank=1),
        _f("starts", "array", "GRU reset before step t [T]", dtype="bool", rank=1),
        _f("dones", "array", "goal reached after step t [T]", dtype="bool", rank=1),
        _f("truncs", "array", "goal abandoned (time-out) after step t [T]", dtype="bool", rank=1),
        _f("versions", "array", "policy version per step [T]", dtype="int64", rank=1),
        _f("h0", "array", "GRU state before step 0 [H]", dtype="float32", rank=1),
        _f("bootstrap", "float", "behaviour value after the last step"),
    ]),
    "imitation": ("memory -> learner, `dgmem/<ns>/imitation`, reliable (paper §III-D)", [
        _f("obs", "array", "features along each edge's best trajectory [B, T, D]",
           dtype="float32", rank=3),
        _f("goal", "array", "the edge's target node feature [B, D]", dtype="float32", rank=2),
        _f("actions", "array", "stored actions [B, T]", dtype="int64", rank=2),
        _f("mask", "array", "real (not padding) steps [B, T]", dtype="bool", rank=2),
    ]),
    "weights": ("learner -> actors, `dgmem/<ns>/weights/announce`: a new version exists", [
        _f("version", "int", "policy version", lo=0),
        _f("size", "int", "bytes of the safetensors blob", lo=1),
        _f("chunks", "int", "number of chunks", lo=1),
        _f("sha256", "str", "hex digest of the blob", max_len=64),
    ]),
    "weights_chunk": ("learner queryable `dgmem/<ns>/weights/fetch` reply, one per chunk", [
        _f("version", "int", "policy version", lo=0),
        _f("index", "int", "chunk index, from 0", lo=0),
        _f("chunks", "int", "number of chunks", lo=1),
        _f("data", "bytes", "a slice of the safetensors blob", max_len=16 << 20),
    ]),
    "graph": ("memory -> anyone, `dgmem/<ns>/graph/changes`, reliable: one graph change", [
        _f("event", "str", "`node` (admitted), `edge` (created or counted) or `edge_removed`",
           max_len=16),
        _f("t", "float", "time, seconds since the epoch"),
        _f("node", "int", "the node (event `node`); -1 otherwise", lo=-1),
        _f("pose", "floats", "the node's pose estimate [x, y, z, yaw] (zeros for edges)",
           max_len=4),
        _f("a", "int", "edge end (events `edge`, `edge_removed`); -1 otherwise", lo=-1),
        _f("b", "int", "other edge end; -1 otherwise", lo=-1),
        _f("count", "int", "the edge's visit count after the change (0 otherwise)", lo=0),
        _f("nodes", "int", "nodes in the graph after the change", lo=0),
        _f("edges", "int", "edges in the graph after the change", lo=0),
    ]),
    "metrics": ("any -> anyone, `dgmem/<ns>/metrics/<role>/<id>`, best effort", [
        _f("role", "str", "actor, memory, learner or supervisor", max_len=32),
        _f("id", "str", "process id within the role", max_len=64),
        _f("t", "float", "time, seconds since the epoch"),
        _f("values", "map", "name -> number"),
    ]),
}


_LITTLE = sys.byteorder == "little"
_NP = {name: np.dtype(name) for name in _DTYPES}


def _scalar(o: Any) -> Any:
    """msgspec's hook for what it cannot encode itself: numpy scalars become Python numbers."""
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot encode {type(o).__name__} on the wire")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_scalar)


def _array_of(dtype: str) -> Any:
    want = _NP[dtype]

    def convert(v: Any) -> dict[str, Any]:
        a = v if v.__class__ is np.ndarray and v.dtype is want else np.asarray(v, dtype=want)
        if not _LITTLE:  # pragma: no cover - big-endian hosts
            a = a.astype(want.newbyteorder("<"))
        return {"dtype": dtype, "shape": list(a.shape), "data": a.tobytes()}
    return convert


def _floats(v: Any) -> list[float]:
    return [float(x) for x in v]


def _compile_encoder(kind: str, fields: list[Field]) -> Any:
    """A straight-line encoder for one schema, generated once (as dataclasses generates its
    methods). It fills in the caller's keyword dict (a fresh one per call) rather than copying
    it: names are checked as sets, arrays and float lists converted, other values sent as given
    (numpy scalars through :func:`_scalar`); the receiver validates every type (``decode``)."""
    names = {f.name for f in fields}
    required = {f.name for f in fields if not f.optional}
    env: dict[str, Any] = {"NAMES": frozenset(names), "REQUIRED": frozenset(required),
                           "KIND": kind}
    lines = [f"def encode_{kind}(values):",
             "    keys = values.keys()",
             "    if not REQUIRED <= keys or not keys <= NAMES:",
             "        _bad_names(KIND, values, REQUIRED, NAMES)"]
    for i, f in enumerate(fields):
        if f.kind == "array":
            env[f"c{i}"] = _array_of(f.dtype)
        elif f.kind == "floats":
            env[f"c{i}"] = _floats
        else:
            if not f.optional:
                lines += [f"    if values[{f.name!r}] is None:",
                          f"        raise ValueError({f'{kind}.{f.name} is required'!r})"]
            continue
        lines.append(f"    v = values.get({f.name!r})")
        if f.optional:
            lines.append(f"    if v is not None: values[{f.name!r}] = c{i}(v)")
        else:
            lines += ["    if v is None:",
                      f"        raise ValueError({f'{kind}.{f.name} is required'!r})",
                      f"    values[{f.name!r}] = c{i}(v)"]
    lines += [f"    values['v'] = {VERSION}", f"    values['type'] = {kind!r}", "    return values"]
    env["_bad_names"] = _bad_names
    exec("\n".join(lines), env)  # noqa: S102 - source built above from the schema table only
    return env[f"encode_{kind}"]


def _bad_names(kind: str, values: dict[str, Any], required: frozenset[str],
               names: frozenset[str]) -> None:
    missing = sorted(required - values.keys())
    if missing:
        raise ValueError(f"{kind}.{missing[0]} is required")
    raise ValueError(f"{kind} has no field {sorted(values.keys() - names)[0]!r}")


_ENCODE = {kind: _compile_encoder(kind, fields) for kind, (_, fields) in SCHEMAS.items()}


def encode(kind: str, **values: Any) -> bytes:
    """Pack one message of ``kind``; arrays may be numpy arrays or sequences, numbers numpy
    scalars. A missing required field or an unknown one is a ValueError here."""
    return _ENCODER.encode(_ENCODE[kind](values))


_FMAX = 1.7976931348623157e308      # a float bound rejects NaN and +-inf as well


class _Array(msgspec.Struct, forbid_unknown_fields=True):
    """``{dtype, shape, data}`` as it travels; the dtype, rank and length are checked after."""

    dtype: Annotated[str, msgspec.Meta(max_length=16)]
    shape: list[Annotated[int, msgspec.Meta(ge=0, le=MAX_DIM)]]
    data: bytes


def _bounded(kind: type, lo: float, hi: float) -> Any:
    meta = {}
    if kind is float:                   # finite: NaN fails every comparison, inf the bound
        meta = {"ge": max(lo, -_FMAX), "le": min(hi, _FMAX)}
    else:
        if math.isfinite(lo):
            meta["ge"] = int(lo)
        if math.isfinite(hi):
            meta["le"] = int(hi)
    return Annotated[kind, msgspec.Meta(**meta)] if meta else kind


def _field_type(f: Field) -> Any:
    """The msgspec type that checks one field's kind, bounds and sizes while decoding."""
    n = {"max_length": f.max_len} if f.max_len else {}
    if f.kind == "int":
        t: Any = _bounded(int, f.lo, f.hi)
    elif f.kind == "float":
        t = _bounded(float, f.lo, f.hi)
    elif f.kind == "bool":
        t = bool
    elif f.kind == "str":
        t = Annotated[str, msgspec.Meta(**n)] if n else str
    elif f.kind == "bytes":
        t = Annotated[bytes, msgspec.Meta(**n)] if n else bytes
    elif f.kind == "floats":
        exact = {"min_length": f.max_len, "max_length": f.max_len} if f.max_len else {}
        t = Annotated[list[_bounded(float, -math.inf, math.inf)], msgspec.Meta(**exact)] \
            if exact else list[_bounded(float, -math.inf, math.inf)]
    elif f.kind == "map":
        t = Annotated[dict[str, _bounded(float, -math.inf, math.inf)],
                      msgspec.Meta(max_length=256)]
    elif f.kind == "array":
        t = _Array
    else:  # pragma: no cover - schema typo
        raise AssertionError(f.kind)
    return t | None if f.optional else t


# the reason a failed field is counted under, by its kind
_REASONS = {"int": "bad_field", "bool": "bad_field", "str": "bad_field", "bytes": "bad_field",
            "map": "bad_field", "float": "bad_number", "floats": "bad_number",
            "array": "bad_array"}


@dataclass(frozen=True)
class _Compiled:
    """One schema compiled once: a msgspec decoder (types, bounds, sizes, finite scalars, in C)
    and what is left to check in Python (arrays: dtype, rank, length, finite values)."""

    decoder: msgspec.msgpack.Decoder
    arrays: tuple[tuple[str, str, int, bool], ...]
    kinds: dict[str, str]


def _compile(kind: str, fields: list[Field]) -> _Compiled:
    spec = [("v", int), ("type", str)]
    for f in fields:
        spec.append((f.name, _field_type(f), None) if f.optional else (f.name, _field_type(f)))
    struct = msgspec.defstruct(f"Wire_{kind}", spec, kw_only=True)
    return _Compiled(msgspec.msgpack.Decoder(struct),
                     tuple((f.name, f.dtype, f.rank, f.dtype == "float32")
                           for f in fields if f.kind == "array"),
                     {f.name: f.kind for f in fields})


_COMPILED = {kind: _compile(kind, fields) for kind, (_, fields) in SCHEMAS.items()}


def _why(kind: str, c: _Compiled, payload: bytes, exc: Exception) -> WireError:
    """Classify a message msgspec refused (the slow path: only bad messages take it)."""
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several kinds on garbage
        return WireError("malformed", f"not MessagePack ({type(e).__name__})")
    if not isinstance(raw, dict):
        return WireError("malformed", "message is not a map")
    if raw.get("v") != VERSION:
        return WireError("bad_version", f"schema version {raw.get('v')!r}, expected {VERSION}")
    if raw.get("type") != kind:
        return WireError("bad_type", f"type {raw.get('type')!r}, expected {kind!r}")
    text = str(exc)
    missing = re.search(r"missing required field `([^`]+)`", text)
    if missing:
        return WireError("missing_field", f"{kind}.{missing.group(1)} is missing")
    at = re.search(r"at `\$\.([A-Za-z_0-9]+)", text)
    name = at.group(1) if at else ""
    return WireError(_REASONS.get(c.kinds.get(name, ""), "bad_field"), f"{kind}: {text}")


def _array_value(where: str, v: _Array, name: str, rank: int, floating: bool) -> np.ndarray:
    if v.dtype != name:
        raise WireError("bad_array", f"{where} must have dtype {name}, got {v.dtype!r}")
    if len(v.shape) != rank:
        raise WireError("bad_array", f"{where} must have rank {rank}")
    dt = _DTYPES[name]
    if len(v.data) != math.prod(v.shape) * dt.itemsize:
        raise WireError("bad_array", f"{where} data length does not match its shape")
    a = np.frombuffer(v.data, dtype=dt)
    if floating and not math.isfinite(a.dot(_zeros(a.size))):
        raise WireError("bad_number", f"{where} holds NaN or inf")
    if rank != 1:
        a = a.reshape(v.shape)
    if not _LITTLE:  # pragma: no cover - big-endian hosts
        a = a.astype(name)
    return a


_ZEROS: dict[int, np.ndarray] = {}
# a NaN in the dot below is the refusal it tests for, not a fault to warn about
warnings.filterwarnings("ignore", "invalid value encountered in dot", RuntimeWarning,
                        module=__name__)


def _zeros(n: int) -> np.ndarray:
    """Zeros to dot an array with: the product is NaN iff some value is NaN or inf (0 * inf is
    NaN), else exactly 0 -- a finiteness test without a temporary (2.5x isfinite().all())."""
    z = _ZEROS.get(n)
    if z is None:
        if len(_ZEROS) >= 64:
            _ZEROS.clear()
        z = _ZEROS[n] = np.zeros(n, np.float32)
    return z


def _cross_checks(kind: str, m: dict[str, Any]) -> None:
    if kind == "rollout":
        T, D = m["obs"].shape
        if T == 0:
            raise WireError("bad_shape", "rollout is empty")
        for k in ("actions", "logp", "values", "rewards", "starts", "dones", "truncs", "versions"):
            if m[k].shape != (T,):
                raise WireError("bad_shape", f"rollout.{k} must have shape ({T},)")
        if m["goal"].shape != (T, D):
            raise WireError("bad_shape", "rollout.goal must match rollout.obs")
    elif kind == "imitation":
        B, T, D = m["obs"].shape
        if m["goal"].shape != (B, D) or m["actions"].shape != (B, T) or m["mask"].shape != (B, T):
            raise WireError("bad_shape", "imitation arrays disagree on B, T or D")
    elif kind == "weights_chunk" and m["index"] >= m["chunks"]:
        raise WireError("bad_field", "weights_chunk.index must be < chunks")


def decode(kind: str, payload: bytes | bytearray | memoryview, max_bytes: int = 16 << 20
           ) -> dict[str, Any]:
    """Unpack and validate one message of ``kind``; :class:`WireError` otherwise.

    msgspec checks types, bounds, sizes and finite scalars while it parses (in C, ~1 us for an
    observation; the Python checks it replaced took ~10 us); arrays are checked here."""
    if len(payload) > max_bytes:
        raise WireError("oversized", f"{len(payload)} bytes > limit {max_bytes}")
    c = _COMPILED[kind]
    try:
        s = c.decoder.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise _why(kind, c, bytes(payload), exc) from None
    if s.v != VERSION:
        raise WireError("bad_version", f"schema version {s.v!r}, expected {VERSION}")
    if s.type != kind:
        raise WireError("bad_type", f"type {s.type!r}, expected {kind!r}")
    out = msgspec.structs.asdict(s)
    for name, dtype, rank, floating in c.arrays:
        v = out[name]
        if v is not None:
            out[name] = _array_value(f"{kind}.{name}", v, dtype, rank, floating)
    _cross_checks(kind, out)
    return out


def protocol_markdown() -> str:
    """The message tables of docs/protocol.md, generated from :data:`SCHEMAS`."""
    lines = []
    for kind, (where, fields) in SCHEMAS.items():
        lines += [f"### `{kind}`", "", where, "", "| field | type | meaning |", "|---|---|---|"]
        for f in fields:
            t = f.kind
            if f.kind == "array":
                t = f"array {f.dtype}, rank {f.rank}"
            elif f.kind == "floats":
                t = f"{f.max_len} floats"
            opt = " (optional)" if f.optional else ""
            lines.append(f"| `{f.name}` | {t}{opt} | {f.doc} |")
        lines.append("")
    return "\n".join(lines)

