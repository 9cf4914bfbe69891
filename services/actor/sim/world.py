"""One call from config to a ready simulated robot: scene, spawn, robot; and the load-time
check of the house's changes."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from dgmem.common.config import SimChange, SimConfig
from dgmem.services.actor.sim.changes import check_changes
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


def check_schedule(cfg: SimConfig, changes: Sequence[SimChange] | None = None) -> None:
    """Load-time check of a house's changes (``cfg.changes`` unless given): each applied in
    order to a scratch copy of the house, the robot at its start; the first unknown target,
    object on the robot or trap is one ``InvalidInput`` line. Nothing to do without changes."""
    changes = cfg.changes if changes is None else changes
    if not changes:
        return
    robot = make_robot(dataclasses.replace(cfg, width=8, height=8, changes=[]))
    try:
        check_changes(robot, changes)
    finally:
        robot.close()
