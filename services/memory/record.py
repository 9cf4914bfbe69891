"""The one record an observation becomes on its way into DGMem (paper §III-B's input).

An actor's step arrives as an :class:`~dgmem.common.messages.Obs` (its types and bounds checked
by the wire codec, its image header by the memory service). :meth:`DGMem.check
<dgmem.services.memory.dgmem.DGMem.check>` turns that, or the loose values a tool or test
holds, into an :class:`Observation`: every value checked once, there (the pose finite and
within the world bound and no odometry jump from the actor's last one, the feature of this
encoder's length and unit norm, the action in the action set, the score finite), an image
without a feature encoded once. :meth:`DGMem.observe
<dgmem.services.memory.dgmem.DGMem.observe>` takes only this record and checks nothing again.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dgmem.common.robot import Pose


@dataclass(frozen=True, slots=True)
class Observation:
    """One observation of one actor, checked (module docstring)."""

    actor: str
    feature: np.ndarray          # unit float32 [D]
    pose: np.ndarray             # (x, y, z, yaw) float64, within memory.world_bound_m
    action: int                  # executed just before this observation; -1: none (the first)
    score: float | None          # semantic score C^o; None passes (a feature sent without one)
    truth: tuple[float, float, float, float] | None = None   # a simulator's pose: evaluation
    #                                                         metadata, stored with a new node
    rgb: np.ndarray | None = None     # the decoded image, when the memory encoded it itself
    sent_view: bytes | None = None    # the encoded image sent beside the feature: a node
    #                                   admitted from it keeps these bytes as its view


class Reading(NamedTuple):
    """The loose values of one observation, before :meth:`DGMem.check_batch
    <dgmem.services.memory.dgmem.DGMem.check_batch>` checks them (its arguments, in order)."""

    actor: str
    obs: np.ndarray | bytes                      # a 1-D feature, an RGB array or JPEG/PNG bytes
    pose: Pose | Sequence[float] | np.ndarray
    action: int | None = None
    score: float | None = None
    truth: Sequence[float] | None = None
    image: bytes | None = None                   # the view sent beside a feature
    seq: int | None = None                       # the actor's step number (odometry jumps)
