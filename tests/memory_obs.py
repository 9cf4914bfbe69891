"""Observations for memory-service tests: a unit feature, a valid ``obs`` record, a drain."""

from __future__ import annotations

import numpy as np

from dgmem.common.messages import Obs
from dgmem.services.memory.service import MemoryService


def unit(dim: int, seed: int) -> np.ndarray:
    """A random unit feature of width ``dim`` (the encoders' features are unit rows)."""
    f = np.random.default_rng(seed).standard_normal(dim).astype(np.float32)
    return f / np.linalg.norm(f)


def make_obs(actor: str, seq: int, pose, feature: np.ndarray | None, **kw) -> Obs:
    """A valid obs (an 8 x 8 image, fields as an actor sends them); ``kw`` overrides fields."""
    o = dict(actor=actor, seq=seq, t=1.0, image=b"", width=8, height=8, pose=list(pose),
             prev_action=-1 if seq == 0 else 0, collided=False, action=0, logp=-1.0,
             value=0.0, version=0, episode=0, subgoal=-1, start=seq == 0,
             hidden=np.zeros(8, np.float32), feature=feature)
    o.update(kw)
    return Obs(**o)  # type: ignore[arg-type]


def drain(mem: MemoryService) -> None:
    """Step the service until its queues are empty."""
    while mem.step():
        pass
