"""Rewards of one transition under a goal node (paper §III-D, Eq. 3-5).

    r_t = r^d + r^n + r^s
    r^d = alpha * (|l(v_{t-1}, v_g)| - |l(v_t, v_g)|)     topological progress (Eq. 3)
    r^n = c * 1[v_t passed for the first time in this goal's episode]       (Eq. 4)
    r^s = r_success when localized at v_g and visually close to the goal (cos > -d_s)

|l(., v_g)| is the BFS hop count to the goal; r^d is 0 when either end has no path to the
goal (an unconnected node carries no distance information) or the actor is not localized.
The node the episode starts at counts as passed, so standing still earns nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from dgmem.services.memory.exploration import UNREACHABLE


class Reward(NamedTuple):
    """One transition's reward and its parts; ``arrived`` ends the goal's episode."""

    total: float
    distance: float
    novelty: float
    success: float
    arrived: bool


@dataclass
class GoalEpisode:
    """What one actor has done since it was given ``goal``."""

    goal: int
    goal_feature: np.ndarray
    passed: set[int] = field(default_factory=set)
    arrived: bool = False


def transition_reward(ep: GoalEpisode, prev: int | None, cur: int | None, feature: np.ndarray,
                      dist_to_goal: np.ndarray, alpha: float, c: float, r_success: float,
                      d_s: float) -> Reward:
    """The reward of moving from ``prev`` to ``cur``; updates ``ep`` (passed set, arrival)."""
    r_d = 0.0
    if prev is not None and cur is not None:
        lp, lc = int(dist_to_goal[prev]), int(dist_to_goal[cur])
        if lp != UNREACHABLE and lc != UNREACHABLE:
            r_d = alpha * (lp - lc)                                   # Eq. 3
    r_n = 0.0
    if cur is not None and cur not in ep.passed:
        ep.passed.add(cur)
        r_n = c                                                       # Eq. 4
    r_s = 0.0
    if not ep.arrived and cur == ep.goal and -float(feature @ ep.goal_feature) < d_s:
        ep.arrived = True
        r_s = r_success
    return Reward(r_d + r_n + r_s, r_d, r_n, r_s, r_s > 0)
