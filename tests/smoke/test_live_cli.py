"""``dgmem up --live``, ``dgmem view`` and ``dgmem bench live`` given bad input or an
environment they cannot run in: one line on stderr and exit code 2, never a traceback."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from dgmem.common.transport import free_port
from tests.smoke.test_cli import assert_one_line_error, dgmem


@pytest.mark.parametrize("args, needle", [
    (["up", "--live", "70000"], "--live PORT must be in 0..65535"),
    (["up", "--live", "x"], "invalid int value"),
    (["up", "--live", "--set", "live.host=0.0.0.0"], "live.host must be a loopback address"),
    (["view", "--port", "-1"], "--port must be in 0..65535"),
    (["bench", "live", "--seconds", "1"], "--seconds must be >= 5"),
    (["bench", "live", "--rounds", "0"], "--rounds must be in 1..20"),
])
def test_bad_live_input_is_one_line_and_exit_2(args, needle):
    assert_one_line_error(dgmem(*args, timeout=60), needle)


def test_view_without_a_stack_or_run_directory_is_one_line(tmp_path: Path):
    assert_one_line_error(dgmem("view", "--connect", f"tcp/127.0.0.1:{free_port()}",
                                timeout=60), "no Zenoh router reachable")
    assert_one_line_error(dgmem("view", "--run-dir", str(tmp_path / "nothing"), timeout=60),
                          "has no config.toml")


def test_up_refuses_a_live_port_in_use_before_starting_anything(tmp_path: Path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        res = dgmem("up", "--live", str(taken), "--run-dir", str(tmp_path / "run"),
                    "--set", f"transport.router=tcp/127.0.0.1:{free_port()}", timeout=60)
    assert_one_line_error(res, f"127.0.0.1:{taken}", "port is in use")
    assert not (tmp_path / "run" / "logs").exists()
