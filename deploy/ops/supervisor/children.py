"""The stack's child processes: which ones a ``dgmem up`` starts (with what command line and
log), and one child's process handle.

Children are started with :mod:`subprocess` (a fresh interpreter each), never forked, so no
child inherits the supervisor's open Zenoh session. On Linux each child gets the parent-death
signal (SIGTERM when the supervisor dies, even by ``kill -9``): none is left running as an
orphan holding the router's port."""

from __future__ import annotations

import ctypes
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from dgmem.common.config import Config
from dgmem.common.heartbeat import ENV as HEARTBEAT_ENV
from dgmem.common.heartbeat import read as read_heartbeat
from dgmem.common.signals import DEADLINE_EXIT
from dgmem.common.transport import local_endpoint
from dgmem.ops.supervisor.options import ROLES, UpOptions

log = logging.getLogger("dgmem.up")

PR_SET_PDEATHSIG = 1
_prctl = None
if sys.platform.startswith("linux"):      # resolved here, never in the forked child
    try:
        _prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
        _prctl = None


def _die_with_parent(parent: int) -> Callable[[], None] | None:
    """A ``preexec_fn`` asking Linux to send the child SIGTERM when the supervisor dies
    (``PR_SET_PDEATHSIG``), even by SIGKILL, so that no child outlives it; if the supervisor
    died before that took effect, the child ends at once. None where there is no prctl."""
    if _prctl is None:
        return None
    prctl = _prctl

    # the signal follows the *thread* that started the child: children are started from the
    # supervisor's main loop, which lives as long as the supervisor
    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
    return preexec

KINDS = ("router", "recorder", "live", "memory", "learner", "actor")
"""Every child's ``role``, in start order."""


@dataclass
class Child:
    """One child process, with the restart bookkeeping of :mod:`dgmem.ops.supervisor.restart`."""

    name: str
    role: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen | None = None
    restarts: int = 0
    next_start: float = 0.0
    """When a scheduled restart is due; 0.0: none scheduled."""
    failures: list[float] = field(default_factory=list)
    """Times of its recent exits (the restart policy's window)."""
    quota: int = 0
    """Env steps it runs and then exits 0 (a simulated actor's share of ``--steps``);
    0: until stopped."""
    done: bool = False
    """It ran its quota and exited 0: finished, not restarted."""
    heartbeat: Path | None = None
    """Its heartbeat file (``dgmem.common.heartbeat``), given to it in ``DGMEM_HEARTBEAT_FILE``."""
    started: float = 0.0
    """When it was last started (wall clock): a heartbeat is never older than that."""
    stuck_kills: int = 0
    """Times it was killed for a stale heartbeat."""
    stop_kills: int = 0
    """Times it missed its stop deadline and the supervisor killed it with SIGKILL."""
    stop_overruns: int = 0
    """Times its own stop deadline ended it (exit status ``dgmem.common.signals.DEADLINE_EXIT``)."""

    def heartbeat_age(self, now: float) -> float | None:
        """Seconds since its last beat (or its start, before the first); None: not watched."""
        if self.heartbeat is None or self.proc is None:
            return None
        got = read_heartbeat(self.heartbeat)
        last = self.started if got is None else max(got[0], self.started)
        return now - last

    def counters(self) -> dict[str, float]:
        """The counters in its heartbeat file (the actor's ``env_steps``); {} without one."""
        got = None if self.heartbeat is None else read_heartbeat(self.heartbeat)
        return {} if got is None else got[1]

    def start(self) -> None:
        """Start it (again), appending to its log."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.log_path, "ab")
        fh.write(f"--- start {time.strftime('%H:%M:%S')}: {' '.join(self.argv)}\n".encode())
        fh.flush()
        env = None
        if self.heartbeat is not None:          # the previous life's beats are not this one's
            self.heartbeat.parent.mkdir(parents=True, exist_ok=True)
            self.heartbeat.unlink(missing_ok=True)
            env = {**os.environ, HEARTBEAT_ENV: str(self.heartbeat)}
        self.started = time.time()
        # own process group: a terminal's Ctrl-C reaches the supervisor only, which then
        # stops the children in order; and SIGTERM when the supervisor dies, however it dies
        self.proc = subprocess.Popen(self.argv, stdout=fh, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True,
                                     preexec_fn=_die_with_parent(os.getpid()), env=env)
        fh.close()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, wait: float) -> None:
        """SIGTERM, then SIGKILL if it has not exited within ``wait`` seconds (logged and
        counted in :attr:`stop_kills`; a child that its own deadline ended is counted in
        :attr:`stop_overruns`)."""
        if not self.alive():
            return
        assert self.proc is not None
        self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(wait)
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within its deadline (%.1f s); killing it with SIGKILL",
                        self.name, wait)
            self.stop_kills += 1
            self.proc.kill()
            self.proc.wait(5)
            return
        if rc == DEADLINE_EXIT:
            log.warning("%s was ended by its own stop deadline", self.name)
            self.stop_overruns += 1


def host_prefix() -> str:
    """Actor ids of a host that joins another's stack: its host name, one key chunk."""
    return re.sub(r"[^A-Za-z0-9_-]", "-", socket.gethostname())[:40] + "-"


def build_children(cfg: Config, opts: UpOptions, endpoint: str,
                   roles: frozenset[str] | set[str]) -> list[Child]:
    """The children of ``roles`` (a router only if this host starts one), router first.
    Each reads the run's saved ``config.toml``."""
    # -P: the working directory is never on the children's path, so a checkout's partial
    # dgmem/ folder cannot shadow the installed package when dgmem up runs from it
    pym = [sys.executable, "-P", "-m"]
    run_dir = opts.run_dir
    common = ["--run-dir", str(run_dir), "--connect", local_endpoint(endpoint), "--config",
              str(run_dir / "config.toml")]
    logs = run_dir / "logs"
    kids: list[Child] = []
    if "router" in roles:
        kids.append(Child("router", "router", [*pym, "dgmem.ops.router", "--listen", endpoint,
                                               "--config", str(run_dir / "config.toml"),
                                               *(["--insecure"] if opts.insecure else [])],
                          logs / "router.log"))
    if opts.record and "memory" in roles:
        kids.append(Child("recorder", "recorder",
                          [*pym, "dgmem.ops.recorder", "--out", str(run_dir / "recording.mcap"),
                           "--namespace", cfg.transport.namespace,
                           "--connect", local_endpoint(endpoint),
                           "--config", str(run_dir / "config.toml")],
                          logs / "recorder.log"))
    sims: list[str] = []
    robots: list[str] = []
    if "actors" in roles:
        prefix = opts.actor_prefix or ("actor" if set(roles) == set(ROLES) else host_prefix())
        sims = [f"{prefix}{i}" for i in range(opts.actors)]
        robots = [f"robot{k}" for k in range(len(opts.robots))]
    if opts.live is not None:
        # a real robot's house has no ground truth: the simulated preset's map would be wrong
        no_map = ["--set", "live.map=false"] if opts.robots else []
        # the actors it will hear from: their channels exist before a viewer can connect
        expect = [*(["--actors", ",".join(sims)] if sims else []),
                  *(["--robots", ",".join(robots)] if robots else [])]
        kids.append(Child("live", "live",
                          [*pym, "dgmem.tools.live", "--connect", endpoint, "--port",
                           str(opts.live), "--config", str(run_dir / "config.toml"), *no_map,
                           *expect],
                          logs / "live.log"))
    if "memory" in roles:
        kids.append(Child("memory", "memory", [*pym, "dgmem.services.memory", *common],
                          logs / "memory.log"))
    if "learner" in roles:
        kids.append(Child("learner", "learner", [*pym, "dgmem.services.learner", *common],
                          logs / "learner.log"))
    if "actors" in roles:
        # with --steps and only simulated actors, each runs its share and stops: the run
        # trains on exactly the steps asked for (a real robot's pace is its own: no quota)
        split = opts.steps > 0 and not opts.robots and opts.actors > 0
        for i, ident in enumerate(sims):
            quota = opts.steps // opts.actors + (i < opts.steps % opts.actors) if split else 0
            kids.append(Child(ident, "actor", [*pym, "dgmem.services.actor", *common,
                                               "--id", ident,
                                               "--seed", str(cfg.train.seed + i),
                                               *(["--steps", str(quota)] if quota else [])],
                              logs / f"{ident}.log", quota=quota))
        for ident, spec in zip(robots, opts.robots):
            kids.append(Child(ident, "actor", [*pym, "dgmem.services.actor", *common,
                                               "--id", ident,
                                               "--robot", "zenoh", "--robot-key", spec],
                              logs / f"{ident}.log"))
    return watch_heartbeats(kids, run_dir)


def watch_heartbeats(kids: list[Child], run_dir: Path) -> list[Child]:
    """Give every child a heartbeat file under ``run_dir/heartbeat/`` (before it starts)."""
    for k in kids:
        k.heartbeat = run_dir / "heartbeat" / k.name
    return kids


def by_kind(kids: list[Child]) -> dict[str, list[Child]]:
    """The children grouped by role, every one of :data:`KINDS` present."""
    return {r: [k for k in kids if k.role == r] for r in KINDS}
