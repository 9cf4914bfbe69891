"""The memory library's errors: each names the offending value (STYLE.md §7).

Bad input (``BadPose``, ``BadFeature``, ``BadImage``, ``BadShape``) is an :class:`InvalidInput`,
so the memory service logs, counts (under its ``reason``) and drops it and keeps running; store
and weight problems are fatal at start.
"""

from dgmem.common.errors import DgmemError, InvalidInput
from dgmem.common.imageheader import BadImage as BadImage  # one home: the header checks


class BadPose(InvalidInput):
    """A pose with a NaN or infinite component, of the wrong shape, outside the world bound
    (``memory.world_bound_m``) or too far from the actor's previous one
    (``memory.max_pose_step_m``)."""

    reason = "bad_pose"


class BadFeature(InvalidInput):
    """A feature vector of the wrong length, dtype or with non-finite values."""

    reason = "bad_feature"


class BadShape(InvalidInput):
    """An array of a message whose length does not fit this run (GRU state, feature)."""

    reason = "bad_shape"


class BadFeatureLength(BadFeature, BadShape):
    """A feature whose length is not this run's encoder's: counted as a bad feature by
    DGMem and as a bad shape (the message does not fit this run) by the service."""

    reason = "bad_shape"


class Busy(InvalidInput):
    """A query cut off by its time budget (``memory.query_timeout_s``): the asker should retry
    (the service answers other queries and keeps ingesting meanwhile)."""

    reason = "busy"


class UnknownNode(InvalidInput):
    """A node id that the graph does not hold."""


class StoreError(DgmemError):
    """The graph database cannot be opened or written: corrupt, foreign, or another version.

    Never answered by silently starting an empty graph: the caller must decide.
    """
