"""``dgmem bench peer``: the stack against Sample Factory (APPO) on the same house, same workers.

Users who want throughput compare against Sample Factory, the fastest single-machine RL
system; this bench is that comparison, rerunnable. Each side takes its best K of
``--envs`` envs per worker:

- **Sample Factory** 2.1.1 (:mod:`dgmem.tools.bench.peer_sf`): APPO on the CPU with ``--workers``
  rollout workers x K envs, batch 512, rollout 64, its default model, over a thin Gymnasium
  wrapper whose step is exactly ``SimRobot.act`` (not ``dgmem.envs``). It needs numpy < 2
  and gymnasium < 1, so it lives in a virtual environment of its own, made on first use
  (``--venv``, default ``~/.cache/dgmem/peer-sf``) from the package index: torch 2.13.0 first
  (the CPU build), then Sample Factory and the simulator's packages. Without an index this
  says so in one line (exit 2). Never a dependency of dgmem, and never run in CI.
- **dgmem**: ``dgmem up`` with ``--workers`` actor processes x K envs on its own loopback
  port (the same run as ``dgmem bench stack``'s stack row): DGMem ingest, rewards, PPO +
  imitation, all of it.

Both are charged the same way: trained env steps per second over a window of ``--seconds``
after ``--warmup`` seconds (Sample Factory: the frame count its own progress lines report,
the samples its learner took; dgmem: the learner's consumed steps less those dropped as
stale), and CPU ms per env step summed over the whole process tree (``/proc``). The two
alternate ``--rounds`` times (Sample Factory then dgmem, every K each round) and the median
of the rounds is reported per (side, K).
"""

from __future__ import annotations

import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from dgmem.common.config import Config
from dgmem.common.errors import DgmemError
from dgmem.tools.bench.stack import tree_cpu_s

TORCH = "torch==2.13.0"
"""Installed first and alone, so that pip takes the CPU build and not a CUDA one."""

PACKAGES = ("sample-factory==2.1.1", "numpy<2", "gymnasium<1", "pybullet",
            "opencv-python-headless", "scipy")
"""Sample Factory at the version compared, with the simulator's packages."""

SF_SCRIPT = Path(__file__).with_name("peer_sf.py")
FRAMES = re.compile(r"Total num frames: (\d+)")
LAG = re.compile(r"lag: \(min: [-\d.]+, avg: ([-\d.]+), max: ([-\d.]+)\)")


class PeerUnavailable(DgmemError):
    """Sample Factory could not be installed or started here."""


def default_venv() -> Path:
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "dgmem" / "peer-sf"


def ensure_venv(venv: Path, log: Callable[[str], None] = print) -> Path:
    """The Python of ``venv`` with Sample Factory installed, making it when it is not yet
    (a marker file names what it holds); :class:`PeerUnavailable` when pip fails."""
    py = venv / "bin" / "python"
    marker = venv / ".dgmem-peer"
    want = "\n".join((TORCH, *PACKAGES)) + "\n"
    if py.is_file() and marker.is_file() and marker.read_text() == want:
        return py
    log(f"making Sample Factory's virtual environment in {venv} (once; a few minutes)")
    made = subprocess.run([sys.executable, "-m", "venv", str(venv)], capture_output=True,
                          text=True)
    if made.returncode != 0:
        raise PeerUnavailable(f"cannot make a virtual environment in {venv}: "
                              f"{(made.stderr.strip().splitlines() or ['?'])[-1]}")
    for group in ((TORCH,), PACKAGES):
        got = subprocess.run([str(py), "-m", "pip", "install", "--quiet", *group],
                             capture_output=True, text=True)
        if got.returncode != 0:
            last = ([x for x in got.stderr.strip().splitlines() if "WARNING" not in x]
                    or ["no output"])[-1]
            raise PeerUnavailable(f"cannot install {' '.join(group)} into {venv} (is a "
                                  f"package index reachable?): pip said: {last.strip()}")
    marker.write_text(want)
    return py


@dataclass
class Measure:
    """One side's run at one K."""

    side: str
    envs: int
    steps_per_s: float          # trained env steps per second over the window
    cpu_ms_per_step: float      # the process tree's CPU per trained env step
    window_s: float
    window_steps: int
    lag_mean: float = 0.0
    lag_max: float = 0.0
    stale_fraction: float = 0.0


def _dgmem_on_path(tmp: Path) -> dict[str, str]:
    """An environment whose PYTHONPATH holds this dgmem package and nothing else of this
    interpreter's (its numpy 2 must not reach Sample Factory's): a ``dgmem`` folder of
    symlinks to the root's own files and to the rooms the simulator needs, wherever they
    lie (an editable install maps source folders to these names; a wheel has them
    together)."""
    import importlib

    import dgmem
    link = tmp / "pypath"
    root = link / "dgmem"
    if not root.exists():
        root.mkdir(parents=True)
        for f in Path(dgmem.__file__).resolve().parent.iterdir():
            if f.suffix in (".py", ".typed"):
                (root / f.name).symlink_to(f)
        for room in ("common", "models", "services", "navigation"):
            mod = importlib.import_module(f"dgmem.{room}")
            assert mod.__file__ is not None
            target = root / room
            if not target.exists():
                target.symlink_to(Path(mod.__file__).resolve().parent, target_is_directory=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PYTHONPATH=str(link), OMP_NUM_THREADS="1")
    return env


def measure_sf(py: Path, preset: str, workers: int, envs: int, seconds: float,
               warmup: float, tmp: Path, timeout_s: float = 600.0) -> Measure:
    """Sample Factory's trained steps/s and CPU ms per step over one window."""
    cmd = [str(py), "-u", str(SF_SCRIPT), "--preset", preset, "--workers", str(workers),
           "--envs", str(envs), "--train-dir", str(tmp / f"sf-{envs}")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=_dgmem_on_path(tmp), start_new_session=True)
    marks: list[tuple[float, float, int]] = []
    lags: list[tuple[float, float]] = []
    tail: list[str] = []
    done = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            tail[:] = (tail + [line.rstrip()])[-20:]
            m = FRAMES.search(line)
            if m:
                marks.append((time.monotonic(), tree_cpu_s(proc.pid), int(m.group(1))))
                lag = LAG.search(line)
                if lag:
                    lags.append((float(lag.group(1)), float(lag.group(2))))
        done.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    t0 = time.monotonic()
    try:
        start = end = None
        while end is None:
            if done.is_set() or time.monotonic() - t0 > timeout_s:
                raise PeerUnavailable("Sample Factory stopped before its window closed: "
                                      + (" | ".join(tail[-3:]) or "no output"))
            for i, mk in enumerate(list(marks)):
                if start is None and mk[0] - t0 >= warmup and mk[2] > 0:
                    start = (i, mk)
                elif start is not None and i > start[0] and mk[0] - start[1][0] >= seconds:
                    end = mk
                    break
            time.sleep(0.2)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        reader.join(5)
    assert start is not None and end is not None
    (t_a, cpu_a, n_a), (t_b, cpu_b, n_b) = start[1], end
    steps = n_b - n_a
    window = [x for x in lags[start[0]:]] or [(0.0, 0.0)]
    return Measure("sample_factory", envs, steps / (t_b - t_a), 1000.0 * (cpu_b - cpu_a) /
                   max(1, steps), t_b - t_a, steps,
                   statistics.fmean(x[0] for x in window), max(x[1] for x in window))


def measure_dgmem(cfg: Config, workers: int, envs: int, seconds: float, warmup: float,
                  overrides: Sequence[str], tmp: Path) -> Measure:
    """``dgmem up``'s trained steps/s and CPU ms per step over one window (bench stack's)."""
    from dgmem.tools.bench import stack
    sets = [x for s in overrides for x in ("--set", s)]
    w = stack.measure_stack(workers, envs, seconds, sets, tmp, cfg.learner.nsteps, warmup)
    return Measure("dgmem", envs, w.trained_per_s, w.cpu_ms_per_step, w.seconds,
                   w.trained_steps, w.lag_mean, w.lag_max, w.stale_fraction)


def summarize(rows: list[Measure]) -> dict[str, object]:
    """Medians per (side, K), each side's best K by median steps/s, and the ratio of the
    bests (dgmem / Sample Factory)."""
    med: dict[str, dict[int, dict[str, float]]] = {}
    for side in sorted({r.side for r in rows}):
        med[side] = {}
        for k in sorted({r.envs for r in rows if r.side == side}):
            got = [r for r in rows if r.side == side and r.envs == k]
            med[side][k] = {"steps_per_s": round(statistics.median(r.steps_per_s
                                                                   for r in got), 1),
                            "cpu_ms_per_step": round(statistics.median(r.cpu_ms_per_step
                                                                       for r in got), 3),
                            "runs": len(got)}
    best = {side: max(ks, key=lambda k: ks[k]["steps_per_s"]) for side, ks in med.items()}
    out: dict[str, object] = {"medians": {s: {str(k): v for k, v in ks.items()}
                                          for s, ks in med.items()},
                              "best_envs": best}
    if {"dgmem", "sample_factory"} <= set(best):
        d, s = med["dgmem"][best["dgmem"]], med["sample_factory"][best["sample_factory"]]
        out["ratio_steps_per_s"] = round(d["steps_per_s"] / max(1e-9, s["steps_per_s"]), 3)
        out["ratio_cpu_ms_per_step"] = round(d["cpu_ms_per_step"] /
                                             max(1e-9, s["cpu_ms_per_step"]), 3)
    return out


def run(cfg: Config, preset: str, workers: int, envs: Sequence[int], rounds: int,
        seconds: float, warmup: float, venv: Path, overrides: Sequence[str] = (),
        log: Callable[[str], None] = print) -> dict[str, object]:
    """The whole comparison (module docstring); every measurement and the summary."""
    py = ensure_venv(venv, log)
    rows: list[Measure] = []
    with tempfile.TemporaryDirectory(prefix="dgmem-bench-peer-") as d:
        tmp = Path(d)
        for r in range(rounds):
            for k in envs:
                got = measure_sf(py, preset, workers, k, seconds, warmup, tmp)
                rows.append(got)
                log(f"round {r + 1}/{rounds} Sample Factory K={k}: {got.steps_per_s:.1f} "
                    f"steps/s, {got.cpu_ms_per_step:.2f} CPU ms/step")
            for k in envs:
                got = measure_dgmem(cfg, workers, k, seconds, warmup,
                                    [f"sim.preset={preset}", *overrides], tmp)
                rows.append(got)
                log(f"round {r + 1}/{rounds} dgmem K={k}: {got.steps_per_s:.1f} trained "
                    f"steps/s, {got.cpu_ms_per_step:.2f} CPU ms/step, stale "
                    f"{got.stale_fraction:.3f}")
    return {"bench": "peer", "preset": preset, "workers": workers, "envs": list(envs),
            "rounds": rounds, "seconds": seconds, "warmup": warmup,
            "sample_factory": PACKAGES[0], "runs": [asdict(r) for r in rows],
            **summarize(rows)}
