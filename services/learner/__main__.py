"""``python -m dgmem.services.learner``: the learner service over Zenoh."""

import threading
from pathlib import Path

from dgmem.common.config import without_house_changes
from dgmem.common.robot import ACTION_NAMES
from dgmem.common.service import base_parser, run_main, run_service, setup
from dgmem.common.signals import stop_on_signals


def main() -> int:
    p = base_parser("python -m dgmem.services.learner", "the PPO + imitation learner")
    p.add_argument("--n-actions", type=int, default=len(ACTION_NAMES),
                   help="the robots' number of actions (default: the house robots' set)")
    args = p.parse_args()
    cfg = without_house_changes(setup(args))     # the schedule is the simulator's
    import torch

    from dgmem.common.runs import memory_config, run_scene
    from dgmem.common.transport import ZenohBus
    from dgmem.models.encoders import make_encoder
    from dgmem.services.learner.service import LearnerService
    torch.set_num_threads(1)
    run_dir = Path(args.run_dir)
    feature_dim = make_encoder(memory_config(cfg, run_scene(cfg, run_dir))).dim
    stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    with ZenohBus.open(cfg.transport, args.connect, identity="learner") as bus:
        return run_service(LearnerService(cfg, bus, run_dir, args.id, feature_dim=feature_dim,
                                          n_actions=args.n_actions), stop, idle_s=0.005)


if __name__ == "__main__":
    run_main(main)
