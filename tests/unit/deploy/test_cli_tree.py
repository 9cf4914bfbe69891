"""The parser tree of ``dgmem``: built from the per-group modules, every command's ``--help``
works, and errors map to one line and the documented exit code."""

from __future__ import annotations

import argparse
import contextlib
import io
from collections.abc import Iterator

import pytest

import dgmem.cli
from dgmem.cli import GROUPS, build_parser, main
from dgmem.cli.options import EXIT_FAILURE, EXIT_USAGE
from dgmem.common.errors import ConfigError, RuntimeFailure, StackError, TransportError


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
              ) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every (sub)command of the tree, with its parser, parents first."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _commands(sub, (*path, name))


def _leaves() -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    return [(p, sp) for p, sp in _commands(build_parser())
            if not any(isinstance(a, argparse._SubParsersAction) for a in sp._actions)]


COMMANDS = [p for p, _ in _commands(build_parser())]


@pytest.mark.parametrize("path", COMMANDS, ids=lambda p: " ".join(("dgmem", *p)))
def test_every_command_has_a_help(path):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    assert exc.value.code == 0
    assert out.getvalue().startswith(f"usage: {' '.join(('dgmem', *path))}")


def test_the_tree_is_built_from_the_group_modules():
    names = [g.__name__.rsplit(".", 1)[1] for g in GROUPS]
    assert names == ["scene", "bench", "learning", "experiment", "stack", "graph", "replay",
                     "certs", "info"]
    for group in GROUPS:
        assert callable(group.add_parser), group.__name__
    leaves = _leaves()
    assert len(leaves) == 32
    for path, parser in leaves:
        func = parser.get_default("func")
        assert callable(func), path
        # each command's handler lives in the module that registers its parser
        assert func.__module__ in {g.__name__ for g in GROUPS}, (path, func.__module__)
    owner = {p[0]: parser.get_default("func").__module__ for p, parser in leaves}
    assert owner["up"] == owner["actor"] == owner["view"] == "dgmem.cli.stack"
    assert owner["train"] == owner["eval"] == owner["gridworld"] == owner["episodes"] == \
        "dgmem.cli.learning"
    assert owner["protocol"] == owner["config"] == "dgmem.cli.info"
    assert owner["replay"] == "dgmem.cli.replay"
    assert owner["certs"] == "dgmem.cli.certs"


def test_one_group_registers_only_its_own_commands():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    dgmem.cli.stack.add_parser(sub)
    assert set(sub.choices) == {"up", "view", "actor"}


@pytest.mark.parametrize("exc,code", [
    (ConfigError("sim.width must be in 8..2048"), EXIT_USAGE),
    (TransportError("no Zenoh router reachable at tcp/127.0.0.1:1"), EXIT_USAGE),
    (StackError("memory exited at start-up (see x.log)"), EXIT_USAGE),
    (RuntimeFailure("learner failed 6 times in two minutes"), EXIT_FAILURE),
])
def test_an_error_is_one_line_and_its_exit_code(monkeypatch, capsys, exc, code):
    def fail(args):
        raise exc
    monkeypatch.setattr(dgmem.cli.info, "cmd_protocol", fail)
    # the parser binds the handler when it is built, so patch before main builds it
    assert main(["protocol"]) == code
    err = capsys.readouterr().err
    assert err == f"dgmem: error: {exc}\n"


def test_the_stack_failure_is_a_runtime_failure():
    from dgmem.ops.supervisor import StackFailed
    assert issubclass(StackFailed, RuntimeFailure) and issubclass(StackFailed, StackError)
    assert not issubclass(TransportError, ConfigError)


def test_up_hands_the_supervisor_typed_options(monkeypatch, tmp_path, capsys):
    import dgmem.ops.supervisor
    seen = {}

    def fake_up(cfg, opts):
        seen.update(cfg=cfg, opts=opts)
        return {"env_steps": 0}
    monkeypatch.setattr(dgmem.ops.supervisor, "up", fake_up)
    assert main(["up", "--actors", "3", "--robot", "bot/a", "--steps", "7", "--only",
                 "memory,actors", "--run-dir", str(tmp_path), "--record"]) == 0
    opts = seen["opts"]
    assert isinstance(opts, dgmem.ops.supervisor.UpOptions)
    assert (opts.actors, opts.steps, opts.robots, opts.record) == (3, 7, ("bot/a",), True)
    assert opts.roles == {"memory", "actors"} and opts.run_dir == tmp_path
    assert seen["cfg"].train.actors == 4               # the learner waits for every actor
    assert capsys.readouterr().out.strip() == '{"env_steps": 0}'
    assert main(["up", "--run-dir", str(tmp_path)]) == 0
    cfg, opts = seen["cfg"], seen["opts"]
    assert (opts.actors, opts.steps) == (cfg.train.actors, cfg.train.steps)
    assert opts.roles == set(dgmem.ops.supervisor.ROLES) and opts.connect is None
