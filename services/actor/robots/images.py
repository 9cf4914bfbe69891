"""Camera images from a robot: decode, convert to RGB, fit to the policy's input size.

Bad input is handled here (docs/robots.md, Bad input): an unknown or undecodable format is rejected;
a declared size that disagrees with the decoded one is noted (the decoded one wins); an image
of another size or aspect is centre-cropped to the expected aspect and resized; grey or RGBA
images are converted. A file whose header claims more than ``max_side`` pixels a side is
rejected *before* decoding (``dgmem.common.imageheader.sniff``), so a tiny file cannot make us
allocate gigabytes.
"""

from __future__ import annotations

import cv2
import numpy as np

from dgmem.common.imageheader import sniff
from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import CameraMsg
from dgmem.services.actor.robots.ros2 import RAW_ENCODINGS


def decode(msg: CameraMsg, max_side: int) -> tuple[np.ndarray, list[str]]:
    """HxWx3 uint8 RGB and the notes (counter names) of what had to be fixed.
    Raises :class:`BadRobotMessage` for images that cannot be used."""
    notes: list[str] = []
    if msg.format in RAW_ENCODINGS:
        return _raw(msg, max_side), notes
    head = sniff(msg.data)
    if head is None:
        raise BadRobotMessage("bad_image", f"camera seq {msg.seq}: data is neither PNG nor "
                                           f"JPEG (format says {msg.format!r})")
    fmt, w, h = head
    if fmt != msg.format:
        notes.append("format_mismatch")
    if not (1 <= w <= max_side and 1 <= h <= max_side):
        raise BadRobotMessage("image_too_large", f"camera seq {msg.seq}: {w}x{h} exceeds "
                                                 f"robot.max_image_side = {max_side}")
    if msg.width and msg.height and (msg.width, msg.height) != (w, h):
        notes.append("size_mismatch")
    try:
        img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    except cv2.error:  # OpenCV mostly returns None on bad data, but not always
        img = None
    if img is None:
        raise BadRobotMessage("bad_image", f"camera seq {msg.seq}: {fmt} data does not decode")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), notes


def _raw(msg: CameraMsg, max_side: int) -> np.ndarray:
    ch = RAW_ENCODINGS[msg.format]
    w, h = msg.width, msg.height
    if not (1 <= w <= max_side and 1 <= h <= max_side):
        raise BadRobotMessage("image_too_large", f"camera seq {msg.seq}: {w}x{h} exceeds "
                                                 f"robot.max_image_side = {max_side}")
    if len(msg.data) != w * h * ch:
        raise BadRobotMessage("bad_size", f"camera seq {msg.seq}: {len(msg.data)} bytes for a "
                                          f"{w}x{h} {msg.format} image ({w * h * ch} expected)")
    a = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, w, ch)
    conv = {"rgb8": None, "bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB,
            "bgra8": cv2.COLOR_BGRA2RGB, "mono8": cv2.COLOR_GRAY2RGB}[msg.format]
    return a.copy() if conv is None else cv2.cvtColor(a, conv)


def fit(img: np.ndarray, width: int, height: int) -> tuple[np.ndarray, bool]:
    """Centre-crop ``img`` to width:height and resize to exactly that; (image, changed)."""
    h, w = img.shape[:2]
    if (w, h) == (width, height):
        return img, False
    target = width / height
    if w / h > target:  # too wide: crop the sides
        cw = max(1, round(h * target))
        x0 = (w - cw) // 2
        img = img[:, x0:x0 + cw]
    elif w / h < target:  # too tall: crop top and bottom
        ch = max(1, round(w / target))
        y0 = (h - ch) // 2
        img = img[y0:y0 + ch]
    interp = cv2.INTER_AREA if img.shape[1] > width else cv2.INTER_LINEAR
    return np.ascontiguousarray(cv2.resize(img, (width, height), interpolation=interp)), True
