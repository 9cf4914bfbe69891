"""``python -m dgmem.services.actor``: one actor (a simulated robot, or a real one over Zenoh)."""

import threading
from pathlib import Path

from dgmem.common.service import base_parser, run_main, setup
from dgmem.common.signals import stop_on_signals


def main() -> int:
    p = base_parser("python -m dgmem.services.actor", "one dgmem actor")
    p.add_argument("--robot", default="sim", choices=["sim", "zenoh"])
    p.add_argument("--robot-key", default="", metavar="PREFIX[,option=value...]",
                   help="robot topics prefix (and spec options, docs/robots.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, default=0, help="stop after N steps (0: run until stopped)")
    args = p.parse_args()
    cfg = setup(args)
    from dgmem.services.actor.run import run_actor
    stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    return run_actor(cfg, Path(args.run_dir), args.connect, args.id, args.robot, args.robot_key,
                     args.seed, args.steps, stop)


if __name__ == "__main__":
    run_main(main)
