"""Weights without pickle; checkpoints; the evaluation metrics by hand."""

from __future__ import annotations

import io
import math
import pickle

import pytest
import torch

from dgmem.models.policy import PolicyNet
from dgmem.models.weights import WeightsError, apply_weights, decode_weights, encode_weights
from dgmem.navigation.metrics import EpisodeResult, summarize
from dgmem.services.learner.checkpoint import (
    CheckpointError,
    load_checkpoint,
    restore_learner,
    save_checkpoint,
)
from dgmem.services.learner.learner import Learner


def test_weights_round_trip_with_version():
    a, b = PolicyNet(16, 3, (32,), 8), PolicyNet(16, 3, (32,), 8)
    blob = encode_weights(a, 7, feature_dim=16)
    assert apply_weights(blob, b) == 7
    for k, v in a.state_dict().items():
        assert torch.equal(v, b.state_dict()[k])


def test_weights_of_another_shape_are_refused_naming_the_tensor():
    blob = encode_weights(PolicyNet(16, 3, (32,), 8), 1)
    with pytest.raises(WeightsError, match=r"fusion.0.weight has shape \(32, 32\).*\(32, 40\)"):
        decode_weights(blob, PolicyNet(20, 3, (32,), 8))
    with pytest.raises(WeightsError, match="names differ"):
        decode_weights(blob, PolicyNet(16, 3, (32, 32), 8))


@pytest.mark.parametrize("blob", [b"", b"garbage-bytes-here", pickle.dumps({"x": 1}),
                                  (10**9).to_bytes(8, "little") + b"{}"])
def test_garbage_weights_are_refused(blob):
    with pytest.raises(WeightsError):
        decode_weights(blob, PolicyNet(16, 3, (32,), 8))


def test_nan_weights_are_refused():
    net = PolicyNet(16, 3, (32,), 8)
    net.v.bias.data[:] = float("nan")
    with pytest.raises(WeightsError, match="NaN"):
        decode_weights(encode_weights(net, 1), PolicyNet(16, 3, (32,), 8))


def test_half_weights_are_cast_back_and_checked():
    a, b = PolicyNet(16, 3, (32,), 8), PolicyNet(16, 3, (32,), 8)
    a.v.bias.data[:] = 1e6                      # beyond float16: this tensor stays float32
    blob = encode_weights(a, 4, half=True)
    assert len(blob) < 0.6 * len(encode_weights(a, 4))
    assert apply_weights(blob, b) == 4
    for k, v in a.state_dict().items():
        got = b.state_dict()[k]
        assert got.dtype == torch.float32
        assert torch.allclose(got, v, rtol=2 ** -11, atol=1e-7), k
    assert torch.equal(b.v.bias, a.v.bias)
    a.v.bias.data[:] = float("nan")
    with pytest.raises(WeightsError, match="NaN"):
        decode_weights(encode_weights(a, 5, half=True), b)
    a.v.bias.data[:] = 0.0
    a.pi.weight.data[0, 0] = float("inf")
    with pytest.raises(WeightsError, match="pi.weight holds NaN or inf"):
        decode_weights(encode_weights(a, 6, half=True), b)


def test_finite_weights_whose_sum_overflows_are_accepted():
    a, b = PolicyNet(16, 3, (32,), 8), PolicyNet(16, 3, (32,), 8)
    a.pi.weight.data[:] = 3e38                  # every value finite, the float32 sum is not
    assert apply_weights(encode_weights(a, 1), b) == 1


def test_other_dtypes_are_refused():
    from safetensors.torch import save
    net = PolicyNet(16, 3, (32,), 8)
    state = {k: v.to(torch.bfloat16) for k, v in net.state_dict().items()}
    blob = save(state, metadata={"format": "dgmem-policy-1", "version": "1"})
    with pytest.raises(WeightsError, match="dtype torch.bfloat16"):
        decode_weights(blob, net)


def test_checkpoint_is_atomic_and_refuses_pickled_objects(tmp_path, cfg):
    learner = Learner(cfg.learner, 16, 3, 0.1)
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, learner.state_dict())
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temp file left"
    assert load_checkpoint(path)["counters"]["version"] == 0

    class Evil:
        def __reduce__(self):
            return (print, ("pwned",))
    buf = io.BytesIO()
    torch.save({"x": Evil()}, buf)
    (tmp_path / "evil.pt").write_bytes(buf.getvalue())
    with pytest.raises(CheckpointError, match="does not load"):
        load_checkpoint(tmp_path / "evil.pt")
    (tmp_path / "torn.pt").write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError):
        load_checkpoint(tmp_path / "torn.pt")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "none.pt")
    other = Learner(cfg.learner, 32, 3, 0.1)
    with pytest.raises(CheckpointError, match="is for a network"):
        restore_learner(other, path)


def test_metrics_by_hand():
    win = EpisodeResult(shortest=4.0, path_length=5.0, final_distance=0.5, steps=30, stopped=True)
    assert win.success and win.spl == pytest.approx(0.8)
    exact = EpisodeResult(4.0, 3.9, 0.2, 20, True)          # p < l: SPL capped at 1
    assert exact.spl == pytest.approx(1.0)
    fail = EpisodeResult(shortest=3.0, path_length=2.0, final_distance=1.0, steps=500,
                         stopped=False)
    assert not fail.success and fail.spl == 0.0               # a failure scores SPL 0
    s = summarize([win, exact, fail])
    assert s["episodes"] == 3
    assert s["success"] == pytest.approx(2 / 3)
    assert s["spl"] == pytest.approx((0.8 + 1.0 + 0.0) / 3)
    assert s["dts"] == pytest.approx((0.5 + 0.2 + 1.0) / 3)
    assert s["spl"] <= s["success"]
    assert all(r.final_distance < 1.0 for r in (win, exact))  # DTS of a success < 1 m
    assert math.isnan(summarize([])["dts"])


@pytest.mark.parametrize("dtype", ["float16", "float32"])
def test_broadcast_reassembles_on_an_actor(cfg, dtype):
    import dataclasses

    from dgmem.common import wire
    from dgmem.services.actor.weights_rx import WeightsReceiver
    from dgmem.services.learner.service import Broadcast
    tcfg = dataclasses.replace(cfg.transport, chunk_bytes=1024, weights_dtype=dtype)
    a, b = PolicyNet(16, 3, (32,), 8), PolicyNet(16, 3, (32,), 8)
    cast = Broadcast(a, 3, tcfg, feature_dim=16)
    assert len(cast.chunks) > 2
    rx = WeightsReceiver()
    from dgmem.common.messages import WeightsAnnounce, WeightsChunk
    rx.announce(wire.decode(WeightsAnnounce, cast.announcement))
    for c in reversed(cast.chunks):
        assert rx.ready() is None
        rx.chunk(wire.decode(WeightsChunk, c))
    assert apply_weights(rx.ready(), b) == 3
    exact = dtype == "float32"
    for k, v in a.state_dict().items():
        assert torch.equal(b.state_dict()[k], v) if exact else \
            torch.allclose(b.state_dict()[k], v, rtol=2 ** -11, atol=1e-7)


def test_intervals_by_hand():
    from dgmem.navigation.metrics import intervals, mean_interval, wilson_interval
    # Wilson, 8 of 10 at z = 1.96: centre (0.8 + 0.192) / 1.384, half-width 1.96 *
    # sqrt(0.016 + 0.0096) / 1.384 -> [0.4902, 0.9433]
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == (pytest.approx(0.4902, abs=1e-4), pytest.approx(0.9433, abs=1e-4))
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(0, 10)[1] > 0.2
    assert wilson_interval(10, 10)[1] == pytest.approx(1.0)
    # mean 2, sample sd 1 (values 1, 2, 3), n 3: 2 +- 1.96 / sqrt(3)
    lo, hi = mean_interval([1.0, 2.0, 3.0])
    half = 1.959964 / 3 ** 0.5
    assert (lo, hi) == (pytest.approx(2 - half), pytest.approx(2 + half))
    win = EpisodeResult(4.0, 5.0, 0.5, 30, True)             # SPL 0.8
    fail = EpisodeResult(3.0, 2.0, 1.5, 500, False)          # SPL 0
    out = intervals([win, fail])
    assert out["spl_over_successes"] == pytest.approx(0.8)   # the paper's variant
    assert out["success_ci95"] == [round(v, 4) for v in wilson_interval(1, 2)]
    assert intervals([fail])["spl_over_successes"] is None
