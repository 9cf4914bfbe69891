"""``dgmem eval --oracle``, as a user runs it: the loss decomposition's JSON, and a bad
oracle name is one line and exit 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
RUN = Path(__file__).resolve().parents[1] / "fixtures" / "v0_1_0" / "run"


def _eval(run: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dgmem.cli", "eval", "--run-dir", str(run),
                           "--episodes", "2", "--seed", "0", "--json", *args],
                          capture_output=True, text=True, timeout=300)


def test_eval_with_both_oracles_reports_causes_and_node_positions(tmp_path):
    run = tmp_path / "run"
    shutil.copytree(RUN, run)
    r = _eval(run, "--oracle", "localize,policy", "--set", "eval.max_steps=60")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["episodes"] == 2 and len(out["per_episode"]) == 2
    assert out["node_positions"]        # this old run has no node truth: it says so
    for ep in out["per_episode"]:
        assert ep["success"] or ep["cause"]


def test_an_unknown_oracle_is_one_line_and_exit_2(tmp_path):
    r = _eval(RUN, "--oracle", "telepathy")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "dgmem: error: unknown oracle telepathy: expected localize, policy"]
