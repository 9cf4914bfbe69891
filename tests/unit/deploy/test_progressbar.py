"""Progress output (deploy/ops/progressbar.py): a bar on a terminal, plain lines elsewhere, never
on stdout."""

from __future__ import annotations

import io
import json
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

from dgmem.ops.progressbar import ProgressBar, duration

ROOT = Path(__file__).resolve().parents[3]
BENCH = [sys.executable, "-m", "dgmem.cli", "bench", "sim", "--resolutions", "16,24",
         "--steps", "10", "--json"]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_plain_lines_with_rate_and_time_left():
    out, clock = io.StringIO(), Clock()
    bar = ProgressBar(100, "train", "step", stream=out, every_s=10, clock=clock)
    assert bar.mode == "lines"                       # a StringIO is no terminal
    clock.t = 5.0
    bar.set(20)                                      # within the period: no line yet
    clock.t = 10.0
    bar.set(40, note="v3 nodes 12")
    clock.t = 20.0
    bar.set(100)
    bar.close()
    bar.close()                                      # idempotent
    lines = out.getvalue().splitlines()
    assert lines == ["train: 40/100 steps (40.0 %), 4 steps/s, 15 s left, v3 nodes 12",
                     "train: 100/100 steps (100.0 %), 5 steps/s, done in 20 s, v3 nodes 12"]
    out2, clock2 = io.StringIO(), Clock()
    early = ProgressBar(10, "x", stream=out2, every_s=10, clock=clock2)
    clock2.t = 2.0
    early.set(4)
    early.close()                                    # stopped early: the last line says where
    assert out2.getvalue() == "x: 4/10 its (40.0 %), 2 its/s, 3 s left\n"
    assert "\r" not in out.getvalue()


def test_unknown_total_slow_units_and_off():
    out, clock = io.StringIO(), Clock()
    bar = ProgressBar(None, "eval", "episode", stream=out, every_s=0, clock=clock)
    clock.t = 30.0
    bar.callback()(3, 10)
    assert out.getvalue().strip() == "eval: 3/10 episodes (30.0 %), 10 s/episode, 1 min 10 s left"
    quiet = io.StringIO()
    off = ProgressBar(10, "x", stream=quiet, mode="off")
    off.set(5)
    off.close()
    disabled = ProgressBar(10, "x", stream=quiet, enabled=False)
    disabled.set(10)
    disabled.close()
    nothing = ProgressBar(None, "eval", "episode", stream=quiet, every_s=0)
    nothing.close()                                  # nothing moved: no line
    try:
        with ProgressBar(10, "x", stream=quiet, every_s=10) as failing:
            failing.set(3)
            raise ValueError("bad input")
    except ValueError:
        pass                                         # an error: its line stays the only one
    assert quiet.getvalue() == ""
    assert duration(3725) == "1 h 02 min" and duration(42) == "42 s"


def _read_all(fd: int, proc: subprocess.Popen) -> bytes:
    chunks = []
    while True:
        ready, _, _ = select.select([fd], [], [], 0.2)
        if ready:
            try:
                data = os.read(fd, 65536)
            except OSError:                          # the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
        elif proc.poll() is not None:
            break
    return b"".join(chunks)


def test_a_bench_draws_a_bar_on_a_terminal_and_keeps_stdout_json():
    master, slave = pty.openpty()
    env = {**os.environ, "DGMEM_PROGRESS": "auto"}
    proc = subprocess.Popen(BENCH, cwd=ROOT, stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL, env=env)
    os.close(slave)
    try:
        err = _read_all(master, proc).decode(errors="replace")
        out, _ = proc.communicate(timeout=120)
    finally:
        os.close(master)
    assert proc.returncode == 0, err
    out_text = out.decode()
    assert json.loads(out_text.splitlines()[-1])["bench"] == "sim"    # last line: the JSON
    assert "bench sim" not in out_text and "\r" not in out_text      # no progress on stdout
    assert "bench sim" in err and "2/2" in err and "100%" in err and "\r" in err
    assert "measurement/s" in err or "s/measurement" in err      # the rate


def test_a_bench_prints_plain_lines_without_a_terminal():
    env = {**os.environ, "DGMEM_PROGRESS_EVERY": "0"}
    env.pop("DGMEM_PROGRESS", None)
    p = subprocess.run(BENCH, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.splitlines()[-1])["bench"] == "sim"
    assert "bench sim" not in p.stdout
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("bench sim:")]
    assert lines[0].startswith("bench sim: 1/2 measurements (50.0 %), ")
    assert lines[0].endswith(" left")
    assert lines[-1].startswith("bench sim: 2/2 measurements (100.0 %), ")
    assert "done in" in lines[-1] and "\r" not in p.stderr
