"""Encoders: one interface, unit rows; ResNet18 reads torchvision's state-dict format."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from dgmem.common.errors import ConfigError, WeightsNotFound
from dgmem.models.encoders import OFFLINE, ResNet18, ResNet18Encoder, make_encoder
from tests.unit.memory.conftest import memory_cfg


def _images(n: int, h: int = 64, w: int = 64, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


@pytest.mark.parametrize("name", list(OFFLINE))
def test_offline_encoders_give_unit_float32_rows(name):
    enc = OFFLINE[name]()
    imgs = _images(3) + _images(1, 48, 80, seed=1)       # any camera size is accepted
    f = enc.encode(imgs)
    assert f.shape == (4, enc.dim) and f.dtype == np.float32
    assert np.allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(f, enc.encode(imgs)), "encoders are deterministic"
    assert enc.encode([]).shape == (0, enc.dim)
    assert not np.allclose(f[0], f[1]), "different images give different features"


def _torchvision_resnet18_keys() -> list[str]:
    """torchvision.models.resnet18().state_dict() keys, written out from its architecture."""
    def bn(p):
        return [f"{p}.weight", f"{p}.bias", f"{p}.running_mean", f"{p}.running_var",
                f"{p}.num_batches_tracked"]
    keys = ["conv1.weight", *bn("bn1")]
    for layer in range(1, 5):
        for block in range(2):
            p = f"layer{layer}.{block}"
            keys += [f"{p}.conv1.weight", *bn(f"{p}.bn1"), f"{p}.conv2.weight", *bn(f"{p}.bn2")]
            if layer > 1 and block == 0:
                keys += [f"{p}.downsample.0.weight", *bn(f"{p}.downsample.1")]
    return keys + ["fc.weight", "fc.bias"]


def test_resnet18_has_torchvisions_exact_state_dict_layout():
    model = ResNet18()
    assert list(model.state_dict()) == _torchvision_resnet18_keys()
    # torchvision documents ResNet18_Weights.IMAGENET1K_V1 with num_params = 11,689,512
    assert sum(p.numel() for p in model.parameters()) == 11_689_512
    shapes = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert shapes["conv1.weight"] == (64, 3, 7, 7)
    assert shapes["layer2.0.downsample.0.weight"] == (128, 64, 1, 1)
    assert shapes["fc.weight"] == (1000, 512)


def test_resnet18_encoder_loads_a_torchvision_format_file(cfg, tmp_path):
    torch.manual_seed(1)
    src = ResNet18().eval()
    with torch.no_grad():                        # non-trivial BN statistics, as trained ones
        for m in src.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    path = tmp_path / "resnet18-f37072fd.pth"
    torch.save(src.state_dict(), path)
    enc = make_encoder(memory_cfg(cfg, encoder="resnet18", encoder_weights=str(path)))
    assert enc.name == "resnet18" and enc.dim == 512
    for k, v in src.state_dict().items():
        assert torch.equal(enc.model.state_dict()[k], v), k
    imgs = _images(2)
    f = enc.encode(imgs)
    assert f.shape == (2, 512) and np.allclose(np.linalg.norm(f, axis=1), 1.0, atol=1e-5)
    # the encoder is the loaded model's pooled 512-d features of the ImageNet-normalised view
    x = np.stack([cv2.resize(im, (128, 128), interpolation=cv2.INTER_LINEAR) for im in imgs])
    x = (x / 255.0 - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]
    with torch.inference_mode():
        ref = src.features(torch.from_numpy(x.transpose(0, 3, 1, 2).astype(np.float32))).numpy()
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.allclose(f, ref, atol=1e-5)
    assert not np.allclose(ResNet18Encoder(None, seed=5).encode(imgs), f, atol=1e-2)
    # files from old torchvision releases lack BatchNorm's num_batches_tracked
    old = {k: v for k, v in src.state_dict().items() if not k.endswith("num_batches_tracked")}
    torch.save(old, tmp_path / "old.pth")
    assert np.allclose(ResNet18Encoder(tmp_path / "old.pth").encode(imgs), f, atol=1e-6)


def test_missing_weights_name_the_path_and_how_to_get_them(cfg, tmp_path):
    missing = tmp_path / "nowhere" / "resnet18.pth"
    with pytest.raises(WeightsNotFound) as exc:
        make_encoder(memory_cfg(cfg, encoder="resnet18", encoder_weights=str(missing)))
    msg = str(exc.value)
    assert str(missing) in msg and "resnet18-f37072fd.pth" in msg
    assert "memory.encoder_weights" in msg
    with pytest.raises(WeightsNotFound, match="encoder_weights"):
        make_encoder(memory_cfg(cfg, encoder="resnet18", encoder_weights=""))


def test_files_that_are_not_resnet18_weights_are_rejected(tmp_path):
    junk = tmp_path / "junk.pth"
    junk.write_bytes(b"definitely not a torch file")
    with pytest.raises(WeightsNotFound, match="cannot read"):
        ResNet18Encoder(junk)
    other = tmp_path / "other.pth"
    torch.save({"foo.weight": torch.zeros(3)}, other)
    with pytest.raises(WeightsNotFound, match="not a torchvision resnet18"):
        ResNet18Encoder(other)
    small = tmp_path / "ten_classes.pth"
    torch.save(ResNet18(num_classes=10).state_dict(), small)
    with pytest.raises(WeightsNotFound, match="wrong shapes.*fc.weight"):
        ResNet18Encoder(small)


def test_unknown_encoder_is_a_config_error(cfg):
    with pytest.raises(ConfigError, match="unknown memory.encoder 'vgg'.*gradpyr"):
        make_encoder(memory_cfg(cfg, encoder="vgg"))


def test_encoder_bench_reports_every_candidate_and_picks_the_best(cfg):
    from dgmem.tools.bench import encoder as bench
    r = bench.run(cfg, ["studio"], n_db=60, n_query=30, names=["gradpyr", "tiny"])
    assert set(r["candidates"]) == {"gradpyr", "tiny"}
    for c in r["candidates"].values():
        assert 0.0 <= c["recall_at_1"] <= 1.0 and c["images_per_s"] > 0
        assert set(c["by_preset"]) == {"studio"}
    best = max(r["candidates"], key=lambda n: r["candidates"][n]["recall_at_1"])
    assert r["winner"] == best
    # the default was chosen by this bench: it must beat the tiny-image baseline
    assert r["candidates"]["gradpyr"]["recall_at_1"] > r["candidates"]["tiny"]["recall_at_1"]


def _reference_gradpyr(image: np.ndarray) -> np.ndarray:
    """gradpyr as first written (one-hot images per bin, pooled per level): the bincount
    implementation must give the same feature."""
    import cv2

    from dgmem.models.encoders import handcrafted as hc

    def cells(a, n):
        h, w, c = a.shape
        return a.reshape(n, h // n, n, w // n, c).sum(axis=(1, 3))

    def soft_onehot(value, bins, weight):
        lo = np.floor(value).astype(np.int64)
        frac = (value - lo).astype(np.float32)
        lo, hi = lo % bins, (lo + 1) % bins
        out = np.zeros(value.shape + (bins,), np.float32)
        for b in range(bins):
            out[..., b] = ((lo == b) * (1 - frac) + (hi == b) * frac) * weight
        return out

    W = hc.WORK
    img = cv2.resize(image, (W, W), interpolation=cv2.INTER_AREA)
    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.sqrt(gx * gx + gy * gy)
    ang = (np.arctan2(gy, gx) % np.pi) / np.pi * hc.ORIENT_BINS
    hist = soft_onehot(ang, hc.ORIENT_BINS, mag)
    blocks = [hc._centre(cells(hist, n)).ravel() / len(hc.LEVELS) ** 0.5 for n in hc.LEVELS]
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV_FULL).astype(np.float32) / 256.0
    h, s, v = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    hue = np.zeros((W, W, hc.HUE_BINS), np.float32)
    np.put_along_axis(hue, (h * hc.HUE_BINS).astype(np.int64)[..., None], s[..., None], -1)
    val = np.full((W, W, hc.VAL_BINS), 1e-3, np.float32)
    np.put_along_axis(val, (v * hc.VAL_BINS).astype(np.int64)[..., None], 1.0, -1)
    colour = np.concatenate([hue, val], axis=-1)
    blocks += [hc.COLOUR_WEIGHT * hc._centre(cells(colour, n)).ravel()
               / len(hc.COLOUR_LEVELS) ** 0.5 for n in hc.COLOUR_LEVELS]
    f = np.concatenate(blocks)
    return f / np.linalg.norm(f)


@pytest.mark.parametrize("side", [64, 96, 37])
def test_gradpyr_matches_its_reference_implementation(side):
    from dgmem.models.encoders.handcrafted import GradPyrEncoder
    rng = np.random.default_rng(side)
    images = [rng.integers(0, 256, (side, side, 3), np.uint8),
              np.zeros((side, side, 3), np.uint8),                  # blank: no gradients
              np.full((side, side, 3), 255, np.uint8)]
    got = GradPyrEncoder().encode(images)
    for im, f in zip(images, got):
        assert np.allclose(f, _reference_gradpyr(im), atol=2e-5)
