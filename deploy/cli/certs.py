"""``dgmem certs``: a CA and per-role and per-actor certificates for Zenoh mTLS, and the config
layer that turns TLS, user/password and access control on (``deploy/ops/certs.py``,
docs/deploy.md "Secure multi-host")."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dgmem.common.errors import InvalidInput


def _list(text: str | None) -> list[str]:
    return [t.strip() for t in (text or "").split(",") if t.strip()]


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``certs``."""
    p = sub.add_parser("certs", help="generate a CA and per-role/per-actor TLS certificates")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="where ca.crt, ca.key, <identity>.crt/.key and secure.toml go; an "
                        "existing CA there is reused (rotation)")
    p.add_argument("--actors", default="", metavar="ID,...",
                   help="actor ids, each its own certificate (e.g. actor0,actor1,hostb-0)")
    p.add_argument("--robots", default="", metavar="NAME,...",
                   help="robot driver / ROS bridge identities (robot topics only)")
    p.add_argument("--robot-keys", default="", metavar="KEYEXPR,...",
                   help="key expressions of the robots' topics, e.g. 'tb4/**'")
    p.add_argument("--hosts", default="", metavar="HOST,...",
                   help="names and addresses clients reach the router by (its certificate "
                        "names them besides localhost and 127.0.0.1)")
    p.add_argument("--days", type=int, default=365, help="validity of each certificate")
    p.add_argument("--passwords", action="store_true",
                   help="also a random password per identity and the router's dictionary")
    p.set_defaults(func=cmd_certs)


def cmd_certs(args: argparse.Namespace) -> int:
    from dgmem.ops.certs import issue
    from dgmem.ops.config import load_full_config
    actors, robots = _list(args.actors), _list(args.robots)
    robot_keys = _list(args.robot_keys)
    if robots and not robot_keys:
        raise InvalidInput("--robots needs --robot-keys (the key expressions of their topics)")
    got = issue(Path(args.out), actors, robots, _list(args.hosts), days=args.days,
                passwords=args.passwords, robot_keys=robot_keys)
    load_full_config(got.config)            # what we wrote loads (and passes the range checks)
    print(json.dumps({"out": str(got.out), "ca_reused": got.reused_ca,
                      "identities": list(got.identities), "config": str(got.config)}))
    return 0
