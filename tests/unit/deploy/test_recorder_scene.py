"""The recorder's graph scene for a player that seeks: the last whole-graph message and the
last changes message before any point are, together, the graph at that point."""

from __future__ import annotations

import io

from mcap.reader import make_reader

from dgmem.common import keys, wire
from dgmem.common.messages import GraphChange
from dgmem.ops.recorder import SCENE_CHANGES_TOPIC, SCENE_TOPIC, McapRecorder
from dgmem.ops.replay import protobuf_class

NS = "scn"
S = 1_000_000_000


def _change(event: str, node: int = -1, a: int = -1, b: int = -1) -> bytes:
    return wire.encode(GraphChange(event=event, t=1.0, node=node, pose=[float(node), 0, 0, 0],
                                   a=a, b=b, count=1, nodes=0, edges=0))


def test_snapshots_and_cumulative_changes():
    buf = io.BytesIO()
    rec = McapRecorder(buf, NS)
    key = keys.graph_changes(NS)
    t = 100 * S
    for i in range(3):                                   # t = 100 s: the first snapshot
        assert rec.handle(key, _change("node", node=i), t)
    rec.handle(key, _change("edge", a=0, b=1), t + S)    # changes since: edge 0-1
    rec.handle(key, _change("node", node=3), t + 2 * S)  # ... and node 3
    rec.handle(key, _change("edge_removed", a=0, b=1), t + 3 * S)
    rec.handle(key, _change("node", node=4), t + 11 * S)  # a second snapshot is due
    rec.handle(key, _change("node", node=5), t + 12 * S)
    rec.finish()                                          # the whole graph, last
    buf.seek(0)
    reader = make_reader(buf)
    got = []
    for sc, ch, msg in reader.iter_messages(topics=[SCENE_TOPIC, SCENE_CHANGES_TOPIC]):
        u = protobuf_class(sc.name, sc.data).FromString(msg.data)
        got.append((ch.topic, msg.log_time // S - 100, sorted(e.id for e in u.entities),
                    sorted(d.id for d in u.deletions)))
    assert got[0] == (SCENE_TOPIC, 0, ["node/0"], [])
    changes = [g for g in got if g[0] == SCENE_CHANGES_TOPIC]
    # each changes message holds everything since the last snapshot (a seek needs only it)
    assert (SCENE_CHANGES_TOPIC, 2, ["edge/0-1", "node/1", "node/2", "node/3"], []) in changes
    assert (SCENE_CHANGES_TOPIC, 3, ["node/1", "node/2", "node/3"], ["edge/0-1"]) in changes
    snaps = [g for g in got if g[0] == SCENE_TOPIC]
    assert snaps[1][1] == 11 and snaps[1][2] == [f"node/{i}" for i in range(5)]
    assert snaps[-1][2] == [f"node/{i}" for i in range(6)]          # the last message


def _obs(actor: str, seq: int, image: bytes, width: int = 16, height: int = 16) -> bytes:
    from dgmem.common.messages import Obs
    return wire.encode(Obs(actor=actor, seq=seq, t=1.0 + seq, image=image, width=width,
                           height=height, pose=[0.0, 0.0, 0.0, 0.0], prev_action=-1,
                           collided=False, action=0, logp=-1.1, value=0.0, version=0,
                           episode=0, subgoal=-1, start=seq == 0))


def test_an_image_the_memory_would_refuse_is_counted_and_not_recorded():
    """The recorder applies the memory's own header check: garbage, an image bomb's header
    and a size that differs from the message's are dropped by reason; a good frame is kept."""
    import struct
    import zlib

    import cv2
    import numpy as np
    ok, enc = cv2.imencode(".jpg", np.full((16, 16, 3), 90, np.uint8))
    good = enc.tobytes()
    ihdr = struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0)
    bomb = (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + b"IHDR" + ihdr
            + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)))
    buf = io.BytesIO()
    rec = McapRecorder(buf, NS, max_image_pixels=1 << 20)
    key = keys.obs(NS, "a0")
    assert rec.handle(key, _obs("a0", 0, good), 5 * S)
    assert not rec.handle(key, _obs("a0", 1, b"\x00garbage"), 6 * S)
    assert not rec.handle(key, _obs("a0", 2, bomb), 7 * S)
    assert not rec.handle(key, _obs("a0", 3, good, width=32), 8 * S)
    rec.finish()
    assert rec.bad.counts == {"bad_image": 1, "image_too_large": 1, "size_mismatch": 1}
    buf.seek(0)
    cams = [m for _, ch, m in make_reader(buf).iter_messages(topics=["/dgmem/a0/camera"])]
    assert len(cams) == 1 and rec.counts["/dgmem/obs"] == 1
