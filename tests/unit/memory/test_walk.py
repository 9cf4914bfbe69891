"""The graph built from scripted walks through preset houses.

Each run tours every room four times (forward, back, forward, back, looking around at each
centre) with ground-truth steering, at odometry noise tau = 0 and tau = 0.3, and feeds every
observation to one DGMem. The truth (poses, rooms) is compared with what the graph holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from dgmem.common.config import load_config
from dgmem.models.encoders import make_encoder
from dgmem.services.memory import DGMem, ObserveResult
from dgmem.services.memory.admission import violates
from dgmem.services.memory.scorers import make_scorer
from tests.unit.memory.walk import Walker, room_of

RUNS = [("apartment", 0.0), ("apartment", 0.3), ("bungalow", 0.0), ("bungalow", 0.3)]
PASSES = 4


@dataclass
class Run:
    preset: str
    tau: float
    walker: Walker
    mem: DGMem
    results: list[ObserveResult]
    pass_ends: list[int]                    # step count at the end of each pass
    nodes_at: list[int]                     # node count at the end of each pass
    node_true: dict[int, tuple[float, float, float]]


def _run(preset: str, tau: float) -> Run:
    cfg = load_config()
    w = Walker(cfg, preset, tau)
    ids = [r.id for r in w.rooms]
    ends = []
    for k in range(PASSES):
        w.tour(order=ids if k % 2 == 0 else ids[::-1])
        ends.append(len(w.walk.steps))
    mem = DGMem(cfg.memory, make_encoder(cfg.memory), make_scorer(cfg.memory))
    results, node_true, nodes_at = [], {}, []
    for k, s in enumerate(w.walk.steps):
        r = mem.observe(mem.check("walker", s.obs.image, s.obs.pose, s.action))
        if r.new_node:
            node_true[r.node] = s.true
        results.append(r)
        if k + 1 in ends:
            nodes_at.append(mem.graph.n)
    return Run(preset, tau, w, mem, results, ends, nodes_at, node_true)


@pytest.fixture(scope="module")
def runs():
    out = {key: _run(*key) for key in RUNS}
    yield out
    for r in out.values():
        r.walker.close()


@pytest.mark.parametrize("key", RUNS, ids=[f"{p}-tau{t}" for p, t in RUNS])
def test_the_graph_connects_all_visited_rooms(runs, key):
    run = runs[key]
    rooms = run.walker.rooms
    visited = {room_of(rooms, s.true[0], s.true[1]) for s in run.walker.walk.steps} - {None}
    assert len(visited) == len(rooms), "the tour enters every room"
    comps = run.mem.graph.components()
    assert len(comps) == 1, f"{len(comps)} components"
    with_nodes = {room_of(rooms, *run.node_true[n][:2]) for n in comps[0]} - {None}
    assert with_nodes >= visited, f"rooms without a node: {visited - with_nodes}"


@pytest.mark.parametrize("key", RUNS, ids=[f"{p}-tau{t}" for p, t in RUNS])
def test_no_two_nodes_violate_the_admission_rule(runs, key):
    g, c = runs[key].mem.graph, runs[key].mem.cfg
    P, F = g.poses[:g.n, :3], g.features[:g.n]
    e = np.linalg.norm(P[:, None] - P[None], axis=-1)
    s = -(F @ F.T)
    bad = violates(e, s, c.d_e, c.d_s) & ~np.eye(g.n, dtype=bool)
    assert not bad.any(), f"nodes {np.argwhere(bad)[:3].tolist()} are near and alike"
    assert g.n >= 20


def _area(points, cell: float = 0.5) -> float:
    return len({(math.floor(x / cell), math.floor(y / cell)) for x, y in points}) * cell ** 2


@pytest.mark.parametrize("key", RUNS, ids=[f"{p}-tau{t}" for p, t in RUNS])
def test_the_graph_stays_sparse_as_steps_grow(runs, key):
    """Nodes per m^2 of visited area stay bounded. Area is measured in the frame the graph
    lives in (odometry): with tau = 0.3 drift spreads revisits over new odometry area, and the
    paper has no loop closure, so density per *true* m^2 is only bounded at tau = 0."""
    run = runs[key]
    steps = run.walker.walk.steps
    dens = []
    for end, n in zip(run.pass_ends, run.nodes_at):
        odo = [(s.obs.pose.x, s.obs.pose.y) for s in steps[:end]]
        dens.append(n / _area(odo))
    assert max(dens) <= 10.0, dens
    assert dens[-1] <= 1.25 * dens[1], f"density grows with steps: {dens}"
    assert run.pass_ends[-1] >= 1.9 * run.pass_ends[1]
    if run.tau == 0.0:
        true_d = run.nodes_at[-1] / _area([(s.true[0], s.true[1]) for s in steps])
        assert true_d <= 10.0
        assert run.nodes_at[-1] <= 1.25 * run.nodes_at[1], run.nodes_at


@pytest.mark.parametrize("key", [k for k in RUNS if k[1] == 0.0], ids=lambda k: k[0])
def test_localization_is_the_ground_truth_nearest_node_at_tau_0(runs, key):
    run = runs[key]
    hits = total = 0
    seen: dict[int, tuple[float, float, float]] = {}
    for s, r in zip(run.walker.walk.steps, run.results):
        if r.new_node:
            seen[r.node] = run.node_true[r.node]
        if r.node is None:
            continue
        ids = np.array(list(seen))
        d = np.hypot([seen[i][0] - s.true[0] for i in ids], [seen[i][1] - s.true[1] for i in ids])
        total += 1
        hits += d[ids == r.node][0] <= d.min() + 0.01      # ties: several views of one spot
    assert total >= 0.8 * len(run.results)
    assert hits / total >= 0.9, f"{hits}/{total}"


def _to_world(start, pose):
    sx, sy, syaw = start
    c, s = math.cos(syaw), math.sin(syaw)
    return sx + c * pose[0] - s * pose[1], sy + s * pose[0] + c * pose[1], syaw + pose[3]


def _to_start(start, x, y, yaw):
    sx, sy, syaw = start
    c, s = math.cos(-syaw), math.sin(-syaw)
    return (c * (x - sx) - s * (y - sy), s * (x - sx) + c * (y - sy), 0.0, yaw - syaw)


@pytest.mark.parametrize("key", [k for k in RUNS if k[1] == 0.0], ids=lambda k: k[0])
def test_an_edge_trajectory_replayed_from_node_i_arrives_at_node_j(runs, key, encoder):
    run = runs[key]
    mem, robot = run.mem, run.walker.robot
    start = run.walker.walk.steps[0].true
    c = mem.cfg
    edges = [e for e in mem.graph.edges.values() if e.traj is not None]
    assert len(edges) >= 0.5 * len(mem.graph.edges)
    rng = np.random.default_rng(0)
    for e in rng.permutation(np.array(edges, dtype=object))[:25]:
        t = e.traj
        g = mem.graph
        d_src = np.linalg.norm(t.poses[0, :3] - g.poses[t.src, :3]) - c.sim_alpha * float(
            t.features[0] @ g.features[t.src])
        assert d_src < c.d_locate, "the trajectory starts at node i"
        robot.place(*_to_world(start, t.poses[0]))
        for a in t.actions:
            robot.act(int(a))
        tp = robot.true_pose
        p = np.array(_to_start(start, tp.x, tp.y, tp.yaw))
        f = encoder.encode([robot.observe().image])[0]
        # the start pose is stored as float32, so the replayed view matches to rendering noise
        assert float(f @ t.features[-1]) > 0.995, "replay reproduces the last view"
        d_dst = np.linalg.norm(p[:3] - g.poses[t.dst, :3]) - c.sim_alpha * float(
            f @ g.features[t.dst])
        assert d_dst < c.d_locate, "the replay arrives at node j"
        assert {t.src, t.dst} == {e.a, e.b}
