"""The Dynamic Graph Memory library (paper §III-B to §III-D): pure Python, numpy and torch.

No transport here: the memory service wires :class:`DGMem` to Zenoh. See docs/memory.md.
"""

from dgmem.models.encoders import Encoder, make_encoder
from dgmem.services.memory.dgmem import DGMem, Localization, ObserveResult
from dgmem.services.memory.imitation import ImitationBatch
from dgmem.services.memory.record import Observation, Reading
from dgmem.services.memory.rewards import Reward
from dgmem.services.memory.scorers import Scorer, make_scorer
from dgmem.services.memory.store import NullStore, SqliteStore

__all__ = ["DGMem", "Encoder", "ImitationBatch", "Localization", "NullStore", "Observation",
           "ObserveResult", "Reading", "Reward", "Scorer", "SqliteStore", "make_encoder",
           "make_scorer"]
