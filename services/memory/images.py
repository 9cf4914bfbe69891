"""Image checks and codecs: the only place that turns bytes into pixels and back.

Nodes keep their image as JPEG (paper §III-B: v_i holds I_i; JPEG keeps a 64x64 view near
2 kB). Every image entering the memory goes through :func:`as_rgb` so malformed input is
rejected with :class:`BadImage` before it can touch the graph; encoded bytes are JPEG or PNG
whose header (:func:`header`) claims at most ``max_pixels`` pixels, checked before decoding.
"""

from __future__ import annotations

import cv2
import numpy as np

from dgmem.common.imageheader import (  # noqa: F401 - re-exported for the memory's callers
    MAX_PIXELS,
    ImageSizeMismatch,
    ImageTooLarge,
    header,
)
from dgmem.services.memory.errors import BadImage


def as_rgb(image: np.ndarray | bytes | bytearray | memoryview, max_pixels: int = MAX_PIXELS
           ) -> np.ndarray:
    """An HxWx3 uint8 RGB array from an array or encoded (JPEG/PNG) bytes; else BadImage
    (encoded bytes: see :func:`header`)."""
    if isinstance(image, (bytes, bytearray, memoryview)):
        if len(image) == 0:
            raise BadImage("empty image bytes")
        _, w, h = header(image, max_pixels)
        buf = np.frombuffer(bytes(image), dtype=np.uint8)
        try:
            bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        except cv2.error:           # OpenCV mostly returns None on bad data, but not always
            bgr = None
        if bgr is None:
            raise BadImage(f"undecodable image bytes ({buf.size} bytes, starting "
                           f"{bytes(buf[:4])!r})")
        if bgr.shape[:2] != (h, w):
            raise ImageSizeMismatch(f"image decodes to {bgr.shape[1]} x {bgr.shape[0]}, its "
                                    f"header says {w} x {h}")
        return np.ascontiguousarray(bgr[..., ::-1])
    if not isinstance(image, np.ndarray):
        raise BadImage(f"image must be an HxWx3 uint8 array or encoded bytes, got "
                       f"{type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise BadImage(f"image must be HxWx3 with H, W > 0, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise BadImage(f"image must be uint8, got {image.dtype}")
    return image


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB image."""
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image[..., ::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - cv2 fails only on invalid arrays, which as_rgb rejects
        raise BadImage(f"cannot JPEG-encode image of shape {image.shape}")
    return buf.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """RGB array of stored JPEG bytes."""
    return as_rgb(data)
