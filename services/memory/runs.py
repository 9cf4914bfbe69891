"""Opening the graph of a run: the one place that turns a config and a run directory into a
:class:`DGMem` (the memory service, ``dgmem train``, ``dgmem eval`` and replay all call it).
"""

from __future__ import annotations

from pathlib import Path

from dgmem.common.config import Config
from dgmem.common.runs import memory_config, run_scene
from dgmem.models.encoders import make_encoder
from dgmem.services.memory.dgmem import DGMem
from dgmem.services.memory.scorers import make_scorer
from dgmem.services.memory.store import SqliteStore


def open_memory(cfg: Config, run_dir: Path, *, scene: str | None = None,
                n_actions: int) -> DGMem:
    """The run's DGMem on ``run_dir/graph.db`` (created when absent), with the encoder its scene
    uses and the robot's number of actions; ``scene`` defaults to :func:`run_scene`."""
    run_dir = Path(run_dir)
    mc = memory_config(cfg, run_scene(cfg, run_dir) if scene is None else scene)
    encoder = make_encoder(mc)
    store = SqliteStore(run_dir / "graph.db", encoder.name, encoder.dim, mc.commit_interval_s)
    return DGMem(mc, encoder, make_scorer(mc), store, n_actions=n_actions)
