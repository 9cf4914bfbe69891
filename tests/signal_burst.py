"""Stop-signal bursts against real stack processes: start one, wait until its loop runs, send it
SIGINT and SIGTERM in a tight loop for a short burst, and see whether it exits cleanly.

A process whose stop handler could block (one that takes a lock, such as
``threading.Event.set``) hangs on some of these bursts: the second signal lands inside the
first handler and waits for a lock its own interrupted frame holds. The integration test runs
this at CI's size; ``python -m tests.signal_burst KIND --trials 100`` runs it at any size and
prints the counts (docs/deploy.md, "Stopping").
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KINDS = ("router", "memory", "learner", "actor", "recorder", "live")
BURST_S = 0.02
READY_S = 120.0
EXIT_S = 15.0
"""A process that has not exited this long after the burst is hung. Its own stop deadline
(``stack.stop_deadline_s``) is set longer, so a hang is never hidden by the deadline."""


def free_port() -> int:
    from dgmem.common.transport import free_port as fp
    return fp()


@dataclass
class Trial:
    kind: str
    outcome: str        # "clean", "hung", "deadline" (ended by its own deadline), "failed"
    rc: int | None
    exit_s: float


def _argv(kind: str, run_dir: Path, endpoint: str, ns: str, router_port: int) -> list[str]:
    py = [sys.executable, "-m"]
    sets = ["--set", f"transport.namespace={ns}", "--set", "stack.stop_deadline_s=60",
            "--set", "sim.envs_per_actor=1"]
    common = ["--run-dir", str(run_dir), "--connect", endpoint, *sets]
    if kind == "router":
        return [*py, "dgmem.ops.router", "--listen", f"tcp/127.0.0.1:{router_port}", *sets]
    if kind in ("memory", "learner"):
        return [*py, f"dgmem.services.{kind}", *common]
    if kind == "actor":
        return [*py, "dgmem.services.actor", *common, "--id", "a0", "--seed", "0"]
    if kind == "recorder":
        return [*py, "dgmem.ops.recorder", "--out", str(run_dir / "rec.mcap"), "--namespace", ns,
                "--connect", endpoint, *sets]
    if kind == "live":
        return [*py, "dgmem.tools.live", "--connect", endpoint, "--port", "0", *sets]
    raise ValueError(kind)


def _beats(path: Path) -> float | None:
    try:
        return float(json.loads(path.read_text())["t"])
    except (OSError, ValueError, KeyError):
        return None


def one_trial(kind: str, endpoint: str, base: Path, i: int) -> Trial:
    """Start ``kind``, wait for its loop (a second heartbeat), burst, wait for its exit."""
    run_dir = base / f"{kind}{i}"
    run_dir.mkdir(parents=True, exist_ok=True)
    hb = run_dir / "heartbeat"
    env = {**os.environ, "DGMEM_HEARTBEAT_FILE": str(hb)}
    argv = _argv(kind, run_dir, endpoint, f"sb{os.getpid()}x{i}", free_port())
    with open(run_dir / "log", "wb") as log:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    try:
        seen: set[float] = set()
        deadline = time.monotonic() + READY_S
        while len(seen) < 2:                # the forced first beat, then the loop's own
            if proc.poll() is not None:
                return Trial(kind, "failed", proc.returncode, 0.0)
            if time.monotonic() > deadline:
                return Trial(kind, "failed", None, 0.0)
            t = _beats(hb)
            if t is not None:
                seen.add(t)
            time.sleep(0.02)
        end = time.monotonic() + BURST_S
        n = 0
        while time.monotonic() < end:
            try:
                os.kill(proc.pid, signal.SIGINT if n % 2 else signal.SIGTERM)
            except ProcessLookupError:
                break
            n += 1
        t0 = time.monotonic()
        try:
            rc = proc.wait(EXIT_S)
        except subprocess.TimeoutExpired:
            return Trial(kind, "hung", None, EXIT_S)
        from dgmem.common.signals import DEADLINE_EXIT
        outcome = "deadline" if rc == DEADLINE_EXIT else "clean"
        return Trial(kind, outcome, rc, time.monotonic() - t0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)


class Router:
    """A router for the trials' clients to join (itself started and stopped normally)."""

    def __init__(self) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.proc = subprocess.Popen([sys.executable, "-m", "dgmem.ops.router", "--listen",
                                      self.endpoint], cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().decode()
        if "listening" not in line:
            self.close()
            raise RuntimeError(f"router did not start: {line!r}")

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(10)


def run_trials(kind: str, trials: int, workers: int, base: Path, endpoint: str) -> list[Trial]:
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda i: one_trial(kind, endpoint, base, i), range(trials)))


def main() -> int:
    p = argparse.ArgumentParser(prog="python -m tests.signal_burst")
    p.add_argument("kinds", nargs="*", default=list(KINDS))
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--workers", type=int, default=4)
    args = p.parse_args()
    router = Router()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for kind in args.kinds:
                t0 = time.monotonic()
                got = run_trials(kind, args.trials, args.workers, Path(tmp), router.endpoint)
                counts = Counter(t.outcome for t in got)
                killed = sum(1 for t in got if t.rc is not None and t.rc < 0)
                print(json.dumps({"kind": kind, "trials": len(got), **counts,
                                  "killed_by_signal": killed,
                                  "max_exit_s": round(max(t.exit_s for t in got), 2),
                                  "wall_s": round(time.monotonic() - t0, 1)}), flush=True)
    finally:
        router.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
