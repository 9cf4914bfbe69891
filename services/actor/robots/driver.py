"""The reference driver's robot: robot-topic commands executed on a :class:`SimRobot` (pure).

``deploy/ops/robot_sim.py`` wraps this in a process that speaks only the robot topics. Motion is
kinematic and takes time, as on hardware:

- discrete (native): an action is checked whole first (SimRobot's all-or-nothing collision:
  a blocked move does not start) and then driven over ``robot.driver_action_s``;
- velocity (native): (linear, angular) for ``duration``, stopping at the first contact;
- twist (ROS 2): a level command, held until the next twist or ``driver_cmd_timeout_s``
  (TurtleBot-class bases stop on a quiet cmd_vel).

Commands are clamped to the physical bounds; an e-stop halts at once and is latched until a
release; "stop" and a lost actor halt too.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from dgmem.common.config import RobotConfig
from dgmem.common.robot import ACTION_NAMES, MOVE_AHEAD, TURN_LEFT, Pose
from dgmem.services.actor.robots.kinematics import step, sweep_clear
from dgmem.services.actor.robots.messages import STOP


@dataclass
class _Motion:
    v: float                 #: m/s
    w: float                 #: rad/s
    start: float
    end: float               #: velocity / twist: motion stops at this time
    fwd_left: float | None = None   #: discrete: distance still to drive
    turn_left: float | None = None  #: discrete: rotation still to do


class DriverCore:
    def __init__(self, robot, rc: RobotConfig, move_step: float, turn_rad: float) -> None:
        self.robot = robot  # a SimRobot (x, y, yaw, odometry, collides, radius, render_at)
        self.rc = rc
        self.move_step, self.turn_rad = move_step, turn_rad
        self.motion: _Motion | None = None
        self.estopped = False
        self.counters: Counter[str] = Counter()

    # -- commands -----------------------------------------------------------------------
    def _refuse_when_stopped(self) -> bool:
        if self.estopped:
            self.counters["cmd_refused_estop"] += 1
            return True
        return False

    def action(self, name: str, now: float) -> None:
        if name == STOP:
            self.halt("stop")
            return
        if self._refuse_when_stopped():
            return
        if self.motion is not None:
            self.counters["cmd_refused_busy"] += 1
            return
        r, T = self.robot, self.rc.driver_action_s
        a = ACTION_NAMES.index(name)
        if a == MOVE_AHEAD:
            if not sweep_clear(r.collides, r.x, r.y, r.yaw, self.move_step, r.radius):
                self.counters["blocked"] += 1  # all or nothing, as SimRobot.act
                return
            self.motion = _Motion(self.move_step / T, 0.0, now, math.inf, self.move_step, 0.0)
        else:
            turn = self.turn_rad if a == TURN_LEFT else -self.turn_rad
            self.motion = _Motion(0.0, turn / T, now, math.inf, 0.0, turn)

    def _clamp(self, linear: float, angular: float) -> tuple[float, float]:
        v = max(-self.rc.max_speed, min(self.rc.max_speed, linear))
        w = max(-self.rc.max_turn_rate, min(self.rc.max_turn_rate, angular))
        if (v, w) != (linear, angular):
            self.counters["cmd_clamped"] += 1
        return v, w

    def velocity(self, linear: float, angular: float, duration: float, now: float) -> None:
        """Native velocity command: drive for ``duration`` s, then stop by ourselves."""
        if not (linear or angular) or duration <= 0:
            self.halt("zero velocity")
            return
        if self._refuse_when_stopped():
            return
        if duration > self.rc.max_cmd_duration_s:
            self.counters["cmd_clamped"] += 1
            duration = self.rc.max_cmd_duration_s
        v, w = self._clamp(linear, angular)
        self.motion = _Motion(v, w, now, now + duration)

    def twist(self, linear: float, angular: float, now: float) -> None:
        """ROS 2 cmd_vel: a level command that lapses after ``driver_cmd_timeout_s``."""
        m = self.motion
        if m is not None and m.fwd_left is None and not self.estopped \
                and (m.v, m.w) == self._clamp(linear, angular):
            m.end = now + self.rc.driver_cmd_timeout_s  # the same twist again: keep driving
            return
        self.velocity(linear, angular, self.rc.driver_cmd_timeout_s, now)

    def halt(self, reason: str) -> None:
        if self.motion is not None:
            self.counters[f"halt_{reason.replace(' ', '_')}"] += 1
        self.motion = None

    def estop(self) -> None:
        self.estopped = True
        self.halt("estop")

    def release(self) -> None:
        self.estopped = False

    # -- physics ------------------------------------------------------------------------
    @property
    def velocity_now(self) -> tuple[float, float]:
        return (self.motion.v, self.motion.w) if self.motion else (0.0, 0.0)

    def tick(self, now: float, dt: float) -> bool:
        """Advance the motion over (now - dt, now]; True if the robot moved."""
        m = self.motion
        if m is None:
            return False
        if m.fwd_left is not None and m.turn_left is not None:  # discrete: the rest of the step
            fwd = min(m.fwd_left, m.v * dt)
            turn = math.copysign(min(abs(m.turn_left), abs(m.w) * dt), m.w) if m.w else 0.0
            m.fwd_left -= fwd
            m.turn_left -= turn
            done = m.fwd_left <= 1e-9 and abs(m.turn_left) <= 1e-9
        else:  # velocity: only the part of this tick inside [start, end]
            span = max(0.0, min(now, m.end) - max(now - dt, m.start))
            fwd, turn = m.v * span, m.w * span
            done = now >= m.end
        r = self.robot
        x, y, yaw, travelled, blocked = step(r.collides, r.x, r.y, r.yaw, fwd, turn, r.radius)
        moved = (x, y, yaw) != (r.x, r.y, r.yaw)
        r.x, r.y, r.yaw = x, y, yaw
        if travelled or turn:
            r.odometry.update(travelled, turn)
        if blocked:
            self.counters["blocked"] += 1
            done = True  # a bumper stops the base
        if done:
            self.motion = None
        return moved

    def odom_pose(self) -> Pose:
        """The robot's own (noisy) pose estimate, what it publishes as odometry."""
        return self.robot.odometry.pose()
