"""``dgmem protocol`` and ``dgmem config``: print reference tables (the wire messages, the
resolved configuration with each field's doc)."""

from __future__ import annotations

import argparse
import json

from dgmem.cli.options import add_config_args, config_from
from dgmem.common.config import config_docs


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``protocol`` and ``config``."""
    pr = sub.add_parser("protocol", help="print the wire message tables (docs/protocol.md)")
    pr.set_defaults(func=cmd_protocol)

    cf = sub.add_parser("config", help="print the resolved configuration with field docs")
    cf.add_argument("--json", action="store_true")
    add_config_args(cf)
    cf.set_defaults(func=cmd_config)


def cmd_protocol(args: argparse.Namespace) -> int:
    from dgmem.common.wire import protocol_markdown
    print(protocol_markdown())
    return 0


def cmd_config(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    if args.json:
        print(json.dumps(cfg.to_dict()))
        return 0
    for key, value, doc in config_docs(cfg):
        print(f"{key} = {json.dumps(value)}    # {doc}")
    return 0
