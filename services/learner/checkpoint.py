"""Checkpoints: model, optimiser, version and counters, written atomically.

Write to a temporary file in the same directory, fsync it, rename over the old one, fsync the
directory: a crash leaves either the old checkpoint or the new one, never half of one. Loading
uses ``torch.load(weights_only=True)``, which refuses arbitrary pickled objects.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch

from dgmem.common.errors import InvalidInput
from dgmem.common.files import atomic_write


class CheckpointError(InvalidInput):
    """A checkpoint that is missing, corrupt or does not fit the learner."""


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write(path, buf.getvalue())


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint not found: {path}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt zip, foreign pickle, truncated file
        why = str(exc).splitlines()[0]
        raise CheckpointError(f"checkpoint {path} does not load: {why}") from None


def restore_learner(learner, path: str | Path) -> None:
    """Load ``path`` into ``learner``, refusing a checkpoint of another network shape."""
    state = load_checkpoint(path)
    want = learner.state_dict()["shape"]
    got = state.get("shape")
    if isinstance(got, dict):       # checkpoints from before the input standardisation
        got = {**got, "input_norm": bool(got.get("input_norm", False))}
    if got != want:
        raise CheckpointError(f"checkpoint {path} is for a network {got}, this learner is {want}")
    try:
        learner.load_state_dict(state)
    except (KeyError, RuntimeError, ValueError) as exc:
        why = str(exc).splitlines()[0]
        raise CheckpointError(f"checkpoint {path} does not fit: {why}") from None
