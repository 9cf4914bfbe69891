"""Ordering, clock, watchdog, rate limit, odometry gate and motion confirmation (pure)."""

from __future__ import annotations

import math

import pytest

from dgmem.services.actor.robots.messages import OdomMsg
from dgmem.services.actor.robots.ordering import (
    DUPLICATE,
    LATE,
    NEW,
    RESTART,
    ClockOffset,
    SequenceFilter,
)
from dgmem.services.actor.robots.safety import (
    RECOVER,
    TRIP,
    MotionMonitor,
    OdomGate,
    RateLimiter,
    Watchdog,
)


def test_sequence_filter_classifies_duplicates_late_and_restarts():
    f = SequenceFilter(restart_gap=20)
    assert [f.admit(s) for s in (5, 6, 8)] == [NEW, NEW, NEW]
    assert f.admit(8) == DUPLICATE
    assert f.admit(6) == DUPLICATE          # seen before, though older
    assert f.admit(7) == LATE               # older than the newest accepted
    assert f.admit(100) == NEW              # gaps are fine
    assert f.admit(3) == RESTART            # a sender that started over
    assert f.admit(4) == NEW and f.admit(4) == DUPLICATE
    assert f.admit(-1) == NEW and f.admit(-1) == NEW  # unordered stream: never filtered
    f.reset()
    assert f.admit(1) == NEW


def test_clock_offset_flags_skew_and_rejects_outlier_stamps():
    c = ClockOffset(bound_s=0.5)
    for i in range(10):  # a robot clock 3 s behind ours, 10 ms of transport delay
        assert c.observe(100.0 + i, 103.01 + i)
    assert c.offset == pytest.approx(3.01) and c.skewed
    assert c.to_local(120.0, 999.0) == pytest.approx(123.01)  # re-based, not receive time
    assert not c.observe(200.0, 113.0)       # a stamp 90 s off: rejected
    assert c.offset == pytest.approx(3.01)   # and it did not move the estimate


def test_clock_offset_follows_a_real_clock_step_after_half_a_window():
    c = ClockOffset(bound_s=0.5, window=9)
    for i in range(9):
        c.observe(100.0 + i, 100.0 + i)
    verdicts = [c.observe(110.0 + i + 5.0, 110.0 + i) for i in range(9)]  # robot clock +5 s
    assert verdicts[0] is False and verdicts[-1] is True
    assert c.offset == pytest.approx(-5.0)


def test_clock_offset_without_enough_samples_uses_the_receive_time():
    c = ClockOffset(bound_s=0.5)
    c.observe(50.0, 10.0)
    assert not c.skewed and c.to_local(50.0, 10.5) == 10.5
    assert c.observe(0.0, 11.0) and c.to_local(0.0, 11.0) == 11.0  # unset stamps pass


def test_watchdog_arms_trips_once_and_recovers_once():
    w = Watchdog(1.0)
    assert w.check(100.0) is None and not w.armed  # silent from the start: not armed yet
    w.feed("camera", 0.0)
    w.feed("odom", 0.0)
    assert w.check(0.5) is None
    assert w.check(1.01) == TRIP and w.check(1.5) is None and w.trips == 1
    assert w.silent(1.5) == ["camera", "odom"]
    w.feed("camera", 1.6)
    assert w.check(1.6) is None                    # odometry still silent
    w.feed("odom", 1.7)
    assert w.check(1.7) == RECOVER and not w.tripped


def test_rate_limiter_spaces_commands():
    r = RateLimiter(20.0)
    assert r.wait(10.0) == 0.0
    r.mark(10.0)
    assert r.wait(10.01) == pytest.approx(0.04)
    assert r.wait(10.06) == 0.0


def odom(t, x=0.0, y=0.0, yaw=0.0, seq=0):
    return OdomMsg(seq, t, x, y, 0.0, yaw)


def test_odom_gate_rejects_physically_impossible_jumps():
    g = OdomGate(max_speed=1.0, max_turn_rate=3.0, slack_m=0.05, slack_rad=0.1, reset_after=3)
    assert g.check(odom(0.0), 0.0) == g.OK
    assert g.check(odom(0.1, x=0.14), 0.1) == g.OK          # 0.14 <= 1.0 * 0.1 + 0.05
    assert g.check(odom(0.2, x=5.0), 0.2) == g.JUMP         # teleport
    assert g.check(odom(0.3, x=0.2, yaw=1.0), 0.3) == g.JUMP  # 1 rad in 0.2 s > 0.7
    assert g.check(odom(0.3, x=0.2, yaw=0.5), 0.3) == g.OK   # judged against the last good one
    # stamps that do not advance: receive times bound the motion instead
    assert g.check(odom(0.3, x=0.3, yaw=0.5), 0.4) == g.OK


def test_odom_gate_accepts_a_consistent_run_of_jumps_as_a_reset():
    g = OdomGate(max_speed=1.0, max_turn_rate=3.0, slack_m=0.05, slack_rad=0.1, reset_after=3)
    g.check(odom(0.0, x=4.0), 0.0)
    assert [g.check(odom(0.1 * i, x=0.0), 0.1 * i) for i in (1, 2, 3)] == \
        [g.JUMP, g.JUMP, g.RESET]
    assert g.check(odom(0.4, x=0.02), 0.4) == g.OK
    # alternating garbage never builds a consistent run
    g2 = OdomGate(1.0, 3.0, 0.05, 0.1, reset_after=3)
    g2.check(odom(0.0), 0.0)
    verdicts = [g2.check(odom(0.1 * i, x=(9.0 if i % 2 else -9.0)), 0.1 * i) for i in range(1, 8)]
    assert g.RESET not in verdicts


def monitor(forward=0.25, turn=0.0):
    return MotionMonitor(odom(0.0), forward, turn, eps_m=0.005, eps_rad=0.005, settle_s=0.15)


def test_motion_monitor_confirms_a_move_once_it_has_settled():
    m = monitor()
    for i in range(1, 6):
        m.update(odom(i * 0.02, x=0.05 * i), i * 0.02)
    assert m.moved and not m.settled(0.12)
    m.update(odom(0.12, x=0.25), 0.12)
    m.update(odom(0.30, x=0.25), 0.30)
    assert m.settled(0.30) and m.progress() == pytest.approx(1.0)


def test_silence_or_creeping_is_not_settling():
    m = monitor()
    m.update(odom(0.02, x=0.1), 0.02)
    assert not m.settled(5.0)          # no messages after the change: unknown, not still
    creep = monitor()
    settled = []
    for i in range(1, 40):             # 3 mm per message, under eps, but it adds up
        creep.update(odom(i * 0.02, x=0.003 * i), i * 0.02)
        settled.append(creep.settled(i * 0.02))
    assert creep.moved and not any(settled)


def test_motion_monitor_progress_for_blocked_partial_backward_and_turns():
    m = monitor()
    for t in (0.1, 0.2, 0.3):
        m.update(odom(t), t)
    assert not m.moved and m.progress() == 0.0           # blocked
    m = monitor()
    m.update(odom(0.1, x=0.1), 0.1)
    assert m.progress() == pytest.approx(0.4)             # partial: blocked below 0.5
    m = monitor()
    m.update(odom(0.1, x=-0.2), 0.1)
    assert m.progress() < 0                               # the wrong way is no progress
    turn = MotionMonitor(odom(0.0, yaw=3.0), 0.0, math.radians(60), 0.005, 0.005, 0.15)
    for i, yaw in enumerate((3.2, -2.9, -2.2), 1):        # across the +-pi seam
        turn.update(odom(0.1 * i, yaw=yaw), 0.1 * i)
    assert turn.progress() == pytest.approx((2 * math.pi - 5.2) / math.radians(60))
