"""Planar kinematics with collision checking, for the reference driver (pure).

The robot is a disc: turning in place never collides; a translation is swept in sub-steps no
longer than the radius (consecutive discs overlap by half), as ``SimRobot`` does, so nothing
thicker than ~0.13 r slips between two checked positions.
"""

from __future__ import annotations

import math
from typing import Callable

from dgmem.common.robot import wrap_angle

Collides = Callable[[float, float], bool]


def sweep_clear(collides: Collides, x: float, y: float, yaw: float, dist: float,
                radius: float) -> bool:
    """Can a disc of ``radius`` travel ``dist`` along ``yaw`` from (x, y) without touching?"""
    n = max(1, math.ceil(abs(dist) / radius - 1e-9))
    dx, dy = math.cos(yaw) * dist, math.sin(yaw) * dist
    return not any(collides(x + dx * k / n, y + dy * k / n) for k in range(1, n + 1))


def step(collides: Collides, x: float, y: float, yaw: float, forward: float, turn: float,
         radius: float) -> tuple[float, float, float, float, bool]:
    """Translate ``forward`` m along the heading, then turn ``turn`` rad.

    Returns (x, y, yaw, forward actually travelled, blocked). A blocked translation does not
    happen at all (a bumper stops the base where it is); the turn still does.
    """
    blocked = False
    travelled = 0.0
    if forward:
        if sweep_clear(collides, x, y, yaw, forward, radius):
            x += math.cos(yaw) * forward
            y += math.sin(yaw) * forward
            travelled = forward
        else:
            blocked = True
    return x, y, wrap_angle(yaw + turn), travelled, blocked
