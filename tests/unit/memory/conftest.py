"""Fixtures of the memory tests: the [memory] config, the default encoder and scorer."""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common.config import Config, MemoryConfig, with_overrides
from dgmem.models.encoders import make_encoder
from dgmem.models.encoders.base import l2_normalise
from dgmem.services.memory import DGMem
from dgmem.services.memory.scorers import make_scorer


@pytest.fixture(scope="session")
def mcfg(cfg: Config) -> MemoryConfig:
    return cfg.memory


@pytest.fixture(scope="session")
def encoder(mcfg: MemoryConfig):
    return make_encoder(mcfg)


@pytest.fixture(scope="session")
def scorer(mcfg: MemoryConfig):
    return make_scorer(mcfg)


class FeatureEncoder:
    """An encoder stand-in for tests that feed features directly."""

    name = "test-features"

    def __init__(self, dim: int = 16) -> None:
        self.dim = dim

    def encode(self, images):
        raise AssertionError("this test feeds features")


def memory_cfg(cfg: Config, **memory) -> MemoryConfig:
    return with_overrides(cfg, memory=memory).memory


def feature_mem(cfg: Config, dim: int = 16, store=None, **memory) -> DGMem:
    """A DGMem over synthetic ``dim``-d features (no images, no scorer)."""
    return DGMem(memory_cfg(cfg, **memory), FeatureEncoder(dim), None, store)


def orthogonal_features(n: int, dim: int, seed: int = 0) -> np.ndarray:
    """``n`` mutually orthogonal unit rows (cos = 0 between any two)."""
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((dim, dim)))
    return l2_normalise(q[:n].astype(np.float32))


def step_obs(actor: str, seq: int, pose, prev_action: int, collided: bool, action: int,
             logp: float, value: float, version: int, episode: int, subgoal: int, start: bool,
             hidden, feature, image: bytes = b""):
    """One actor step as the coach receives it (``dgmem.common.messages.Obs``), positionally."""
    from dgmem.common.messages import Obs
    return Obs(actor=actor, seq=seq, t=0.0, image=image, width=1, height=1, pose=list(pose),
               prev_action=prev_action, collided=collided, action=action, logp=logp,
               value=value, version=version, episode=episode, subgoal=subgoal, start=start,
               hidden=hidden, feature=feature)
