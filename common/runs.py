"""Facts about a run directory that every service reads: which scene it trains in, and the
memory section its encoder is built from (the learner needs the encoder's feature size too,
without importing the memory service)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from dgmem.common.config import Config, MemoryConfig

GRIDWORLD = "gridworld"


def memory_config(cfg: Config, scene: str | None) -> MemoryConfig:
    """The memory section, with the GridWorld's own encoder when the run is there (its views
    are tiny symbolic grids; ``gridworld.encoder``)."""
    if scene == GRIDWORLD:
        return dataclasses.replace(cfg.memory, encoder=cfg.gridworld.encoder)
    return cfg.memory


def run_scene(cfg: Config, run_dir: Path) -> str:
    """The scene a run trains in: ``scene.txt`` of the run directory, else ``sim.preset``."""
    f = Path(run_dir) / "scene.txt"
    return f.read_text().strip() if f.is_file() else cfg.sim.preset
