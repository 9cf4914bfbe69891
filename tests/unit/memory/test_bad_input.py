"""Bad input is rejected with a specific error, counted, and changes nothing."""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common.errors import InvalidInput
from dgmem.services.memory import DGMem
from dgmem.services.memory.errors import BadFeature, BadImage, BadPose
from dgmem.services.memory.validate import BadAction
from tests.unit.memory.conftest import feature_mem, orthogonal_features

NAN, INF = float("nan"), float("inf")


def _snapshot(mem: DGMem):
    g = mem.graph
    return (g.n, g.features[:g.n].copy(), g.poses[:g.n].copy(), g.visits[:g.n].copy(),
            {k: e.count for k, e in g.edges.items()},
            {a: (s.trail.node, s.trail.steps, s.trail.best_d) for a, s in mem.actors.slots()},
            dict(mem.counts))


def _same(a, b) -> bool:
    return a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:4], b[1:4])) \
        and a[4:] == b[4:]


@pytest.fixture
def fmem(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(3, 16)
    for k in range(3):
        mem.observe(mem.check("a", f[k], (2.0 * k, 0.0, 0.0), 0))
    return mem


@pytest.mark.parametrize("pose, match", [
    ((NAN, 0.0, 0.0), "finite"), ((0.0, INF, 0.0), "finite"), ((0.0, 0.0, 0.0, -INF), "finite"),
    ((0.0, 0.0), "3 .* or 4"), (("a", "b", "c"), "numbers"), ((1.0, 2.0, 3.0, 4.0, 5.0), "got 5")])
def test_bad_poses(fmem, pose, match):
    before = _snapshot(fmem)
    with pytest.raises(BadPose, match=match):
        fmem.observe(fmem.check("a", orthogonal_features(4, 16)[3], pose, 0))
    assert _same(before, _snapshot(fmem))
    assert fmem.stats()["rejected"] == {"pose": 1}


@pytest.mark.parametrize("feature, match", [
    (np.ones(15, np.float32), "length 16"), (np.ones(17, np.float32), "length 16"),
    (np.full(16, np.nan, np.float32), "non-finite"), (np.zeros(16, np.float32), "all zeros")])
def test_bad_features(fmem, feature, match):
    before = _snapshot(fmem)
    with pytest.raises(BadFeature, match=match):
        fmem.observe(fmem.check("a", feature, (1.0, 0.0, 0.0), 0))
    assert _same(before, _snapshot(fmem))
    assert fmem.stats()["rejected"] == {"feature": 1}


@pytest.mark.parametrize("image, match", [
    (np.zeros((0, 0, 3), np.uint8), "H, W > 0"), (np.zeros((64, 64), np.uint8), "HxWx3"),
    (np.zeros((64, 64, 4), np.uint8), "HxWx3"), (np.zeros((8, 8, 3), np.float32), "uint8"),
    (b"", "empty image bytes"), (b"\x89PNG not really", "neither JPEG nor PNG"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x08\x00\x00\x00\x08", "undecodable"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x01\x00\x00\x00\x01\x00\x00", "pixels"),
    ("a string", "HxWx3 uint8 array or encoded bytes")])
def test_bad_images(cfg, encoder, scorer, image, match):
    mem = DGMem(cfg.memory, encoder, scorer)
    ok = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    mem.observe(mem.check("a", ok, (0.0, 0.0, 0.0), score=5.0))
    before = _snapshot(mem)
    with pytest.raises(BadImage, match=match):
        mem.observe(mem.check("a", image, (0.0, 0.0, 0.0), 0))
    assert _same(before, _snapshot(mem))
    assert mem.stats()["rejected"] == {"image": 1}


def test_bad_actions_and_scores(fmem):
    before = _snapshot(fmem)
    f = orthogonal_features(4, 16)[3]
    for action in (3, -1, 1.0, True, "left"):
        with pytest.raises(BadAction, match="invalid action"):
            fmem.observe(fmem.check("a", f, (1.0, 0.0, 0.0), action))
    with pytest.raises(InvalidInput, match="score must be finite"):
        fmem.observe(fmem.check("a", f, (1.0, 0.0, 0.0), 0, score=NAN))
    assert _same(before, _snapshot(fmem))
    assert fmem.stats()["rejected"] == {"action": 5, "other": 1}
    # ...and good input still works afterwards
    assert fmem.observe(fmem.check("a", f, (8.0, 0.0, 0.0), 0)).new_node


def test_every_rejection_is_an_invalid_input_for_the_service_to_log_and_drop(fmem):
    # the memory service catches InvalidInput, logs and counts it, and keeps running
    for args in (((NAN, 0, 0), np.ones(16)), ((0, 0, 0), np.ones(3)), ((0, 0, 0), b"")):
        with pytest.raises(InvalidInput):
            fmem.observe(fmem.check("a", args[1], args[0]))
    assert sum(fmem.stats()["rejected"].values()) == 3
