"""A seeded, structure-aware generator of malformed messages.

Given a *valid* message (a ``dgmem.common.messages`` record), :class:`Malformed` yields variants
that
break it one way at a time, named by kind: type confusion, missing and unknown fields, NaN/inf
and huge finite numbers, wrong array dtypes, shapes and byte lengths, truncated or garbage
MessagePack, containers and strings far too large, deep nesting, oversize payloads, and --
for image fields -- invalid, truncated and mislabelled JPEG/PNG and decompression bombs.

Why a seeded generator rather than hypothesis: every run sends exactly the same messages
(a failure names its seed and index and replays at once), the counts by reason are exact, the
suite's time is fixed (no shrinking phase on a 2-core CI machine), and nothing new is
installed. ``DGMEM_FUZZ_N`` (default 1000) is the number of variants per key and
``DGMEM_FUZZ_SEED`` (default 15) the seed.
"""

from __future__ import annotations

import os
import random
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import msgpack
import msgspec
import numpy as np

from dgmem.common import wire

N = int(os.environ.get("DGMEM_FUZZ_N", "1000"))
SEED = int(os.environ.get("DGMEM_FUZZ_SEED", "15"))

NUMBERS = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 1.7976931348623157e308,
           5e-324, -0.0, 2 ** 63 - 1, -(2 ** 63), 2 ** 64 - 1, -1, 0, 1 << 40, -(1 << 40), 3.5]
"""Extreme values (msgpack cannot hold integers beyond 64 bits)."""
OTHERS = ["x", "", 7, 1.5, True, False, None, [1, 2], {"a": 1}, b"\x00\xff", [], {}]
"""Values of every MessagePack type, for type confusion."""


@dataclass(frozen=True)
class Variant:
    kind: str
    payload: bytes


def jpeg(w: int = 32, h: int = 32, seed: int = 0) -> bytes:
    import cv2
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def png(w: int = 32, h: int = 32, seed: int = 0) -> bytes:
    import cv2
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), np.uint8)
    return cv2.imencode(".png", img)[1].tobytes()


def jpeg_claiming(w: int, h: int) -> bytes:
    """A small valid JPEG whose frame header claims ``w`` x ``h`` pixels (a bomb)."""
    good = jpeg(16, 16)
    i = good.index(b"\xff\xc0")
    return good[:i + 5] + h.to_bytes(2, "big") + w.to_bytes(2, "big") + good[i + 9:]


def png_claiming(w: int, h: int) -> bytes:
    """A PNG whose IHDR claims ``w`` x ``h`` (CRC fixed up, so the header itself is valid)."""
    good = png(8, 8)
    ihdr = struct.pack(">II", w, h) + good[24:29]
    chunk = b"IHDR" + ihdr
    return good[:8] + struct.pack(">I", 13) + chunk + struct.pack(">I", zlib.crc32(chunk)) + \
        good[33:]


def bad_images(rng: random.Random, w: int, h: int) -> list[tuple[str, bytes]]:
    """Images a receiver must refuse, each paired with its kind (valid size claims ``w`` x
    ``h`` where the kind keeps a valid header)."""
    good_j, good_p = jpeg(w, h, rng.randrange(1000)), png(w, h, rng.randrange(1000))
    cut = rng.randrange(2, 40)
    return [
        ("jpeg_bomb", jpeg_claiming(rng.choice([20000, 32000, 65535]),
                                    rng.choice([20000, 32000, 65535]))),
        ("png_bomb", png_claiming(rng.choice([20000, 100000, 2 ** 31 - 1]),
                                  rng.choice([20000, 100000, 2 ** 31 - 1]))),
        ("jpeg_truncated_header", good_j[:cut]),
        ("png_truncated_header", good_p[:cut]),
        ("jpeg_wrong_size", jpeg(w + rng.randrange(1, 9), h)),
        ("png_wrong_size", png(w, h + rng.randrange(1, 9))),
        ("not_an_image", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64)))),
        ("gif", b"GIF89a" + good_j[6:]),
        ("jpeg_no_frame", good_j[:2] + b"\x00" * rng.randrange(4, 64)),
        ("png_zero_size", png_claiming(0, 0)),
    ]


def _plain(msg: msgspec.Struct) -> dict:
    return msgpack.unpackb(wire.encode(msg), raw=False)


def _pack(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


class Malformed:
    """Variants of one valid ``base`` record. ``image_fields`` name bytes fields holding an
    image (``(field, width field, height field)``); ``protect`` names fields left alone (e.g.
    the message tag)."""

    def __init__(self, base: msgspec.Struct, seed: int = SEED,
                 image_fields: tuple[tuple[str, str | None, str | None], ...] = (),
                 oversize: int | None = None, extra: list[Callable[[random.Random], Variant]]
                 | None = None, plain: dict | None = None,
                 fresh: Callable[[dict, int], None] | None = None) -> None:
        self.cls = type(base)
        self.base = _plain(base) if plain is None else dict(plain)
        self.rng = random.Random(seed)
        self.fields = {f.name: f for f in msgspec.structs.fields(self.cls)}
        self.image_fields = image_fields
        self.oversize = oversize
        self.extra = extra or []
        self.fresh = fresh          # updates the base before each variant (a new seq, ...)

    # -- helpers --------------------------------------------------------------------------
    def _field(self, pred: Callable[[str, object], bool] = lambda k, v: True) -> str | None:
        names = [k for k, v in self.base.items() if k not in ("type", "v") and pred(k, v)]
        return self.rng.choice(names) if names else None

    def _with(self, **changes: object) -> bytes:
        d = dict(self.base)
        d.update(changes)
        return _pack(d)

    # -- the kinds --------------------------------------------------------------------------
    def truncated(self) -> Variant:
        raw = _pack(self.base)
        return Variant("truncated", raw[:self.rng.randrange(0, max(1, len(raw) - 1))])

    def garbage(self) -> Variant:
        n = self.rng.choice([0, 1, 2, 7, 64, 300])
        return Variant("garbage", bytes(self.rng.randrange(256) for _ in range(n)))

    def not_a_map(self) -> Variant:
        return Variant("not_a_map", _pack(self.rng.choice([[1, 2, 3], 5, "obs", b"\x00", None,
                                                           list(self.base.values())])))

    def missing(self) -> Variant:
        req = [k for k, f in self.fields.items() if f.required and k in self.base]
        req += ["type"] if "type" in self.base else []
        if not req:
            return self.unknown()
        d = dict(self.base)
        name = self.rng.choice(req)
        d.pop(name, None)
        # msgspec decodes a record without its tag into the one type asked for: accepted
        return Variant("missing_tag" if name == "type" else "missing_field", _pack(d))

    def unknown(self) -> Variant:
        d = dict(self.base)
        d[f"zz_{self.rng.randrange(10 ** 6)}"] = self.rng.choice(OTHERS + NUMBERS)
        return Variant("unknown_field", _pack(d))

    def wrong_version_or_tag(self) -> Variant:
        d = dict(self.base)
        if "type" in d and self.rng.random() < 0.5:
            d["type"] = self.rng.choice(["obs", "goal", "rollout", "weights", "nope", 3, None])
            if d["type"] == self.base["type"]:
                d["type"] = "nope"
        else:
            d["v"] = self.rng.choice([0, 2, -1, "1", 1.0, None, 2 ** 63 - 1])
        return Variant("version_or_tag", _pack(d))

    def confused(self) -> Variant:
        name = self._field()
        if name is None:
            return self.unknown()
        orig = self.base[name]
        pool = [v for v in OTHERS if type(v) is not type(orig)
                and not (isinstance(orig, float) and type(v) is int)
                and not (v is None and not self.fields[name].required)]
        return Variant("type_confusion", self._with(**{name: self.rng.choice(pool)}))

    def number(self) -> Variant:
        name = self._field(lambda k, v: isinstance(v, (int, float)) and not isinstance(v, bool)
                           or (isinstance(v, list) and v and isinstance(v[0], float)))
        if name is None:
            return self.garbage()
        x = self.rng.choice(NUMBERS)
        if isinstance(self.base[name], list):
            lst = list(self.base[name])
            lst[self.rng.randrange(len(lst))] = x
            return Variant("extreme_number", self._with(**{name: lst}))
        return Variant("extreme_number", self._with(**{name: x}))

    def array(self) -> Variant:
        name = self._field(lambda k, v: isinstance(v, dict) and set(v) == {"dtype", "shape",
                                                                            "data"})
        if name is None:
            return self.number()
        a = dict(self.base[name])
        how = self.rng.randrange(6)
        if how == 0:
            a["dtype"] = self.rng.choice(["float64", "int8", "uint8", "float16", "object", "",
                                          5, None, "float32" if a["dtype"] != "float32"
                                          else "int64"])
            kind = "array_dtype"
        elif how == 1:
            shape = list(a["shape"])
            a["shape"] = self.rng.choice([shape + [1], [x + 1 for x in shape] or [1], [-1],
                                          [2 ** 40], [], [1] * 9, "3", [0.5], [-1] + shape,
                                          [0] if shape != [0] else [1]])
            kind = "array_shape"
        elif how == 2:
            data = bytes(a["data"])
            a["data"] = data[:self.rng.randrange(0, max(1, len(data)))] if data and \
                self.rng.random() < 0.5 else data + b"\x00" * self.rng.choice([1, 3, 4, 8])
            kind = "array_bytes"
        elif how == 3:
            if a["dtype"] != "float32" or not len(a["data"]):
                a["data"] = bytes(a["data"]) + b"\x00"
                kind = "array_bytes"
            else:
                arr = np.frombuffer(a["data"], "<f4").copy()
                arr[self.rng.randrange(arr.size)] = self.rng.choice([np.nan, np.inf, -np.inf])
                a["data"] = arr.tobytes()
                kind = "array_nonfinite"
        elif how == 4:
            a = self.rng.choice([[1.0, 2.0], "array", 5, {"dtype": "float32"},
                                 {**a, "extra": 1}] + ([None] if self.fields[name].required
                                                       else []))
            kind = "array_structure"
        else:
            a["data"] = self.rng.choice(["text", 5, None, [1, 2]])
            kind = "array_structure"
        return Variant(kind, self._with(**{name: a}))

    def huge_container(self) -> Variant:
        name = self._field()
        if name is None:
            return self.unknown()
        big = self.rng.choice([list(range(200_000)), "x" * 300_000, {str(i): i for i in
                                                                     range(20_000)}])
        return Variant("huge_container", self._with(**{name: big}))

    def deep(self) -> Variant:
        name = self._field()
        if name is None:
            return self.unknown()
        v: object = 1
        for _ in range(self.rng.choice([100, 1000, 5000])):
            v = [v]
        try:
            return Variant("deep_nesting", self._with(**{name: v}))
        except (ValueError, RecursionError):      # msgpack's own depth limit: send it raw
            depth = 5000
            return Variant("deep_nesting", b"\x91" * depth + b"\x01")

    def oversized(self) -> Variant:
        assert self.oversize is not None
        name = self._field(lambda k, v: isinstance(v, (bytes, str)))
        pad = b"\x00" * (self.oversize + 1)
        return Variant("oversize", self._with(**{name or "zz_pad": pad}))

    def image(self) -> Variant:
        field, wf, hf = self.rng.choice(self.image_fields)
        w = int(self.base[wf]) if wf else 32
        h = int(self.base[hf]) if hf else 32
        kind, img = self.rng.choice(bad_images(self.rng, w, h))
        return Variant(kind, self._with(**{field: img}))

    # -- the stream -------------------------------------------------------------------------
    def variants(self, n: int = N) -> Iterator[Variant]:
        """``n`` variants, every kind in turn (a few oversize ones: each is 16 MiB)."""
        kinds: list[Callable[[], Variant]] = [
            self.truncated, self.garbage, self.not_a_map, self.missing, self.unknown,
            self.wrong_version_or_tag, self.confused, self.confused, self.number, self.number,
            self.array, self.array, self.array, self.huge_container, self.deep]
        if self.image_fields:
            kinds += [self.image] * 4
        kinds += [lambda f=f: f(self.rng) for f in self.extra]
        for i in range(n):
            if self.fresh is not None:
                self.fresh(self.base, i)
            if self.oversize is not None and i % 200 == 199:
                yield self.oversized()
            else:
                yield kinds[i % len(kinds)]()


def wire_verdict(cls: type, payload: bytes, max_bytes: int) -> str | None:
    """What the wire alone says of ``payload`` as a ``cls``: a drop reason, or None (valid)."""
    try:
        wire.decode(cls, payload, max_bytes)
    except wire.WireError as exc:
        return exc.reason
    return None


def rss_bytes() -> int:
    """This process's resident set size now (Linux), after a garbage collection and glibc's
    ``malloc_trim`` (freed heap goes back to the system, so what remains is what is held:
    without it a freed 16 MiB payload stays resident as allocator cache)."""
    import ctypes
    import gc
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    return 0
