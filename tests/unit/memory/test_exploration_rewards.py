"""Goal sampling (Eq. 2), BFS paths, rewards (Eq. 3-5) and imitation batches on toy graphs."""

from __future__ import annotations

import numpy as np
import pytest

from dgmem.common.errors import InvalidInput
from dgmem.common.messages import ImitationBatch as TrainingBatch
from dgmem.services.memory.errors import UnknownNode
from tests.unit.memory.conftest import feature_mem, orthogonal_features, step_obs

ALPHA, C, R_SUCCESS = 0.2, 0.05, 1.0


@pytest.fixture
def chain(cfg):
    """Five places 2 m apart walked 0 -> 4 -> 0: nodes 0..4 in a chain 0-1-2-3-4."""
    mem = feature_mem(cfg, alpha=ALPHA, c=C, r_success=R_SUCCESS)
    f = orthogonal_features(6, 16)
    poses = [(2.0 * k, 0.0, 0.0) for k in range(5)]
    for k in [0, 1, 2, 3, 4, 3, 2, 1, 0]:
        mem.observe(mem.check("a", f[k], poses[k], 0))
    assert mem.graph.n == 5 and set(mem.graph.edges) == {(0, 1), (1, 2), (2, 3), (3, 4)}
    return mem, f, poses


def test_rewards_equal_hand_computed_values(chain):
    mem, f, poses = chain

    def step(k, feature=None):
        res = mem.observe(mem.check("a", f[k] if feature is None else feature, poses[k], 0))
        return mem.reward("a", res)

    mem.set_goal("a", 4)                               # the actor stands at node 0
    # r^d = alpha * (|l(prev, g)| - |l(cur, g)|), r^n = c the first time a node is passed
    assert step(1) == pytest.approx((ALPHA * (4 - 3) + C, ALPHA, C, 0.0, False))
    assert step(0) == pytest.approx((-ALPHA, -ALPHA, 0.0, 0.0, False))   # 0 was passed at start
    assert step(0) == pytest.approx((0.0, 0.0, 0.0, 0.0, False))         # standing still
    assert step(1) == pytest.approx((ALPHA, ALPHA, 0.0, 0.0, False))     # 1 already passed
    assert step(2) == pytest.approx((ALPHA + C, ALPHA, C, 0.0, False))
    assert step(3) == pytest.approx((ALPHA + C, ALPHA, C, 0.0, False))
    r = step(4)                                        # at the goal node, looking like the goal
    assert r == pytest.approx((ALPHA + C + R_SUCCESS, ALPHA, C, R_SUCCESS, True))
    assert r.arrived
    assert step(4).success == 0.0, "arrival is paid once per goal"


def test_arrival_needs_the_goal_view_not_just_the_goal_node(chain):
    mem, f, poses = chain
    mem.set_goal("a", 1, goal_feature=f[5])            # a goal image unlike node 1's view
    res = mem.observe(mem.check("a", f[1], poses[1], 0))
    assert res.node == 1
    r = mem.reward("a", res)
    assert r.success == 0.0 and not r.arrived and r.distance == pytest.approx(ALPHA)


def test_distance_reward_is_zero_without_a_path(chain):
    mem, f, poses = chain
    (island,) = mem.bulk_load(f[5:6], np.array([[50.0, 0.0, 0.0, 0.0]]))
    mem.set_goal("a", int(island))
    r = mem.reward("a", mem.observe(mem.check("a", f[1], poses[1], 0)))
    assert r.distance == 0.0 and r.novelty == C
    with pytest.raises(InvalidInput, match="no goal"):
        mem.reward("nobody", mem.observe(mem.check("nobody", f[1], poses[1], 0)))


def test_paths_and_next_subgoal(chain):
    mem, _, _ = chain
    assert mem.path(0, 4) == [0, 1, 2, 3, 4] and mem.path(3, 1) == [3, 2, 1]
    assert mem.path(2, 2) == [2]
    assert mem.actor_node("a") == 0
    assert mem.next_subgoal("a", 4) == 1 and mem.next_subgoal("a", 0) == 0
    assert mem.next_subgoal("stranger", 4) is None
    assert list(mem.distances_to(4)) == [4, 3, 2, 1, 0]
    with pytest.raises(UnknownNode, match="unknown node 9"):
        mem.path(0, 9)


def test_goal_sampling_follows_the_softmax_of_visit_counts(cfg):
    gamma = 0.5
    mem = feature_mem(cfg, gamma=gamma)
    visits = np.array([1, 2, 3, 5, 8, 1])
    mem.bulk_load(orthogonal_features(6, 16), np.column_stack(
        [np.arange(6) * 3.0, np.zeros((6, 3))]), visits)
    p = np.exp(-gamma * visits) / np.exp(-gamma * visits).sum()        # Eq. 2, by hand
    assert np.allclose(mem.goal_probabilities(), p)
    rng = np.random.default_rng(0)
    n = 20000
    freq = np.bincount([mem.sample_goal(rng) for _ in range(n)], minlength=6) / n
    sigma = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(freq - p) < 4 * sigma), (freq, p)
    chi2 = float(((freq - p) ** 2 / p).sum() * n)
    assert chi2 < 20.5                                 # 5 dof, p = 0.001
    assert feature_mem(cfg).sample_goal(rng) is None   # an empty graph has no goal


def test_imitation_batches_come_from_the_stored_edge_trajectories(chain):
    mem, _, _ = chain
    rng = np.random.default_rng(1)
    b = mem.sample_imitation_batch(rng, 8)
    assert b.features.shape[:2] == b.actions.shape == b.mask.shape and b.features.shape[0] == 8
    assert b.goal_features.shape == (8, 16)
    for row, (src, dst) in enumerate(b.edges):
        t = mem.edge(src, dst).traj
        n = int(b.lengths[row])
        assert (t.src, t.dst) == (src, dst) and n == t.length
        assert np.array_equal(b.actions[row, :n], t.actions)
        assert np.array_equal(b.features[row, :n], t.features[:n])
        assert np.array_equal(b.goal_features[row], mem.node_feature(dst))
        assert b.mask[row, :n].all() and not b.mask[row, n:].any()
        assert (b.actions[row, n:] == 0).all()
    tb = b.to_rollout()
    assert isinstance(tb, TrainingBatch) and tb.obs is b.features and tb.goal is b.goal_features
    assert mem.sample_imitation_batch(rng, 4, max_len=1).features.shape[1] == 1


def test_no_imitation_batch_without_trajectories(cfg):
    mem = feature_mem(cfg)
    mem.bulk_load(orthogonal_features(2, 16), np.zeros((2, 4)))
    assert mem.sample_imitation_batch(np.random.default_rng(0), 4) is None


def test_edge_betweenness_counts_shortest_paths_through_a_bridge():
    """Two triangles joined by one edge: every path between them uses the bridge."""
    from dgmem.services.memory.exploration import edge_betweenness
    from dgmem.services.memory.graph import Edge, Graph
    g = Graph(dim=2, grid_cell=1.0)
    for _ in range(6):
        g.add_node(np.array([1.0, 0.0], np.float32), np.zeros(4), None)
    for a, b in [(0, 1), (1, 2), (0, 2), (2, 3), (3, 4), (4, 5), (3, 5)]:
        g.add_edge(Edge(a, b))
    bw = edge_betweenness(g, range(6))
    # from each of 0, 1, 2 to each of 3, 4, 5: 9 paths cross 2 -> 3, and 9 cross back
    assert bw[(2, 3)] == pytest.approx(9.0) and bw[(3, 2)] == pytest.approx(9.0)
    assert max(v for k, v in bw.items() if k not in ((2, 3), (3, 2))) < 9.0
    assert bw[(0, 1)] == pytest.approx(1.0)          # only 0 -> 1 itself


def test_imitation_favours_the_edges_shortest_paths_share(cfg):
    """The coach draws the bridge's demonstration more often than a leaf edge's."""
    from dgmem.services.memory.coach import Coach
    from dgmem.services.memory.graph import Edge
    mem = feature_mem(cfg)
    for i in range(6):
        mem.graph.add_node(np.eye(mem.encoder.dim, dtype=np.float32)[i], np.zeros(4), None)
    for a, b in [(0, 1), (1, 2), (0, 2), (2, 3), (3, 4), (4, 5), (3, 5)]:
        mem.graph.add_edge(Edge(a, b))
    coach = Coach(mem, 8, 50, 4, seed=0)
    D = mem.encoder.dim
    for k in [(a, b) for a, b in mem.graph.edges] + [(b, a) for a, b in mem.graph.edges]:
        coach.demos[k] = (np.zeros((1, D), np.float32), np.array([k[0] % 3]), (0.0, 1))
    p = coach._demo_weights(list(coach.demos))
    keys = list(coach.demos)
    assert p[keys.index((2, 3))] > 2 * p[keys.index((0, 1))]
    assert p.sum() == pytest.approx(1.0) and (p > 0).all()   # every edge keeps a share


def test_hindsight_demonstrations_follow_simple_walks_only(cfg):
    """From each of the last few views, its action toward the view reached now -- unless the
    walk since came back to a view it had seen (then the action was not progress)."""
    from dgmem.services.memory.coach import Coach
    mem = feature_mem(cfg)
    F = orthogonal_features(4, 16)
    coach = Coach(mem, 64, 50, 4, seed=0)
    walk = [(0, 0), (1, 1), (2, 2), (1, 0)]      # views A, B, C, B with the action taken at each
    for seq, (view, action) in enumerate(walk):
        coach.ingest(step_obs("a0", seq, (0.3 * seq, 0.0, 0.0, 0.0), -1 if seq == 0 else
                                walk[seq - 1][1], False, action, -1.0, 0.0, 0, 0, -1,
                                seq == 0, np.zeros(4, np.float32), F[view]))
    got = {(int(np.argmax(F @ f0)), a, int(np.argmax(F @ f1))) for f0, a, f1 in coach.steps}
    assert {(0, 0, 1), (1, 1, 2), (0, 0, 2), (2, 2, 1)} <= got       # A->B, B->C, A..C, C->B
    assert (1, 1, 1) not in got                                       # B..B is a loop
    assert sum(1 for x in got if x[0] == 0 and x[2] == 1) == 1        # A..B only once: A->B
    assert len(coach.steps) == 4


def _zigzag(cos_02: float):
    """Nodes 0 (0, 0), 1 (0.4, 0.6), 2 (0.8, 0), 3 (1.6, 0); edges 0-1, 1-2, 2-3: the walk from
    0 to 2 was localized through 1, beside the straight line. ``cos_02``: how alike 0 and 2 look."""
    from dgmem.services.memory.graph import Edge, Graph
    g = Graph(dim=3, grid_cell=1.0)
    f0 = np.array([1.0, 0.0, 0.0])
    f2 = np.array([cos_02, np.sqrt(1 - cos_02 ** 2), 0.0])
    for f, xy in ((f0, (0, 0)), (np.array([0.0, 0.0, 1.0]), (0.4, 0.6)), (f2, (0.8, 0)),
                  (f2, (1.6, 0))):
        g.add_node(f.astype(np.float32), np.array([xy[0], xy[1], 0.0, 0.0]), None)
    for a, b in ((0, 1), (1, 2), (2, 3)):
        g.add_edge(Edge(a, b))
    return g


def test_plans_take_a_shortcut_only_between_near_alike_nodes():
    """exploration.planning_path: fewest steps over the edges plus shortcuts within the pose
    radius, the hop bound and the view bound; radius 0 is the paper's plain BFS."""
    from dgmem.services.memory.exploration import planning_path, shortcut_neighbours, shortest_path
    g = _zigzag(0.8)
    assert shortest_path(g, 0, 3) == [0, 1, 2, 3]
    assert planning_path(g, 0, 3, 0.0, 0.5, 4) == [0, 1, 2, 3]       # radius 0: plain BFS
    assert planning_path(g, 0, 3, 1.0, 0.5, 2) == [0, 2, 3]          # 0 -> 2 directly
    assert shortcut_neighbours(g, 0, 1.0, 0.5, 4) == [2]             # not 1 (an edge), not 3
    assert planning_path(g, 0, 3, 0.5, 0.5, 2) == [0, 1, 2, 3]       # 0.8 m > radius
    assert planning_path(g, 0, 3, 1.0, 0.9, 2) == [0, 1, 2, 3]       # views disagree
    assert planning_path(g, 3, 0, 1.0, 0.5, 2) == [3, 2, 0]          # either direction
    wall = _zigzag(0.1)      # 0 and 2 close in pose, unlike in view: two sides of a wall
    assert planning_path(wall, 0, 3, 1.0, 0.5, 2) == [0, 1, 2, 3]
    assert planning_path(g, 0, 0, 1.0, 0.5, 2) == [0]


def test_shortcuts_need_a_short_walk_and_ties_go_to_the_shorter_path():
    """A node near in pose but only joined by a long walk (around a wall) is no shortcut
    within the hop bound; between plans of as many steps, the one shorter in pose wins."""
    from dgmem.services.memory.exploration import planning_path, shortcut_neighbours
    from dgmem.services.memory.graph import Edge, Graph
    g = Graph(dim=2, grid_cell=2.0)
    f = np.array([1.0, 0.0], np.float32)
    # 0 (0, 0) - 1 (0, 1) - 2 (1, 1) - 3 (1, 0): a U; 3 is 1 m from 0 but 3 edges away
    for xy in ((0, 0), (0, 1), (1, 1), (1, 0)):
        g.add_node(f, np.array([xy[0], xy[1], 0.0, 0.0]), None)
    for a, b in ((0, 1), (1, 2), (2, 3)):
        g.add_edge(Edge(a, b))
    assert 3 not in shortcut_neighbours(g, 0, 1.0, 0.5, 2)
    assert 3 in shortcut_neighbours(g, 0, 1.0, 0.5, 3)
    assert planning_path(g, 0, 3, 1.0, 0.5, 3) == [0, 3]
    # two 2-step plans 0 -> 2: through 1 (1.58 m + 0.71 m) or through 3 (1 m + 1 m): take 3
    h = Graph(dim=2, grid_cell=0.1)         # a tiny grid cell: no shortcut candidates
    for xy in ((0, 0), (1.5, 0.5), (2, 0), (1, 0)):
        h.add_node(f, np.array([xy[0], xy[1], 0.0, 0.0]), None)
    for a, b in ((0, 1), (1, 2), (0, 3), (3, 2)):
        h.add_edge(Edge(a, b))
    assert planning_path(h, 0, 2, 1.0, 0.5, 2) == [0, 3, 2]


def test_the_path_query_answers_the_plain_and_the_shortcut_plan(cfg):
    """dgmem.services.memory.service.QueryHandler: ``path`` is BFS over the edges unless the query
    names a radius (the navigator's plan, DGMem.plan)."""
    from dgmem.services.memory.graph import Edge
    from dgmem.services.memory.service import QueryHandler
    mem = feature_mem(cfg)
    zig = _zigzag(0.8)
    D = mem.encoder.dim
    for i in range(zig.n):
        f = np.zeros(D, np.float32)
        f[:3] = zig.features[i]
        mem.graph.add_node(f, zig.poses[i], None)
    for a, b in zig.edges:
        mem.graph.add_edge(Edge(a, b))
    from dgmem.common import wire
    from dgmem.common.messages import PathQuery, PathReply, QueryError
    q = QueryHandler(mem)
    assert q.answer("path", PathQuery(a=0, b=3)).path == [0, 1, 2, 3]
    assert q.answer("path", PathQuery(a=0, b=3, radius=1.0, min_cos=0.5)).path == [0, 2, 3]
    with pytest.raises(UnknownNode):
        q.answer("path", PathQuery(a=0, b=99, radius=1.0))
    # as it travels: encoded parameters in, an encoded typed reply out; a bad query is a reply
    raw = q.reply_bytes("path", wire.encode(PathQuery(a=0, b=3, radius=1.0, min_cos=0.5)))
    assert wire.decode(PathReply, raw).path == [0, 2, 3]
    err = wire.decode(QueryError, q.reply_bytes("path", wire.encode(PathQuery(a=0, b=99))))
    assert not err.ok and "99" in err.error
