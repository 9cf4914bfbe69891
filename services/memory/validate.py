"""Checks on every value that enters the graph; each failure names the value (STYLE.md §7).

The memory service receives observations from other processes: a NaN pose or a truncated
feature must be rejected before it can poison a node or a distance (§III-B distances are
computed against every nearby node, so one NaN would make a whole neighbourhood unreachable).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.errors import InvalidInput
from common.robot import ACTION_NAMES, Pose
from services.memory.errors import BadFeature, BadPose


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
        raise BadFeature(f"feature must have length {dim}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise BadFeature(f"feature has {int(np.sum(~np.isfinite(arr)))} non-finite values")
    norm = float(np.linalg.norm(arr))
    if norm < 1e-6:
        raise BadFeature("feature is all zeros (cosine similarity undefined)")
    if abs(norm - 1.0) > 1e-3:
        arr = arr / norm
    return arr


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
