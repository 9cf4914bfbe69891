"""What every command group shares: the parser class that reports a usage error as one line,
the ``--config``/``--set`` flags, and turning those flags (and a PRESET|FILE argument) into a
:class:`~dgmem.common.config.Config`. Handlers convert their Namespace here, at the CLI layer, so
the
library functions they call take typed values only."""

from __future__ import annotations

import argparse
import sys

from dgmem.common.config import with_overrides
from dgmem.common.keys import check_name
from dgmem.ops.config import FullConfig, load_full_config

EXIT_FAILURE = 1
"""A command that started and then failed (:class:`~dgmem.common.errors.RuntimeFailure`)."""
EXIT_USAGE = 2
"""Bad input, bad config, or an environment the command cannot run in (every other
:class:`~dgmem.common.errors.DgmemError`, and argparse's own usage errors)."""


class Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (not usage + error) and exits 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def add_config_args(p: argparse.ArgumentParser) -> None:
    """``--config FILE`` and the repeatable ``--set SECTION.KEY=VALUE``."""
    p.add_argument("--config", metavar="FILE",
                   help="TOML file overriding deploy/research/config/default.toml")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[],
                   help="override one config value (repeatable)")


def config_from(args: argparse.Namespace) -> FullConfig:
    """The config that ``--config`` and ``--set`` resolve to."""
    return load_full_config(args.config, args.set)


def stack_config(args: argparse.Namespace) -> FullConfig:
    """The config of a command that talks to a stack: ``--namespace`` overrides
    ``transport.namespace`` when given."""
    cfg = config_from(args)
    tr: dict[str, object] = {}
    if getattr(args, "namespace", None):
        tr["namespace"] = check_name(args.namespace, "namespace")
    return with_overrides(cfg, transport=tr) if tr else cfg
