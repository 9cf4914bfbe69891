"""Noisy odometry: the robot's own pose estimate, drifting as real odometry does.

Paper §III-A gives each observation a noisy pose estimate relative to the start, and its
ablation adds Gaussian noise of scale tau (0.1, 0.2, 0.3). The paper does not say how tau enters;
we choose a *motion-proportional* model, the usual one for wheel odometry: each executed motion
of true length ``d`` metres and true rotation ``dtheta`` radians is measured as

    d_hat      = d      + N(0, (tau * d)^2)          (forward)
    lateral    =          N(0, (tau * d)^2)          (sideways slip)
    dtheta_hat = dtheta + N(0, (tau * |dtheta|)^2)

and integrated in the *estimated* frame, so heading errors bend every later translation and
the error accumulates (drift). A blocked move (``d = 0``) adds no error, and tau = 0 is exact.
z is taken as exact: floors are planar, as for a wheeled robot.
"""

from __future__ import annotations

import math

import numpy as np

from common.robot import Pose, wrap_angle


class Odometry:
    """Integrates measured motions into a pose estimate in the start frame."""

    def __init__(self, tau: float, rng: np.random.Generator) -> None:
        if tau < 0:
            raise ValueError(f"odometry noise tau must be >= 0, got {tau}")
        self.tau = float(tau)
        self.rng = rng
        self.x = self.y = self.yaw = 0.0

    def update(self, forward: float, dtheta: float) -> None:
        """Add one executed motion: ``forward`` metres along the heading, then ``dtheta`` turn."""
        tau = self.tau
        if tau > 0:
            fwd = forward + self.rng.normal(0.0, tau * abs(forward)) if forward else 0.0
            lat = self.rng.normal(0.0, tau * abs(forward)) if forward else 0.0
            dth = dtheta + self.rng.normal(0.0, tau * abs(dtheta)) if dtheta else 0.0
        else:
            fwd, lat, dth = forward, 0.0, dtheta
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.x += c * fwd - s * lat
        self.y += s * fwd + c * lat
        self.yaw = wrap_angle(self.yaw + dth)

    def pose(self, z: float = 0.0) -> Pose:
        return Pose(self.x, self.y, z, self.yaw)


def to_start_frame(start: tuple[float, float, float], x: float, y: float, yaw: float) -> Pose:
    """A world pose expressed relative to the start pose (x, y, yaw)."""
    sx, sy, syaw = start
    dx, dy = x - sx, y - sy
    c, s = math.cos(-syaw), math.sin(-syaw)
    return Pose(c * dx - s * dy, s * dx + c * dy, 0.0, wrap_angle(yaw - syaw))
