"""ResNet18 (He et al. 2015) in plain torch, reading torchvision's state-dict format.

Paper §III-B and Implementation Details: a frozen ImageNet ResNet18 is the visual encoder, its
512-d global-average-pooled features are Phi(I). torchvision does not import beside this
machine's CPU torch build, so the network is defined here with *exactly* torchvision's module
names (``conv1``, ``bn1``, ``layer1.0.conv1``, ..., ``layerK.0.downsample.0/1``, ``fc``) and
loads ``resnet18-f37072fd.pth`` as is. Nothing is downloaded at run time.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from dgmem.common.errors import WeightsNotFound
from dgmem.models.encoders.base import l2_normalise

WEIGHTS_HINT = ("download resnet18-f37072fd.pth from "
                "https://download.pytorch.org/models/resnet18-f37072fd.pth (torchvision's "
                "ImageNet weights) and pass --set memory.encoder_weights=PATH")
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


class BasicBlock(nn.Module):
    """torchvision's ``BasicBlock``: two 3x3 convs and an identity (or 1x1 projected) skip."""

    def __init__(self, inplanes: int, planes: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample: nn.Module | None = None
        if stride != 1 or inplanes != planes:
            self.downsample = nn.Sequential(nn.Conv2d(inplanes, planes, 1, stride, bias=False),
                                            nn.BatchNorm2d(planes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """torchvision.models.resnet18's layout; :meth:`features` gives the 512-d pooled vector."""

    def __init__(self, num_classes: int = 1000) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(64, 64), BasicBlock(64, 64))
        self.layer2 = nn.Sequential(BasicBlock(64, 128, 2), BasicBlock(128, 128))
        self.layer3 = nn.Sequential(BasicBlock(128, 256, 2), BasicBlock(256, 256))
        self.layer4 = nn.Sequential(BasicBlock(256, 512, 2), BasicBlock(512, 512))
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(512, num_classes)
        for m in self.modules():  # torchvision's initialisation
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def features(self, x: torch.Tensor) -> torch.Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(x))


def load_torchvision_weights(model: ResNet18, path: str | Path) -> None:
    """Load a torchvision ``resnet18`` state dict; clear errors for every way it can fail."""
    path = Path(path)
    if not path.is_file():
        raise WeightsNotFound(f"ResNet18 weights not found at {str(path)!r}: {WEIGHTS_HINT}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file
        first = str(exc).splitlines()[0] if str(exc) else ""
        raise WeightsNotFound(f"cannot read ResNet18 weights {str(path)!r} "
                              f"({exc.__class__.__name__}: {first}); {WEIGHTS_HINT}") from None
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise WeightsNotFound(f"{str(path)!r} holds a {type(state).__name__}, not a state dict; "
                              f"{WEIGHTS_HINT}")
    own = model.state_dict()
    # Old torchvision files lack BatchNorm's num_batches_tracked; it does not affect eval.
    missing = [k for k in own if k not in state and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in state if k not in own]
    if missing or unexpected:
        raise WeightsNotFound(f"{str(path)!r} is not a torchvision resnet18 state dict: "
                              f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
                              f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}")
    bad = [k for k in state if tuple(state[k].shape) != tuple(own[k].shape)]
    if bad:
        raise WeightsNotFound(f"{str(path)!r}: wrong shapes for {bad[:5]} "
                              f"(e.g. {bad[0]}: {tuple(state[bad[0]].shape)} vs "
                              f"{tuple(own[bad[0]].shape)})")
    model.load_state_dict(state, strict=False)


class ResNet18Encoder:
    """Frozen ResNet18 features at ``input_size`` pixels, ImageNet-normalised (paper §III-B).

    ``weights`` is a torchvision state-dict file; ``None`` keeps a seeded random
    initialisation (a benchmark candidate only, never the default).
    """

    dim = 512

    def __init__(self, weights: str | Path | None, input_size: int = 128, seed: int = 0,
                 batch: int = 64) -> None:
        self.name = "resnet18" if weights is not None else "resnet18_random"
        torch.manual_seed(seed)
        self.model = ResNet18()
        if weights is not None:
            load_torchvision_weights(self.model, weights)
        self.model.eval()
        for prm in self.model.parameters():
            prm.requires_grad_(False)
        self.input_size = input_size
        self.batch = batch

    def encode(self, images: Sequence[np.ndarray]) -> np.ndarray:
        if len(images) == 0:
            return np.zeros((0, self.dim), np.float32)
        s = self.input_size
        x = np.stack([cv2.resize(im, (s, s), interpolation=cv2.INTER_LINEAR) for im in images])
        x = (x.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
        t = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2)))
        out = []
        with torch.inference_mode():
            for k in range(0, len(t), self.batch):
                out.append(self.model.features(t[k:k + self.batch]).numpy())
        return l2_normalise(np.concatenate(out))
