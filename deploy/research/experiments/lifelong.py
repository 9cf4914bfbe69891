"""``dgmem experiment lifelong``: what a trained robot does after its house changes.

One *row* is one change of one house (``ROWS``); for each training seed:

1. **base**: DGMem trained in the unchanged house for its navigation budget
   (``experiment.navigate_steps``), a ``dgmem train`` run kept under ``<runs>/lifelong/``;
2. **before**: the base run scored on the row's episodes in the unchanged house;
3. the change is applied at the base run's last step, and training goes on in the changed
   house for ``after`` steps, in two copies of the base run: **trust** (edge trust on,
   ``memory.edge_fail_limit = experiment.lifelong_fail_limit``) and **frozen** (off: the
   paper's Edge Iteration alone); each is scored every ``every`` steps since the change,
   from 0 ("immediately after": the base graph in the changed house) on;
4. **retrain**: DGMem trained from scratch in the changed house for the full budget.

The episodes are paired across methods: the changed house's still-reachable pairs of one
episode seed (``dgmem episodes --changes``), and the same pairs, by index, in the unchanged
house for *before*; pairs a change cut apart are left out, never scored as failures. Beside
success and SPL every point records the *stale edges*: graph edges whose two nodes' true
positions (evaluation only) are farther apart in the changed house than before by more than
``STALE_M`` (or cut apart), i.e. edges through the shut door.

Every point is a row file ``<results>/lifelong/<row>/cells/<method>__s<seed>__<since>.json``
written when it finishes and never recomputed; the training runs resume from their
checkpoints (``train(total=True)``), so a killed experiment goes on where it stopped. All
stages share one learning-rate horizon (``learner.total_steps`` = budget + after), so the
continued runs keep learning at the rate the base run ended on.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dgmem.common.config import Config, SimChange, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.ops.config import FullConfig
from dgmem.services.learner.checkpoint import atomic_write

METHODS = ("trust", "frozen", "retrain")
Truth = tuple[float, float, float, float]
"""A node's true pose (x, y, z, yaw)."""
STALE_M = 1.0
"""An edge is stale when the change lengthens its nodes' geodesic by more than this (metres)."""


@dataclass(frozen=True)
class Row:
    """One change of one house."""

    name: str
    preset: str
    changes: tuple[tuple[str, str], ...]        # (kind, target): kinds without parameters

    def sim_changes(self, at_step: int) -> list[SimChange]:
        return [SimChange(at_step, kind, target, x=None, y=None, yaw_deg=None, width=None,
                          offset=None, size=None) for kind, target in self.changes]


ROWS = {
    # the bungalow's rooms 0-1-3-2 form a loop: with door 0 (rooms 0-1) shut, the way round
    # through rooms 2 and 3 remains
    "closed_door": Row("closed_door", "bungalow", (("close_door", "door:0"),)),
}


class Lifelong:
    """One row's runs, episode sets and points, for any seeds."""

    def __init__(self, cfg: FullConfig, row: Row, results: Path, runs: Path,
                 budget: int | None = None, log: Callable[[str], None] = print) -> None:
        """``budget``: the base run's steps (default ``experiment.navigate_steps``)."""
        x = cfg.experiment
        self.row, self.log = row, log
        self.budget = x.navigate_steps if budget is None else int(budget)
        self.after, self.every = x.lifelong_after_steps, x.lifelong_every
        self.episodes, self.fail_limit = x.lifelong_episodes, x.lifelong_fail_limit
        self.cfg = with_overrides(cfg, sim={"preset": row.preset, "scene_file": ""},
                                  learner={"total_steps": self.budget + self.after})
        self.out = results / "lifelong" / row.name
        self.runs = runs / "lifelong" / row.name
        (self.out / "cells").mkdir(parents=True, exist_ok=True)
        self.runs.mkdir(parents=True, exist_ok=True)

    # -- episode sets -----------------------------------------------------------------------
    def episode_sets(self) -> tuple[Path, Path]:
        """(before, after): the pairs of episode seed ``experiment.lifelong_episode_seed`` in
        the unchanged house, and those of them still joined in the changed one."""
        before, after = self.out / "episodes_before.json", self.out / "episodes_after.json"
        changes = self.out / "changes.toml"
        if not changes.exists():
            changes.write_text("".join(
                f'[[sim.changes]]\nat_step = 0\nkind = "{k}"\ntarget = "{t}"\n\n'
                for k, t in self.row.changes))
        seed = str(self.cfg.experiment.lifelong_episode_seed)
        base = [sys.executable, "-P", "-m", "dgmem.cli", "episodes", "--scene", self.row.preset,
                "--episodes", str(self.episodes), "--seed", seed]
        for out, extra in ((before, []), (after, ["--changes", str(changes)])):
            if not out.exists():            # what a user runs (in its own process)
                res = subprocess.run([*base, "--out", str(out), *extra], capture_output=True,
                                     text=True)
                if res.returncode:
                    raise InvalidInput(f"dgmem episodes failed for {out}: "
                                       f"{res.stderr.strip()[-300:]}")
        return before, after

    # -- training ---------------------------------------------------------------------------
    def _train(self, run: Path, total: int, cfg: FullConfig) -> None:
        from dgmem.ops.train import train
        have = _run_steps(run)
        if have >= total:
            return
        self.log(f"lifelong {self.row.name}: training {run.name} to {total} steps "
                 f"(has {have})")
        train(cfg, run, self.row.preset, total, log=lambda m: None, total=True)

    def _seeded(self, seed: int, **memory: Any) -> FullConfig:
        return with_overrides(self.cfg, train={"seed": seed}, memory=memory)

    def base(self, seed: int) -> Path:
        run = self.runs / f"base-s{seed}"
        self._train(run, self.budget, self._seeded(seed, edge_fail_limit=0))
        return run

    def continued(self, method: str, seed: int, since: int) -> Path:
        """The base run copied, then trained ``since`` steps in the changed house."""
        run = self.runs / f"{method}-s{seed}"
        if not run.exists():
            base = self.base(seed)
            shutil.copytree(base, run, ignore=shutil.ignore_patterns("*.lock", "heartbeat"))
        limit = self.fail_limit if method == "trust" else 0
        cfg = with_overrides(self._seeded(seed, edge_fail_limit=limit),
                             sim={"changes": self.row.sim_changes(self.budget)})
        self._train(run, self.budget + since, cfg)
        return run

    def retrained(self, seed: int) -> Path:
        run = self.runs / f"retrain-s{seed}"
        cfg = with_overrides(self._seeded(seed, edge_fail_limit=0),
                             sim={"changes": self.row.sim_changes(0)})
        self._train(run, self.budget, cfg)
        return run

    # -- points -----------------------------------------------------------------------------
    def cell(self, method: str, seed: int, since: int) -> Path:
        return self.out / "cells" / f"{method}__s{seed}__{since}.json"

    def points(self, seed: int) -> list[tuple[str, int]]:
        """(method, steps since the change) of one seed, in the order they are computed."""
        out = [("before", 0)]
        for since in range(0, self.after + 1, self.every):
            out += [("trust", since), ("frozen", since)]
        return out + [("retrain", self.budget)]

    def run_seed(self, seed: int) -> int:
        """Every point of one seed not yet written; returns how many it computed."""
        before, after = self.episode_sets()
        changes = self.row.sim_changes(0)
        done = 0
        for method, since in self.points(seed):
            cell = self.cell(method, seed, since)
            if cell.exists():
                continue
            if method == "before":
                run, eps, ch = self.base(seed), before, []
            elif method == "retrain":
                run, eps, ch = self.retrained(seed), after, changes
            else:
                run, eps, ch = self.continued(method, seed, since), after, changes
            row = self._score(run, eps, ch, seed, from_base=method != "retrain")
            row.update(row=self.row.name, preset=self.row.preset, method=method, seed=seed,
                       since_change=since, env_steps=_run_steps(run))
            atomic_write(cell, (json.dumps(row, indent=1) + "\n").encode())
            self.log(f"lifelong {self.row.name} {method} s{seed} +{since}: success "
                     f"{row['success']:.3f} SPL {row['spl']:.3f} stale edges "
                     f"{row['stale_edges']} of {row['edges']}")
            done += 1
        return done

    def _score(self, run: Path, episodes: Path, changes: Sequence[SimChange], seed: int,
               from_base: bool = True) -> dict[str, Any]:
        """Success and SPL on ``episodes``, and the graph's edges against the base run's at
        the change: the stale ones still there, and the survival of the others (what
        neither the change nor a mistake should remove; pruning removes some in every
        method). A run not grown from the base run (``from_base`` False: retrained) has
        other node ids: only its own stale edges are counted."""
        from dgmem.evaluation.evaluate import evaluate
        r = evaluate(run, episodes_file=episodes, changes=changes)
        edges, truth = graph_edges(run)
        stale = stale_of(edges, truth, self.cfg, self.row.sim_changes(0))
        out: dict[str, Any] = {k: r[k] for k in ("success", "spl", "episodes", "success_ci95")
                               if k in r}
        out |= {"edges": len(edges), "stale_edges": len(stale), "nodes": r["nodes"]}
        if not from_base:
            return out
        base_edges, base_truth = graph_edges(self.runs / f"base-s{seed}")
        base_stale = stale_of(base_edges, base_truth, self.cfg, self.row.sim_changes(0))
        kept = base_edges - base_stale
        return out | {"base_stale_edges": len(base_stale),
                      "base_stale_left": len(base_stale & edges),
                      "base_other_edges": len(kept), "base_other_left": len(kept & edges)}


def _run_steps(run: Path) -> int:
    """The env steps of a run's last finished training (its summary; 0: none yet). A stage
    killed part-way resumes from its checkpoint (``train(total=True)``)."""
    try:
        return int(json.loads((run / "summary.json").read_text())["env_steps"])
    except (OSError, ValueError, KeyError):
        return 0


def graph_edges(run: Path) -> tuple[set[tuple[int, int]], dict[int, Truth]]:
    """The run's edges and its nodes' true poses (evaluation only)."""
    from dgmem.evaluation.evaluate import load_run
    _, _, mem, _ = load_run(run)
    try:
        return set(mem.graph.edges), mem.nodes_truth()
    finally:
        mem.close()


def stale_of(edges: set[tuple[int, int]], truth: dict[int, Truth], cfg: Config,
             changes: Sequence[SimChange]) -> set[tuple[int, int]]:
    """The stale ones of ``edges``: the changes lengthen the geodesic between the two nodes'
    true positions by more than :data:`STALE_M`, or cut them apart (ground truth)."""
    from dgmem.services.actor.sim.changes import check_changes
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.world import make_robot
    s = with_overrides(cfg, sim={"changes": []}).sim
    robot = make_robot(s)
    try:
        gts = [GroundTruth(robot.scene, s.occupancy_res, s.robot_radius, s.robot_height)]
        check_changes(robot, changes)
        gts.append(GroundTruth(robot.scene, s.occupancy_res, s.robot_radius, s.robot_height))
    finally:
        robot.close()
    out = set()
    for a, b in edges:
        if a not in truth or b not in truth:
            continue
        pa, pb = (truth[a][0], truth[a][1]), (truth[b][0], truth[b][1])
        d0, d1 = (gt.geodesic(pa, pb) for gt in gts)
        if math.isfinite(d0) and (not math.isfinite(d1) or d1 > d0 + STALE_M):
            out.add((a, b))
    return out


def summarize(results: Path, row: str) -> list[dict[str, Any]]:
    """Every point of a row, as the mean over seeds per (method, since): success, SPL, stale
    edges, with the seeds counted."""
    cells = sorted((results / "lifelong" / row / "cells").glob("*.json"))
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for f in cells:
        r = json.loads(f.read_text())
        groups.setdefault((r["method"], int(r["since_change"])), []).append(r)
    out = []
    order = {m: k for k, m in enumerate(("before", *METHODS))}
    for (method, since), rs in sorted(groups.items(),
                                      key=lambda kv: (order.get(kv[0][0], 99), kv[0][1])):
        out.append({"method": method, "since_change": since, "seeds": len(rs),
                    "success": float(np.mean([r["success"] for r in rs])),
                    "spl": float(np.mean([r["spl"] for r in rs])),
                    "stale_edges": float(np.mean([r["stale_edges"] for r in rs])),
                    "edges": float(np.mean([r["edges"] for r in rs])),
                    "stale_removed": _share(rs, "base_stale_left", "base_stale_edges"),
                    "others_kept": 1.0 - _share(rs, "base_other_left", "base_other_edges")})
    return out


def _share(rows: list[dict[str, Any]], left: str, of: str) -> float:
    """1 - (the pooled share of ``of`` still there): what was removed; nan when none."""
    total = sum(int(r.get(of, 0)) for r in rows)
    return 1.0 - sum(int(r.get(left, 0)) for r in rows) / total if total else float("nan")


def render(results: Path, row: str) -> str:
    """The row's table (markdown), written to ``results.md`` beside its cells."""
    lines = [f"# Lifelong: {row} ({ROWS[row].preset})", "",
             "Stale edges: the graph's edges the change made wrong (ground truth); removed: "
             "the share of the base graph's stale edges gone; kept: the share of its other "
             "edges still there (pooled over seeds).", "",
             "| method | steps since the change | seeds | success | SPL | stale edges | "
             "edges | stale removed | others kept |", "|---|---|---|---|---|---|---|---|---|"]
    for p in summarize(results, row):
        lines.append(f"| {p['method']} | {p['since_change']} | {p['seeds']} | "
                     f"{p['success']:.3f} | {p['spl']:.3f} | {p['stale_edges']:.1f} | "
                     f"{p['edges']:.0f} | {p['stale_removed']:.2f} | {p['others_kept']:.2f} |")
    text = "\n".join(lines) + "\n"
    (results / "lifelong" / row / "results.md").write_text(text)
    return text
