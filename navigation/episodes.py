"""Episode-set files: the ImageNav episodes of one house, generated once, used by everyone.

``dgmem eval --episodes-file``, the experiment runners and anything else that compares
navigators read the same file, so two methods are scored on the same start poses, goal poses
and goal images. A file records:

- ``version`` (:data:`VERSION`): the file format;
- ``scene``, ``layout_seed`` and ``scene_digest``: which house. The digest is a SHA-256 of
  the house's reachable occupancy grid (``GroundTruth.reachable``), so a file made for another
  house, another layout seed or another robot radius is refused with one line instead of
  silently scoring episodes that start inside a wall. A changed house (``[[sim.changes]]``)
  also hashes its changes, and its file lists them under ``changes``
  (``navigation/changed_episodes.py``);
- ``seed`` and ``distance_bins``: how the episodes were drawn (:func:`draw_episodes`:
  start and goal poses sampled from the reachable floor, geodesic distance cycling through the
  ranges); the same seed gives the same episodes as ``dgmem eval --seed``;
- per episode: ``start`` and ``goal`` (x, y, yaw in the world frame), ``shortest`` (geodesic
  metres), ``range`` and ``goal_image``: how the goal image is made. Goal images are rendered
  at the goal pose by the simulator, which has no randomness once the layout is fixed, so the
  layout seed is the goal image's seed (``"rendered at goal, layout seed N"``).

Evaluation only: this module reads ground truth, and nothing in memory or learner imports it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dgmem.common.errors import InvalidInput

VERSION = 1
EPISODE_DIR = Path(__file__).parent / "episodes"   # the shipped sets, one per house
Episode = tuple[tuple[float, float, float], tuple[float, float, float], float]


def scene_digest(gt: Any, changes: Sequence[Any] = ()) -> str:
    """SHA-256 of the reachable occupancy grid (with its shape and resolution), and of the
    house's applied changes (``[[sim.changes]]`` items, in the order applied) when there are
    any: a changed house's digest differs from the unchanged one's even where the grid comes
    out the same (a moved toy the grid does not resolve), and a house without changes keeps
    the digest it always had."""
    h = hashlib.sha256()
    h.update(np.asarray(gt.reachable.shape, np.int64).tobytes())
    h.update(np.float64(gt.res).tobytes())
    h.update(np.packbits(np.asarray(gt.reachable, bool)).tobytes())
    if changes:
        h.update(b"changes")
        h.update(json.dumps(changes_json(changes), sort_keys=True).encode())
    return h.hexdigest()


def changes_json(changes: Sequence[Any]) -> list[dict[str, Any]]:
    """The changes as plain objects, their unset parameters left out (as in TOML)."""
    return [{k: v for k, v in dataclasses.asdict(c).items() if v is not None} for c in changes]


def draw_episodes(gt: Any, n: int, bins: list[float], rng: np.random.Generator,
                  free: Callable[[float, float], bool] | None = None
                  ) -> list[Episode]:
    """(start, goal, geodesic) triples, cycling through the distance ranges. ``free``: the
    robot's own collision check (``not robot.collides``); the ground truth's reachable grid is
    a raster of the same geometry, and a few of its cell centres touch an obstacle's edge for
    the robot's body (one in the villa), where the robot cannot be placed. A pair with such a
    pose is drawn again; without ``free`` (or where no pose is refused) the draws are the same."""
    ranges = list(zip(bins[:-1], bins[1:]))
    out: list[Episode] = []
    tries = 0
    while len(out) < n:
        lo, hi = ranges[len(out) % len(ranges)]
        s = gt.sample_pose(rng)
        g = gt.sample_pose(rng)
        d = gt.geodesic(s[:2], g[:2])
        tries += 1
        if lo <= d < hi or tries > 200 * n:
            if math.isfinite(d) and d > 0 and (free is None or (free(*s[:2]) and free(*g[:2]))):
                out.append((s, g, d))
    return out


def _range_name(bins: list[float], d: float) -> str:
    for lo, hi in zip(bins[:-1], bins[1:]):
        if lo <= d < hi:
            return f"{lo:g}-{hi:g}m"
    return "out of range"


def make_episode_set(gt: Any, scene: str, layout_seed: int, n: int, seed: int,
                     bins: list[float], free: Any = None) -> dict[str, Any]:
    """``n`` episodes of ``scene`` drawn with ``seed``, as the file's JSON object; ``free``:
    the robot's collision check (:func:`draw_episodes`)."""
    eps = draw_episodes(gt, n, bins, np.random.default_rng(seed), free)
    return {
        "version": VERSION, "scene": scene, "layout_seed": layout_seed,
        "scene_digest": scene_digest(gt), "seed": seed, "distance_bins": list(bins),
        "episodes": [{"start": [round(v, 6) for v in s], "goal": [round(v, 6) for v in g],
                      "shortest": round(d, 6), "range": _range_name(bins, d),
                      "goal_image": f"rendered at goal, layout seed {layout_seed}"}
                     for s, g, d in eps]}


def write_episode_set(path: Path, data: dict[str, Any]) -> None:
    """Write the file; :class:`InvalidInput` (one line) when it cannot be written."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1) + "\n")
    except OSError as exc:
        raise InvalidInput(f"cannot write episode set {path}: {exc.strerror or exc}") from None


def _triple(v: object, what: str) -> tuple[float, float, float]:
    if not (isinstance(v, list) and len(v) == 3
            and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                    and math.isfinite(x) for x in v)):
        raise InvalidInput(f"episode set: {what} must be 3 finite numbers, got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def load_episode_set(path: Path, gt: Any | None = None, scene: str | None = None,
                     changes: Sequence[Any] = ()) -> tuple[dict[str, Any], list[Episode]]:
    """(header, episodes) of an episode-set file; :class:`InvalidInput` (one line) for a
    missing, malformed or foreign file. With ``gt`` the house's digest (with ``changes``, the
    changes applied to it) must match, and every start and goal must lie on its reachable
    floor; with ``scene`` the scene name too."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InvalidInput(f"episode set not found: {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InvalidInput(f"episode set {path} is not JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("version") != VERSION:
        raise InvalidInput(f"episode set {path}: expected version {VERSION}, got "
                           f"{data.get('version') if isinstance(data, dict) else data!r}")
    eps = data.get("episodes")
    if not isinstance(eps, list) or not eps:
        raise InvalidInput(f"episode set {path} has no episodes")
    if scene is not None and data.get("scene") != scene:
        raise InvalidInput(f"episode set {path} is for scene {data.get('scene')!r}, "
                           f"this run's is {scene!r}")
    if gt is not None and data.get("scene_digest") != scene_digest(gt, changes):
        raise InvalidInput(f"episode set {path} was made for another layout of "
                           f"{data.get('scene')!r} (scene digest differs: layout seed, robot "
                           f"radius, occupancy resolution or the house's changes differ)")
    out: list[Episode] = []
    for k, e in enumerate(eps):
        if not isinstance(e, dict):
            raise InvalidInput(f"episode set {path}: episode {k} is not an object")
        s, g = _triple(e.get("start"), f"episode {k} start"), _triple(e.get("goal"),
                                                                      f"episode {k} goal")
        d = e.get("shortest")
        if not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
            raise InvalidInput(f"episode set {path}: episode {k} shortest must be > 0")
        if gt is not None and not (gt.is_reachable(*s[:2]) and gt.is_reachable(*g[:2])):
            raise InvalidInput(f"episode set {path}: episode {k} starts or ends off the "
                               f"reachable floor")
        out.append((s, g, float(d)))
    return data, out
