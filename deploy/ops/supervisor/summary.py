"""What a finished ``dgmem up`` leaves: ``DIR/summary.json`` (also the CLI's last line) and the
PNG plots in ``DIR/plots/``. Counts come from the run's own files where they exist (the graph
in ``graph.db``, the actors' coverage grids), else from the last metrics."""

from __future__ import annotations

import json
import logging
import sqlite3
from pathlib import Path

import numpy as np

from dgmem.common.config import Config
from dgmem.ops.config import load_full_config
from dgmem.ops.supervisor.progress import Progress

log = logging.getLogger("dgmem.up")


def steady_steps_per_s(history: list[dict[str, float]]) -> float | None:
    """Env steps/s between the first and last sample with steps (start-up excluded)."""
    moving = [h for h in history if h["steps"] > 0]
    if len(moving) >= 2 and moving[-1]["t"] > moving[0]["t"]:
        return round((moving[-1]["steps"] - moving[0]["steps"]) /
                     (moving[-1]["t"] - moving[0]["t"]), 1)
    return None


def write_outputs(run_dir: Path, progress: Progress, restarts: int,
                  wall: float, stops: dict[str, int] | None = None) -> dict[str, object]:
    """Write ``summary.json`` and the plots; return the summary. ``stops``: the missed stop
    deadlines (``stop_kills``, ``stop_overruns``). Plots are a convenience: a failure there is
    logged and never costs the summary."""
    summary = summarize(run_dir, progress, restarts, wall)
    summary.update(stops or {"stop_kills": 0, "stop_overruns": 0})
    steady = steady_steps_per_s(progress.history)
    if steady is not None:
        summary["steady_steps_per_s"] = steady
    from dgmem.services.actor.house_changes import house_change_events
    changes = house_change_events(run_dir)      # each actor's own state file
    if changes:
        summary["house_changes"] = changes
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    try:
        from dgmem.tools.plots import write_plots
        write_plots(run_dir, progress.history)
    except Exception as exc:
        log.warning("plots not written: %s", exc)
    return summary


def summarize(run_dir: Path, progress: Progress, restarts: int, wall: float) -> dict[str, object]:
    """The summary's fields (without the steady rate)."""
    steps = progress.env_steps()
    try:
        coverage = _coverage(run_dir, progress)
    except Exception as exc:
        log.warning("coverage not computed: %s", exc)
        coverage = progress.get("actor", "coverage")
    nodes = edges = 0
    if (run_dir / "graph.db").exists():
        con = sqlite3.connect(run_dir / "graph.db")
        try:
            nodes = con.execute("SELECT COUNT(*) FROM nodes").fetchone()[0]
            edges = con.execute("SELECT COUNT(*) FROM edges").fetchone()[0]
        except sqlite3.Error:
            nodes = int(progress.get("memory", "nodes"))
            edges = int(progress.get("memory", "edges"))
        finally:
            con.close()
    return {"env_steps": steps, "steps_per_s": round(steps / max(1e-9, wall), 1),
            "nodes": int(nodes), "edges": int(edges), "coverage": round(coverage, 4),
            "policy_version": int(progress.get("learner", "version")),
            "success_rate": round(progress.get("memory", "success_rate"), 3),
            "restarts": restarts, "wall_s": round(wall, 1),
            "metrics_refused": dict(progress.refused),
            "weights_applied": int(progress.total("actor", "weights_applied")),
            "bad_messages": int(progress.total("memory", "bad_messages")),
            "observations": int(progress.total("memory", "observations")),
            # steps the learner dropped as acted by a policy older than learner.max_policy_lag
            "dropped_stale": int(progress.get("learner", "dropped_stale")),
            "dropped_stale_fraction": round(progress.get("learner", "dropped_stale")
                                            / max(1.0, progress.get("learner", "env_steps")), 4),
            "run_dir": str(run_dir)}


def _coverage(run_dir: Path, progress: Progress) -> float:
    """Union of the actors' visited cells (their coverage/*.npy), else the best actor's."""
    files = sorted((run_dir / "coverage").glob("*.npy"))
    if not files:
        return progress.get("actor", "coverage")
    from dgmem.services.actor.sim.groundtruth import Coverage, GroundTruth  # metrics only
    from dgmem.services.actor.sim.scene import open_scene
    cfg_sim = _load_run_cfg(run_dir).sim
    scene = open_scene(cfg_sim.preset, cfg_sim.seed, cfg_sim.scene_file, cfg_sim.renderer)
    try:
        cov = Coverage(GroundTruth(scene, cfg_sim.occupancy_res, cfg_sim.robot_radius,
                                   cfg_sim.robot_height), cfg_sim.coverage_cell)
    finally:
        scene.close()
    union = np.zeros_like(cov.visited)
    for f in files:
        v = np.load(f)
        if v.shape == union.shape:
            union |= v
    return float((union & cov.reachable).sum()) / max(1, cov.total)


def _load_run_cfg(run_dir: Path) -> Config:
    return load_full_config(run_dir / "config.toml")
