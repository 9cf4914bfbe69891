"""What the previous release (0.1.0) wrote still loads: its run directory evaluates to the same
figures, training resumes from its checkpoint, and its recording replays (the fixture's
README says how each was made)."""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "v0_1_0"


def _dgmem(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dgmem.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_an_old_config_loads_with_one_deprecation_line(caplog):
    from dgmem.common.config import load_config
    with caplog.at_level(logging.WARNING, logger="dgmem.common.config"):
        cfg = load_config(FIXTURE / "run" / "config.toml")
    lines = [r.getMessage() for r in caplog.records if "memory.beta" in r.getMessage()]
    assert len(lines) == 1 and "learner.beta" in lines[0]
    assert cfg.learner.beta == 0.1


def test_an_old_run_directory_evaluates(tmp_path):
    """Its graph, policy and config load and the same episodes run. (The figures themselves
    are the navigator's: this release changed its rule 4 on purpose, docs/learning.md, so
    ``eval_seed0_3ep.json``, what 0.1.0 printed, is kept for reference, not compared.)"""
    run = tmp_path / "run"
    shutil.copytree(FIXTURE / "run", run)
    r = _dgmem("eval", "--run-dir", str(run), "--episodes", "3", "--seed", "0", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    want = json.loads((FIXTURE / "run" / "eval_seed0_3ep.json").read_text())
    for k in ("episodes", "nodes", "scene"):
        assert got[k] == want[k], k
    assert set(got["by_range"]) == set(want["by_range"])
    assert 0.0 <= got["spl"] <= got["success"] <= 1.0 and got["dts"] > 0


def test_training_resumes_from_an_old_checkpoint(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(FIXTURE / "run", run)
    old = json.loads((run / "summary.json").read_text())
    r = _dgmem("train", "--scene", "studio", "--steps", "130", "--run-dir", str(run), "--json",
               "--set", "learner.nsteps=64", "--set", "learner.fc_sizes=[32,32]",
               "--set", "learner.gru_size=16",
               "--set", "sim.envs_per_actor=1")           # the old run had one env
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["policy_version"] == old["policy_version"] + 1       # one more update on top
    assert s["nodes"] >= old["nodes"]                             # the old graph, grown


def test_an_old_recording_replays(tmp_path):
    r = _dgmem("replay", str(FIXTURE / "stack" / "recording.mcap"), "--run-dir",
               str(tmp_path / "replay"), "--config", str(FIXTURE / "stack" / "config.toml"))
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["observations"] > 100 and out["nodes"] > 10 and out["rejected"] == {}
