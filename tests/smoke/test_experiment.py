"""``dgmem experiment`` as a user runs it: quick budgets, a finished cell kept, a killed cell
resumed from its checkpoint, the tables rendered, bad input refused in one line."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from dgmem.ops.config import default_full_config
from tests.smoke.test_cli import assert_one_line_error, dgmem
from tests.wait import wait_until

ROOT = Path(__file__).resolve().parents[2]


def _dirs(tmp: Path) -> list[str]:
    return ["--results", str(tmp / "res"), "--runs", str(tmp / "runs")]


def test_explore_quick_writes_every_cell_renders_and_keeps_finished_cells(tmp_path: Path):
    args = ["experiment", "explore", "--quick", "--methods", "random,straight,dp,rnd",
            *_dirs(tmp_path)]
    res = dgmem(*args)
    assert res.returncode == 0, res.stderr
    rows = sorted((tmp_path / "res" / "explore" / "cells").glob("*.json"))
    assert [p.name.split("__")[0] for p in rows] == ["dp", "random", "rnd", "straight"]
    for p in rows:
        row = json.loads(p.read_text())
        curve = row["curve"]
        assert curve[0][0] == 0 and curve[-1][0] == row["steps"] == 256
        assert all(b[1] >= a[1] for a, b in zip(curve, curve[1:]))   # coverage only grows
        assert 0 < row["coverage"] <= 1
    # the curiosity baseline's PPO ran at the PPO baselines' rate, and its row says so
    # ... and its optimizer did run at that rate (read from the optimizer, not the config)
    dp = json.loads(rows[0].read_text())
    assert dp["ppo_lr"] == dp["lr_ran"] == default_full_config().experiment.ppo_lr
    # ... and it says what its policy did after each update: action shares, entropy, reward
    assert dp["policy"] and [p["steps"] for p in dp["policy"]][-1] == 256
    for p in dp["policy"]:
        assert len(p["actions"]) == 3 and sum(p["actions"]) == pytest.approx(1, abs=1e-3)
        assert 0 < p["entropy"] <= math.log(3) + 1e-6 and p["reward_mean"] >= 0
        paid = [(s, r) for s, r in zip(p["actions"], p["reward_by_action"]) if s > 0]
        assert paid and all(r >= 0 for _, r in paid)
        assert p["reward_mean"] == pytest.approx(sum(s * r for s, r in paid), abs=1e-4)
    assert "ppo_lr" not in json.loads(rows[1].read_text())
    # RND in a house: the same PPO rate, and a policy point for every update
    rnd = json.loads(rows[2].read_text())
    assert rnd["ppo_lr"] == rnd["lr_ran"] and rnd["policy"][-1]["steps"] == 256
    md = (tmp_path / "res" / "results.md").read_text()
    assert "| studio |" in md and "straight" in md
    assert (tmp_path / "res" / "plots" / "coverage.png").stat().st_size > 1000
    mtimes = [p.stat().st_mtime_ns for p in rows]
    again = dgmem(*args)
    assert again.returncode == 0, again.stderr
    assert "4 cells run" not in again.stdout and "0 cells run, 4 kept" in again.stdout
    assert [p.stat().st_mtime_ns for p in rows] == mtimes


def test_noise_quick_runs_a_cell_per_model_and_tau_and_renders_the_table(tmp_path: Path):
    args = ["experiment", "noise", "--quick", "--models", "reading,drift", "--taus", "0.2",
            *_dirs(tmp_path)]
    res = dgmem(*args)
    assert res.returncode == 0, res.stderr
    rows = {p.name: json.loads(p.read_text())
            for p in (tmp_path / "res" / "noise" / "cells").glob("*.json")}
    assert sorted(rows) == ["dgmem__studio__s0__256__drift-t0.2.json",
                            "dgmem__studio__s0__256__reading-t0.2.json"]
    for name, row in rows.items():
        assert (row["model"], row["tau"]) == (name.split("__")[-1].split("-t")[0], 0.2)
        assert row["episodes"] == 3 and 0 <= row["success"] <= 1 and row["nodes"] > 0
        # each (model, tau) trains its own run, under its own noise
        assert Path(row["run_dir"]).name == f"studio__s0__256__{row['model']}-t0.2"
        sim = tomllib.loads((Path(row["run_dir"]) / "config.toml").read_text())["sim"]
        assert (sim["odom_model"], sim["odom_noise_tau"]) == (row["model"], 0.2)
    md = (tmp_path / "res" / "results.md").read_text()
    table = md.split("## Pose-noise ablation")[1].split("##")[0]
    assert "| studio | drift |" in table and "| studio | reading |" in table
    assert (tmp_path / "res" / "plots" / "noise.png").stat().st_size > 1000
    again = dgmem(*args)
    assert again.returncode == 0 and "0 cells run, 2 kept" in again.stdout


def test_the_exploration_dgmem_cell_reuses_a_finished_navigation_run(tmp_path: Path):
    """Same house, seed and budget: one DGMem run for both tables, whichever ran first; a
    finished run is read, never trained again."""
    nav = dgmem("experiment", "navigate", "--quick", "--methods", "dgmem", *_dirs(tmp_path))
    assert nav.returncode == 0, nav.stderr
    run = tmp_path / "runs" / "dgmem" / "studio__s0__256"
    log_rows = (run / "train_log.jsonl").read_text()
    ckpt = (run / "checkpoint.pt").stat().st_mtime_ns
    res = dgmem("experiment", "explore", "--quick", "--methods", "dgmem", *_dirs(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "trained already" in res.stdout
    assert (run / "train_log.jsonl").read_text() == log_rows
    assert (run / "checkpoint.pt").stat().st_mtime_ns == ckpt
    row = json.loads((tmp_path / "res" / "explore" / "cells" /
                      "dgmem__studio__s0__256.json").read_text())
    assert row["curve"][-1][0] == 256 and 0 < row["coverage"] <= 1


def test_the_exploration_dgmem_cell_never_reads_a_resumed_run(tmp_path: Path):
    """A resumed run restarted its robots and coverage: the exploration cell trains its own
    uninterrupted run beside it and leaves the navigation table's run untouched."""
    nav = dgmem("experiment", "navigate", "--quick", "--methods", "dgmem", *_dirs(tmp_path))
    assert nav.returncode == 0, nav.stderr
    run = tmp_path / "runs" / "dgmem" / "studio__s0__256"
    summary = json.loads((run / "summary.json").read_text())
    summary["resumed_at_steps"] = 128            # as a killed and resumed run's summary says
    (run / "summary.json").write_text(json.dumps(summary))
    ckpt = (run / "checkpoint.pt").stat().st_mtime_ns
    res = dgmem("experiment", "explore", "--quick", "--methods", "dgmem", *_dirs(tmp_path))
    assert res.returncode == 0, res.stderr
    assert (run / "checkpoint.pt").stat().st_mtime_ns == ckpt
    row = json.loads((tmp_path / "res" / "explore" / "cells" /
                      "dgmem__studio__s0__256.json").read_text())
    assert row["run_dir"].endswith("studio__s0__256__coverage")
    own = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
    assert own["env_steps"] == 256 and own["resumed_at_steps"] == 0
    assert row["curve"][-1][0] == 256


def _start(args: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dgmem.cli", *args], cwd=ROOT,
                            stdout=log.open("w"), stderr=subprocess.STDOUT,
                            env={**os.environ, "DGMEM_PROGRESS": "lines"},
                            start_new_session=True)


def test_a_dgmem_cell_killed_mid_run_resumes_from_its_checkpoint(tmp_path: Path):
    args = ["experiment", "navigate", "--quick", "--methods", "dgmem", "--steps", "1200",
            *_dirs(tmp_path)]
    run = tmp_path / "runs" / "dgmem" / "studio__s0__1200"
    proc = _start(args, tmp_path / "first.log")
    try:
        def trained_some() -> bool:
            log = run / "train_log.jsonl"
            return (run / "checkpoint.pt").is_file() and log.is_file() and \
                len(log.read_text().splitlines()) >= 3
        wait_until(trained_some, 240, "a checkpoint of the DGMem run")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (tmp_path / "res" / "navigate" / "cells").exists() or \
        not list((tmp_path / "res" / "navigate" / "cells").glob("*.json"))
    res = dgmem(*args)
    assert res.returncode == 0, res.stderr
    assert "resumed from" in res.stdout
    (row_path,) = (tmp_path / "res" / "navigate" / "cells").glob("*.json")
    row = json.loads(row_path.read_text())
    # the resumed run trains only what its checkpoint lacks: the budget is the whole run's
    assert row["train"]["env_steps"] == 1200 and row["episodes"] == 3
    summary = json.loads((run / "summary.json").read_text())
    assert 0 < summary["resumed_at_steps"] < 1200
    learned = [json.loads(x)["env_steps"] for x in
               (run / "learner_log.jsonl").read_text().splitlines()]
    assert learned[-1] <= 1200
    logged = [json.loads(x)["env_steps"] for x in
              (run / "train_log.jsonl").read_text().splitlines()]
    assert logged == sorted(set(logged)) and logged[-1] <= 1200   # one run's history
    assert "| studio | 1200 |" in (tmp_path / "res" / "results.md").read_text()


def test_a_ppo_cell_killed_mid_run_resumes_from_its_learner_checkpoint(tmp_path: Path):
    args = ["experiment", "navigate", "--quick", "--methods", "ppo_dense", "--steps", "1500",
            *_dirs(tmp_path)]
    ckpt = tmp_path / "runs" / "navigate" / "ppo_dense__studio__s0__1500" / "checkpoint.pt"
    proc = _start(args, tmp_path / "first.log")
    try:
        wait_until(ckpt.is_file, 240, "the PPO cell's checkpoint")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    res = dgmem(*args)
    assert res.returncode == 0, res.stderr
    assert "resumed" in res.stdout
    (row_path,) = (tmp_path / "res" / "navigate" / "cells").glob("*.json")
    row = json.loads(row_path.read_text())
    assert row["method"] == "ppo_dense" and row["train"]["env_steps"] >= 1500


def test_a_baseline_on_near_training_goals_is_its_own_cell_and_a_sanity_row(tmp_path: Path):
    near = ["--set", "experiment.train_distance_bins=[1.0,2.0]"]
    res = dgmem("experiment", "navigate", "--quick", "--methods", "ppo_sparse,ppo_point",
                "--steps", "64", *near, *_dirs(tmp_path))
    assert res.returncode == 0, res.stderr
    row = json.loads((tmp_path / "res" / "navigate" / "cells" /
                      "ppo_sparse__studio__s0__64__pairs1-2.json").read_text())
    assert row["train_distance_bins"] == [1.0, 2.0]
    assert {"train_success_first100", "train_success_last100", "train_steps_first100",
            "train_steps_last100"} <= set(row["train"])
    # every training pair was drawn from 1-2 m: 4 to 8 moves of 0.25 m at the least
    assert 4.0 <= row["train"]["train_shortest_moves_mean"] <= 8.0
    md = (tmp_path / "res" / "results.md").read_text()
    assert "| studio | ppo_sparse | 0.001 | 64 | 1, 2 |" in md.split("### Sanity checks")[1]
    assert "| studio | ppo_point | 0.001 | 64 | 1, 2 |" in md.split("### Sanity checks")[1]
    assert "ppo_point" not in md.split("### Sanity checks")[0]
    assert_one_line_error(dgmem("experiment", "navigate", "--quick", *near, *_dirs(tmp_path)),
                          "baselines only")


def test_bad_experiment_input_is_one_line_and_exit_2(tmp_path: Path):
    assert_one_line_error(dgmem("experiment", "explore", "--methods", "teleport",
                                *_dirs(tmp_path)), "teleport")
    assert_one_line_error(dgmem("experiment", "navigate", "--presets", "castle",
                                *_dirs(tmp_path)), "castle")
    assert_one_line_error(dgmem("experiment", "noise", "--models", "gps", *_dirs(tmp_path)),
                          "gps")
    assert_one_line_error(dgmem("experiment", "explore", "--seeds", "x", *_dirs(tmp_path)),
                          "--seeds")
    assert_one_line_error(dgmem("experiment", "explore", "--steps", "0", *_dirs(tmp_path)),
                          "--steps")
    assert_one_line_error(dgmem("experiment", "explore", "--jobs", "0", *_dirs(tmp_path)),
                          "--jobs")
    assert_one_line_error(dgmem("experiment", "lifelong", "--rows", "earthquake",
                                *_dirs(tmp_path)), "earthquake")


def test_lifelong_quick_scores_every_point_applies_the_change_and_keeps_finished_points(
        tmp_path: Path):
    """The closed-door row at CI size: the base run, before / after the change for trust and
    frozen at each point since it, and the retrained run; the continued runs closed the door
    at the base run's last step; a second call computes nothing."""
    args = ["experiment", "lifelong", "--quick", "--seeds", "0", *_dirs(tmp_path)]
    res = dgmem(*args, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    cells = tmp_path / "res" / "lifelong" / "closed_door" / "cells"
    names = sorted(p.stem for p in cells.glob("*.json"))
    assert names == sorted(["before__s0__0", "trust__s0__0", "frozen__s0__0", "trust__s0__64",
                            "frozen__s0__64", "retrain__s0__256"]), names
    rows = {n: json.loads((cells / f"{n}.json").read_text()) for n in names}
    assert all(0 <= r["success"] <= 1 and r["episodes"] >= 1 for r in rows.values())
    assert rows["trust__s0__64"]["env_steps"] == 256 + 64
    runs = tmp_path / "runs" / "lifelong" / "closed_door"
    for method, at in (("trust", 256), ("frozen", 256), ("retrain", 0)):
        events = json.loads((runs / f"{method}-s0" / "summary.json").read_text())[
            "house_changes"]
        assert {(e["kind"], e["target"]) for e in events} == {("close_door", "door:0")}
        # each actor at its first step of the round in which the run's count came
        assert all(at <= e["env_step"] <= at + 1 for e in events), (method, events)
        assert {e["actor"] for e in events} == {"actor0", "actor1"}     # each its own house
    assert not list((runs / "base-s0").glob("house_changes*"))
    table = (tmp_path / "res" / "lifelong" / "closed_door" / "results.md").read_text()
    assert "| trust | 64 | 1 |" in table and "| before | 0 | 1 |" in table
    again = dgmem(*args, timeout=300)
    assert again.returncode == 0 and "training" not in again.stdout + again.stderr


def test_jobs_run_cells_side_by_side_each_in_its_own_process_with_the_same_rows(tmp_path: Path):
    args = ["experiment", "explore", "--quick", "--methods", "random,straight,dp"]
    res = dgmem(*args, "--jobs", "2", *_dirs(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "3 cells run, 0 kept" in res.stdout
    cells = tmp_path / "res" / "explore" / "cells"
    names = sorted(p.stem for p in cells.glob("*.json"))
    assert names == ["dp__studio__s0__256", "random__studio__s0__256",
                     "straight__studio__s0__256"]
    for n in names:       # each cell ran in a child of its own, which logged to its own file
        log = (tmp_path / "runs" / "explore" / f"{n}.log").read_text()
        assert f"{n}: running" in log and f"{n}: coverage" in log
    assert "| studio |" in (tmp_path / "res" / "results.md").read_text()
    # a child runs the very cell a serial run does: the same rows
    serial = dgmem(*args[:3], "--methods", "random,straight", "--results",
                   str(tmp_path / "serial"), "--runs", str(tmp_path / "serial_runs"))
    assert serial.returncode == 0, serial.stderr
    for n in ("random__studio__s0__256", "straight__studio__s0__256"):
        a = json.loads((cells / f"{n}.json").read_text())
        b = json.loads((tmp_path / "serial" / "explore" / "cells" / f"{n}.json").read_text())
        assert a["curve"] == b["curve"] and a["coverage"] == b["coverage"]
    again = dgmem(*args, "--jobs", "2", *_dirs(tmp_path))
    assert again.returncode == 0 and "0 cells run, 3 kept" in again.stdout, again.stdout


def test_a_cell_another_process_is_running_is_left_to_it(tmp_path: Path):
    import fcntl
    lock = tmp_path / "runs" / "locks" / "explore__random__studio__s0__256.lock"
    lock.parent.mkdir(parents=True)
    args = ["experiment", "explore", "--quick", "--methods", "random,straight",
            *_dirs(tmp_path)]
    with open(lock, "ab") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)   # "another process"
        res = dgmem(*args)
        assert res.returncode == 0, res.stderr
        assert "random__studio__s0__256: busy" in res.stdout
        assert "1 cells run, 0 kept, 1 busy elsewhere" in res.stdout
        rows = [p.stem for p in (tmp_path / "res" / "explore" / "cells").glob("*.json")]
        assert rows == ["straight__studio__s0__256"]
    res = dgmem(*args)                        # released: now it runs, the other is kept
    assert res.returncode == 0 and "1 cells run, 1 kept" in res.stdout, res.stdout


def _children(tag: str) -> list[int]:
    """Pids of ``dgmem experiment --child`` processes whose command line names ``tag``."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--child" in cmd and any(tag.encode() in c for c in cmd):
            out.append(int(d.name))
    return out


def test_stopping_a_jobs_run_stops_its_children(tmp_path: Path):
    args = ["experiment", "navigate", "--quick", "--methods", "ppo_dense,ppo_sparse",
            "--steps", "50000", "--jobs", "2", *_dirs(tmp_path)]   # minutes: still running
    proc = _start(args, tmp_path / "first.log")
    try:
        wait_until(lambda: len(_children(str(tmp_path))) == 2, 120, "two child processes")
        proc.terminate()                      # SIGTERM to the parent alone
        assert proc.wait(timeout=60) != 0
        wait_until(lambda: not _children(str(tmp_path)), 60, "the children to stop")
    finally:
        with contextlib.suppress(ProcessLookupError):    # the whole group has exited
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not list((tmp_path / "res" / "navigate" / "cells").glob("*.json"))

