"""``dgmem bench stack``: what the distribution costs, for N = 1, 2 actor processes and
K = 1, 4, 8 envs per actor.

Three runs per (N, K), in one bench run, on the same house and the same N x K env
instances:

- **bare**: N processes, each stepping K simulated robots in turn with random actions (the
  simulator alone: nothing is encoded, learnt or sent);
- **inproc**: ``dgmem train`` in one process over the in-process bus (``dgmem.common.bus.LocalBus``)
  doing the whole work: actors, DGMem, PPO + imitation;
- **stack**: ``dgmem up`` (router, memory, learner, N actor processes over Zenoh on its own
  loopback port).

Steps/s alone cannot say what the distribution costs, since the in-process run uses one core
and the stack all of them, so each run is also charged its **CPU time per env step**, summed
over every process of its tree (``/proc/<pid>/stat``: the supervisor, router, memory, learner
and actors; for the bare loops each process's own ``time.process_time``).

The window. Both runs write ``learner_log.jsonl`` (one row per PPO update: env steps consumed,
steps dropped as stale, policy lag) from the same learner service; the window opens and closes
on rows that end a *round* of updates (consumed steps a multiple of N x K x
``learner.nsteps``, when every
env's segment of the round has been trained on), the first one after ``warmup_s`` and the first
one ``seconds`` later, and the process tree's CPU time is read when each of the two rows
appears. Steps in the window = the steps consumed between them; steps trained = those less
the ones dropped as stale (``learner.max_policy_lag``), which is the numerator of
``ratio_bare`` (the throughput target counts only steps the learner trained on).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from dgmem.common.config import Config
from dgmem.common.transport import free_port

BARE = r'''
import sys, time, numpy as np
from dgmem.ops.config import load_full_config
from dgmem.services.actor.sim.world import make_robot
seconds, seed, envs = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
robots = [make_robot(load_full_config().sim, seed=seed + 100_003 * k) for k in range(envs)]
rng = np.random.default_rng(seed)
n, t0, c0 = 0, time.perf_counter(), time.process_time()
while time.perf_counter() - t0 < seconds:
    for r in robots:
        r.act(int(rng.choice(3, p=[0.6, 0.2, 0.2])))
    n += envs
print(n / (time.perf_counter() - t0), (time.process_time() - c0) / n)
'''

TICK = os.sysconf("SC_CLK_TCK")


def tree_cpu_s(root: int) -> float:
    """User + system CPU seconds of ``root`` and every live descendant (``/proc``)."""
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()   # after "(comm)": state is field 3
        parent[int(d)] = int(fields[1])
        cpu[int(d)] = (int(fields[11]) + int(fields[12])) / TICK
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        total += cpu.get(pid, 0.0)
        todo.extend(p for p, pp in parent.items() if pp == pid)
    return total


@dataclass
class Mark:
    """One end of the measuring window: a learner log row and the tree's CPU then."""

    t: float
    cpu_s: float
    env_steps: int
    dropped: int


@dataclass
class Window:
    """What a run did between its two marks."""

    seconds: float
    env_steps: int
    trained_steps: int
    cpu_s: float
    lag_mean: float
    lag_max: float

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.seconds

    @property
    def trained_per_s(self) -> float:
        return self.trained_steps / self.seconds

    @property
    def cpu_ms_per_step(self) -> float:
        return 1000.0 * self.cpu_s / max(1, self.env_steps)

    @property
    def stale_fraction(self) -> float:
        return 1.0 - self.trained_steps / max(1, self.env_steps)


def _rows(path: Path, seen: int) -> list[dict[str, float]]:
    """Complete rows of ``learner_log.jsonl`` after the first ``seen`` ones."""
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]          # the last, maybe partial, line waits
    return [json.loads(x) for x in lines[seen:] if x.strip()]


def measure(cmd: list[str], run_dir: Path, round_steps: int, seconds: float,
            warmup_s: float, timeout_s: float) -> Window:
    """Run ``cmd`` (a ``dgmem train`` or ``dgmem up`` writing ``run_dir``), measure the window
    described in the module docstring, then stop it (SIGINT, then SIGKILL of its group)."""
    # stderr to a file, not a pipe: nobody reads it while the run goes, and a full pipe
    # would block the run's logging (and the run) after 64 kB
    err_path = run_dir.parent / f"{run_dir.name}.stderr"
    err_file = open(err_path, "wb")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err_file,
                            start_new_session=True)
    log = run_dir / "learner_log.jsonl"
    seen, start, end = 0, None, None
    lags: list[tuple[float, float]] = []
    t_begin = time.monotonic()
    try:
        while end is None:
            if proc.poll() is not None:
                err = err_path.read_bytes().decode(errors="replace")
                raise RuntimeError(f"{cmd[4]} exited ({proc.returncode}) before the window "
                                   f"closed: {err.strip().splitlines()[-1:] }")
            if time.monotonic() - t_begin > timeout_s:
                raise RuntimeError(f"{cmd[4]}: no window of {seconds} s within {timeout_s} s")
            rows = _rows(log, seen)
            if not rows:
                time.sleep(0.05)
                continue
            cpu, now = tree_cpu_s(proc.pid), time.monotonic()
            seen += len(rows)
            for r in rows:
                if start is not None and "policy_lag_mean" in r:
                    lags.append((float(r["policy_lag_mean"]), float(r["policy_lag_max"])))
            last = rows[-1]
            if int(last["env_steps"]) % round_steps:
                continue                                 # a round is still being trained on
            mark = Mark(now, cpu, int(last["env_steps"]), int(last["dropped_stale"]))
            if start is None:
                if now - t_begin >= warmup_s:
                    start, lags = mark, []
            elif now - start.t >= seconds:
                end = mark
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        err_file.close()
    assert start is not None and end is not None
    steps = end.env_steps - start.env_steps
    dropped = end.dropped - start.dropped
    lag_mean = sum(x[0] for x in lags) / len(lags) if lags else 0.0
    return Window(end.t - start.t, steps, steps - dropped, end.cpu_s - start.cpu_s,
                  lag_mean, max((x[1] for x in lags), default=0.0))


def _bare(n: int, seconds: float, envs: int) -> tuple[float, float]:
    """(steps/s summed over ``n`` bare loops, CPU ms per step averaged)."""
    procs = [subprocess.Popen([sys.executable, "-P", "-c", BARE, str(seconds), str(i), str(envs)],
                              stdout=subprocess.PIPE, text=True) for i in range(n)]
    outs = [p.communicate(timeout=seconds + 120)[0].strip().splitlines()[-1].split()
            for p in procs]
    return (sum(float(o[0]) for o in outs),
            1000.0 * sum(float(o[1]) for o in outs) / len(outs))


def _common(n: int, envs: int, run_dir: Path, sets: list[str]) -> list[str]:
    return ["--actors", str(n), "--run-dir", str(run_dir),
            "--set", f"sim.envs_per_actor={envs}", *sets]


def _inproc(n: int, envs: int, seconds: float, sets: list[str], tmp: Path,
            nsteps: int) -> Window:
    run_dir = tmp / f"inproc-{n}x{envs}"
    cmd = [sys.executable, "-P", "-m", "dgmem.cli", "train", "--steps", "100000000", "--json",
           *_common(n, envs, run_dir, sets)]
    return measure(cmd, run_dir, n * envs * nsteps, seconds, 3.0, 30 * seconds + 300)


def measure_stack(n: int, envs: int, seconds: float, sets: list[str], tmp: Path,
                  nsteps: int, warmup_s: float = 3.0) -> Window:
    """``dgmem up`` with ``n`` actors x ``envs`` envs on a free loopback port, measured over
    one window (:func:`measure`); ``sets`` are ``--set`` arguments."""
    port = free_port()
    run_dir = tmp / f"stack-{n}x{envs}"
    cmd = [sys.executable, "-P", "-m", "dgmem.cli", "up", "--steps", "0",
           *_common(n, envs, run_dir, sets),
           "--set", f"transport.router=tcp/127.0.0.1:{port}",
           "--set", f"transport.namespace=bench{port}"]
    return measure(cmd, run_dir, n * envs * nsteps, seconds, warmup_s,
                   30 * seconds + 300 + warmup_s)


def run(cfg: Config, seconds: float, overrides: Sequence[str] = (),
        progress: Callable[[int, int], None] | None = None,
        envs: Sequence[int] | None = None, actors: Sequence[int] = (1, 2)) -> dict[str, object]:
    """One row per (actors N, envs per actor K); ``overrides`` (``section.key=value``, the
    CLI's ``--set``) go to the inproc and stack runs; ``envs`` default (1, 4, 8);
    ``progress(done, total)`` is called after each run."""
    ks = list(envs) if envs else [1, 4, 8]
    sets = [x for s in overrides for x in ("--set", s)]
    rows = []
    total, done = 3 * len(ks) * len(actors), 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    with tempfile.TemporaryDirectory(prefix="dgmem-bench-stack-") as d:
        tmp = Path(d)
        for n in actors:
            for k in ks:
                bare, bare_cpu = _bare(n, seconds, k)
                tick()
                inproc = _inproc(n, k, seconds, sets, tmp, cfg.learner.nsteps)
                tick()
                stack = measure_stack(n, k, seconds, sets, tmp, cfg.learner.nsteps)
                tick()
                rows.append({
                    "actors": n, "envs_per_actor": k,
                    "bare_steps_per_s": round(bare, 1),
                    "inproc_steps_per_s": round(inproc.steps_per_s, 1),
                    "stack_steps_per_s": round(stack.steps_per_s, 1),
                    "stack_trained_steps_per_s": round(stack.trained_per_s, 1),
                    "bare_cpu_ms_per_step": round(bare_cpu, 3),
                    "inproc_cpu_ms_per_step": round(inproc.cpu_ms_per_step, 3),
                    "stack_cpu_ms_per_step": round(stack.cpu_ms_per_step, 3),
                    "stack_stale_fraction": round(stack.stale_fraction, 3),
                    "inproc_stale_fraction": round(inproc.stale_fraction, 3),
                    "stack_policy_lag_mean": round(stack.lag_mean, 2),
                    "stack_policy_lag_max": round(stack.lag_max, 1),
                    "window_steps": {"inproc": inproc.env_steps, "stack": stack.env_steps},
                    "ratio_bare": round(stack.trained_per_s / bare, 3),
                    "ratio_inproc": round(inproc.cpu_ms_per_step /
                                          max(1e-9, stack.cpu_ms_per_step), 3)})
    return {"bench": "stack", "seconds": seconds, "rows": rows}
