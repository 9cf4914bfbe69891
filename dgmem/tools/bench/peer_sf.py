"""Sample Factory APPO on dgmem's own house: the peer side of ``dgmem bench peer``.

Run by the peer bench with the Python of its own virtual environment (Sample Factory 2.1.1
needs numpy < 2 and gymnasium < 1, so it is never one of dgmem's dependencies), with the
dgmem source on ``PYTHONPATH``; it imports only the simulator (pybullet, numpy, OpenCV) from
dgmem. The env is a thin Gymnasium wrapper whose step is exactly ``SimRobot.act`` (the
house's 64x64 TinyRenderer camera, 3 actions, no reward: throughput is what is measured);
episodes are truncated every ``--episode-steps`` steps and a reset does not move the robot,
so nothing but ``act`` is timed. Sample Factory runs with a fixed configuration: APPO on the
CPU, ``--workers`` rollout workers x ``--envs`` envs each, batch 512, rollout 64, its
default model. It trains until killed; the bench reads its own progress lines ("Fps is ...
Total num frames: N").

    python peer_sf.py --preset studio --workers 2 --envs 4 --train-dir DIR
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="peer_sf.py")
    p.add_argument("--preset", default="studio")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--episode-steps", type=int, default=500)
    p.add_argument("--train-dir", required=True)
    args = p.parse_args(argv)

    import gymnasium as gym
    import numpy as np
    from sample_factory.cfg.arguments import parse_full_cfg, parse_sf_args
    from sample_factory.envs.env_utils import register_env
    from sample_factory.train import run_rl

    from dgmem.common.config import load_config
    from dgmem.services.actor.sim.presets import scene_config
    from dgmem.services.actor.sim.world import make_robot

    sim = scene_config(load_config(), args.preset, None).sim

    class SimEnv(gym.Env):
        """``SimRobot.act`` as a Gymnasium step."""

        def __init__(self, seed: int) -> None:
            self.robot = make_robot(sim, seed=seed)
            self.observation_space = gym.spaces.Box(0, 255, (sim.height, sim.width, 3),
                                                    np.uint8)
            self.action_space = gym.spaces.Discrete(3)
            self.t = 0

        def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
            self.t = 0
            return self.robot.observe().image, {}

        def step(self, action):  # noqa: ANN001, ANN201
            self.t += 1
            image = self.robot.act(int(action)).observation.image
            return image, 0.0, False, self.t >= args.episode_steps, {}

        def close(self) -> None:
            self.robot.close()

    def make(full_env_name, cfg=None, env_config=None, render_mode=None):  # noqa: ANN001, ANN202
        seed = 0 if env_config is None else 1000 * env_config.worker_index + env_config.env_id
        return SimEnv(seed)

    register_env("dgmem_house", make)
    sf_argv = ["--env=dgmem_house", "--experiment=peer", f"--train_dir={args.train_dir}",
               "--device=cpu", f"--num_workers={args.workers}",
               f"--num_envs_per_worker={args.envs}", "--batch_size=512", "--rollout=64",
               "--train_for_env_steps=10000000000", "--save_every_sec=1000000",
               "--with_wandb=False", "--restart_behavior=overwrite"]
    parser, _ = parse_sf_args(sf_argv)
    cfg = parse_full_cfg(parser, sf_argv)
    return int(run_rl(cfg))


if __name__ == "__main__":
    sys.exit(main())
