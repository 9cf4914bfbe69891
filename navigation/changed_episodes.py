"""Episode sets of a changed house (``[[sim.changes]]``): what a method is scored on after it.

Two sets, both in the episode-set file format (``episodes.py``) with the changed house's
digest (its grid and its changes) and the changes themselves under ``changes``:

- :func:`still_reachable_set`: the house's episodes as drawn before the change (the same seed
  gives the same pairs as the unchanged house's file, so before and after pair up by
  ``index``), split by the change: ``episodes`` still joined in the changed house, each with
  its new ``shortest`` beside ``shortest_before``; ``unreachable``, the pairs a change cut
  apart (a closed door that was the only way), reported apart and never scored: no method
  could reach them;
- :func:`through_opening_set`: pairs whose shortest path in the changed house runs through a
  doorway a change opened (the path is longer with that doorway walled up again): the set on
  which a new shortcut shows, or does not.

Evaluation only: this module reads ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dgmem.common.errors import InvalidInput
from dgmem.navigation.episodes import VERSION, Episode, _range_name, changes_json, scene_digest

Free = Callable[[float, float], bool]


def _header(gt: Any, scene: str, layout_seed: int, seed: int, bins: list[float],
            changes: Sequence[Any], selection: str) -> dict[str, Any]:
    return {"version": VERSION, "scene": scene, "layout_seed": layout_seed,
            "scene_digest": scene_digest(gt, changes), "seed": seed,
            "distance_bins": list(bins), "changes": changes_json(changes),
            "selection": selection}


def _episode(s, g, d: float, bins: list[float], layout_seed: int, **extra: Any
             ) -> dict[str, Any]:
    return {"start": [round(v, 6) for v in s], "goal": [round(v, 6) for v in g],
            "shortest": round(d, 6), "range": _range_name(bins, d),
            "goal_image": f"rendered at goal, layout seed {layout_seed}", **extra}


def still_reachable_set(before: Sequence[Episode], gt_after: Any, scene: str,
                        layout_seed: int, seed: int, bins: list[float],
                        changes: Sequence[Any], free_after: Free | None = None
                        ) -> dict[str, Any]:
    """The unchanged house's episodes ``before`` (``draw_episodes`` with ``seed``: the pairs
    its own file holds), split by the change into still-reachable ``episodes`` and
    ``unreachable`` ones (see the module doc)."""
    data = _header(gt_after, scene, layout_seed, seed, bins, changes, "still_reachable")
    kept, cut = [], []
    for k, (s, g, d0) in enumerate(before):
        d1 = gt_after.geodesic(s[:2], g[:2])
        on_floor = gt_after.is_reachable(*s[:2]) and gt_after.is_reachable(*g[:2])
        usable = free_after is None or (free_after(*s[:2]) and free_after(*g[:2]))
        if math.isfinite(d1) and d1 > 0 and on_floor and usable:
            kept.append(_episode(s, g, d1, bins, layout_seed, index=k,
                                 shortest_before=round(d0, 6)))
        else:
            cut.append({"index": k, "start": [round(v, 6) for v in s],
                        "goal": [round(v, 6) for v in g], "shortest_before": round(d0, 6)})
    if not kept:
        raise InvalidInput(f"no episode of {scene} (seed {seed}) is reachable after the "
                           f"changes ({len(cut)} cut off)")
    data["episodes"] = kept
    data["unreachable"] = cut
    return data


def through_opening_set(gt: Any, gt_walled: Any, scene: str, layout_seed: int, n: int,
                        seed: int, bins: list[float], changes: Sequence[Any],
                        free: Free | None = None, max_tries: int = 0) -> dict[str, Any]:
    """``n`` pairs of the changed house (``gt``) whose shortest path needs a new doorway:
    longer, by more than a grid cell, in ``gt_walled`` (the same house with those doorways
    walled up again), or impossible there. ``max_tries``: draws before giving up (0: 400
    per episode); fewer found is an :class:`InvalidInput` naming how many."""
    rng = np.random.default_rng(seed)
    tries = max_tries or 400 * n
    out: list[dict[str, Any]] = []
    for _ in range(tries):
        if len(out) == n:
            break
        s, g = gt.sample_pose(rng), gt.sample_pose(rng)
        d = gt.geodesic(s[:2], g[:2])
        if not (math.isfinite(d) and d > 0):
            continue
        if free is not None and not (free(*s[:2]) and free(*g[:2])):
            continue
        walled = gt_walled.geodesic(s[:2], g[:2])
        if walled > d + gt.res:
            out.append(_episode(s, g, d, bins, layout_seed,
                                shortest_walled=round(walled, 6) if math.isfinite(walled)
                                else None))
    if len(out) < n:
        raise InvalidInput(f"only {len(out)} of {n} pairs in {tries} draws run through a new "
                           f"doorway of {scene}: ask for fewer, or open a doorway more paths "
                           f"need")
    data = _header(gt, scene, layout_seed, seed, bins, changes, "through_opening")
    data["episodes"] = out
    return data
