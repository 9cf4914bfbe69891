"""Fixtures of the fuzz tier: a small run's config, and a guard that fails the test (instead
of allocating gigabytes) when an image bomb reaches a decoder."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from dgmem.common.config import load_config, with_overrides

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 2, "imitation_batches": 1, "steps": 1000},
                          memory={"encoder": "tiny"})


def claimed_pixels(buf: bytes) -> int:
    """Pixels a JPEG frame header or a PNG IHDR claims (0 when neither is found)."""
    if buf[:8] == b"\x89PNG\r\n\x1a\n" and len(buf) >= 24:
        w, h = struct.unpack(">II", buf[16:24])
        return w * h
    for sof in (b"\xff\xc0", b"\xff\xc1", b"\xff\xc2"):
        i = buf.find(sof)
        if i >= 0 and len(buf) >= i + 9:
            return int.from_bytes(buf[i + 5:i + 7], "big") * int.from_bytes(buf[i + 7:i + 9],
                                                                              "big")
    return 0


@pytest.fixture(autouse=True)
def no_bomb_decoding(monkeypatch):
    import cv2
    real = cv2.imdecode

    def guarded(buf, flags):  # noqa: ANN001, ANN202
        head = bytes(np.asarray(buf, np.uint8)[:4096])
        if claimed_pixels(head) > 8192 * 8192:
            raise AssertionError("an image bomb reached cv2.imdecode")
        return real(buf, flags)
    monkeypatch.setattr(cv2, "imdecode", guarded)
