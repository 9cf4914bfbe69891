"""The simulated robot: discrete actions, collision checking, an RGB camera, noisy odometry.

Paper §III-A: actions MoveAhead / TurnLeft / TurnRight, an RGB image and a noisy pose
estimate relative to the start; one endless episode with no reset. Motion is kinematic: the
robot is a collision cylinder (no visual shape; parked below the floor between probes because
TinyRenderer draws collision-only bodies too, so the camera never sees it) swept along a
move in sub-steps no longer than its radius; if any sub-step touches a wall or furniture
the move is refused and the robot stays where it was (a collision). Turning in place never
collides (the body is round).
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from dgmem.common.config import SimChange, SimConfig
from dgmem.common.errors import InvalidInput
from dgmem.common.robot import (
    ACTION_NAMES,
    MOVE_AHEAD,
    TURN_LEFT,
    TURN_RIGHT,
    Observation,
    Pose,
    StepResult,
    check_action,
    wrap_angle,
)
from dgmem.services.actor.sim.changes import apply_change
from dgmem.services.actor.sim.odometry import make_odometry
from dgmem.services.actor.sim.pb import p
from dgmem.services.actor.sim.scene import Scene

FLOOR_CLEARANCE = 0.02
PARKED = [0.0, 0.0, -50.0]      # where the collision body waits between probes


class Camera:
    """A pinhole RGB camera mounted at ``height``, looking along the robot's heading."""

    def __init__(self, client, width: int, height: int, hfov_deg: float, mount_height: float,
                 renderer: int) -> None:
        self.client = client
        self.width, self.height = width, height
        self.mount_height = mount_height
        self.renderer = renderer
        aspect = width / height
        # pybullet's fov is vertical; derive it from the horizontal one
        vfov = 2 * math.degrees(math.atan(math.tan(math.radians(hfov_deg) / 2) / aspect))
        self.projection = client.computeProjectionMatrixFOV(vfov, aspect, 0.05, 40.0)

    def view(self, x: float, y: float, yaw: float) -> list[float]:
        eye = [x, y, self.mount_height]
        target = [x + math.cos(yaw), y + math.sin(yaw), self.mount_height]
        return self.client.computeViewMatrix(eye, target, [0, 0, 1])

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        """HxWx3 uint8 RGB."""
        _, _, rgba, _, _ = self.client.getCameraImage(
            self.width, self.height, self.view(x, y, yaw), self.projection,
            renderer=self.renderer, flags=p.ER_NO_SEGMENTATION_MASK, shadow=0)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(self.height, self.width, 4)
        return cv2.cvtColor(rgba, cv2.COLOR_RGBA2RGB)  # a contiguous copy, faster than slicing


class SimRobot:
    """A robot in a pybullet :class:`Scene`, implementing :class:`dgmem.common.robot.Robot`.

    ``true_pose`` is ground truth for evaluation; the learning system sees only
    :meth:`observe`'s noisy estimate.
    """

    action_names = ACTION_NAMES

    def __init__(self, scene: Scene, cfg: SimConfig, start: tuple[float, float, float],
                 seed: int = 0) -> None:
        self.scene = scene
        self.cfg = cfg
        c = scene.client
        self.client = c
        self.radius = cfg.robot_radius
        self.body_half_h = (cfg.robot_height - FLOOR_CLEARANCE) / 2
        col = c.createCollisionShape(p.GEOM_CYLINDER, radius=self.radius,
                                     height=2 * self.body_half_h)
        self.body = c.createMultiBody(0, col, -1, PARKED)
        scene.agent_bodies.append(self.body)
        self._ignore = set(scene.floor_bodies) | {self.body}
        self.camera = Camera(c, cfg.width, cfg.height, cfg.hfov_deg, cfg.camera_height,
                             scene.renderer)
        self.move_step = cfg.move_step
        self.turn = math.radians(cfg.turn_deg)
        self.rng = np.random.default_rng(seed)
        self.x, self.y, self.yaw = (float(v) for v in start)
        if self.collides(self.x, self.y):
            raise InvalidInput(f"start pose ({self.x:.2f}, {self.y:.2f}) is inside an obstacle")
        self.odometry = make_odometry(cfg.odom_model, cfg.odom_noise_tau, self.rng)
        self.steps = 0
        self.collisions = 0
        self.house_version = 0          # changes applied to the house (apply_change)
        self._last_collided = False
        self._image = self.camera.render(self.x, self.y, self.yaw)

    # -- physics ------------------------------------------------------------------------
    def collides(self, x: float, y: float) -> bool:
        """Would the robot's body at (x, y) touch any wall, furniture or scene geometry?"""
        c = self.client
        z = FLOOR_CLEARANCE + self.body_half_h
        c.resetBasePositionAndOrientation(self.body, [x, y, z], [0, 0, 0, 1])
        r = self.radius
        hits = c.getOverlappingObjects([x - r, y - r, FLOOR_CLEARANCE],
                                       [x + r, y + r, FLOOR_CLEARANCE + 2 * self.body_half_h])
        try:
            for body, link in hits or ():
                if body in self._ignore:
                    continue
                if c.getClosestPoints(self.body, body, 0.0, linkIndexB=link):
                    return True
            return False
        finally:
            # TinyRenderer draws collision-only bodies too: park the probe out of every view
            c.resetBasePositionAndOrientation(self.body, PARKED, [0, 0, 0, 1])

    def _try_move(self, dist: float) -> bool:
        # sub-steps no longer than the radius: consecutive discs overlap by half, so nothing
        # thicker than ~0.13 r can slip between two checked positions
        n = max(1, math.ceil(abs(dist) / self.radius - 1e-9))
        dx, dy = math.cos(self.yaw) * dist, math.sin(self.yaw) * dist
        for k in range(1, n + 1):
            if self.collides(self.x + dx * k / n, self.y + dy * k / n):
                return False
        self.x += dx
        self.y += dy
        return True

    # -- Robot interface ----------------------------------------------------------------
    def act(self, action: int) -> StepResult:
        action = check_action(action)
        collided = False
        if action == MOVE_AHEAD:
            if self._try_move(self.move_step):
                self.odometry.update(self.move_step, 0.0)
            else:
                collided = True
                self.collisions += 1
        else:
            dtheta = self.turn if action == TURN_LEFT else -self.turn
            assert action in (TURN_LEFT, TURN_RIGHT)
            self.yaw = wrap_angle(self.yaw + dtheta)
            self.odometry.update(0.0, dtheta)
        self.steps += 1
        self._last_collided = collided
        self._image = self.camera.render(self.x, self.y, self.yaw)
        return StepResult(self.observe(), action)

    def observe(self) -> Observation:
        return Observation(self._image, self.odometry.pose(), time.time(), self._last_collided,
                           (self.x, self.y, 0.0, self.yaw))

    def health(self) -> dict[str, object]:
        return {"ok": True, "steps": self.steps, "collisions": self.collisions}

    def stop(self) -> None:
        """Nothing moves between actions in simulation."""

    def close(self) -> None:
        self.scene.close()

    # -- ground truth and evaluation only ----------------------------------------------
    @property
    def true_pose(self) -> Pose:
        """World pose (ground truth; evaluation and baselines only)."""
        return Pose(self.x, self.y, 0.0, self.yaw)

    def place(self, x: float, y: float, yaw: float) -> Observation:
        """Teleport to a pose. Evaluation only: training is one endless episode (§III-A)."""
        if self.collides(x, y):
            raise InvalidInput(f"pose ({x:.2f}, {y:.2f}) is inside an obstacle")
        self.x, self.y, self.yaw = float(x), float(y), float(yaw)
        self._last_collided = False
        self._image = self.camera.render(self.x, self.y, self.yaw)
        return self.observe()

    # -- a changing house ----------------------------------------------------------------
    def apply_change(self, change: SimChange, name: str = "change") -> None:
        """Change the house this robot lives in (``changes.apply_change``: a door closes, a
        doorway opens, furniture moves or arrives, a box blocks a way), never onto the robot
        or trapping it; the next observation already sees it. Raises ``InvalidInput`` (one
        line; ``changes.RobotInTheWay`` when the robot stands where an object would go) and
        changes nothing then. Holders of a ``GroundTruth`` or ``Expert`` of this house
        rebuild them when :attr:`house_version` moves."""
        apply_change(self.scene, change, occupant=self, name=name)
        self._ignore = set(self.scene.floor_bodies) | {self.body}
        self.house_version += 1
        self._image = self.camera.render(self.x, self.y, self.yaw)

    def render_at(self, x: float, y: float, yaw: float) -> np.ndarray:
        """The camera image from any pose, without moving (goal images for evaluation)."""
        return self.camera.render(x, y, yaw)
