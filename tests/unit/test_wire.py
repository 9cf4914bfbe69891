"""The wire protocol: typed round trips, every rejection path, golden bytes, and the docs kept
in step with the declarations."""

from __future__ import annotations

import json
import os
from pathlib import Path

import msgpack
import numpy as np
import pytest

from dgmem.common import keys, messages, wire
from dgmem.common.errors import InvalidInput
from dgmem.common.messages import (
    MESSAGES,
    QUERIES,
    EdgeInfo,
    EdgesReply,
    Goal,
    GraphChange,
    ImitationBatch,
    LocalizeQuery,
    LocalizeReply,
    Metrics,
    NodeInfo,
    NodeQuery,
    NodeReply,
    NodesReply,
    NoParams,
    Obs,
    ObsBatch,
    PageQuery,
    PathQuery,
    PathReply,
    QueryError,
    Segment,
    StatsReply,
    WeightsAnnounce,
    WeightsChunk,
)
from dgmem.common.wire import WireError, decode, encode

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "fixtures" / "wire_golden.json"


def _obs(**over) -> Obs:
    v = dict(actor="a0", seq=3, t=1.5, image=b"\xff\xd8jpeg", width=64, height=64,
             pose=[0.1, 0.2, 0.0, 0.3], prev_action=0, collided=False, action=2, logp=-1.1,
             value=0.4, version=7, episode=2, subgoal=5, start=True,
             hidden=np.zeros(8, np.float32), feature=np.ones(16, np.float32))
    v.update(over)
    return Obs(**v)


def _segment(T: int = 5, D: int = 4, **over) -> Segment:
    seg = dict(actor="a1", obs=np.zeros((T, D)), goal=np.zeros((T, D)), actions=np.arange(T) % 3,
               logp=np.zeros(T), values=np.zeros(T), rewards=np.ones(T), starts=np.zeros(T, bool),
               dones=np.zeros(T, bool), truncs=np.zeros(T, bool), versions=np.zeros(T, int),
               h0=np.zeros(8), bootstrap=0.5)
    seg.update(over)
    return Segment(**seg)


def test_obs_round_trip_gives_the_typed_record():
    m = decode(Obs, encode(_obs()))
    assert isinstance(m, Obs) and m.actor == "a0" and m.pose == [0.1, 0.2, 0.0, 0.3]
    assert m.feature.dtype == np.float32 and m.feature.shape == (16,)
    assert decode(Obs, encode(_obs(feature=None))).feature is None
    assert decode(Obs, encode(_obs(true_pose=[1.0, 2.0, 0.0, 0.5]))).true_pose == \
        [1.0, 2.0, 0.0, 0.5]


def test_building_a_record_coerces_sequences_and_refuses_what_cannot_travel():
    seg = _segment()          # float64 / int lists in: the declared dtypes out
    assert seg.obs.dtype == np.float32 and seg.actions.dtype == np.int64
    assert seg.starts.dtype == bool and len(seg) == 5
    with pytest.raises(messages.Invalid) as e:
        _segment(rewards=np.ones(6))
    assert e.value.reason == "bad_shape"
    with pytest.raises(messages.Invalid) as e:
        _obs(hidden=np.full(3, np.nan, np.float32))
    assert e.value.reason == "bad_number"
    with pytest.raises(messages.Invalid):
        _obs(feature=np.zeros((2, 2), np.float32))       # rank 2 where 1 is declared


def test_rollout_round_trip_and_cross_checks():
    m = decode(Segment, encode(_segment()))
    assert m.actions.dtype == np.int64 and m.rewards.tolist() == [1.0] * 5
    raw = msgpack.unpackb(encode(_segment()))
    raw["rewards"] = msgpack.unpackb(encode(_segment(T=6)))["rewards"]
    with pytest.raises(WireError) as e:
        decode(Segment, msgpack.packb(raw, use_bin_type=True))
    assert e.value.reason == "bad_shape"


@pytest.mark.parametrize("payload,reason", [
    (b"\xc1garbage", "malformed"),
    (msgpack.packb([1, 2, 3]), "malformed"),
    (msgpack.packb({"v": 2, "type": "obs"}), "bad_version"),
    (msgpack.packb({"v": 1, "type": "goal"}), "bad_type"),
    (msgpack.packb({"v": 1, "type": "obs", "actor": "a0"}), "missing_field"),
])
def test_garbage_is_rejected_with_a_reason(payload, reason):
    with pytest.raises(WireError) as e:
        decode(Obs, payload)
    assert e.value.reason == reason


def test_a_valid_message_with_another_version_is_refused():
    raw = msgpack.unpackb(encode(_obs()))
    raw["v"] = 2
    with pytest.raises(WireError) as e:
        decode(Obs, msgpack.packb(raw, use_bin_type=True))
    assert e.value.reason == "bad_version"


def test_field_checks():
    def reason(**over):
        raw = msgpack.unpackb(encode(_obs()))
        raw.update(over)
        with pytest.raises(WireError) as e:
            decode(Obs, msgpack.packb(raw, use_bin_type=True))
        return e.value.reason
    assert reason(pose=[0.0, float("nan"), 0.0, 0.0]) == "bad_number"
    assert reason(pose=[0.0, 0.0]) == "bad_number"
    assert reason(value=float("inf")) == "bad_number"
    assert reason(seq=-1) == "bad_field"
    assert reason(collided=1) == "bad_field"
    assert reason(actor="a.b") == "bad_field"
    assert reason(actor="") == "bad_field"
    assert reason(logp=-1e300) == "bad_number"     # the learner's ratio would overflow
    assert reason(value=1e300) == "bad_number"
    assert reason(feature={"dtype": "float64", "shape": [2], "data": b"\0" * 16}) == "bad_array"
    assert reason(feature={"dtype": "float32", "shape": [3], "data": b"\0" * 8}) == "bad_array"
    assert reason(feature={"dtype": "float32", "shape": [-1], "data": b"\0" * 8}) == "bad_array"
    assert reason(hidden={"dtype": "int64", "shape": [1], "data": b"\0" * 8}) == "bad_array"
    nan = np.array([np.nan], np.float32).tobytes()
    assert reason(feature={"dtype": "float32", "shape": [1], "data": nan}) == "bad_number"


def test_oversized_messages_are_dropped_before_parsing():
    with pytest.raises(WireError) as e:
        decode(Obs, b"\0" * 100, max_bytes=50)
    assert e.value.reason == "oversized"


def test_queries_take_typed_parameters_and_refuse_unknown_ones():
    assert isinstance(wire.decode_query("stats", b""), NoParams)
    p = wire.decode_query("path", msgpack.packb({"a": 1, "b": 2}))
    assert (p.a, p.b, p.radius, p.min_cos, p.hops) == (1, 2, 0.0, 1.0, 2)
    for bad in ({"a": 1}, {"a": 1, "b": 2, "drop": True}, {"a": -1, "b": 2}):
        with pytest.raises(WireError):
            wire.decode_query("path", msgpack.packb(bad))
    with pytest.raises(WireError):
        wire.decode_query("stats", msgpack.packb({"x": 1}))
    assert set(QUERIES) == set(keys.QUERIES)


def test_query_parameters_are_bounded():
    """A query's work and payload have declared bounds (hops, radius, image size, page)."""
    def refused(name, params):
        with pytest.raises(WireError):
            wire.decode_query(name, msgpack.packb(params))
    refused("path", {"a": 0, "b": 1, "hops": 10 ** 9})
    refused("path", {"a": 0, "b": 1, "radius": 1e300})
    refused("localize", {"image": b"\xff\xd8" + b"\0" * messages.MAX_QUERY_BYTES})
    for name in ("nodes", "edges"):
        refused(name, {"limit": messages.MAX_PAGE + 1})
        refused(name, {"limit": 0})
        refused(name, {"offset": -1})
        p = wire.decode_query(name, b"")
        assert (p.offset, p.limit) == (0, messages.MAX_PAGE)
    # the largest page of either fits the asker's reply limit
    big = NodesReply(nodes=[NodeInfo(id=2 ** 40, pose=[-1e300] * 4, visits=2 ** 40)]
                     * messages.MAX_PAGE, total=2 ** 40, next=2 ** 40)
    assert len(encode(big)) < 16 << 20


def test_keys_live_under_one_namespace_and_names_are_checked():
    assert keys.obs("lab", "a0") == "dgmem/lab/obs/a0"
    assert keys.everything("lab") == "dgmem/lab/**"
    assert keys.parse_alive(keys.alive("lab", "actor", "a0")) == ("actor", "a0")
    for bad in ("", "a/b", "a*", "x" * 65):
        with pytest.raises(InvalidInput):
            keys.obs("lab", bad)
    with pytest.raises(InvalidInput):
        keys.query("lab", "drop_tables")


def test_protocol_doc_holds_the_generated_tables():
    doc = (ROOT / "docs" / "protocol.md").read_text()
    assert wire.protocol_markdown().strip() in doc, "run `dgmem protocol` into docs/protocol.md"
    for tag in MESSAGES:
        assert f"### `{tag}`" in doc
    for name in QUERIES:
        assert f"#### `{name}`" in doc


# -- golden bytes: one encoded example of every message, query and reply ------------------------

def golden_examples() -> dict[str, object]:
    """Fixed examples whose encodings are checked in (a format change shows in review)."""
    f = np.arange(4, dtype=np.float32) / 4
    return {
        "obs": _obs(true_pose=[1.0, 2.0, 0.0, 0.5]),
        "obs_batch": ObsBatch(actor="a0", obs=[_obs(actor="a0-0"), _obs(actor="a0-1", seq=4)]),
        "goal": Goal(actor="a0", episode=3, goal=7, subgoal=4, feature=f),
        "rollout": _segment(T=3, D=4),
        "imitation": ImitationBatch(obs=np.zeros((2, 3, 4)), goal=np.ones((2, 4)),
                                    actions=np.zeros((2, 3), int), mask=np.ones((2, 3), bool)),
        "weights": WeightsAnnounce(version=5, size=100, chunks=1, sha256="ab" * 32),
        "weights_chunk": WeightsChunk(version=5, index=0, chunks=1, data=b"\x01\x02"),
        "graph": GraphChange(event="node", t=10.0, node=2, pose=[1.0, 0.0, 0.0, 0.0], a=-1, b=-1,
                             count=0, nodes=3, edges=2),
        "metrics": Metrics(role="memory", id="main", t=10.0, values={"nodes": 3.0}),
        "query.stats": NoParams(),
        "query.node": NodeQuery(id=2),
        "query.nodes": PageQuery(offset=10, limit=5),
        "query.path": PathQuery(a=0, b=3, radius=1.0, min_cos=0.5, hops=4),
        "query.localize": LocalizeQuery(image=b"\xff\xd8"),
        "reply.stats": StatsReply(nodes=3, edges=2, edges_with_trajectory=1, actors=1,
                                  observations=10, admitted=3, semantic_rejects=0, pruned=0,
                                  rejected={"InvalidPose": 1}, visual_index="exact",
                                  dropped={"malformed": 2}),
        "reply.nodes": NodesReply(nodes=[NodeInfo(id=0, pose=[0.0] * 4, visits=2)], total=3,
                                  next=1),
        "reply.edges": EdgesReply(edges=[EdgeInfo(a=0, b=1, count=3, trajectory=4)], total=1),
        "reply.node": NodeReply(id=0, pose=[0.0] * 4, visits=2, jpeg=b""),
        "reply.path": PathReply(path=[0, 2, 3]),
        "reply.localize": LocalizeReply(node=None, cos=None),
        "reply.error": QueryError(error="no node 99"),
    }


def test_golden_bytes_decode_and_reencode_identically():
    examples = golden_examples()
    if os.environ.get("DGMEM_REGEN_GOLDEN"):
        GOLDEN.write_text(json.dumps({k: encode(v).hex() for k, v in examples.items()},
                                     indent=1) + "\n")
    golden = json.loads(GOLDEN.read_text())
    assert set(golden) == set(examples), "DGMEM_REGEN_GOLDEN=1 pytest tests/unit/test_wire.py"
    for name, hexed in golden.items():
        raw = bytes.fromhex(hexed)
        m = decode(type(examples[name]), raw)
        assert encode(m) == raw, f"{name}: the encoding changed (regenerate and review)"
        assert encode(examples[name]) == raw, f"{name}: the example encodes differently"


def test_a_recording_of_the_previous_release_still_decodes():
    """The obs messages in a 0.1.0 recording validate as today's typed records."""
    from dgmem.ops.replay import read_observations
    got = list(read_observations(ROOT / "tests/fixtures/v0_1_0/stack/recording.mcap"))
    assert len(got) > 100 and all(isinstance(m, Obs) for m in got)
    assert got[0].feature is not None and got[0].true_pose is None


def test_the_largest_default_imitation_batch_fits_in_one_message():
    """A batch of ``learner.il_batch_size`` edge walks of ``memory.max_traj_len`` steps of the
    default encoder's features travels whole (it was once dropped as oversized)."""
    from dgmem.common.config import load_config
    from dgmem.models.encoders import make_encoder
    cfg = load_config()
    B, T, D = cfg.learner.il_batch_size, cfg.memory.max_traj_len, make_encoder(cfg.memory).dim
    b = ImitationBatch(obs=np.zeros((B, T, D), np.float32), goal=np.zeros((B, D), np.float32),
                       actions=np.zeros((B, T), np.int64), mask=np.ones((B, T), bool))
    raw = encode(b)
    assert len(raw) < cfg.transport.max_message_bytes
    assert decode(ImitationBatch, raw, cfg.transport.max_message_bytes).obs.shape == (B, T, D)
