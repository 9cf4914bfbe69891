"""A scripted walk through a preset house, steered by ground truth (tests only).

The robot visits room centres in turn, following the geodesic distance field with the
paper's discrete actions, and looks around (a full turn) at each centre. Every step is
recorded with its true pose, so tests can compare the graph with the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dgmem.common.config import Config, with_overrides
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, Observation
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.world import make_robot


@dataclass
class Step:
    obs: Observation
    action: int | None           # action that led to this observation (None: the first)
    true: tuple[float, float, float]


@dataclass
class Walk:
    steps: list[Step] = field(default_factory=list)


def park_body(robot) -> None:
    """Move the robot's collision cylinder out of sight.

    pybullet's TinyRenderer draws a collision-only body, so after ``robot.collides`` probed a
    pose other than the robot's own, the cylinder showed up in the next view. The simulator
    parks it itself since commit 186a6ae; this guard keeps the tests independent of that.
    """
    robot.client.resetBasePositionAndOrientation(robot.body, [0.0, 0.0, -50.0], [0, 0, 0, 1])


def room_of(rooms, x: float, y: float) -> int | None:
    for r in rooms:
        if r.x0 <= x <= r.x1 and r.y0 <= y <= r.y1:
            return r.id
    return None


class Walker:
    """Drive a SimRobot to waypoints with MoveAhead / TurnLeft / TurnRight."""

    def __init__(self, cfg: Config, preset: str, tau: float, seed: int = 0) -> None:
        self.cfg = with_overrides(cfg, sim={"preset": preset, "odom_noise_tau": tau,
                                            "scene_file": ""})
        self.robot = make_robot(self.cfg.sim, seed=seed)
        s = self.cfg.sim
        self.gt = GroundTruth(self.robot.scene, s.occupancy_res, s.robot_radius, s.robot_height)
        self.rooms = self.robot.scene.layout.rooms
        self.walk = Walk()
        self._record(self.robot.observe(), None)

    def close(self) -> None:
        self.robot.close()

    def _record(self, obs: Observation, action: int | None) -> None:
        r = self.robot
        self.walk.steps.append(Step(obs, action, (r.x, r.y, r.yaw)))

    def act(self, action: int) -> None:
        self._record(self.robot.act(action).observation, action)

    def _field_at(self, field_: np.ndarray, x: float, y: float) -> float:
        i, j = self.gt.spec.cell(x, y)
        if not self.gt.spec.inside(i, j):
            return math.inf
        return float(field_[i, j])

    def _free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Would a move from (x0, y0) to (x1, y1) be collision-free (checked at 4 points)?"""
        free = not any(self.robot.collides(x0 + (x1 - x0) * k / 4, y0 + (y1 - y0) * k / 4)
                       for k in range(1, 5))
        park_body(self.robot)
        return free

    def go_to(self, x: float, y: float, max_moves: int = 200, tol: float = 0.3) -> bool:
        """Greedy descent of the geodesic field: each move picks the fewest turns (0..6 either
        way) followed by a collision-free MoveAhead that gets closest to the target."""
        field_ = self.gt.distance_field(x, y)
        r = self.robot
        turn, step = math.radians(self.cfg.sim.turn_deg), self.cfg.sim.move_step
        for _ in range(max_moves):
            if math.hypot(r.x - x, r.y - y) < tol:
                return True
            here = self._field_at(field_, r.x, r.y)
            best = None
            for k in range(-6, 7):
                yaw = r.yaw + k * turn
                nx, ny = r.x + step * math.cos(yaw), r.y + step * math.sin(yaw)
                cost = self._field_at(field_, nx, ny) + 0.03 * abs(k)
                if (best is None or cost < best[0]) and self._free(r.x, r.y, nx, ny):
                    best = (cost, k)
            if best is None or best[0] - 0.03 * abs(best[1]) >= here - 0.01:
                return math.hypot(r.x - x, r.y - y) < 2 * tol
            k = best[1]
            for _ in range(abs(k)):
                self.act(TURN_LEFT if k > 0 else TURN_RIGHT)
            self.act(MOVE_AHEAD)
        return False

    def look_around(self) -> None:
        for _ in range(12):                          # 12 x 30 degrees
            self.act(TURN_LEFT)

    def tour(self, order: list[int] | None = None, look: bool = True) -> None:
        rooms = {r.id: r for r in self.rooms}
        order = order if order is not None else [r.id for r in self.rooms]
        for rid in order:
            cx, cy = rooms[rid].center
            if self.gt.is_reachable(cx, cy) and self.go_to(cx, cy) and look:
                self.look_around()
