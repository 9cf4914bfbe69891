"""Noisy odometry: the robot's own pose estimate, under one of two noise models.

Paper §III-A gives each observation a noisy pose estimate relative to the start, and its
ablation adds "gaussian noise tau as pose estimation error" (tau = 0.1, 0.2, 0.3). The paper
does not say how tau enters, so both readings are implemented (``sim.odom_model``):

``"drift"`` (:class:`Odometry`, the default): a *motion-proportional* model, the usual one for
wheel odometry: each executed motion of true length ``d`` metres and true rotation ``dtheta``
radians is measured as

    d_hat      = d      + N(0, (tau * d)^2)          (forward)
    lateral    =          N(0, (tau * d)^2)          (sideways slip)
    dtheta_hat = dtheta + N(0, (tau * |dtheta|)^2)

and integrated in the *estimated* frame, so heading errors bend every later translation and
the error accumulates (drift). A blocked move (``d = 0``) adds no error, and tau = 0 is exact.
z is taken as exact: floors are planar, as for a wheeled robot.

``"reading"`` (:class:`PoseReadings`): a *per-reading* model, the closer match to the paper's
wording ("noise as pose estimation error") and to its small losses (55.0 / 54.6 / 51.7 success
at tau = 0.1 / 0.2 / 0.3 -- an accumulating drift would cost far more on long paths): the true
pose relative to the start, plus independent Gaussian errors on each reading,

    x_hat = x + N(0, tau^2),  y_hat = y + N(0, tau^2)   (metres)
    yaw_hat = yaw + N(0, tau^2)                          (radians)

drawn afresh after every executed motion and never accumulated: the error of one reading
does not carry into the next. tau = 0 is exact under both models.
"""

from __future__ import annotations

import math

import numpy as np

from dgmem.common.robot import Pose, wrap_angle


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


class PoseReadings:
    """Exact integration of the executed motions, reported with a fresh Gaussian error per
    reading (the ``"reading"`` model above); the same interface as :class:`Odometry`."""

    def __init__(self, tau: float, rng: np.random.Generator) -> None:
        if tau < 0:
            raise ValueError(f"pose noise tau must be >= 0, got {tau}")
        self.tau = float(tau)
        self.rng = rng
        self._true = Odometry(0.0, rng)
        self.x = self.y = self.yaw = 0.0

    def update(self, forward: float, dtheta: float) -> None:
        """Add one executed motion and draw the next reading's error."""
        t = self._true
        t.update(forward, dtheta)
        if self.tau > 0:
            ex, ey, eyaw = self.rng.normal(0.0, self.tau, 3)
        else:
            ex = ey = eyaw = 0.0
        self.x, self.y, self.yaw = t.x + ex, t.y + ey, wrap_angle(t.yaw + eyaw)

    def pose(self, z: float = 0.0) -> Pose:
        return Pose(self.x, self.y, z, self.yaw)


ODOM_MODELS = ("drift", "reading")


def make_odometry(model: str, tau: float, rng: np.random.Generator) -> Odometry | PoseReadings:
    """The pose estimator of ``sim.odom_model``: ``"drift"`` or ``"reading"``."""
    if model == "drift":
        return Odometry(tau, rng)
    if model == "reading":
        return PoseReadings(tau, rng)
    raise ValueError(f"unknown odometry model {model!r} (known: {', '.join(ODOM_MODELS)})")


def to_start_frame(start: tuple[float, float, float], x: float, y: float, yaw: float) -> Pose:
    """A world pose expressed relative to the start pose (x, y, yaw)."""
    sx, sy, syaw = start
    dx, dy = x - sx, y - sy
    c, s = math.cos(-syaw), math.sin(-syaw)
    return Pose(c * dx - s * dy, s * dx + c * dy, 0.0, wrap_angle(yaw - syaw))
