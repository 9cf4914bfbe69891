"""Shared fixtures: the default config and small simulated worlds."""

from __future__ import annotations

import pytest
import torch

from dgmem.common.config import with_overrides
from dgmem.ops.config import FullConfig, load_full_config

# One intra-op thread, as every dgmem process uses: on 2 shared cores, torch's default thread
# pool spins against the other processes and can make a small update 20x slower.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def cfg() -> FullConfig:
    return load_full_config()


def sim_cfg(cfg: FullConfig, **sim):
    """The default config with some [sim] fields replaced."""
    return with_overrides(cfg, sim=sim)
