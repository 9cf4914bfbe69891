"""Camera images: decoding, colour order, wrong sizes and encodings, unsafe files."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from dgmem.services.actor.robots import images
from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import CameraMsg

RED_RGB = np.zeros((24, 32, 3), np.uint8)
RED_RGB[..., 0] = 255


def encoded(rgb: np.ndarray, ext: str) -> bytes:
    ok, buf = cv2.imencode(ext, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def cam(data: bytes, fmt="jpeg", w=32, h=24) -> CameraMsg:
    return CameraMsg(1, 1.0, fmt, w, h, data)


@pytest.mark.parametrize("ext,fmt", [(".jpg", "jpeg"), (".png", "png")])
def test_header_sniffing_reads_format_and_size(ext, fmt):
    assert images.sniff(encoded(RED_RGB, ext)) == (fmt, 32, 24)
    assert images.sniff(b"GIF89a....") is None


def test_decode_gives_rgb_not_bgr():
    img, notes = images.decode(cam(encoded(RED_RGB, ".png"), "png"), 4096)
    assert img.shape == (24, 32, 3) and notes == []
    assert img[0, 0].tolist() == [255, 0, 0]


def test_grey_images_become_three_channels():
    ok, buf = cv2.imencode(".png", np.full((24, 32), 77, np.uint8))
    img, _ = images.decode(cam(buf.tobytes(), "png"), 4096)
    assert img.shape == (24, 32, 3) and img[3, 3].tolist() == [77, 77, 77]


def test_a_wrong_declared_size_or_format_is_noted_and_the_file_wins():
    img, notes = images.decode(cam(encoded(RED_RGB, ".png"), "jpeg", w=640, h=480), 4096)
    assert img.shape == (24, 32, 3)
    assert set(notes) == {"format_mismatch", "size_mismatch"}


def _png_header(w: int, h: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr + \
        struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))


def test_a_huge_image_is_rejected_before_decoding():
    with pytest.raises(BadRobotMessage) as exc:
        images.decode(cam(_png_header(100_000, 100_000), "png"), 4096)
    assert exc.value.reason == "image_too_large"


@pytest.mark.parametrize("data,reason", [
    (b"not an image at all", "bad_image"),
    (_png_header(32, 24), "bad_image"),          # a header without pixels
])
def test_undecodable_images_are_rejected(data, reason):
    with pytest.raises(BadRobotMessage) as exc:
        images.decode(cam(data, "png"), 4096)
    assert exc.value.reason == reason


@pytest.mark.parametrize("enc,ch,expect", [("rgb8", 3, [10, 20, 30]), ("bgr8", 3, [30, 20, 10]),
                                           ("rgba8", 4, [10, 20, 30]),
                                           ("bgra8", 4, [30, 20, 10]),
                                           ("mono8", 1, [10, 10, 10])])
def test_raw_encodings_are_converted_to_rgb(enc, ch, expect):
    px = np.array([10, 20, 30, 40][:ch], np.uint8)
    data = np.tile(px, (2, 3, 1)).tobytes()
    img, _ = images.decode(CameraMsg(1, 1.0, enc, 3, 2, data), 4096)
    assert img.shape == (2, 3, 3) and img[1, 2].tolist() == expect


def test_raw_image_of_the_wrong_length_is_rejected():
    with pytest.raises(BadRobotMessage) as exc:
        images.decode(CameraMsg(1, 1.0, "rgb8", 3, 2, b"\x00" * 17), 4096)
    assert exc.value.reason == "bad_size"


def test_fit_crops_to_the_aspect_then_resizes():
    wide = np.zeros((40, 120, 3), np.uint8)
    wide[:, 40:80] = 255  # a white centre third survives the crop of a 3:1 image to 1:1
    out, changed = images.fit(wide, 64, 64)
    assert changed and out.shape == (64, 64, 3)
    assert out.min() == 255
    tall = np.zeros((90, 30, 3), np.uint8)
    tall[30:60] = 200
    out, _ = images.fit(tall, 16, 16)
    assert out.shape == (16, 16, 3) and out.min() == 200
    same, changed = images.fit(out, 16, 16)
    assert not changed and same is out
