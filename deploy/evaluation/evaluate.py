"""``dgmem eval``: ImageNav episodes in a trained run's house, scored with the field's metrics.

Episodes are fixed by the seed: start and goal poses are sampled from the navigable space
(ground truth) so that their geodesic distance falls in the configured ranges
(``eval.distance_bins``, cycled); the goal is the camera image at the goal pose. The
hierarchical navigator (paper §III-E) drives the robot from the start using only images: the
trained policy, the run's graph and the frozen encoder. Success, SPL and DTS follow
``dgmem.navigation.metrics``.

Oracles (``navigation/oracle.py``) replace the navigator's localization, its local policy or
both by ground truth on the same episodes, and every failed episode gets a cause, so that the
JSON says where the navigation loses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from dgmem.common.config import Config, SimChange, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.models.policy import PolicyNet, policy_for
from dgmem.models.weights import apply_weights, read_metadata
from dgmem.navigation.episodes import draw_episodes
from dgmem.navigation.metrics import EpisodeResult, intervals, summarize
from dgmem.navigation.navigator import Navigator
from dgmem.ops.config import load_full_config
from dgmem.services.memory.dgmem import DGMem


class RunDirError(InvalidInput):
    """A run directory that lacks what evaluation needs."""


@dataclass
class DGMemView:
    """:class:`dgmem.common.graphview.GraphView` over an in-process DGMem."""

    mem: DGMem

    def node_features(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.mem.graph
        ids = np.arange(g.n, dtype=np.int64)
        return ids, np.asarray(g.features[:g.n], np.float32)

    def path(self, a: int, b: int, radius: float = 0.0, min_cos: float = 1.0, hops: int = 2
             ) -> list[int] | None:
        return self.mem.plan(a, b, radius, min_cos, hops)

    def node_poses(self) -> np.ndarray:
        g = self.mem.graph
        return np.asarray(g.poses[:g.n], np.float64)

    def view_frames(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.mem.graph
        feats = [np.asarray(g.features[:g.n], np.float32)]
        poses = [np.asarray(g.poses[:g.n], np.float64)]
        for e in g.edges.values():
            if e.traj is not None:
                feats.append(np.asarray(e.traj.features, np.float32))
                poses.append(np.asarray(e.traj.poses, np.float64))
        f = np.concatenate(feats)
        f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
        return f, np.concatenate(poses)

    def edge_waypoints(self, a: int, b: int) -> np.ndarray | None:
        e = self.mem.graph.edge(a, b)
        if e is None or e.traj is None:
            return None
        xy = np.asarray(e.traj.poses[:, :2], np.float64)
        return xy if e.traj.src == a else xy[::-1]


def load_run(run_dir: Path, overrides: list[str] | tuple[str, ...] = ()
             ) -> tuple[Config, str, DGMem, PolicyNet]:
    """The run's config, scene, graph (read into memory) and policy; one clear error if not."""
    if not run_dir.is_dir():
        raise RunDirError(f"run directory not found: {run_dir}")
    for name in ("config.toml", "graph.db", "policy.safetensors"):
        if not (run_dir / name).is_file():
            raise RunDirError(f"run directory {run_dir} has no {name} (train it first: "
                              f"dgmem train --run-dir {run_dir} ...)")
    cfg = load_full_config(run_dir / "config.toml", overrides)
    from dgmem.common.runs import run_scene
    from dgmem.services.memory.runs import open_memory
    scene = run_scene(cfg, run_dir)
    blob = (run_dir / "policy.safetensors").read_bytes()
    md = read_metadata(blob)
    try:       # the robot's action count, as the learner recorded it with the weights
        n_actions = int(md["n_actions"])
    except (KeyError, ValueError):
        raise RunDirError("policy.safetensors metadata has no integer n_actions") from None
    mem = open_memory(cfg, run_dir, scene=scene, n_actions=n_actions)
    encoder = mem.encoder
    if mem.graph.n == 0:
        mem.close()
        raise RunDirError(f"the graph in {run_dir / 'graph.db'} has no nodes")
    lc = cfg.learner
    policy = policy_for(lc, encoder.dim, n_actions)
    try:
        apply_weights(blob, policy)
    except InvalidInput:
        mem.close()
        raise
    return cfg, scene, mem, policy


def evaluate(run_dir: Path, episodes: int | None = None, scene: str | None = None,
             seed: int = 0, overrides: list[str] | tuple[str, ...] = (),
             goal_image: np.ndarray | None = None,
             oracles: frozenset[str] = frozenset(),
             episodes_file: Path | None = None,
             progress: Callable[[int, int], None] | None = None,
             changes: Sequence[SimChange] = ()) -> dict[str, object]:
    """ImageNav episodes of a run; ``oracles`` (``dgmem.navigation.oracle.ORACLES``) replace the
    navigator's localization and/or its local policy by ground truth on the same episodes.

    Every failed episode gets a cause (``eval_oracle.failure_cause``) and the first few are
    drawn into ``run_dir/plots/``. ``episodes_file``: an episode-set file
    (``dgmem.navigation.episodes``) instead of episodes drawn from ``seed``; ``episodes`` then takes
    its first so many. ``changes``: ``[[sim.changes]]`` applied, in order, to the house before
    the first episode (the changed house's reachable floor and expert follow)."""
    from dgmem.navigation.oracle import ORACLES
    oracles = frozenset(oracles)
    if oracles - ORACLES:
        raise InvalidInput(f"unknown oracle {', '.join(sorted(oracles - ORACLES))}: expected "
                           f"{', '.join(sorted(ORACLES))}")
    cfg, run_scene, mem, policy = load_run(run_dir, overrides)
    try:
        scene = scene or run_scene
        if scene == "gridworld":
            raise InvalidInput("GridWorld runs are evaluated by `dgmem gridworld`")
        from dgmem.services.actor.sim.world import make_robot
        sim = with_overrides(cfg, sim={"preset": scene} if not scene.endswith(
            (".urdf", ".obj", ".sdf")) else {"scene_file": scene}).sim
        robot = make_robot(sim, seed=seed)
        try:
            if changes:
                from dgmem.services.actor.sim.changes import check_changes
                check_changes(robot, changes)       # all applied, the robot at its start
            if goal_image is not None and goal_image.shape != (sim.height, sim.width, 3):
                raise InvalidInput(f"goal image is {goal_image.shape[1]}x{goal_image.shape[0]}, "
                                   f"the camera is {sim.width}x{sim.height}")
            fixed = None
            if episodes_file is not None:
                from dgmem.navigation.episodes import load_episode_set
                from dgmem.services.actor.sim.groundtruth import GroundTruth
                gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius,
                                 sim.robot_height)
                header, fixed = load_episode_set(episodes_file, gt, scene, changes)
                seed = int(header.get("seed", seed))
                fixed = fixed[:episodes] if episodes else fixed
            out = _run_episodes(cfg, sim, mem, policy, robot, episodes, seed, goal_image,
                                oracles, run_dir, fixed, progress=progress)
            if episodes_file is not None:
                out["episodes_file"] = str(episodes_file)
            if changes:
                out["house_changes"] = len(changes)
        finally:
            robot.close()
    finally:
        mem.close()
    out.update({"scene": scene, "seed": seed, "nodes": mem.graph.n})
    return out


def _run_episodes(cfg: Config, sim, mem: DGMem, policy: PolicyNet, robot, episodes: int | None,
                  seed: int, goal_image: np.ndarray | None, oracles: frozenset[str],
                  run_dir: Path, fixed: list | None = None, plots: bool = True,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    from dgmem.evaluation.plots import plot_failures
    from dgmem.navigation.oracle import (
        CAUSES,
        LOC_TOL_M,
        EpisodeTrace,
        ExpertDriver,
        NodeTruth,
        OracleNavigator,
        failure_cause,
        node_positions,
    )
    from dgmem.services.actor.sim.expert import Expert
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
    ec = cfg.eval
    n = episodes or ec.episodes
    eps = fixed if fixed is not None else \
        draw_episodes(gt, n, list(ec.distance_bins), np.random.default_rng(seed),
                  lambda x, y: not robot.collides(x, y))
    # where the actors started: the frame of the pose estimates (for graphs without truth)
    start = robot.scene.spawn or (*gt.open_point(), 0.0)
    g = mem.graph
    positions, source, recorded = node_positions(
        getattr(mem, "nodes_truth", dict)(), np.asarray(g.poses[:g.n]), start)
    truth = NodeTruth(gt, positions)
    view = DGMemView(mem)
    nav = OracleNavigator(view, policy, ec, truth, arrive_rad=math.radians(sim.turn_deg) / 2,
                          turn_deg=sim.turn_deg, origin=start) \
        if "localize" in oracles \
        else Navigator(view, policy, ec, turn_deg=sim.turn_deg)
    driver = ExpertDriver(Expert.from_ground_truth(gt, sim.move_step, sim.turn_deg),
                          positions) if "policy" in oracles else None
    enc = mem.encoder
    results, details = [], []
    for k, (s0, goal, d) in enumerate(eps):
        gimg = goal_image if goal_image is not None else robot.render_at(*goal)
        obs = robot.place(*s0)
        if isinstance(nav, OracleNavigator):
            nav.true_goal = goal
        nav.reset(enc.encode([gimg])[0])
        if driver is not None:
            driver.reset(goal)
        dg = truth.distances(*goal[:2])
        goal_err = float(dg[nav.state.goal_node] - dg.min()) if np.isfinite(dg).any() \
            else math.inf
        trace = EpisodeTrace(False, False, goal_err, expert=driver is not None)
        xy = [(robot.x, robot.y)]
        path, steps, stopped = 0.0, 0, False
        while steps < ec.max_steps:
            pose = (robot.x, robot.y, robot.yaw)
            if isinstance(nav, OracleNavigator):
                nav.pose = pose
            odom = (obs.pose.x, obs.pose.y, obs.pose.yaw)
            a = nav.step(enc.encode([obs.image])[0], odom, obs.collided)
            st = nav.state
            dn = truth.distances(robot.x, robot.y)
            trace.loc_ok.append(bool(np.isfinite(dn).any()
                                     and dn[st.current] - dn.min() <= LOC_TOL_M))
            trace.no_plan.append(st.subgoal < 0 and not st.last_leg)
            if a is None:
                stopped = True
                break
            if driver is not None:
                a = driver.action(pose, st.subgoal, a)
            obs = robot.act(a).observation
            path += math.dist(pose[:2], (robot.x, robot.y))
            steps += 1
            trace.dist_to_goal.append(gt.geodesic((robot.x, robot.y), goal[:2]))
            xy.append((robot.x, robot.y))
        final = gt.geodesic((robot.x, robot.y), goal[:2])
        r = EpisodeResult(d, path, final, steps, stopped, ec.success_distance)
        results.append(r)
        trace.success, trace.stopped = r.success, stopped
        details.append({
            "episode": k, "start": [round(v, 3) for v in s0], "goal": [round(v, 3) for v in goal],
            "shortest": round(d, 3), "success": r.success, "spl": round(r.spl, 3),
            "dts": round(final, 3), "steps": steps, "stopped": stopped,
            "cause": failure_cause(trace), "goal_node": nav.state.goal_node,
            "goal_node_error": round(goal_err, 3),
            "localized_frac": round(float(np.mean(trace.loc_ok)) if trace.loc_ok else 0.0, 3),
            "replans": nav.state.replans,
            **({"hold_steps": driver.hold_steps, "unreachable_steps": driver.unreachable_steps}
               if driver is not None else {}),
            "path_xy": [(round(x, 3), round(y, 3)) for x, y in xy]})
        if progress is not None:                 # (episodes done, episodes): a progress bar
            progress(k + 1, len(eps))
    summary: dict[str, object] = dict(summarize(results))
    summary.update(intervals(results))
    causes = {c: sum(e["cause"] == c for e in details) for c in CAUSES}
    tag = "+".join(sorted(oracles)) or "none"
    plot_error: str | None = None
    plot = None
    try:
        if plots:
            plot = plot_failures(gt, positions, details,
                                 run_dir / "plots" / f"eval_failures_{tag}.png")
    except OSError as exc:               # a read-only run directory still gets its figures
        plot, plot_error = None, str(exc)
    note = {"node_truth": "the simulator's true pose of each node, recorded at admission",
            "estimate": "no node truth in this graph: stored pose estimates through the start "
                        "pose (exact only at odometry noise 0)",
            "mixed": "node truth where recorded, else pose estimates through the start pose"}
    summary.update({
        "oracles": sorted(oracles),
        "node_positions": {"source": source, "nodes_with_truth": recorded,
                           "note": note[source]},
        "by_range": _by_range(results, list(ec.distance_bins)),
        "failures": causes,
        "failure_plot": str(plot) if plot else plot_error,
        "per_episode": [{k: v for k, v in e.items() if k != "path_xy"} for e in details]})
    return summary


def _by_range(results: list[EpisodeResult], bins: list[float]) -> dict[str, dict[str, object]]:
    out = {}
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = [r for r in results if lo <= r.shortest < hi]
        if sel:
            s = summarize(sel)
            out[f"{lo:g}-{hi:g}m"] = {**{k: round(float(v), 3) for k, v in s.items()},
                                      "success_ci95": intervals(sel)["success_ci95"]}
    return out


def read_goal_image(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidInput(f"goal image {path} is missing or not an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
