"""The size an encoded image claims, read from its header without decoding it.

A few hundred bytes of JPEG or PNG can claim 20000 x 20000 pixels, and a decoder allocates
what the header claims (1.2 GB for that one): every receiver of images (the robot adapter's
camera, the memory service's ``obs`` and ``localize``) reads the header here first and refuses
what is too large, or not JPEG or PNG, before any decoder sees it.
"""

from __future__ import annotations

import struct

from dgmem.common.errors import InvalidInput

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, ...); C4, C8 and CC are not frames
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def sniff(data: bytes | bytearray | memoryview) -> tuple[str, int, int] | None:
    """(format, width, height) read from a PNG or JPEG header, or None if neither."""
    data = data if isinstance(data, bytes) else bytes(data)
    if data[:8] == _PNG_MAGIC and len(data) >= 24 and data[12:16] == b"IHDR":
        w, h = struct.unpack(">II", data[16:24])
        return "png", w, h
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                return None
            marker = data[i + 1]
            if marker == 0xFF:  # fill byte
                i += 1
                continue
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
                i += 2
                continue
            (length,) = struct.unpack(">H", data[i + 2:i + 4])
            if marker in _SOF:
                h, w = struct.unpack(">HH", data[i + 5:i + 9])
                return "jpeg", w, h
            i += 2 + length
    return None


class BadImage(InvalidInput):
    """An empty, wrongly shaped, undecodable or oversized image (``memory.max_image_pixels``)."""

    reason = "bad_image"


#: the pixel cap of callers without a config (memory.max_image_pixels is the configured one)
MAX_PIXELS = 8 << 20


class ImageTooLarge(BadImage):
    """An image whose header claims more pixels than the cap (a decompression bomb)."""

    reason = "image_too_large"


class ImageSizeMismatch(BadImage):
    """An image whose header disagrees with the width and height its message declares."""

    reason = "size_mismatch"


def header(data: bytes | bytearray | memoryview, max_pixels: int = MAX_PIXELS,
           size: tuple[int, int] | None = None) -> tuple[str, int, int]:
    """(format, width, height) of JPEG or PNG bytes, read from the header without decoding:
    BadImage when neither, ImageTooLarge above ``max_pixels``, ImageSizeMismatch when
    ``size`` (width, height) is given and differs."""
    head = sniff(data)
    if head is None:
        raise BadImage(f"image bytes are neither JPEG nor PNG ({len(data)} bytes, starting "
                       f"{bytes(data[:4])!r})")
    fmt, w, h = head
    if w < 1 or h < 1 or w * h > max_pixels:
        raise ImageTooLarge(f"{fmt} header claims {w} x {h} pixels (at most {max_pixels} "
                            f"pixels, memory.max_image_pixels)")
    if size is not None and size != (w, h):
        raise ImageSizeMismatch(f"{fmt} header says {w} x {h}, the message {size[0]} x "
                                f"{size[1]}")
    return head


def view_refusal(image: bytes, width: int, height: int, max_pixels: int) -> BadImage | None:
    """Why the memory service would refuse an observation for its image (the header check of
    :func:`header` against the message's own width and height), or None. An empty image (an
    observation that carries a feature only) passes, as it does in the memory."""
    if not image:
        return None
    try:
        header(image, max_pixels, (width, height))
    except BadImage as exc:
        return exc
    return None
