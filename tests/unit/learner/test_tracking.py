"""The frame tracker finds the odometry-to-graph transform from noisy, partly wrong matches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.navigation.tracking import FrameTracker


def _apply(rot: float, t: tuple[float, float], o: tuple[float, float, float]
           ) -> tuple[float, float, float]:
    c, s = math.cos(rot), math.sin(rot)
    return (c * o[0] - s * o[1] + t[0], s * o[0] + c * o[1] + t[1],
            math.remainder(o[2] + rot, 2 * math.pi))


def _walk(n: int, rng: np.random.Generator) -> list[tuple[float, float, float]]:
    x = y = yaw = 0.0
    out = []
    for _ in range(n):
        if rng.random() < 0.3:
            yaw += rng.choice([-1, 1]) * math.radians(30)
        else:
            x, y = x + 0.25 * math.cos(yaw), y + 0.25 * math.sin(yaw)
        out.append((x, y, math.remainder(yaw, 2 * math.pi)))
    return out


def test_recovers_the_transform_despite_a_third_of_the_matches_being_look_alikes():
    rng = np.random.default_rng(0)
    rot, t = 2.1, (4.0, -3.0)
    tr = FrameTracker(0.75, math.radians(45), 4)
    odoms = _walk(60, rng)
    for o in odoms:
        if rng.random() < 0.33:       # a look-alike somewhere else in the house
            match = (rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-3, 3))
        else:                         # the right node, a little off (views match nearby)
            x, y, yaw = _apply(rot, t, o)
            match = (x + rng.normal(0, 0.2), y + rng.normal(0, 0.2), yaw + rng.normal(0, 0.2))
        tr.add(o, match)
    assert tr.aligned
    for o in odoms[::7]:
        got, want = tr.to_graph(o), _apply(rot, t, o)
        assert math.hypot(got[0] - want[0], got[1] - want[1]) < 0.25
        assert abs(math.remainder(got[2] - want[2], 2 * math.pi)) < math.radians(10)


def test_not_aligned_until_enough_matches_agree():
    tr = FrameTracker(0.75, math.radians(45), 4)
    for k in range(3):
        tr.add((0.25 * k, 0.0, 0.0), (1.0 + 0.25 * k, 2.0, 0.0))
    assert not tr.aligned
    tr.add((0.75, 0.0, 0.0), (1.75, 2.0, 0.0))
    assert tr.aligned
    assert tr.to_graph((0.0, 0.0, 0.0))[:2] == pytest.approx((1.0, 2.0), abs=1e-9)


def test_an_agreed_frame_survives_a_run_of_consistent_look_alikes():
    """A few matches that agree among themselves on another frame (a look-alike room) do
    not move the robot there: the agreed frame gives way only to clearly more support."""
    tr = FrameTracker(0.75, math.radians(45), 4)
    for k in range(8):
        tr.add((0.25 * k, 0.0, 0.0), (0.25 * k, 0.0, 0.0))          # identity
    for k in range(8, 14):
        tr.add((0.25 * k, 0.0, 0.0), (0.25 * k + 5.0, 0.0, 0.0))    # 6 agree on +5 m
    assert tr.to_graph((0.0, 0.0, 0.0))[0] == pytest.approx(0.0, abs=0.05)
    for k in range(14, 30):
        tr.add((0.25 * k, 0.0, 0.0), (0.25 * k + 5.0, 0.0, 0.0))    # now 22 against 8
    assert tr.to_graph((0.0, 0.0, 0.0))[0] == pytest.approx(5.0, abs=0.05)


def test_a_robot_bumping_a_wall_adds_one_match_not_hundreds():
    tr = FrameTracker(0.75, math.radians(45), 4)
    for k in range(6):
        tr.add((0.25 * k, 0.0, 0.0), (0.25 * k, 0.0, 0.0))
    for _ in range(200):              # the same pose, a match 0.6 m off each time
        tr.add((1.25, 0.0, 0.0), (1.85, 0.0, 0.0))
    assert tr.support <= 7
    assert tr.to_graph((0.0, 0.0, 0.0))[0] == pytest.approx(0.0, abs=0.15)


def test_tolerances_are_checked():
    with pytest.raises(ValueError):
        FrameTracker(0.0, 1.0, 4)
    with pytest.raises(ValueError):
        FrameTracker(1.0, 1.0, 0)
