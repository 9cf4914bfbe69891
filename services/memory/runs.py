"""Opening the graph of a run: the one place that turns a config and a run directory into a
:class:`DGMem` (the memory service, ``dgmem train``, ``dgmem eval`` and replay all call it).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from common.config import Config, MemoryConfig
from services.memory.dgmem import DGMem
from services.memory.encoders import make_encoder
from services.memory.scorers import make_scorer
from services.memory.store import SqliteStore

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


def open_memory(cfg: Config, run_dir: Path, *, scene: str | None = None,
                n_actions: int) -> DGMem:
    """The run's DGMem on ``run_dir/graph.db`` (created when absent), with the encoder its scene
    uses and the robot's number of actions; ``scene`` defaults to :func:`run_scene`."""
    run_dir = Path(run_dir)
    mc = memory_config(cfg, run_scene(cfg, run_dir) if scene is None else scene)
    encoder = make_encoder(mc)
    store = SqliteStore(run_dir / "graph.db", encoder.name, encoder.dim, mc.commit_interval_s)
    return DGMem(mc, encoder, make_scorer(mc), store, n_actions=n_actions)
