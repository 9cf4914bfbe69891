"""The CLI as a user runs it: real subprocesses of the installed ``dgmem`` entry point."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from dgmem.services.actor.sim.presets import PRESETS


def dgmem(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dgmem.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=Path(__file__).resolve().parents[2])


def assert_one_line_error(res: subprocess.CompletedProcess, *needles: str) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "Traceback" not in res.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_scene_list_prints_the_preset_names_one_a_line():
    res = dgmem("scene", "list")
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == list(PRESETS)
    assert res.stderr == ""


def test_scene_show_writes_a_map_and_a_view_strip(tmp_path: Path):
    res = dgmem("scene", "show", "apartment", "--out", str(tmp_path), "--views", "4")
    assert res.returncode == 0, res.stderr
    m = cv2.imread(str(tmp_path / "map.png"))
    v = cv2.imread(str(tmp_path / "views.png"))
    assert m is not None and m.shape[0] > 100 and m.shape[1] > 100
    assert v is not None and v.shape[1] == 4 * v.shape[0]      # four square tiles
    assert len({tuple(px) for px in m.reshape(-1, 3)[::97]}) >= 4   # walls, floor, furniture...


def test_scene_walk_reports_poses_and_collisions():
    res = dgmem("scene", "walk", "studio", "--actions", ",".join(["move_ahead"] * 40))
    assert res.returncode == 0, res.stderr
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert len(rows) == 40
    assert any(r["collided"] for r in rows), "40 steps ahead in a 4 m room must hit a wall"
    assert rows[0]["pose_estimate"] == [0.25, 0.0, 0.0] or rows[0]["collided"]


def test_bench_sim_json_last_line():
    res = dgmem("bench", "sim", "--resolutions", "32", "--steps", "60", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("steps_per_s", "raw_per_s", "ratio"):
        assert out[key] > 0
    assert out["ratio"] == pytest.approx(out["steps_per_s"] / out["raw_per_s"], rel=0.01)


@pytest.mark.parametrize("args,needles", [
    (["scene", "show", "castle", "--out", "x"], ["unknown preset 'castle'", "studio"]),
    (["scene", "show", "/nonexistent/house.urdf", "--out", "x"], ["not found"]),
    (["scene", "walk", "studio", "--actions", "move_ahead,fly"], ["invalid action 'fly'"]),
    (["scene", "show", "studio", "--out", "x", "--set", "sim.width=3"], ["sim.width"]),
    (["bench", "sim", "--resolutions", "0"], ["invalid resolution"]),
    (["bench", "sim", "--resolutions", "a,b"], ["--resolutions"]),
    (["scene", "show", "studio", "--out", "x", "--config", "/nonexistent.toml"], ["not found"]),
    (["scene", "shw"], ["invalid choice"]),
    (["replay", "/nonexistent/rec.mcap"], ["cannot read recording"]),
    (["up", "--config", "/nonexistent.toml"], ["config file not found"]),
    (["up", "--namespace", "a/b"], ["invalid namespace"]),
    (["up", "--steps", "-5", "--set", "transport.router=tcp/127.0.0.1:1"], ["--steps"]),
    (["actor", "--robot", "zenoh"], ["needs --robot-key"]),
    (["eval", "--run-dir", "/nonexistent/run"], ["run directory not found"]),
    (["train", "--steps", "0", "--run-dir", "x"], ["--steps must be >= 1"]),
    (["scene", "show", "studio"], ["--out"]),
])
def test_bad_input_is_one_line_and_exit_2(args, needles):
    assert_one_line_error(dgmem(*args), *needles)


def test_a_scene_file_that_does_not_load(tmp_path: Path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'><visual>")
    res = dgmem("scene", "show", str(bad), "--out", str(tmp_path / "o"))
    assert_one_line_error(res, "does not load")
    assert res.stdout == ""


def test_console_script_is_installed():
    exe = Path(sys.executable).with_name("dgmem")
    assert exe.exists(), "pip install must create the dgmem console script"
    res = subprocess.run([str(exe), "scene", "list"], capture_output=True, text=True,
                         env={**os.environ}, timeout=60)
    assert res.returncode == 0 and "studio" in res.stdout


def test_bench_learner_json_last_line():
    res = dgmem("bench", "learner", "--feature-dim", "16", "--actors", "1", "--rounds", "1",
                "--set", "learner.nsteps=16", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["samples_per_s"] > 0 and out["raw_samples_per_s"] > 0
    assert out["ratio"] == pytest.approx(out["samples_per_s"] / out["raw_samples_per_s"], rel=0.01)


def test_bench_learner_bad_argument():
    assert_one_line_error(dgmem("bench", "learner", "--actors", "0"), "--actors must be >= 1")



def test_graph_query_without_a_stack_is_one_line_and_exit_1():
    res = dgmem("graph", "stats", "--timeout", "1", "--set", "transport.router=tcp/127.0.0.1:1")
    assert res.returncode == 1, (res.returncode, res.stderr)
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_replay_of_a_file_that_is_not_mcap(tmp_path: Path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"definitely not mcap")
    assert_one_line_error(dgmem("replay", str(bad), "--run-dir", str(tmp_path / "r")),
                          "not an MCAP file")


@pytest.mark.slow
def test_bench_cost_accounts_for_the_steps_it_timed():
    """The parts add up to the measured total (the rest is "other"), one row per K."""
    res = dgmem("bench", "cost", "--envs-per-actor", "1,2", "--rounds", "1",
                "--set", "learner.nsteps=16", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert [r["envs_per_actor"] for r in out["rows"]] == [1, 2]
    for r in out["rows"]:
        assert r["env_steps"] == 16 * r["envs_per_actor"]          # one round of updates
        parts = r["ms_per_step"]
        assert parts["sim"] > 0 and parts["ppo update"] > 0 and parts["dgmem update"] > 0
        inside = sum(v for k, v in parts.items() if k != "zenoh put+receive")
        assert inside == pytest.approx(r["wall_ms_per_step"], rel=0.02)


@pytest.mark.slow
def test_bench_stack_rows_carry_both_rates_and_cpu_per_step():
    res = dgmem("bench", "stack", "--actors", "1", "--envs-per-actor", "2", "--seconds", "5",
                "--set", "learner.nsteps=16", "--json", timeout=600)
    assert res.returncode == 0, res.stderr
    (row,) = json.loads(res.stdout.strip().splitlines()[-1])["rows"]
    assert (row["actors"], row["envs_per_actor"]) == (1, 2)
    for k in ("bare", "inproc", "stack"):
        assert row[f"{k}_steps_per_s"] > 0 and row[f"{k}_cpu_ms_per_step"] > 0
    assert row["window_steps"]["stack"] % 32 == 0 and row["window_steps"]["inproc"] % 32 == 0
    # the ratios are rounded to 3 decimals from unrounded rates: allow that rounding (a
    # small ratio, 0.0287 -> 0.029, is 1 % off relatively) beside the rates' own rounding
    assert row["ratio_bare"] == pytest.approx(row["stack_trained_steps_per_s"] /
                                              row["bare_steps_per_s"], rel=0.01, abs=6e-4)
    assert row["ratio_inproc"] == pytest.approx(row["inproc_cpu_ms_per_step"] /
                                                row["stack_cpu_ms_per_step"], rel=0.01, abs=6e-4)
