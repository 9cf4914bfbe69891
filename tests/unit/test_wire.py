"""The wire protocol: round trips, every rejection path, and the docs kept in step."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from common import keys, wire
from common.errors import InvalidInput
from common.wire import WireError, decode, encode

ROOT = Path(__file__).resolve().parents[2]


def _obs(**over):
    v = dict(actor="a0", seq=3, t=1.5, image=b"\xff\xd8jpeg", width=64, height=64,
             pose=[0.1, 0.2, 0.0, 0.3], prev_action=0, collided=False, action=2, logp=-1.1,
             value=0.4, version=7, episode=2, subgoal=5, start=True,
             hidden=np.zeros(8, np.float32), feature=np.ones(16, np.float32))
    v.update(over)
    return v


def test_obs_round_trip():
    m = decode("obs", encode("obs", **_obs()))
    assert m["actor"] == "a0" and m["pose"] == [0.1, 0.2, 0.0, 0.3]
    assert m["feature"].dtype == np.float32 and m["feature"].shape == (16,)
    assert decode("obs", encode("obs", **_obs(feature=None)))["feature"] is None


def test_rollout_round_trip_and_cross_checks():
    T, D = 5, 4
    seg = dict(actor="a1", obs=np.zeros((T, D)), goal=np.zeros((T, D)), actions=np.arange(T) % 3,
               logp=np.zeros(T), values=np.zeros(T), rewards=np.ones(T), starts=np.zeros(T, bool),
               dones=np.zeros(T, bool), truncs=np.zeros(T, bool), versions=np.zeros(T, int),
               h0=np.zeros(8), bootstrap=0.5)
    m = decode("rollout", encode("rollout", **seg))
    assert m["actions"].dtype == np.int64 and m["rewards"].tolist() == [1.0] * T
    with pytest.raises(WireError) as e:
        decode("rollout", encode("rollout", **{**seg, "rewards": np.ones(T + 1)}))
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
        decode("obs", payload)
    assert e.value.reason == reason


def test_field_checks():
    def reason(**over):
        raw = msgpack.unpackb(encode("obs", **_obs()))
        raw.update(over)
        with pytest.raises(WireError) as e:
            decode("obs", msgpack.packb(raw, use_bin_type=True))
        return e.value.reason
    assert reason(pose=[0.0, float("nan"), 0.0, 0.0]) == "bad_number"
    assert reason(pose=[0.0, 0.0]) == "bad_number"
    assert reason(value=float("inf")) == "bad_number"
    assert reason(seq=-1) == "bad_field"
    assert reason(collided=1) == "bad_field"
    assert reason(feature={"dtype": "float64", "shape": [2], "data": b"\0" * 16}) == "bad_array"
    assert reason(feature={"dtype": "float32", "shape": [3], "data": b"\0" * 8}) == "bad_array"
    nan = np.array([np.nan], np.float32).tobytes()
    assert reason(feature={"dtype": "float32", "shape": [1], "data": nan}) == "bad_number"


def test_oversized_messages_are_dropped_before_parsing():
    with pytest.raises(WireError) as e:
        decode("obs", b"\0" * 100, max_bytes=50)
    assert e.value.reason == "oversized"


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


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("shape", [(1,), (7,), (3, 5), (2, 3, 4)])
def test_non_finite_values_anywhere_in_an_array_are_refused(bad, shape):
    a = np.zeros(shape, np.float32)
    a.flat[a.size // 2] = bad
    T, D = (shape[0], int(np.prod(shape[1:]))) if len(shape) > 1 else (1, shape[0])
    obs = a.reshape(T, D)
    seg = dict(actor="a1", obs=obs, goal=np.zeros((T, D)), actions=np.zeros(T, int),
               logp=np.zeros(T), values=np.zeros(T), rewards=np.zeros(T),
               starts=np.zeros(T, bool), dones=np.zeros(T, bool), truncs=np.zeros(T, bool),
               versions=np.zeros(T, int), h0=np.zeros(4), bootstrap=0.0)
    with pytest.raises(WireError) as e:
        decode("rollout", encode("rollout", **seg))
    assert e.value.reason == "bad_number"
    # large finite values are not mistaken for overflow
    ok = np.full((T, D), 3e38, np.float32)
    assert np.array_equal(decode("rollout", encode("rollout", **{**seg, "obs": ok}))["obs"], ok)


def test_scalar_bounds_refuse_nan_and_inf_with_their_reason():
    for bad in (float("nan"), float("inf"), float("-inf")):
        raw = msgpack.unpackb(encode("obs", **_obs()))
        raw["t"] = bad
        with pytest.raises(WireError) as e:
            decode("obs", msgpack.packb(raw, use_bin_type=True))
        assert e.value.reason == "bad_number"
    raw = msgpack.unpackb(encode("obs", **_obs()))
    raw["logp"] = 0.5                                  # a log-probability above 0
    with pytest.raises(WireError):
        decode("obs", msgpack.packb(raw, use_bin_type=True))


def test_the_encoder_names_a_missing_or_unknown_field_and_takes_numpy_values():
    """encode() fills in the caller's values without copying them field by field: names are
    checked up front, numpy scalars and sequences become wire values, arrays get the schema's
    dtype."""
    with pytest.raises(ValueError, match=r"obs\.seq is required"):
        encode("obs", **{k: v for k, v in _obs().items() if k != "seq"})
    with pytest.raises(ValueError, match="no field 'bogus'"):
        encode("obs", **_obs(), bogus=1)
    with pytest.raises(ValueError, match=r"obs\.actor is required"):
        encode("obs", **_obs(actor=None))
    m = decode("obs", encode("obs", **_obs(seq=np.int64(7), logp=np.float32(-0.5),
                                            collided=np.bool_(True), pose=np.arange(4.0),
                                            feature=[1.0, 2.0, 3.0], hidden=None)))
    assert m["seq"] == 7 and type(m["seq"]) is int and m["logp"] == -0.5
    assert m["collided"] is True and m["pose"] == [0.0, 1.0, 2.0, 3.0]
    assert m["feature"].dtype == np.float32 and list(m["feature"]) == [1.0, 2.0, 3.0]
    assert m["hidden"] is None
    with pytest.raises(TypeError, match="cannot encode"):
        encode("obs", **_obs(t=object()))
