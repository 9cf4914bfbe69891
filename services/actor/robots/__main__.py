"""Operator tools for a robot on Zenoh (docs/robots.md, Bring-up):

    python -m dgmem.services.actor.robots check   ROBOT [--seconds 3]   # listen, report, command
    nothing
    python -m dgmem.services.actor.robots estop   ROBOT                 # halt it and every actor
    on it
    python -m dgmem.services.actor.robots release ROBOT                 # clear a latched e-stop

ROBOT is a robot spec, e.g. ``tb4,mode=ros2dds,connect=tcp/192.168.1.20:7447``. Exit status
0 when all is well, 1 when ``check`` found the robot unhealthy, 2 on a usage/config error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import msgpack

from dgmem.common.config import load_config
from dgmem.common.errors import DgmemError
from dgmem.common.transport import open_client
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.spec import parse_robot_spec


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dgmem.services.actor.robots",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("command", choices=("check", "estop", "release"))
    ap.add_argument("robot", help="robot spec: PREFIX[,field=value]...")
    ap.add_argument("--seconds", type=float, default=3.0, help="check: how long to listen")
    ap.add_argument("--identity", default="robot", metavar="NAME",
                    help="whose certificate and user the session presents when TLS or auth "
                         "is on: one of transport.acl.robots (default robot)")
    ap.add_argument("--config", metavar="FILE")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    a = ap.parse_args(argv)
    try:
        cfg = load_config(a.config, a.set)
        spec = parse_robot_spec(a.robot, cfg.robot)
        keys = spec.keys()
        if a.command in ("estop", "release"):
            key = keys.estop if a.command == "estop" else keys.estop_release
            with open_client(cfg.transport, spec.connect or None, a.identity) as session:
                time.sleep(0.3)  # let the router learn our interest before the one message
                session.put(key, msgpack.packb({"v": 1, "t": time.time(), "source": "operator"}))
                time.sleep(0.2)
            print(f"{a.command}: sent on {key}")
            return 0
        with make_robot(spec, cfg, identity=a.identity) as robot:
            ready = robot.wait_ready(cfg.robot.startup_timeout_s)
            time.sleep(a.seconds if ready else 0.0)
            health = robot.health()
        print(json.dumps(health, indent=2, default=str))
        return 0 if health.get("ok") else 1
    except DgmemError as exc:
        print(f"robots: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
