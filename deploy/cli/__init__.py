"""The ``dgmem`` command line (console script ``dgmem.cli:main``; ``python -m dgmem.cli``).

One module per command group, each holding its subcommands' parsers beside their handlers and
exposing ``add_parser(subparsers)``: :mod:`~dgmem.cli.scene`, :mod:`~dgmem.cli.bench`,
:mod:`~dgmem.cli.learning` (train, eval, gridworld), :mod:`~dgmem.cli.stack` (up, actor),
:mod:`~dgmem.cli.graph`, :mod:`~dgmem.cli.replay`, :mod:`~dgmem.cli.certs`,
:mod:`~dgmem.cli.info` (protocol, config). Handlers turn the Namespace into typed values;
library code never sees argparse.

Exit codes: 0 done; 2 for a usage error and for every :class:`~dgmem.common.errors.DgmemError`
(bad input or config, no router to join, a stack that does not come up); 1 for a
:class:`~dgmem.common.errors.RuntimeFailure` (it started and then failed) and for a graph query no
stack answered. Each error is one line on stderr, ``dgmem: error: ...``, never a traceback.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from types import ModuleType

from dgmem.cli import bench, certs, experiment, graph, info, learning, replay, scene, stack
from dgmem.cli.options import EXIT_FAILURE, EXIT_USAGE, Parser
from dgmem.common.errors import DgmemError, RuntimeFailure

GROUPS: tuple[ModuleType, ...] = (scene, bench, learning, experiment, stack, graph, replay,
                                  certs, info)
"""The command groups, in the order ``dgmem --help`` lists their commands."""

__all__ = ["GROUPS", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The whole parser tree: the global flags, then each group's subcommands."""
    parser = Parser(prog="dgmem", description="Dynamic Graph Memory: label-free visual navigation")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for group in GROUPS:
        group.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, run the chosen handler, and map errors to one line and an exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        return int(args.func(args) or 0)
    except RuntimeFailure as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        return EXIT_FAILURE
    except DgmemError as exc:
        sys.stderr.write(f"dgmem: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
