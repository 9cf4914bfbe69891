"""Checks on every value that enters the graph; each failure names the value (STYLE.md §7).

The memory service receives observations from other processes: a NaN pose or a truncated
feature must be rejected before it can poison a node or a distance (§III-B distances are
computed against every nearby node, so one NaN would make a whole neighbourhood unreachable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import ACTION_NAMES, Pose
from dgmem.services.memory.errors import BadFeature, BadFeatureLength, BadPose


class BadAction(InvalidInput):
    """An action id outside the action set (paper §III-A)."""

    reason = "bad_action"


#: largest |yaw| accepted with a world bound, radians: headings are wrapped to [-pi, pi] by the
#: simulator and ROS odometry; an unwrapped one may have turned many times, not 10^4 rad
MAX_YAW_RAD = 1e4


def as_pose(pose: Pose | Sequence[float] | np.ndarray, bound: float | None = None
            ) -> np.ndarray:
    """(x, y, z, yaw) float64 from a :class:`Pose`, (x, y, yaw) or (x, y, z, yaw); else BadPose.

    With ``bound`` (``memory.world_bound_m``), a position with |x|, |y| or |z| above it, or a
    heading with |yaw| above :data:`MAX_YAW_RAD`, is a BadPose too: finite but absurd values
    would become nodes no distance or plot can handle."""
    if isinstance(pose, Pose):
        arr = np.array([pose.x, pose.y, pose.z, pose.yaw], dtype=np.float64)
    else:
        try:
            arr = np.asarray(pose, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            raise BadPose(f"pose must be numbers (x, y[, z], yaw), got {pose!r}") from None
        if arr.shape == (3,):
            arr = np.array([arr[0], arr[1], 0.0, arr[2]])
        elif arr.shape != (4,):
            raise BadPose(f"pose must have 3 (x, y, yaw) or 4 (x, y, z, yaw) values, got "
                          f"{arr.size}: {pose!r}")
    if not np.all(np.isfinite(arr)):
        raise BadPose(f"pose must be finite, got {arr.tolist()}")
    if bound is not None and (float(np.abs(arr[:3]).max()) > bound
                              or abs(float(arr[3])) > MAX_YAW_RAD):
        raise BadPose(f"pose {arr.tolist()} is outside the world bound (|x|, |y|, |z| <= "
                      f"memory.world_bound_m = {bound:g} m, |yaw| <= {MAX_YAW_RAD:g} rad)")
    return arr


def as_feature(feature: np.ndarray | Sequence[float], dim: int) -> np.ndarray:
    """A unit float32 row of length ``dim``; else BadFeature (wrong length, non-finite, zero)."""
    try:
        arr = np.asarray(feature, dtype=np.float32)
    except (TypeError, ValueError):
        raise BadFeature(f"feature must be {dim} numbers, got {type(feature).__name__}") from None
    if arr.ndim != 1 or arr.shape[0] != dim:
        raise BadFeatureLength(f"feature must have length {dim} (this run's encoder), got "
                               f"shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise BadFeature(f"feature has {int(np.sum(~np.isfinite(arr)))} non-finite values")
    norm = float(np.linalg.norm(arr))
    if norm < 1e-6:
        raise BadFeature("feature is all zeros (cosine similarity undefined)")
    if abs(norm - 1.0) > 1e-3:
        arr = arr / norm
    return arr


def as_poses(poses: Sequence[Sequence[float] | np.ndarray], bound: float | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`as_pose` of a batch of (x, y, z, yaw) poses in one numpy pass: ([B, 4] float64,
    [B] bool, True where the row passed). A refused row's own error is :func:`as_pose`'s
    (call it on that row for the message); rows not of 4 numbers are refused here."""
    try:
        arr = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros((0, 4))
    if arr.shape != (len(poses), 4):
        return np.zeros((len(poses), 4)), np.zeros(len(poses), bool)
    ok = np.asarray(np.isfinite(arr).all(axis=1))
    if bound is not None:
        with np.errstate(invalid="ignore"):
            ok &= (np.abs(arr[:, :3]).max(axis=1) <= bound) & (np.abs(arr[:, 3]) <= MAX_YAW_RAD)
    return arr, ok


def as_features(rows: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`as_feature` of a [B, dim] batch in one numpy pass: (unit float32 rows, [B] bool,
    True where the row passed). A refused row's own error is :func:`as_feature`'s."""
    arr = np.asarray(rows, dtype=np.float32)
    if arr.ndim != 2 or arr.shape[1] != dim:
        return np.zeros((len(arr), dim), np.float32), np.zeros(len(arr), bool)
    with np.errstate(invalid="ignore", over="ignore"):
        norm = np.linalg.norm(arr, axis=1)
        ok = np.asarray(np.isfinite(norm) & (norm >= 1e-6))   # a NaN or inf makes it so
        scale = np.where(ok & (np.abs(norm - 1.0) > 1e-3), norm, 1.0).astype(np.float32)
    return arr / scale[:, None], ok


def as_action(action: int | None, n_actions: int = len(ACTION_NAMES)) -> int:
    """An action id in the action set (``n_actions`` ids: 3 in the houses, 4 in the
    GridWorld), or -1 for 'no action' (an actor's first observation)."""
    if action is None:
        return -1
    if isinstance(action, bool) or not isinstance(action, (int, np.integer)) \
            or not 0 <= int(action) < n_actions:
        names = f" ({', '.join(ACTION_NAMES)})" if n_actions == len(ACTION_NAMES) else ""
        raise BadAction(f"invalid action {action!r}: expected None or 0..{n_actions - 1}{names}")
    return int(action)


def as_score(score: float | None) -> float | None:
    if score is None:
        return None
    s = float(score)
    if not math.isfinite(s):
        raise InvalidInput(f"semantic score must be finite, got {score!r}")
    return s
