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


Z95 = 1.959963984540054      # the standard normal's 97.5 % quantile


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion k / n (95 % by default): unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_interval(xs: list[float], z: float = Z95) -> tuple[float, float]:
    """Mean +- z standard errors (sample standard deviation): the normal approximation, fair
    for the 100-episode sets the figures use; (nan, nan) for fewer than two values."""
    n = len(xs)
    if n < 2:
        return (math.nan, math.nan)
    m = sum(xs) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    return (m - z * sd / math.sqrt(n), m + z * sd / math.sqrt(n))


def intervals(results: list[EpisodeResult]) -> dict[str, object]:
    """95 % intervals beside :func:`summarize`'s means, and SPL over successes only (the
    variant the paper's table appears to report; failures count 0 in ``spl``)."""
    n = len(results)
    wins = [r for r in results if r.success]
    finite = [r.final_distance for r in results if math.isfinite(r.final_distance)]
    lo, hi = mean_interval([r.spl for r in results])
    return {"success_ci95": [round(v, 4) for v in wilson_interval(len(wins), n)],
            "spl_ci95": [round(max(0.0, lo), 4), round(min(1.0, hi), 4)] if n > 1 else None,
            "dts_ci95": [round(v, 4) for v in mean_interval(finite)] if len(finite) > 1
            else None,
            "spl_over_successes": round(sum(r.spl for r in wins) / len(wins), 4) if wins
            else None}
