"""``dgmem scene show``: a top-down map and a strip of camera views, to look before training."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from dgmem.common.config import SimChange, SimConfig
from dgmem.services.actor.sim.changes import check_changes
from dgmem.services.actor.sim.groundtruth import FLOOR, OBSTACLE, VOID, GroundTruth
from dgmem.services.actor.sim.robot import SimRobot

PX_PER_M = 40


def map_image(gt: GroundTruth, obstacle_bodies: set[int] | None = None,
              poses: list[tuple[float, float, float]] | None = None,
              spawn: tuple[float, float, float] | None = None,
              px_per_m: float = PX_PER_M) -> np.ndarray:
    """RGB top-down map: void grey, walls dark, furniture brown, reachable floor green.

    North (+y) is up, ``px_per_m`` pixels a metre (rounded to whole pixels per grid cell).
    ``poses`` are drawn as numbered arrows, ``spawn`` as a blue disc.
    """
    cls = gt.classes
    img: np.ndarray = np.zeros(cls.shape + (3,), np.uint8)
    img[cls == VOID] = (70, 70, 70)
    img[cls == FLOOR] = (235, 235, 235)
    img[gt.reachable] = (180, 230, 180)
    obstacle = cls == OBSTACLE
    img[obstacle] = (30, 30, 30)
    if obstacle_bodies is not None:
        furniture = obstacle & np.isin(gt.bodies, list(obstacle_bodies))
        img[furniture] = (170, 110, 60)
    scale = max(1, int(round(px_per_m * gt.res)))
    img = cv2.resize(img, (cls.shape[1] * scale, cls.shape[0] * scale),
                     interpolation=cv2.INTER_NEAREST)

    def px(x: float, y: float) -> tuple[int, int]:
        s = gt.spec
        return int((x - s.x0) / s.res * scale), int((y - s.y0) / s.res * scale)

    if spawn is not None:
        cv2.circle(img, px(*spawn[:2]), max(3, scale), (40, 80, 220), -1)
    for x, y, yaw in poses or []:
        a = px(x, y)
        b = px(x + 0.5 * math.cos(yaw), y + 0.5 * math.sin(yaw))
        cv2.arrowedLine(img, a, b, (200, 30, 30), 2, tipLength=0.4)
    img = np.ascontiguousarray(img[::-1])  # +y up
    h = img.shape[0]
    for k, (x, y, _) in enumerate(poses or []):
        u, v = px(x, y)
        cv2.putText(img, str(k + 1), (u + 4, h - v - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (200, 30, 30), 1, cv2.LINE_AA)
    return img


def view_strip(robot: SimRobot, poses: list[tuple[float, float, float]], tile: int = 160
               ) -> np.ndarray:
    """The camera views from ``poses``, side by side, each numbered as on the map."""
    tiles = []
    for k, (x, y, yaw) in enumerate(poses):
        img = robot.render_at(x, y, yaw)
        img = cv2.resize(img, (tile, tile * img.shape[0] // img.shape[1]),
                         interpolation=cv2.INTER_NEAREST)
        cv2.putText(img, str(k + 1), (5, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 40, 40), 2,
                    cv2.LINE_AA)
        tiles.append(img)
    return np.concatenate(tiles, axis=1)


def _furniture(robot: SimRobot) -> set[int]:
    """The bodies drawn as furniture: in a preset house everything solid but its walls and
    door panels (boxes a change put down included); in a user scene, everything."""
    scene = robot.scene
    if scene.layout is None:
        return set(scene.obstacle_bodies)
    walls = {body for _, body in scene.wall_pieces} | set(scene.closed_doors.values())
    return set(scene.obstacle_bodies) - walls


def show_scene(robot: SimRobot, cfg: SimConfig, out: Path, n_views: int = 6,
               seed: int = 0, changes: Sequence[SimChange] = ()) -> dict[str, str]:
    """Write ``map.png`` and ``views.png`` into ``out``; with ``changes`` also
    ``map_after.png`` and ``views_after.png``, the house once they all applied (in their
    order), from the same poses. Returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    gt = GroundTruth(robot.scene, cfg.occupancy_res, cfg.robot_radius, cfg.robot_height)
    rng = np.random.default_rng(seed)
    poses = [gt.sample_pose(rng) for _ in range(n_views)]
    start = (robot.x, robot.y, robot.yaw)
    paths: dict[str, str] = {}
    suffixes = [""] + (["_after"] if changes else [])
    for suffix in suffixes:
        if suffix:
            check_changes(robot, changes)
        for kind in ("map", "views"):
            paths[kind + suffix] = str(out / f"{kind}{suffix}.png")
        gt_now = GroundTruth(robot.scene, cfg.occupancy_res, cfg.robot_radius,
                             cfg.robot_height)
        m = map_image(gt_now, _furniture(robot), poses, spawn=start)
        cv2.imwrite(paths["map" + suffix], cv2.cvtColor(m, cv2.COLOR_RGB2BGR))
        cv2.imwrite(paths["views" + suffix],
                    cv2.cvtColor(view_strip(robot, poses), cv2.COLOR_RGB2BGR))
    return paths
