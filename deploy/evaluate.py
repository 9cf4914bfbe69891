"""``dgmem eval``: ImageNav episodes in a trained run's house, scored with the field's metrics.

Episodes are fixed by the seed: start and goal poses are sampled from the navigable space
(ground truth) so that their geodesic distance falls in the configured ranges
(``eval.distance_bins``, cycled); the goal is the camera image at the goal pose. The
hierarchical navigator (paper §III-E) drives the robot from the start using only images: the
trained policy, the run's graph and the frozen encoder. Success, SPL and DTS follow
``services.learner.metrics``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from common.config import Config, load_config, with_overrides
from common.errors import InvalidInput
from services.learner.metrics import EpisodeResult, summarize
from services.learner.navigator import Navigator
from services.learner.policy import PolicyNet
from services.learner.weights import apply_weights, read_metadata
from services.memory.dgmem import DGMem


class RunDirError(InvalidInput):
    """A run directory that lacks what evaluation needs."""


@dataclass
class DGMemView:
    """:class:`common.graphview.GraphView` over an in-process DGMem."""

    mem: DGMem

    def node_features(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.mem.graph
        ids = np.arange(g.n, dtype=np.int64)
        return ids, np.asarray(g.features[:g.n], np.float32)

    def path(self, a: int, b: int, radius: float = 0.0, min_cos: float = 1.0, hops: int = 2
             ) -> list[int] | None:
        return self.mem.plan(a, b, radius, min_cos, hops)


def load_run(run_dir: Path, overrides: list[str] | tuple[str, ...] = ()
             ) -> tuple[Config, str, DGMem, PolicyNet]:
    """The run's config, scene, graph (read into memory) and policy; one clear error if not."""
    if not run_dir.is_dir():
        raise RunDirError(f"run directory not found: {run_dir}")
    for name in ("config.toml", "graph.db", "policy.safetensors"):
        if not (run_dir / name).is_file():
            raise RunDirError(f"run directory {run_dir} has no {name} (train it first: "
                              f"dgmem train --run-dir {run_dir} ...)")
    cfg = load_config(run_dir / "config.toml", overrides)
    scene = (run_dir / "scene.txt").read_text().strip() if (run_dir / "scene.txt").exists() \
        else cfg.sim.preset
    from deploy.train import memory_config
    from services.memory.encoders import make_encoder
    from services.memory.scorers import make_scorer
    from services.memory.store import SqliteStore
    mc = memory_config(cfg, scene)
    encoder = make_encoder(mc)
    store = SqliteStore(run_dir / "graph.db", encoder.name, encoder.dim, mc.commit_interval_s)
    mem = DGMem(mc, encoder, make_scorer(mc), store, n_actions=4 if scene == "gridworld" else 3)
    if mem.graph.n == 0:
        mem.close()
        raise RunDirError(f"the graph in {run_dir / 'graph.db'} has no nodes")
    blob = (run_dir / "policy.safetensors").read_bytes()
    md = read_metadata(blob)
    try:
        n_actions = int(md.get("n_actions", 3))
    except ValueError:
        raise RunDirError("policy.safetensors metadata n_actions is not an integer") from None
    lc = cfg.learner
    policy = PolicyNet(encoder.dim, n_actions, lc.fc_sizes, lc.gru_size)
    try:
        apply_weights(blob, policy)
    except InvalidInput:
        mem.close()
        raise
    return cfg, scene, mem, policy


def _episodes(gt, n: int, bins: list[float], rng: np.random.Generator
              ) -> list[tuple[tuple[float, float, float], tuple[float, float, float], float]]:
    """(start, goal, geodesic) triples, cycling through the distance ranges."""
    ranges = list(zip(bins[:-1], bins[1:]))
    out = []
    tries = 0
    while len(out) < n:
        lo, hi = ranges[len(out) % len(ranges)]
        s = gt.sample_pose(rng)
        g = gt.sample_pose(rng)
        d = gt.geodesic(s[:2], g[:2])
        tries += 1
        if lo <= d < hi or tries > 200 * n:
            if math.isfinite(d) and d > 0:
                out.append((s, g, d))
    return out


def evaluate(run_dir: Path, episodes: int | None = None, scene: str | None = None,
             seed: int = 0, overrides: list[str] | tuple[str, ...] = (),
             goal_image: np.ndarray | None = None) -> dict[str, object]:
    cfg, run_scene, mem, policy = load_run(run_dir, overrides)
    try:
        scene = scene or run_scene
        if scene == "gridworld":
            raise InvalidInput("GridWorld runs are evaluated by `dgmem gridworld`")
        from services.actor.sim.groundtruth import GroundTruth
        from services.actor.sim.world import make_robot
        sim = with_overrides(cfg, sim={"preset": scene} if not scene.endswith(
            (".urdf", ".obj", ".sdf")) else {"scene_file": scene}).sim
        robot = make_robot(sim, seed=seed)
        try:
            if goal_image is not None and goal_image.shape != (sim.height, sim.width, 3):
                raise InvalidInput(f"goal image is {goal_image.shape[1]}x{goal_image.shape[0]}, "
                                   f"the camera is {sim.width}x{sim.height}")
            gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
            ec = cfg.eval
            n = episodes or ec.episodes
            eps = _episodes(gt, n, list(ec.distance_bins), np.random.default_rng(seed))
            nav = Navigator(DGMemView(mem), policy, ec)
            enc = mem.encoder
            results = []
            for start, goal, d in eps:
                gimg = goal_image if goal_image is not None else robot.render_at(*goal)
                obs = robot.place(*start)
                nav.reset(enc.encode([gimg])[0])
                path, steps, stopped = 0.0, 0, False
                while steps < ec.max_steps:
                    a = nav.step(enc.encode([obs.image])[0])
                    if a is None:
                        stopped = True
                        break
                    x, y = robot.x, robot.y
                    obs = robot.act(a).observation
                    path += math.dist((x, y), (robot.x, robot.y))
                    steps += 1
                final = gt.geodesic((robot.x, robot.y), goal[:2])
                results.append(EpisodeResult(d, path, final, steps, stopped,
                                             ec.success_distance))
        finally:
            robot.close()
    finally:
        mem.close()
    summary = summarize(results)
    summary.update({"scene": scene, "seed": seed, "nodes": mem.graph.n,
                    "by_range": _by_range(results, list(cfg.eval.distance_bins))})
    return summary


def _by_range(results: list[EpisodeResult], bins: list[float]) -> dict[str, dict[str, float]]:
    out = {}
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = [r for r in results if lo <= r.shortest < hi]
        if sel:
            s = summarize(sel)
            out[f"{lo:g}-{hi:g}m"] = {k: round(float(v), 3) for k, v in s.items()}
    return out


def read_goal_image(path: str) -> np.ndarray:
    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidInput(f"goal image {path} is missing or not an image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
