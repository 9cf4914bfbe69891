"""common/heartbeat.py: the file a child's loop rewrites and the supervisor reads."""

from __future__ import annotations

import os
import time

from dgmem.common import heartbeat
from tests.wait import wait_until


def test_beats_are_throttled_carry_counters_and_read_back(tmp_path):
    hb = heartbeat.Heartbeat(tmp_path / "hb" / "actor0", period_s=0.2)
    assert heartbeat.read(tmp_path / "hb" / "actor0") is None
    hb.counters["env_steps"] = 12
    hb.beat()
    t0, counters = heartbeat.read(hb.path)
    assert counters == {"env_steps": 12.0}
    hb.counters["env_steps"] = 13
    hb.beat()                                   # within the period: not rewritten
    assert heartbeat.read(hb.path)[1] == {"env_steps": 12.0}
    hb.beat(force=True)
    assert heartbeat.read(hb.path)[1] == {"env_steps": 13.0}
    hb.path.write_bytes(b"{not json")           # a torn file still gives its time
    assert heartbeat.read(hb.path)[1] == {}


def test_a_long_operation_keeps_beating_and_a_missing_path_is_a_no_op(tmp_path):
    hb = heartbeat.Heartbeat(tmp_path / "x", period_s=0.05)
    hb.beat(force=True)
    os.utime(hb.path, (1.0, 1.0))               # as if the last beat were long ago
    with hb.long_operation("a test", max_s=5.0):
        # the main thread is busy elsewhere; the helper thread rewrites the file meanwhile
        beats: set[float] = set()
        wait_until(lambda: beats.add(heartbeat.read(hb.path)[0]) or len(beats - {1.0}) >= 2,
                   10, "two beats from the long operation's thread")
    none = heartbeat.Heartbeat(None)
    none.beat(force=True)
    with none.long_operation("nothing"):
        pass


def test_a_full_disk_still_touches_the_heartbeat(tmp_path, monkeypatch):
    hb = heartbeat.Heartbeat(tmp_path / "y")
    hb.beat(force=True)
    os.utime(hb.path, (1.0, 1.0))
    real_open = open

    def full(path, *a, **kw):  # noqa: ANN001, ANN202
        if str(path).endswith(".tmp"):
            raise OSError(28, "No space left on device")
        return real_open(path, *a, **kw)
    monkeypatch.setattr("builtins.open", full)
    hb.beat(force=True)
    assert hb.failures == 1 and time.time() - hb.path.stat().st_mtime < 5
