import sys, math
import numpy as np
from pathlib import Path
sys.path.insert(0, '/work/main')
from deploy.evaluate import load_run, DGMemView
from deploy.eval_oracle import node_positions, NodeTruth
from services.actor.sim.world import make_robot
from services.actor.sim.groundtruth import GroundTruth
from common.config import with_overrides
run = Path(sys.argv[1])
cfg, scene, mem, policy = load_run(run)
sim = with_overrides(cfg, sim={"preset": scene}).sim
robot = make_robot(sim, seed=0)
gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
g = mem.graph
start = robot.scene.spawn or (*gt.open_point(), 0.0)
pos, _, _ = node_positions(mem.nodes_truth(), np.asarray(g.poses[:g.n]), start)
truth = NodeTruth(gt, pos)
feats = np.asarray(g.features[:g.n], np.float32)
P = np.asarray(g.poses[:g.n], np.float64)
rng = np.random.default_rng(12345)
poses = [gt.sample_pose(rng) for _ in range(300)]
imgs = [robot.render_at(*p) for p in poses]
F = mem.encoder.encode(imgs)
def rules(f):
    sims = feats @ f
    order = np.argsort(-sims)
    out = {"best": int(order[0])}
    for m in (0.01, 0.02, 0.04):
        c = order[sims[order] >= sims[order[0]] - m][:10]
        xy = P[c, :2]
        d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
        # weighted medoid: candidate minimizing sum of cos-weighted distances
        w = sims[c]
        out[f"medoid{m}"] = int(c[int(np.argmin((d * w[None, :]).sum(1)))])
    for r in (0.5, 1.0):
        # neighbourhood support: sum over nodes within r of max(0, cos-0.5)
        xy = P[:, :2]
        c = order[:10]
        sup = []
        for k in c:
            dd = np.hypot(*(xy - xy[k]).T)
            sup.append(np.clip(sims[dd <= r] - 0.6, 0, None).sum())
        out[f"support{r}"] = int(c[int(np.argmax(sup))])
    return out
errs = {}
for p, f in zip(poses, F):
    dg = truth.distances(p[0], p[1])
    if not np.isfinite(dg).any(): continue
    for k, n in rules(f).items():
        errs.setdefault(k, []).append(dg[n] - dg.min())
for k, v in errs.items():
    v = np.array(v); print(k, "share>1m", round(float((v > 1).mean()), 3), "share>0.5m", round(float((v > .5).mean()), 3), "mean", round(float(v.mean()), 3))

# dense: every trajectory frame of every edge
fs, ps = [], []
for e in g.edges.values() if isinstance(g.edges, dict) else g.edges:
    if e.traj is None: continue
    fs.append(e.traj.features); ps.append(e.traj.poses)
TF = np.concatenate(fs).astype(np.float32); TF /= np.linalg.norm(TF, axis=1, keepdims=True)
TP = np.concatenate(ps).astype(np.float64)
print("trajectory frames", len(TF), "nodes", len(feats))
sx, sy, syaw = start
c, s = math.cos(syaw), math.sin(syaw)
def world(xy):
    return np.stack([sx + c * xy[:, 0] - s * xy[:, 1], sy + s * xy[:, 0] + c * xy[:, 1]], 1)
TW = world(TP[:, :2]); NW = world(P[:, :2])
dn, dt = [], []
for p, f in zip(poses, F):
    n = int(np.argmax(feats @ f)); k = int(np.argmax(TF @ f))
    dn.append(math.dist(NW[n], p[:2])); dt.append(math.dist(TW[k], p[:2]))
for name, v in (("node", dn), ("traj", dt)):
    v = np.array(v); print(name, ">1m", round(float((v > 1).mean()), 3), ">0.5m", round(float((v > .5).mean()), 3), "median", round(float(np.median(v)), 3))
