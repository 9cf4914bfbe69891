"""``dgmem bench encoder``: place-recognition recall@1 and images/s of each visual encoder.

Protocol (per preset): ``n_db`` database views at poses drawn uniformly from the reachable
floor (ground truth; benchmarks may use it) and ``n_query`` query views, each at a database
pose perturbed by up to ``QUERY_SHIFT`` metres and ``QUERY_TURN`` degrees. A query is
recalled when its most cosine-similar database view lies within ``MATCH_DIST`` metres and
``MATCH_TURN`` degrees of it (recall@1). Beside recall, the bench reports how the paper's
d_s threshold (cos > -d_s means "the same view", §III-B) separates a query from its source
view (should pass) and from an unrelated view more than 2 m or 90 degrees away (should
not): the admission rule relies on both.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from dgmem.common.config import Config, with_overrides
from dgmem.models.encoders import OFFLINE, Encoder, ResNet18Encoder
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.world import make_robot

QUERY_SHIFT = 0.5      # metres
QUERY_TURN = 20.0      # degrees
MATCH_DIST = 1.0       # metres
MATCH_TURN = 30.0      # degrees
MIN_IMAGES_PER_S = 200.0  # an encoder slower than this cannot keep up with live actors


def _angle(a: np.ndarray, b: np.ndarray | float) -> np.ndarray:
    """|a - b| wrapped to [0, pi]."""
    return np.abs(np.arctan2(np.sin(a - b), np.cos(a - b)))


def _park_body(robot: object) -> None:
    """Move the robot's collision cylinder out of sight: pybullet's TinyRenderer draws a
    collision-only body, and ``collides`` probes leave it wherever they probed last."""
    robot.client.resetBasePositionAndOrientation(  # type: ignore[attr-defined]
        robot.body, [0.0, 0.0, -50.0], [0, 0, 0, 1])  # type: ignore[attr-defined]


def _views(cfg: Config, preset: str, n_db: int, n_query: int, seed: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(db images, db poses, query images, query poses, index of each query's source view)."""
    c = with_overrides(cfg, sim={"preset": preset, "scene_file": ""})
    robot = make_robot(c.sim, seed=seed)
    try:
        gt = GroundTruth(robot.scene, c.sim.occupancy_res, c.sim.robot_radius,
                         c.sim.robot_height)
        rng = np.random.default_rng(seed)
        db_pose = np.array([gt.sample_pose(rng) for _ in range(n_db)])
        _park_body(robot)
        db_img = np.stack([robot.render_at(*q) for q in db_pose])
        q_pose: list[tuple[float, float, float]] = []
        q_src: list[int] = []
        while len(q_pose) < n_query:
            k = int(rng.integers(n_db))
            r, th = QUERY_SHIFT * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
            x, y = db_pose[k, 0] + r * math.cos(th), db_pose[k, 1] + r * math.sin(th)
            if not gt.is_reachable(x, y) or robot.collides(x, y):
                continue
            yaw = db_pose[k, 2] + math.radians(rng.uniform(-QUERY_TURN, QUERY_TURN))
            q_pose.append((x, y, yaw))
            q_src.append(k)
        _park_body(robot)
        q_img = np.stack([robot.render_at(*q) for q in q_pose])
        return db_img, db_pose, q_img, np.array(q_pose), np.array(q_src)
    finally:
        robot.close()


def evaluate(enc: Encoder, views: tuple, d_s: float, seed: int) -> dict[str, float]:
    """recall@1, threshold separation and images/s of one encoder on one preset's views."""
    db_img, db_pose, q_img, q_pose, q_src = views
    t0 = time.perf_counter()
    fd = enc.encode(list(db_img))
    fq = enc.encode(list(q_img))
    dt = time.perf_counter() - t0
    cos = fq @ fd.T
    top = np.argmax(cos, axis=1)
    dist = np.hypot(db_pose[top, 0] - q_pose[:, 0], db_pose[top, 1] - q_pose[:, 1])
    turn = np.degrees(_angle(db_pose[top, 2], q_pose[:, 2]))
    hit = (dist <= MATCH_DIST) & (turn <= MATCH_TURN)
    rng = np.random.default_rng(seed)
    same, other = [], []
    for qi in range(len(q_pose)):
        same.append(cos[qi, q_src[qi]])
        d = np.hypot(db_pose[:, 0] - q_pose[qi, 0], db_pose[:, 1] - q_pose[qi, 1])
        far = np.nonzero((d > 2.0) | (np.degrees(_angle(db_pose[:, 2], q_pose[qi, 2])) > 90))[0]
        if len(far):
            other.append(cos[qi, int(rng.choice(far))])
    thr = -d_s
    return {"recall_at_1": float(hit.mean()),
            "same_view_pass": float(np.mean(np.array(same) > thr)),
            "other_view_pass": float(np.mean(np.array(other) > thr)),
            "images_per_s": (len(db_img) + len(q_img)) / dt}


def candidates(cfg: Config, names: list[str] | None) -> dict[str, Encoder]:
    """The offline encoders (or ``names``), plus real ResNet18 when weights are configured."""
    names = list(OFFLINE) if names is None else names
    out: dict[str, Encoder] = {n: OFFLINE[n]() for n in names if n in OFFLINE}
    if cfg.memory.encoder_weights and (names is None or "resnet18" in names):
        out["resnet18"] = ResNet18Encoder(cfg.memory.encoder_weights)
    return out


def run(cfg: Config, presets: list[str], n_db: int, n_query: int,
        names: list[str] | None = None, seed: int = 0,
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """``progress(done, total)``: called after each encoder, never inside a timed loop."""
    encs = candidates(cfg, names)
    views = {p: _views(cfg, p, n_db, n_query, seed) for p in presets}
    results: dict[str, dict[str, Any]] = {}
    for name, enc in encs.items():
        per = {p: evaluate(enc, v, cfg.memory.d_s, seed) for p, v in views.items()}
        mean = {k: round(float(np.mean([r[k] for r in per.values()])), 3)
                for k in ("recall_at_1", "same_view_pass", "other_view_pass", "images_per_s")}
        results[name] = {**mean, "dim": enc.dim,
                         "by_preset": {p: {k: round(v, 3) for k, v in r.items()}
                                       for p, r in per.items()}}
        if progress is not None:
            progress(len(results), len(encs))
    fast = {n: r for n, r in results.items() if r["images_per_s"] >= MIN_IMAGES_PER_S
            and n != "resnet18"}
    pool = fast or results
    winner = max(pool, key=lambda n: (pool[n]["recall_at_1"], pool[n]["images_per_s"]))
    return {"bench": "encoder", "presets": presets, "n_db": n_db, "n_query": n_query,
            "protocol": {"query_shift_m": QUERY_SHIFT, "query_turn_deg": QUERY_TURN,
                         "match_m": MATCH_DIST, "match_deg": MATCH_TURN, "d_s": cfg.memory.d_s},
            "winner": winner, "recall_at_1": results[winner]["recall_at_1"],
            "images_per_s": results[winner]["images_per_s"], "candidates": results}
