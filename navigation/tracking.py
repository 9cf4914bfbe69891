"""Where the robot is in the graph's frame, from its own odometry and its visual matches.

At evaluation the robot starts anywhere (paper §III-A, testing stage): its odometry is relative
to that start and says nothing about the graph's pose frame. But the odometry is good over one
episode, so once a few views have been matched to nodes, the *transform* between the two
frames is known, and from then on the robot knows where it is in the graph's frame between
matches. A view matched to a look-alike elsewhere in the house is one outlier among many
consistent matches instead of a teleport.

Each match (odometry pose o, pose p of the node the view looks most like) is one hypothesis
for the rigid transform T with T(o) = p (rotation by yaw_p - yaw_o, then the translation that
maps o's position onto p's). A hypothesis's support is the number of matches that agree with
it within ``inlier_m`` in position and ``inlier_rad`` in heading; the best supported one is
refitted on its inliers (circular mean of the rotations, mean translation). This is RANSAC
with every match tried as the minimal sample: a few hundred matches per episode at most, so
the exhaustive version is a few milliseconds of numpy.

Once a frame has been agreed it is kept (refitted on its own inliers) until a frame with
``SWITCH_RATIO`` times its support appears: two nearly tied frames half a metre apart
otherwise swapped at every step, and a run of look-alike matches in a new room lowers the
agreeing share without making the old frame wrong. A robot bumping a wall repeats one view;
its matches replace each other instead of piling up, or their offset would outweigh the rest.

Pure numpy: no graph, no policy. ``dgmem.navigation.navigator`` uses it when ``eval.odometry``
is on.
"""

from __future__ import annotations

import math

import numpy as np

MAX_MATCHES = 240       # matches kept per episode (the latest); enough for any 500-step episode
SAME_POSE_M = 0.02      # a match at the last match's pose replaces it: a robot bumping a wall
SWITCH_RATIO = 1.5      # an agreed frame gives way only to one with 1.5 x its support
SAME_POSE_RAD = 0.02    # repeats one view, and its match's offset would outweigh the rest


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


class FrameTracker:
    """Aligns odometry poses (x, y, yaw) with graph poses from (odometry, node pose) matches."""

    def __init__(self, inlier_m: float, inlier_rad: float, min_inliers: int,
                 min_share: float = 0.4) -> None:
        """``min_inliers`` matches, and at least ``min_share`` of all, must agree before the
        transform counts as known (:attr:`aligned`)."""
        if inlier_m <= 0 or inlier_rad <= 0 or min_inliers < 1:
            raise ValueError("tracker tolerances must be positive and min_inliers >= 1")
        self.inlier_m, self.inlier_rad = float(inlier_m), float(inlier_rad)
        self.min_inliers, self.min_share = int(min_inliers), float(min_share)
        self.reset()

    def reset(self) -> None:
        self._odom: list[tuple[float, float, float]] = []
        self._node: list[tuple[float, float, float]] = []
        self.rot = 0.0
        self.trans = np.zeros(2)
        self.support = 0
        self.aligned = False

    def add(self, odom: tuple[float, float, float], node_pose: tuple[float, float, float]
            ) -> None:
        """One visual match: at odometry pose ``odom`` the view looked most like the node at
        ``node_pose`` (graph frame). Refits the transform."""
        o = tuple(float(v) for v in odom)
        if self._odom:           # standing still (bumping a wall): one match per pose, the last
            last = self._odom[-1]
            if math.hypot(o[0] - last[0], o[1] - last[1]) < SAME_POSE_M and \
                    abs(math.remainder(o[2] - last[2], 2 * math.pi)) < SAME_POSE_RAD:
                self._odom.pop()
                self._node.pop()
        self._odom.append(o)                                   # type: ignore[arg-type]
        self._node.append(tuple(float(v) for v in node_pose))  # type: ignore[arg-type]
        if len(self._odom) > MAX_MATCHES:
            del self._odom[0], self._node[0]
        self._fit()

    def _fit(self) -> None:
        o = np.asarray(self._odom)
        p = np.asarray(self._node)
        rot = _wrap(p[:, 2] - o[:, 2])                         # one hypothesis per match
        c, s = np.cos(rot), np.sin(rot)
        tx = p[:, 0] - (c * o[:, 0] - s * o[:, 1])
        ty = p[:, 1] - (s * o[:, 0] + c * o[:, 1])
        # hypothesis h applied to match j: rows h, columns j
        px = c[:, None] * o[None, :, 0] - s[:, None] * o[None, :, 1] + tx[:, None]
        py = s[:, None] * o[None, :, 0] + c[:, None] * o[None, :, 1] + ty[:, None]
        err = np.hypot(px - p[None, :, 0], py - p[None, :, 1])
        herr = np.abs(_wrap(rot[:, None] - rot[None, :]))
        inl = (err <= self.inlier_m) & (herr <= self.inlier_rad)
        best = int(np.argmax(inl.sum(1)))
        sel = inl[best]
        if self.aligned:         # hysteresis: keep the agreed frame unless clearly beaten
            mine = self._inliers(o, p, self.rot, self.trans)
            if SWITCH_RATIO * mine.sum() >= sel.sum():
                sel = mine if mine.any() else sel
        r = math.atan2(float(np.sin(rot[sel]).mean()), float(np.cos(rot[sel]).mean()))
        cr, sr = math.cos(r), math.sin(r)
        t = p[sel, :2] - np.stack([cr * o[sel, 0] - sr * o[sel, 1],
                                   sr * o[sel, 0] + cr * o[sel, 1]], 1)
        support = int(sel.sum())
        if support >= self.min_inliers and support >= self.min_share * len(o):
            self.rot, self.trans, self.support = r, t.mean(0), support
            self.aligned = True
        elif not self.aligned or support > self.support:
            self.rot, self.trans, self.support = r, t.mean(0), support
        # else: keep the last agreed frame; a few inconsistent matches do not lose it

    def _inliers(self, o: np.ndarray, p: np.ndarray, rot: float, trans: np.ndarray
                 ) -> np.ndarray:
        c, s = math.cos(rot), math.sin(rot)
        px = c * o[:, 0] - s * o[:, 1] + trans[0]
        py = s * o[:, 0] + c * o[:, 1] + trans[1]
        herr = np.abs(_wrap(p[:, 2] - o[:, 2] - rot))
        return (np.hypot(px - p[:, 0], py - p[:, 1]) <= self.inlier_m) & \
            (herr <= self.inlier_rad)

    def to_graph(self, odom: tuple[float, float, float]) -> tuple[float, float, float]:
        """An odometry pose in the graph's frame (meaningful once :attr:`aligned`)."""
        c, s = math.cos(self.rot), math.sin(self.rot)
        x, y, yaw = odom
        return (c * x - s * y + float(self.trans[0]), s * x + c * y + float(self.trans[1]),
                float(_wrap(np.array(yaw + self.rot))))
