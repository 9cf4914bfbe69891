"""The stack's children die with the supervisor, even when it is killed with SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[3]

SUPERVISOR = """
import sys, time
from pathlib import Path
from dgmem.ops.supervisor.children import Child
c = Child("x", "actor", [sys.executable, "-c", "import time; time.sleep(600)"],
          Path(sys.argv[1]))
c.start()
print(c.proc.pid, flush=True)
time.sleep(600)
"""


def _gone(pid: int) -> bool:
    """Exited (a zombie nobody reaped counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="parent-death signal: Linux")
def test_a_child_dies_when_the_supervisor_is_killed(tmp_path):
    sup = subprocess.Popen([sys.executable, "-c", SUPERVISOR, str(tmp_path / "x.log")],
                           cwd=ROOT, stdout=subprocess.PIPE, text=True)
    child = 0
    try:
        child = int(sup.stdout.readline())
        assert not _gone(child)
        sup.send_signal(signal.SIGKILL)
        sup.wait(10)
        wait_until(lambda: _gone(child), 10, "the orphaned child to exit")
    finally:
        if sup.poll() is None:
            sup.kill()
        if child and not _gone(child):
            os.kill(child, signal.SIGKILL)
