"""Stopping never hangs: bursts of stop signals against every kind of stack process, a real
``dgmem up`` stopped the way a terminal stops it, and one whose supervisor is SIGKILLed.

Sized for CI with ``DGMEM_SIGNAL_TRIALS`` (bursts per process kind, default 30) and
``DGMEM_STOP_RUNS`` (stacks per stop test, default 6); ``python -m tests.signal_burst`` runs the
bursts at any size. Before stop handlers only set a flag, 100 bursts hung 31 routers, 16 memory
services, 14 learners, 14 recorders and 5 actors (``results/stop_signals/``): at 30 trials the
test fails on that code with probability 0.99 or more for the router, memory, learner and
recorder, 0.79 for the actor.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from dgmem.common.transport import free_port
from tests import signal_burst
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.integration, pytest.mark.slow]

TRIALS = int(os.environ.get("DGMEM_SIGNAL_TRIALS", "30"))
RUNS = int(os.environ.get("DGMEM_STOP_RUNS", "6"))
WORKERS = 4
STOP_DEADLINE_S = 10.0
"""The stacks' ``stack.stop_deadline_s`` here; the supervisor's SIGKILL comes 2 s later."""
KILLED_WITHIN_S = 5.0
"""No process of a stack outlives its SIGKILLed supervisor by more than this."""


@pytest.fixture(scope="module")
def router():
    r = signal_burst.Router()
    try:
        yield r
    finally:
        r.close()


@pytest.mark.parametrize("kind", signal_burst.KINDS)
def test_a_burst_of_stop_signals_never_hangs_a_process(kind, router, tmp_path):
    got = signal_burst.run_trials(kind, TRIALS, WORKERS, tmp_path, router.endpoint)
    counts = Counter(t.outcome for t in got)
    logs = sorted(tmp_path.glob(f"{kind}*/log"))
    assert counts["failed"] == 0, (counts, logs[0].read_text()[-2000:] if logs else "")
    assert counts == Counter(clean=TRIALS), counts
    assert all(t.rc == 0 for t in got), [t.rc for t in got]


def _pids(run_dir: Path) -> list[int]:
    """Every live process whose command line names the run directory (the supervisor, and
    each child: they all take the run's config or run dir)."""
    out = subprocess.run(["pgrep", "-f", str(run_dir)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split() if int(p) != os.getpid()]


def _describe(pid: int) -> str:
    """A live process, for a failure message: its pid, state and command line."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return f"{pid} (gone)"
    return f"{pid} [{state}] {argv[:160]}"


def _kill(run_dir: Path) -> None:
    for pid in _pids(run_dir):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _start_stack(run_dir: Path) -> subprocess.Popen:
    port = free_port()
    sets = ["--set", f"transport.router=tcp/127.0.0.1:{port}",
            "--set", f"transport.namespace=s{port}", "--set", "sim.envs_per_actor=1",
            "--set", f"stack.stop_deadline_s={STOP_DEADLINE_S}"]
    return subprocess.Popen([sys.executable, "-m", "dgmem.cli", "up", "--actors", "1",
                             "--run-dir", str(run_dir), *sets], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, start_new_session=True)


class _Loops:
    """Whether every child's loop runs: each heartbeat file was rewritten after its first beat
    (the first is forced at start-up, the later ones come from the loop)."""

    NAMES = ("router", "memory", "learner", "actor0")

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.first: dict[str, float] = {}

    def __call__(self) -> bool:
        ok = True
        for name in self.NAMES:
            try:
                t = json.loads((self.run_dir / "heartbeat" / name).read_text())["t"]
            except (OSError, ValueError, KeyError):
                return False
            ok = self.first.setdefault(name, t) != t and ok
        return ok


def _one_stop(tmp: Path, i: int, how: str) -> str:
    """One stack, stopped ``how``; returns "ok" or what went wrong."""
    run_dir = tmp / f"{how}{i}"
    proc = _start_stack(run_dir)
    try:
        try:
            loops = _Loops(run_dir)
            wait_until(lambda: proc.poll() is not None or loops(), 180,
                       "the stack's loops to run")
        except AssertionError:
            return "never came up"
        if proc.poll() is not None:
            return f"supervisor exited {proc.returncode} before the stop"
        if how == "terminal":
            # Ctrl-C: SIGINT to the terminal's process group (twice, an impatient user); the
            # supervisor then sends each child its SIGTERM
            os.killpg(proc.pid, signal.SIGINT)
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(8 * (STOP_DEADLINE_S + 2) + 10)
            except subprocess.TimeoutExpired:
                return "the supervisor did not exit"
            left = _pids(run_dir)
            if left:
                return f"left running: {left}"
            summary = json.loads((run_dir / "summary.json").read_text())
            if summary["stop_kills"] or summary["stop_overruns"]:
                return f"missed stop deadlines: {summary['stop_kills']} killed"
            return "ok"
        # the supervisor's death sends each child SIGTERM (PR_SET_PDEATHSIG): every process of
        # the stack, the router included, is gone within KILLED_WITHIN_S (one stack on the
        # machine: 2.3-2.7 s measured; three at once on two cores took 4.5-6.3 s)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        try:
            wait_until(lambda: not _pids(run_dir), KILLED_WITHIN_S, "every child to exit")
        except AssertionError:
            return f"alive {KILLED_WITHIN_S:g} s after the supervisor died: " + \
                "; ".join(_describe(p) for p in _pids(run_dir))
        return "ok"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
        _kill(run_dir)


@pytest.mark.parametrize("how", ["terminal", "sigkill"])
def test_a_stack_never_outlives_its_stop(how, tmp_path):
    # stopped from the terminal, three stacks at a time (a stop under load); SIGKILLed, one at
    # a time, as a machine runs its stack: the bound is then a user's, not the scheduler's
    with ThreadPoolExecutor(3 if how == "terminal" else 1) as pool:
        got = list(pool.map(lambda i: _one_stop(tmp_path, i, how), range(RUNS)))
    assert got == ["ok"] * RUNS, Counter(got)


STUCK = """
import sys, threading, time
from dgmem.common.signals import stop_on_signals
stop = stop_on_signals(threading.Event(), deadline_s=float(sys.argv[1]))
print("ready", flush=True)
while True:          # a loop that never looks at the stop event: stuck, as far as stopping goes
    time.sleep(0.01)
"""


def test_a_process_that_ignores_its_stop_ends_at_its_deadline():
    proc = subprocess.Popen([sys.executable, "-c", STUCK, "1.0"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(30)
        from dgmem.common.signals import DEADLINE_EXIT
        assert rc == DEADLINE_EXIT
        assert "stop deadline of 1 s passed" in proc.stderr.read()   # type: ignore[union-attr]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
