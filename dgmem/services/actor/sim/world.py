"""One call from config to a ready simulated robot: scene, spawn, robot."""

from __future__ import annotations

from dgmem.common.config import SimConfig
from dgmem.services.actor.sim.robot import SimRobot
from dgmem.services.actor.sim.scene import open_scene


def make_robot(cfg: SimConfig, seed: int = 0,
               start: tuple[float, float, float] | None = None) -> SimRobot:
    """Build ``cfg``'s scene and put a robot at ``start``, the preset's spawn, or, for a user
    scene, its most open navigable point (found from the scene's ground truth)."""
    scene = open_scene(cfg.preset, cfg.seed, cfg.scene_file, cfg.renderer)
    try:
        if start is None:
            start = scene.spawn
        if start is None:
            from dgmem.services.actor.sim.groundtruth import (
                GroundTruth,  # set-up only, not learning
            )
            gt = GroundTruth(scene, cfg.occupancy_res, cfg.robot_radius, cfg.robot_height)
            x, y = gt.open_point()
            start = (x, y, 0.0)
        return SimRobot(scene, cfg, start, seed=seed)
    except BaseException:
        scene.close()
        raise
