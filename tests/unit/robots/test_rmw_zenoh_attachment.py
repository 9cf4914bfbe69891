"""rmw_zenoh's per-sample attachment: rmw_zenoh drops a sample without it."""

from __future__ import annotations

import struct

import pytest

from dgmem.services.actor.robots.adapter import parse_rmw_zenoh_attachment, rmw_zenoh_attachment
from dgmem.services.actor.robots.errors import BadRobotMessage


def test_the_attachment_has_rmw_zenohs_33_byte_layout():
    gid = bytes(range(16))
    att = rmw_zenoh_attachment(42, 1_700_000_000_123_456_789, gid)
    # int64 LE sequence, int64 LE timestamp, LEB128 length 16, then the GID
    assert att == struct.pack("<qqB16s", 42, 1_700_000_000_123_456_789, 16, gid)
    assert parse_rmw_zenoh_attachment(att) == (42, 1_700_000_000_123_456_789, gid)


@pytest.mark.parametrize("att", [None, b"", b"\x01" * 10,
                                 struct.pack("<qqB8s", 1, 2, 8, bytes(8))])
def test_missing_or_malformed_attachments_are_rejected(att):
    with pytest.raises(BadRobotMessage) as exc:
        parse_rmw_zenoh_attachment(att)
    assert exc.value.reason == "bad_attachment"
