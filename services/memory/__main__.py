"""``python -m dgmem.services.memory``: the memory service over Zenoh."""

import threading
from pathlib import Path

from dgmem.common.config import without_house_changes
from dgmem.common.robot import ACTION_NAMES
from dgmem.common.service import base_parser, run_main, run_service, setup
from dgmem.common.signals import stop_on_signals


def main() -> int:
    p = base_parser("python -m dgmem.services.memory", "the DGMem memory service")
    p.add_argument("--n-actions", type=int, default=len(ACTION_NAMES),
                   help="the robots' number of actions (default: the house robots' set)")
    args = p.parse_args()
    cfg = without_house_changes(setup(args))     # the schedule is the simulator's
    from dgmem.common.transport import ZenohBus
    from dgmem.services.memory.service import MemoryService
    stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    with ZenohBus.open(cfg.transport, args.connect, identity="memory") as bus:
        return run_service(MemoryService(cfg, bus, Path(args.run_dir), args.id,
                                         n_actions=args.n_actions), stop)


if __name__ == "__main__":
    run_main(main)
