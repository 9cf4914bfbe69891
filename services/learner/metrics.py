"""ImageNav metrics of the field (paper §IV, Evaluation Metrics).

- Success: geodesic distance to the goal below ``success_distance`` (1.0 m) when the
  navigator stops or the step limit is reached.
- SPL (Anderson et al. 2018, "On Evaluation of Embodied Navigation Agents"):
  ``S * l / max(p, l)`` with ``l`` the geodesic shortest-path length from start to goal and
  ``p`` the length of the path the agent took.
- DTS: geodesic distance to the goal at the end of the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluation episode, in metres."""

    shortest: float        # l: geodesic start -> goal
    path_length: float     # p: metres actually travelled
    final_distance: float  # geodesic end -> goal (DTS)
    steps: int
    stopped: bool          # the navigator called stop (else the step limit ended it)
    success_distance: float = 1.0

    @property
    def success(self) -> bool:
        return self.final_distance < self.success_distance

    @property
    def spl(self) -> float:
        if not self.success:
            return 0.0
        denom = max(self.path_length, self.shortest)
        return 1.0 if denom <= 0 else self.shortest / denom


def summarize(results: list[EpisodeResult]) -> dict[str, float]:
    """Mean success, SPL and DTS (finite episodes only for DTS) over ``results``."""
    n = len(results)
    if n == 0:
        return {"episodes": 0, "success": 0.0, "spl": 0.0, "dts": math.nan}
    finite = [r.final_distance for r in results if math.isfinite(r.final_distance)]
    return {"episodes": n,
            "success": sum(r.success for r in results) / n,
            "spl": sum(r.spl for r in results) / n,
            "dts": sum(finite) / len(finite) if finite else math.nan,
            "mean_steps": sum(r.steps for r in results) / n}
