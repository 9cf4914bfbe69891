"""The whole configuration file as the commands read it: :class:`Config`'s sections and the top
floor's own, ``[experiment]`` (:mod:`dgmem.research.experiments.settings`) and ``[live]``
(:mod:`dgmem.tools.live.settings`).

Every command loads this (so a user's file is checked whole, whichever command reads it) and
saves it with a run; the processes below the top floor load :class:`Config`, which reads past
the top floor's sections.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dgmem.common.config import Config, load_config
from dgmem.research.experiments.settings import ExperimentConfig
from dgmem.tools.live.settings import LiveConfig


@dataclass(frozen=True)
class FullConfig(Config):
    """:class:`Config` and the top floor's sections."""

    experiment: ExperimentConfig
    live: LiveConfig


def load_full_config(path: str | Path | None = None, overrides: Sequence[str] = (),
                     profiles: Sequence[str | Path] = ()) -> FullConfig:
    """:func:`dgmem.common.config.load_config` of the whole file."""
    cfg = load_config(path, overrides, profiles, schema=FullConfig)
    assert isinstance(cfg, FullConfig)
    return cfg


@functools.lru_cache(maxsize=1)
def default_full_config() -> FullConfig:
    """The default file's whole config, loaded once."""
    return load_full_config()
