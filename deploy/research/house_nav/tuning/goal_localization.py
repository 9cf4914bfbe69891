"""Offline: how far from the goal do goal-image localization rules land? (docs/learning.md,
"Navigating by odometry").

300 random reachable poses of a run's house (rng 12345, neither evaluation seed) are rendered
as goal images and localized by: the best-matching node, the medoid of near-tied candidates,
a neighbourhood vote, and the best-matching frame among every stored view (nodes and every
edge trajectory's frames, rule 13). Printed: the share more than 1 m (and 0.5 m) wrong.

    .venv/bin/python deploy/research/house_nav/tuning/goal_localization.py /work/runs/studio20k_new
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from dgmem.common.config import with_overrides
from dgmem.evaluation.evaluate import DGMemView, load_run
from dgmem.navigation.oracle import NodeTruth, node_positions
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.world import make_robot


def main(run: Path) -> None:
    cfg, scene, mem, _ = load_run(run)
    sim = with_overrides(cfg, sim={"preset": scene}).sim
    robot = make_robot(sim, seed=0)
    gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
    g = mem.graph
    start = robot.scene.spawn or (*gt.open_point(), 0.0)
    pos, _, _ = node_positions(mem.nodes_truth(), np.asarray(g.poses[:g.n]), start)
    truth = NodeTruth(gt, pos)
    feats = np.asarray(g.features[:g.n], np.float32)
    poses_est = np.asarray(g.poses[:g.n], np.float64)
    rng = np.random.default_rng(12345)
    goals = [gt.sample_pose(rng) for _ in range(300)]
    F = mem.encoder.encode([robot.render_at(*p) for p in goals])

    def rules(f: np.ndarray) -> dict[str, int]:
        sims = feats @ f
        order = np.argsort(-sims)
        out = {"best node": int(order[0])}
        for m in (0.01, 0.02, 0.04):
            c = order[sims[order] >= sims[order[0]] - m][:10]
            xy = poses_est[c, :2]
            d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
            out[f"medoid {m}"] = int(c[int(np.argmin((d * sims[c][None, :]).sum(1)))])
        for r in (0.5, 1.0):
            support = []
            for k in order[:10]:
                near = np.hypot(*(poses_est[:, :2] - poses_est[k, :2]).T) <= r
                support.append(np.clip(sims[near] - 0.6, 0, None).sum())
            out[f"vote {r} m"] = int(order[int(np.argmax(support))])
        return out

    errs: dict[str, list[float]] = {}
    for p, f in zip(goals, F):
        dg = truth.distances(p[0], p[1])
        if np.isfinite(dg).any():
            for k, n in rules(f).items():
                errs.setdefault(k, []).append(float(dg[n] - dg.min()))
    print("geodesic error against the node nearest to the goal:")
    for k, v in errs.items():
        a = np.array(v)
        print(f"  {k}: > 1 m {np.mean(a > 1):.3f}, > 0.5 m {np.mean(a > 0.5):.3f}, "
              f"mean {a.mean():.3f} m")
    frames, fposes = DGMemView(mem).view_frames()
    sx, sy, syaw = start
    c, s = math.cos(syaw), math.sin(syaw)

    def world(xy: np.ndarray) -> np.ndarray:
        return np.stack([sx + c * xy[:, 0] - s * xy[:, 1], sy + s * xy[:, 0] + c * xy[:, 1]], 1)

    node_w, frame_w = world(poses_est[:, :2]), world(fposes[:, :2])
    dn = [math.dist(node_w[int(np.argmax(feats @ f))], p[:2]) for p, f in zip(goals, F)]
    dt = [math.dist(frame_w[int(np.argmax(frames @ f))], p[:2]) for p, f in zip(goals, F)]
    print(f"straight-line distance to the goal ({len(frames)} frames, {g.n} nodes):")
    for name, v in (("best node", dn), ("best frame", dt)):
        a = np.array(v)
        print(f"  {name}: > 1 m {np.mean(a > 1):.3f}, > 0.5 m {np.mean(a > 0.5):.3f}, "
              f"median {np.median(a):.3f} m")
    mem.close()
    robot.close()


if __name__ == "__main__":
    main(Path(sys.argv[1]))
