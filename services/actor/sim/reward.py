"""The simulator's dense rewards, from ground truth: ImageNav shaping and new-cell exploration.

Ground truth, like ``groundtruth.py``: for the Gymnasium environments (``dgmem/envs.py``) and
the label-using baselines (a dense-reward PPO), never for DGMem, which learns from its own
graph's label-free reward (``services/memory/rewards.py``; the layering test keeps memory and
learner modules from importing ground truth).

:class:`DenseReward` is the usual dense ImageNav/PointNav shaping (Savva et al. 2019, "Habitat";
Mezghani et al. 2021 for ImageNav)::

    r_t = progress * (d_{t-1} - d_t) + success * [arrived at t] - slack

with ``d_t`` the geodesic distance to the goal after step t and arrival ``d_t <
success_distance`` (``eval.success_distance``, the success rule of ``dgmem eval``). The
coefficients are ``[reward]`` in the config; ``progress = slack = 0`` gives the sparse reward.
A distance that is not finite (the robot stands off the reachable floor's snap radius, or the
goal does) contributes no progress term, so one bad reading never yields an infinite reward.

:class:`NewCells` rewards each coverage cell (``groundtruth.Coverage``, 0.25 m by default)
the first time the robot enters it: ``new_cell`` per cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dgmem.common.config import RewardConfig


@dataclass(frozen=True)
class RewardTerms:
    """One step's reward and its parts."""

    total: float
    progress: float
    success: float
    slack: float
    arrived: bool

    def as_dict(self) -> dict[str, float]:
        return {"progress": self.progress, "success": self.success, "slack": self.slack}


class DenseReward:
    """The dense ImageNav reward of one episode: :meth:`reset` with the start's geodesic
    distance, then :meth:`step` with each new distance."""

    def __init__(self, cfg: RewardConfig, success_distance: float) -> None:
        if success_distance <= 0:
            raise ValueError(f"success_distance must be > 0, got {success_distance}")
        self.cfg = cfg
        self.success_distance = float(success_distance)
        self.last = math.inf

    def arrived(self, distance: float) -> bool:
        """Within the success distance of the goal (``EpisodeResult.success``'s rule)."""
        return distance < self.success_distance

    def reset(self, distance: float) -> None:
        self.last = float(distance)

    def step(self, distance: float) -> RewardTerms:
        c = self.cfg
        d = float(distance)
        gained = self.last - d if math.isfinite(d) and math.isfinite(self.last) else 0.0
        if math.isfinite(d):
            self.last = d
        arrived = self.arrived(d)
        progress = c.progress * gained
        success = c.success if arrived else 0.0
        slack = -c.slack
        return RewardTerms(progress + success + slack, progress, success, slack, arrived)


class NewCells:
    """Reward for newly visited coverage cells (``groundtruth.Coverage``)."""

    def __init__(self, cfg: RewardConfig, coverage) -> None:  # noqa: ANN001 - a Coverage
        self.cfg = cfg
        self.coverage = coverage
        self.visited = int(coverage.visited.sum())

    def reset(self) -> None:
        """Forget every visit (a new episode)."""
        self.coverage.visited[:] = False
        self.visited = 0

    def step(self, x: float, y: float) -> tuple[float, int]:
        """Visit (x, y): (reward, cells newly visited)."""
        self.coverage.visit(x, y)
        now = int(self.coverage.visited.sum())
        new, self.visited = now - self.visited, now
        return self.cfg.new_cell * new, new
