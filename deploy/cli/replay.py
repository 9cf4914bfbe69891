"""``dgmem replay FILE.mcap``: rebuild a graph offline from a recording
(:func:`dgmem.ops.replay.replay`)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dgmem.cli.options import add_config_args, config_from


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``replay``."""
    rp = sub.add_parser("replay", help="rebuild a graph offline from a recording")
    rp.add_argument("file", metavar="FILE.mcap")
    rp.add_argument("--run-dir", default=None, metavar="DIR",
                    help="where the rebuilt graph goes (default: replay/ beside the file)")
    add_config_args(rp)
    rp.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    """Replay ``args.file`` into ``--run-dir`` (default: ``replay/`` beside the file) and
    print the stats as one JSON line."""
    from dgmem.ops.replay import default_run_dir, replay
    cfg = config_from(args)
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(args.file)
    print(json.dumps(replay(args.file, cfg, run_dir), sort_keys=True))
    return 0
