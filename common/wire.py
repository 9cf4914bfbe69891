"""The codec for the messages of ``dgmem.common.messages``: MessagePack in, typed records out.

:func:`encode` packs any declared record; :func:`decode` parses bytes into the record class it
is asked for and validates while it parses (msgspec, in C: types, bounds, string and byte
sizes, finite scalars), then the record's own checks run (array dtypes, ranks, finite values,
shapes that must agree). Anything else raises :class:`WireError` with a short ``reason`` for
counting, so a service can log, count and drop it and carry on. Nothing is ever unpickled.

The same bytes flow through this codec whichever bus carries them (Zenoh between processes,
the in-process bus of ``dgmem train``), so every run exercises the wire.
"""

from __future__ import annotations

import re
import sys
from functools import lru_cache
from typing import Annotated, Any, TypeVar

import msgpack
import msgspec
import numpy as np

from dgmem.common.errors import InvalidInput
from dgmem.common.messages import (
    FMAX,
    MAX_PAGE,
    MAX_QUERY_BYTES,
    MESSAGES,
    QUERIES,
    RECEIVING,
    VERSION,
    Array,
    Invalid,
    Message,
    _Checked,
    describe,
)

__all__ = ["VERSION", "WireError", "encode", "decode", "decode_any", "decode_query",
           "protocol_markdown"]

T = TypeVar("T", bound=msgspec.Struct)
_LITTLE = sys.byteorder == "little"
_DTYPES = {name: np.dtype(name).newbyteorder("<") for name in ("float32", "int64", "bool")}


class WireError(InvalidInput):
    """A message that fails validation; ``reason`` is a short label for metrics."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


_NAMES = {np.dtype(n): n for n in _DTYPES}


def _enc_hook(o: Any) -> Any:
    """What msgspec cannot encode itself: arrays become ``{dtype, shape, data}``, numpy scalars
    Python numbers."""
    if isinstance(o, np.ndarray):
        name = _NAMES.get(o.dtype)
        if name is None:
            raise TypeError(f"arrays of dtype {o.dtype} do not travel on the wire")
        return {"dtype": name, "shape": list(o.shape), "data": o.data if o.flags.c_contiguous
                and _LITTLE else np.ascontiguousarray(o, o.dtype.newbyteorder("<")).data}
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot encode {type(o).__name__} on the wire")


def _dec_hook(typ: type, obj: Any) -> Any:
    """An array as it travels: the dtype is one we send, the bytes exactly fill the shape,
    every size is >= 0 (the message's size bounds the rest). The record's ``__post_init__``
    then checks dtype, rank and values."""
    if typ is not np.ndarray:
        raise NotImplementedError(typ)
    try:
        if obj.__class__ is not dict or len(obj) != 3:
            raise TypeError
        shape = obj["shape"]
        a = np.frombuffer(obj["data"], dtype=_DTYPES[obj["dtype"]])
        if shape.__class__ is not list or len(shape) > 8:
            raise TypeError
        if len(shape) == 1:
            if shape[0] != a.size:
                raise ValueError
        else:
            a = a.reshape(shape)
            if a.shape != tuple(shape):        # a -1 in the shape reshapes, but differs here
                raise ValueError
    except (KeyError, TypeError, ValueError, AttributeError):
        raise Invalid("bad_array", "an array is a map of dtype (float32, int64 or bool), shape "
                                   "and data whose length matches the shape") from None
    # a copy the receiver owns (writable, as torch expects), not a view of the message bytes
    return a.copy() if _LITTLE else a.astype(a.dtype.newbyteorder("="))


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


def encode(msg: msgspec.Struct) -> bytes:
    """Pack one declared record (a message, query parameters or a reply)."""
    return _ENCODER.encode(msg)


@lru_cache(maxsize=None)
def _decoder(cls: type) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(cls, dec_hook=_dec_hook)


@lru_cache(maxsize=None)
def _kinds(cls: type) -> dict[str, str]:
    """The reason a failed field is counted under, by field name."""
    out = {}
    for f in msgspec.structs.fields(cls):
        t = f.type
        s = repr(t)
        if any(isinstance(m, Array) for m in getattr(t, "__metadata__", ())):
            out[f.name] = "bad_array"
        elif "float" in s:
            out[f.name] = "bad_number"
        else:
            out[f.name] = "bad_field"
    return out


def _why(cls: type, payload: bytes, exc: Exception) -> WireError:
    """Classify a message msgspec refused (the slow path: only bad messages take it)."""
    tag = getattr(getattr(cls, "__struct_config__", None), "tag", None)
    # the check that failed (``Invalid``, from a record's own checks or the array hook); never
    # an exception that happened to be handled when decode was called (found by the fuzzer: a
    # decode inside an ``except`` block took that exception's reason)
    cause = exc.__cause__ or exc.__context__
    reason = cause.reason if isinstance(cause, Invalid) else None
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception as e:  # msgpack raises several kinds on garbage
        return WireError("malformed", f"not MessagePack ({type(e).__name__})")
    if not isinstance(raw, dict):
        return WireError("malformed", "message is not a map")
    if tag is not None:
        if raw.get("v") != VERSION:
            return WireError("bad_version", f"schema version {raw.get('v')!r}, expected "
                                            f"{VERSION}")
        if raw.get("type") != tag:
            return WireError("bad_type", f"type {raw.get('type')!r}, expected {tag!r}")
    text = str(exc)
    m = re.match(r"(bad_[a-z]+): ", text)
    if m:
        return WireError(m.group(1), f"{tag or cls.__name__}: {text[m.end():]}")
    if reason:
        return WireError(reason, text)
    missing = re.search(r"missing required field `([^`]+)`", text)
    if missing:
        return WireError("missing_field", f"{tag or cls.__name__}.{missing.group(1)} is missing")
    at = re.search(r"at `\$\.([A-Za-z_0-9]+)(?:\[\d+\]\.([A-Za-z_0-9]+))?", text)
    name = at.group(1) if at else ""
    kinds = _kinds(cls)
    if at and at.group(2):          # a field of a listed record (an obs_batch entry's field)
        inner = _listed(cls).get(name)
        if inner is not None:
            kinds, name = _kinds(inner), at.group(2)
    return WireError(kinds.get(name, "bad_field"), f"{tag or cls.__name__}: {text}")


@lru_cache(maxsize=None)
def _listed(cls: type) -> dict[str, type]:
    """Fields of ``cls`` that are lists of records, with the record class: a bad field of
    an ``obs_batch`` entry is counted under the reason it has in an ``obs`` message."""
    import typing
    out = {}
    for name, hint in typing.get_type_hints(cls, include_extras=True).items():
        base = typing.get_args(hint)[0] if typing.get_origin(hint) is Annotated else hint
        args = typing.get_args(base) if typing.get_origin(base) is list else ()
        if args and isinstance(args[0], type) and issubclass(args[0], msgspec.Struct):
            out[name] = args[0]
    return out


def decode(cls: type[T], payload: bytes | bytearray | memoryview, max_bytes: int = 16 << 20
           ) -> T:
    """Parse and validate one ``cls`` record; :class:`WireError` otherwise."""
    if len(payload) > max_bytes:
        raise WireError("oversized", f"{len(payload)} bytes > limit {max_bytes}")
    token = RECEIVING.set(True)
    try:
        msg = _decoder(cls).decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as exc:
        raise _why(cls, bytes(payload), exc) from None
    except RecursionError:          # containers nested thousands deep (found by the fuzzer)
        raise WireError("malformed", "containers nested too deeply") from None
    except UnicodeDecodeError:      # a string that is not UTF-8 (found by the fuzzer)
        raise WireError("malformed", "a string is not valid UTF-8") from None
    finally:
        RECEIVING.reset(token)
    if isinstance(msg, Message) and msg.v != VERSION:
        raise WireError("bad_version", f"schema version {msg.v!r}, expected {VERSION}")
    return msg


@lru_cache(maxsize=None)
def _union_decoder(classes: tuple[type[Message], ...]) -> msgspec.msgpack.Decoder:
    union = classes[0]
    for c in classes[1:]:
        union = union | c  # type: ignore[assignment]
    return msgspec.msgpack.Decoder(union, dec_hook=_dec_hook)


def decode_any(classes: tuple[type[Message], ...], payload: bytes | bytearray | memoryview,
               max_bytes: int = 16 << 20) -> Message:
    """Parse one of several tagged messages that share a key (``obs`` and ``obs_batch`` on
    ``obs/<actor>``), chosen by its ``type`` tag in one pass; a refused message is classified
    as :func:`decode` classifies it for the class its tag names (the first class when the tag
    names none of them, so an unknown tag is ``bad_type``)."""
    if len(payload) > max_bytes:
        raise WireError("oversized", f"{len(payload)} bytes > limit {max_bytes}")
    token = RECEIVING.set(True)
    msg: Message | None = None
    try:
        msg = _union_decoder(classes).decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError):
        pass                                 # classified below, for the class its tag names
    except RecursionError:
        raise WireError("malformed", "containers nested too deeply") from None
    except UnicodeDecodeError:
        raise WireError("malformed", "a string is not valid UTF-8") from None
    finally:
        RECEIVING.reset(token)
    if msg is None:
        tag = None
        try:
            raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=False)
            tag = raw.get("type") if isinstance(raw, dict) else None
        except Exception:  # noqa: BLE001 - garbage: decode below names it
            pass
        cls = next((c for c in classes if c.__struct_config__.tag == tag), classes[0])
        decode(cls, payload, max_bytes)          # raises the classified WireError
        raise WireError("malformed", "message refused")   # pragma: no cover
    if msg.v != VERSION:
        raise WireError("bad_version", f"schema version {msg.v!r}, expected {VERSION}")
    return msg


def decode_query(name: str, payload: bytes) -> _Checked:
    """The parameters of graph query ``name`` (an empty payload means no parameters)."""
    params_cls = QUERIES[name][0]
    return decode(params_cls, payload or b"\x80", MAX_QUERY_BYTES)


# -- docs/protocol.md ----------------------------------------------------------------------------

def _type_text(hint: Any) -> str:
    """The type of one field annotation, with its bounds, for the tables."""
    meta = getattr(hint, "__metadata__", ())
    arr = next((m for m in meta if isinstance(m, Array)), None)
    base = getattr(hint, "__origin__", hint) if meta else hint
    text = repr(base).replace("typing.", "")
    if arr is not None:
        text = repr(arr)
    else:
        bounds = next((m for m in meta if isinstance(m, msgspec.Meta)), None)
        for py, name in (("<class 'int'>", "int"), ("<class 'float'>", "float"),
                         ("<class 'bool'>", "bool"), ("<class 'str'>", "str"),
                         ("<class 'bytes'>", "bytes")):
            text = text.replace(py, name)
        text = re.sub(r"Annotated\[float, msgspec.Meta\([^)]*\)\]", "float", text)
        text = re.sub(r"Annotated\[str, msgspec.Meta\([^)]*\)\]", "str", text)
        text = re.sub(r"<class '[a-z_.]*\.([A-Za-z]+)'>", r"\1", text)
        text = re.sub(r"list\[dgmem\.common\.messages\.([A-Za-z]+)\]", r"list[\1]", text)
        text = re.sub(r"Optional\[Annotated\[list\[float\], msgspec.Meta\(min_length=(\d+), "
                      r"max_length=\d+\)\]\]", r"\1 floats", text)
        text = text.replace(" | None", "").replace("NoneType", "").strip()
        if bounds is not None:
            if bounds.min_length is not None and bounds.min_length == bounds.max_length:
                text = f"{bounds.min_length} floats" if "float" in text else text
            elif bounds.max_length is not None and text in ("str", "bytes"):
                text = f"{text} (at most {bounds.max_length})"
            if bounds.ge is not None and abs(bounds.ge) < FMAX:
                text += f" >= {bounds.ge:g}"
            if bounds.le is not None and abs(bounds.le) < FMAX:
                text += f" <= {bounds.le:g}"
    return text


def _field_rows(cls: type) -> list[str]:
    """One table row per field: ``describe`` gives the name, doc and optionality, the
    annotation the type with its bounds."""
    import typing
    hints = typing.get_type_hints(cls, include_extras=True)
    return [f"| `{f.name}` | {_type_text(hints[f.name])}{' (optional)' if f.optional else ''} "
            f"| {f.doc} |" for f in describe(cls)]


def protocol_markdown() -> str:
    """The message and query tables of docs/protocol.md, generated from
    ``dgmem.common.messages``."""
    lines = []
    for tag, cls in MESSAGES.items():
        lines += [f"### `{tag}`", "", cls.where, "", "| field | type | meaning |", "|---|---|---|",
                  *_field_rows(cls), ""]
    lines += ["### Graph queries", "",
              "Queryables of the memory service on `dgmem/<ns>/query/<name>`. The parameters are "
              "a MessagePack map (an empty payload when there are none; unknown keys are "
              "refused); every reply is a map with `ok` (true) and the fields below, or "
              "`{ok: false, error}` with one line saying why. Parameters are bounded as the "
              f"tables say and take at most {MAX_QUERY_BYTES} bytes; `nodes` and `edges` "
              f"answer a page at a time (`limit` at most {MAX_PAGE}, from `offset`; `next` is "
              "the next page's `offset`, null after the last; ask again until it is null). "
              "The memory answers a bounded number of queries, for a bounded time "
              "(`memory.query_budget_s`), between ingest steps, so a flood of queries or slow "
              "ones delay replies, not observations; a `path` search running past "
              "`memory.query_timeout_s` is cut off with the error `busy: ... busy, retry` "
              "(ask again, or for a nearer goal). Error replies are counted by reason in "
              "`stats.query_errors`.", ""]
    for name, (params, reply, what) in QUERIES.items():
        lines += [f"#### `{name}`: {what}", ""]
        p = _field_rows(params)
        lines += ["Parameters: none.", ""] if not p else \
            ["| parameter | type | meaning |", "|---|---|---|", *p, ""]
        lines += ["| reply field | type | meaning |", "|---|---|---|", *_field_rows(reply), ""]
    return "\n".join(lines)
