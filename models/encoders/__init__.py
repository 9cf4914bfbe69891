"""Visual encoders behind one interface (:class:`Encoder`); pick one by name from config.

``resnet18`` is the paper's encoder (frozen ImageNet weights from a local torchvision file);
the others need no download. The offline default was chosen by ``dgmem bench encoder``
(docs/memory.md records the figures).
"""

from __future__ import annotations

from collections.abc import Callable

from dgmem.common.config import MemoryConfig
from dgmem.common.errors import ConfigError
from dgmem.models.encoders.base import Encoder, l2_normalise
from dgmem.models.encoders.handcrafted import (
    GradPyrEncoder,
    PyramidTinyEncoder,
    TinyImageEncoder,
)
from dgmem.models.encoders.randconv import RandomConvEncoder
from dgmem.models.encoders.resnet import ResNet18, ResNet18Encoder, load_torchvision_weights

#: Encoders that need no file, by name: the candidates of ``dgmem bench encoder``.
OFFLINE: dict[str, Callable[[], Encoder]] = {
    "gradpyr": GradPyrEncoder,
    "tiny": TinyImageEncoder,
    "pyrtiny": PyramidTinyEncoder,
    "randconv": RandomConvEncoder,
    "resnet18_random": lambda: ResNet18Encoder(None),
}
NAMES = (*OFFLINE, "resnet18")


def make_encoder(cfg: MemoryConfig) -> Encoder:
    """The encoder ``cfg.encoder`` names; resnet18 loads ``cfg.encoder_weights``."""
    if cfg.encoder == "resnet18":
        return ResNet18Encoder(cfg.encoder_weights or "<memory.encoder_weights is empty>")
    if cfg.encoder in OFFLINE:
        return OFFLINE[cfg.encoder]()
    raise ConfigError(f"unknown memory.encoder {cfg.encoder!r} (known: {', '.join(NAMES)})")


__all__ = [
    "NAMES",
    "OFFLINE",
    "Encoder",
    "GradPyrEncoder",
    "PyramidTinyEncoder",
    "RandomConvEncoder",
    "ResNet18",
    "ResNet18Encoder",
    "TinyImageEncoder",
    "l2_normalise",
    "load_torchvision_weights",
    "make_encoder",
]
