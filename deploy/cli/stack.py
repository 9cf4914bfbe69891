"""``dgmem up`` and ``dgmem actor``: run the distributed stack, or one actor against it.

The Namespace becomes :class:`dgmem.ops.supervisor.UpOptions` here; the supervisor never sees
argparse."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dgmem.cli.options import add_config_args, stack_config
from dgmem.common.config import with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.common.keys import check_name


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``up`` and ``actor``."""
    upp = sub.add_parser("up", help="start the stack: router, memory, learner, actors")
    add_config_args(upp)
    upp.add_argument("--actors", type=int, default=None, help="simulated actors (train.actors)")
    upp.add_argument("--steps", type=int, default=None,
                     help="stop after this many env steps, all actors (train.steps; 0: never)")
    upp.add_argument("--run-dir", default="runs/stack", metavar="DIR")
    upp.add_argument("--record", action="store_true", help="write DIR/recording.mcap")
    upp.add_argument("--live", nargs="?", type=int, const=-1, default=None, metavar="PORT",
                     help="serve a live Foxglove WebSocket on 127.0.0.1:PORT (default "
                          "live.port, 8765)")
    upp.add_argument("--connect", default=None, metavar="ENDPOINT",
                     help="join the router at ENDPOINT instead of starting one")
    upp.add_argument("--only", default=None, metavar="ROLES",
                     help="comma list of router,memory,learner,actors to start")
    upp.add_argument("--robot", action="append", default=[], metavar="SPEC",
                     help="add an actor driving a real robot (docs/robots.md); repeatable")
    upp.add_argument("--actor-prefix", default=None, help="actor ids are PREFIX0, PREFIX1, ...")
    upp.add_argument("--insecure", action="store_true",
                     help="let the router listen beyond loopback without TLS (refused otherwise)")
    upp.add_argument("--namespace", default=None, help="key namespace (transport.namespace)")
    upp.set_defaults(func=cmd_up)

    vw = sub.add_parser("view", help="serve a running stack live to Foxglove (read-only)")
    vw.add_argument("--connect", default=None, metavar="ENDPOINT",
                    help="the stack's router (default: transport.connect or transport.router)")
    vw.add_argument("--port", type=int, default=None, help="WebSocket port (live.port, 8765)")
    vw.add_argument("--run-dir", default=None, metavar="DIR",
                    help="the stack's run directory: its config.toml gives the house for the "
                         "map and the namespace")
    vw.add_argument("--namespace", default=None, help="key namespace (transport.namespace)")
    add_config_args(vw)
    vw.set_defaults(func=cmd_view)

    ac = sub.add_parser("actor", help="run one actor against a running stack")
    ac.add_argument("--robot", default="sim", choices=["sim", "zenoh"])
    ac.add_argument("--robot-key", default="", metavar="PREFIX[,option=value...]",
                    help="the robot's topic prefix and spec options (docs/robots.md)")
    ac.add_argument("--connect", default=None, metavar="ENDPOINT")
    ac.add_argument("--id", default="actor-x", help="actor id (one key chunk)")
    ac.add_argument("--seed", type=int, default=0)
    ac.add_argument("--steps", type=int, default=0, help="stop after N steps (0: until stopped)")
    ac.add_argument("--run-dir", default="runs/actor", metavar="DIR")
    ac.add_argument("--namespace", default=None)
    add_config_args(ac)
    ac.set_defaults(func=cmd_actor)


def cmd_up(args: argparse.Namespace) -> int:
    """Resolve the flags against the config (``--actors``/``--steps`` default to
    ``train.actors``/``train.steps``; with ``--actors``, ``train.actors`` becomes the total
    including the ``--robot`` actors, so the learner waits for each), then run the stack.
    A stack whose child keeps crashing is a RuntimeFailure: one line, exit 1."""
    cfg = stack_config(args)
    robots = tuple(args.robot or [])
    train: dict[str, object] = {}
    if args.actors is not None:
        if args.actors < 0:
            raise InvalidInput(f"--actors must be >= 0, got {args.actors}")
        train["actors"] = max(1, args.actors + len(robots))
        actors = args.actors
    else:
        actors = cfg.train.actors
    steps = cfg.train.steps if args.steps is None else args.steps
    if steps < 0:
        raise InvalidInput(f"--steps must be >= 0 (0: until stopped), got {steps}")
    if train:
        cfg = with_overrides(cfg, train=train)
    if cfg.sim.changes:                      # an unknown target or a trap: one line, exit 2
        from dgmem.services.actor.sim.world import check_schedule
        check_schedule(cfg.sim)
    from dgmem.ops.supervisor import UpOptions, parse_roles, up
    live = None if args.live is None else (cfg.live.port if args.live == -1 else args.live)
    if live is not None and not 0 <= live <= 65535:
        raise InvalidInput(f"--live PORT must be in 0..65535, got {live}")
    opts = UpOptions(run_dir=Path(args.run_dir), actors=actors, steps=steps, record=args.record,
                     live=live,
                     connect=args.connect, roles=parse_roles(args.only), robots=robots,
                     actor_prefix=args.actor_prefix, insecure=args.insecure)
    print(json.dumps(up(cfg, opts)))
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    """``dgmem view``: the live view in the foreground, joining a running stack's router as
    a read-only client (it publishes nothing on the stack). A router that is not there or a
    port that is taken is one line and exit 2."""
    from dgmem.common.errors import TransportError
    from dgmem.common.transport import router_reachable
    from dgmem.ops.config import load_full_config
    base = args.config
    if args.run_dir is not None:
        saved = Path(args.run_dir) / "config.toml"
        if not saved.is_file():
            raise InvalidInput(f"--run-dir {args.run_dir!r} has no config.toml (not a run "
                               f"directory of dgmem up)")
        if base is None:
            base = str(saved)
    cfg = load_full_config(base, args.set)
    if args.namespace:
        cfg = with_overrides(cfg, transport={"namespace": check_name(args.namespace,
                                                                     "namespace")})
    if args.port is not None and not 0 <= args.port <= 65535:
        raise InvalidInput(f"--port must be in 0..65535, got {args.port}")
    endpoint = args.connect or cfg.transport.connect or cfg.transport.router
    if not router_reachable(endpoint):
        raise TransportError(f"no Zenoh router reachable at {endpoint} (is the stack up? "
                             f"pass --connect ENDPOINT)")
    from dgmem.tools.live.view import run
    run(cfg, endpoint, args.port)
    return 0


def cmd_actor(args: argparse.Namespace) -> int:
    cfg = stack_config(args)
    if args.robot == "zenoh" and not args.robot_key:
        raise InvalidInput("--robot zenoh needs --robot-key PREFIX")
    check_name(args.id, "actor id")
    import threading

    from dgmem.common.signals import stop_on_signals
    from dgmem.services.actor.run import run_actor
    stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    return run_actor(cfg, Path(args.run_dir), args.connect, args.id, args.robot, args.robot_key,
                     args.seed, args.steps, stop)
