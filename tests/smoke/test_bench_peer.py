"""``dgmem bench peer`` given bad input, or where Sample Factory cannot be installed: one line
on stderr and exit code 2, never a traceback (the comparison itself runs by hand: README)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.smoke.test_cli import assert_one_line_error, dgmem


@pytest.mark.parametrize("args, needle", [
    (["--envs", "0"], "--envs must be in [1, 64]"),
    (["--envs", "two"], "--envs must be comma-separated integers"),
    (["--scene", "nowhere"], "--scene must be a preset"),
    (["--workers", "0"], "--workers must be in [1, 16]"),
    (["--seconds", "5"], "--seconds must be >= 10"),
])
def test_bad_peer_input_is_one_line_and_exit_2(args, needle, tmp_path: Path):
    assert_one_line_error(dgmem("bench", "peer", "--venv", str(tmp_path / "v"), *args,
                                timeout=60), needle)
    assert not (tmp_path / "v").exists()                 # refused before anything was made


def test_no_package_index_is_one_line_and_exit_2(tmp_path: Path):
    """With no index to install from, the bench says so and leaves no venv it would trust."""
    env = {**os.environ, "PIP_NO_INDEX": "1", "PIP_FIND_LINKS": " ", "PIP_EXTRA_INDEX_URL": " "}
    res = subprocess.run([sys.executable, "-m", "dgmem.cli", "bench", "peer", "--venv",
                          str(tmp_path / "v"), "--rounds", "1"], capture_output=True, text=True,
                         timeout=300, env=env, cwd=Path(__file__).resolve().parents[2])
    assert_one_line_error(res, "cannot install torch==2.13.0", "package index")
    assert not (tmp_path / "v" / ".dgmem-peer").exists()
