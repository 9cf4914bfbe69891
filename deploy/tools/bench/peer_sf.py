"""Sample Factory APPO on dgmem's own house: the peer side of ``dgmem bench peer``.

Run by the peer bench with the Python of its own virtual environment (Sample Factory 2.1.1
needs numpy < 2 and gymnasium < 1, so it is never one of dgmem's dependencies), with the
dgmem source on ``PYTHONPATH``; it imports only the simulator (pybullet, numpy, OpenCV) from
dgmem. The env is a thin Gymnasium wrapper whose step is exactly ``SimRobot.act`` (the
house's 64x64 TinyRenderer camera, its image as a channels-first view for Sample Factory's
default convolutional encoder, 3 actions, no reward: throughput is what is measured);
episodes are truncated every ``--episode-steps`` steps and a reset does not move the robot,
so nothing but ``act`` is timed. Sample Factory runs with a fixed configuration: APPO on the
CPU, ``--workers`` rollout workers x ``--envs`` envs each, batch 512, rollout 64, its
default model. It trains until killed; the bench reads its own progress lines ("Fps is ...
Total num frames: N").

    python peer_sf.py --preset studio --workers 2 --envs 4 --train-dir DIR
"""

from __future__ import annotations

import argparse
import os
import sys

import gymnasium as gym
import numpy as np


def _sim():  # noqa: ANN202 - dgmem's SimConfig
    from dgmem.common.config import load_config
    from dgmem.services.actor.sim.presets import scene_config
    return scene_config(load_config(), os.environ["DGMEM_PEER_PRESET"], None).sim


class SimEnv(gym.Env):
    """``SimRobot.act`` as a Gymnasium step (module level: Sample Factory's workers are
    spawned and unpickle the env factory by name)."""

    def __init__(self, seed: int) -> None:
        from dgmem.services.actor.sim.world import make_robot
        sim = _sim()
        self.robot = make_robot(sim, seed=seed)
        # channels first, as Sample Factory's default convolutional encoder takes images
        self.observation_space = gym.spaces.Box(0, 255, (3, sim.height, sim.width), np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self.episode_steps = int(os.environ["DGMEM_PEER_EPISODE_STEPS"])
        self.t = 0

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        self.t = 0
        return self.robot.observe().image.transpose(2, 0, 1), {}

    def step(self, action):  # noqa: ANN001, ANN201
        self.t += 1
        image = self.robot.act(int(action)).observation.image.transpose(2, 0, 1)
        return image, 0.0, False, self.t >= self.episode_steps, {}

    def close(self) -> None:
        self.robot.close()


def make_env(full_env_name, cfg=None, env_config=None, render_mode=None):  # noqa: ANN001, ANN201
    seed = 0 if env_config is None else 1000 * env_config.worker_index + env_config.env_id
    return SimEnv(seed)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="peer_sf.py")
    p.add_argument("--preset", default="studio")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--episode-steps", type=int, default=500)
    p.add_argument("--train-dir", required=True)
    args = p.parse_args(argv)
    os.environ["DGMEM_PEER_PRESET"] = args.preset             # the spawned workers read them
    os.environ["DGMEM_PEER_EPISODE_STEPS"] = str(args.episode_steps)

    from sample_factory.cfg.arguments import parse_full_cfg, parse_sf_args
    from sample_factory.envs.env_utils import register_env
    from sample_factory.train import run_rl

    register_env("dgmem_house", make_env)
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
