"""The robot interface every actor drives: simulated houses, the GridWorld, real robots.

The loop an actor runs is::

    obs = robot.observe()
    while running:
        action = policy(obs.image, goal)
        result = robot.act(action)      # executes one discrete action
        obs = result.observation

A real robot may raise :class:`dgmem.common.errors.RobotUnavailable` from ``observe``/``act`` when
its data is stale (e.g. the camera stopped); the actor then stops it, waits and goes on.
Nothing here knows about pybullet or Zenoh, so the actor depends on this module alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from dgmem.common.errors import InvalidInput

#: The paper's action set (§III-A). Indices are what policies output and the wire carries.
MOVE_AHEAD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
ACTION_NAMES: tuple[str, ...] = ("move_ahead", "turn_left", "turn_right")


def check_action(action: object, names: tuple[str, ...] = ACTION_NAMES) -> int:
    """``action`` as an int index into ``names``; :class:`InvalidInput` naming it otherwise."""
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) \
            or not 0 <= int(action) < len(names):
        raise InvalidInput(f"invalid action {action!r}: expected 0..{len(names) - 1} "
                           f"({', '.join(names)})")
    return int(action)


@dataclass(frozen=True)
class Pose:
    """A planar pose: position in metres and yaw in radians (counter-clockwise, x forward)."""

    x: float
    y: float
    z: float
    yaw: float


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def action_toward(pose: np.ndarray, target: np.ndarray, turn_rad: float,
                  near_m: float) -> int | None:
    """The discrete action a pose controller takes from ``pose`` toward ``target`` (both
    x, y, z, yaw in one odometry frame): farther than ``near_m``, turn toward the target's
    position until within half a turn of it, then move ahead; nearer, turn toward its
    heading. None when already there (within ``near_m`` and half a turn)."""
    dx, dy = float(target[0] - pose[0]), float(target[1] - pose[1])
    if math.hypot(dx, dy) > near_m:
        err = wrap_angle(math.atan2(dy, dx) - float(pose[3]))
        if abs(err) <= turn_rad / 2 + 1e-9:
            return MOVE_AHEAD
    else:
        err = wrap_angle(float(target[3]) - float(pose[3]))
        if abs(err) <= turn_rad / 2 + 1e-9:
            return None
    return TURN_LEFT if err > 0 else TURN_RIGHT


@dataclass(frozen=True)
class Observation:
    """What a robot tells its actor after each action.

    ``image`` is HxWx3 uint8 RGB. ``pose`` is the robot's own (noisy) estimate relative to its
    start, the only pose the learning system may see (paper §III-A). ``collided`` says the last
    action was blocked and left the robot in place.

    ``true_pose`` (x, y, z, yaw in the world frame) is filled in by simulated robots only and
    is evaluation metadata: memory may store it beside a node so that evaluation can score the
    graph at any odometry noise, but nothing that learns or navigates may read it.
    """

    image: np.ndarray
    pose: Pose
    t: float
    collided: bool = False
    true_pose: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class StepResult:
    observation: Observation
    action: int


@runtime_checkable
class Robot(Protocol):
    """Anything an actor can drive with discrete actions."""

    #: Names of the actions, indexed by action id.
    action_names: tuple[str, ...]

    def observe(self) -> Observation:
        """The current observation, without acting."""
        ...

    def act(self, action: int) -> StepResult:
        """Execute one action and return the observation that follows it."""
        ...

    def health(self) -> dict[str, object]:
        """Liveness facts for logs and metrics (e.g. ``{"ok": True}``)."""
        ...

    def stop(self) -> None:
        """Zero motion now (a no-op for simulated robots, which never move on their own)."""
        ...

    def close(self) -> None:
        """Release the robot's resources."""
        ...
