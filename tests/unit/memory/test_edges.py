"""Edge iteration and pruning (paper §III-B), and several actors sharing one graph."""

from __future__ import annotations

import numpy as np

from dgmem.services.memory.edges import prune, record_transition, spanning_forest, weak_edges
from dgmem.services.memory.graph import Edge, Graph, Trajectory
from tests.unit.memory.conftest import feature_mem, orthogonal_features


def _graph(n: int, counts: dict[tuple[int, int], int]) -> Graph:
    g = Graph(dim=4, grid_cell=1.0)
    for i in range(n):
        g.add_node(np.eye(4, dtype=np.float32)[i % 4], np.array([i, 0, 0, 0.0]), None)
    for (a, b), c in counts.items():
        g.add_edge(Edge(min(a, b), max(a, b), c))
    return g


def _traj(src: int, dst: int, n_actions: int) -> Trajectory:
    return Trajectory(src, dst, np.zeros((n_actions + 1, 4), np.float32),
                      np.zeros(n_actions, np.int8), np.zeros((n_actions + 1, 4), np.float32))


def test_a_transition_creates_then_counts_the_edge_and_keeps_the_shortest_trajectory():
    g = _graph(2, {})
    e, created, replaced = record_transition(g, 1, 0, _traj(1, 0, 5))
    assert created and replaced and e.key == (0, 1) and e.count == 1 and e.traj.length == 5
    e, created, replaced = record_transition(g, 0, 1, _traj(0, 1, 7))
    assert not created and not replaced and e.count == 2 and e.traj.length == 5
    e, _, replaced = record_transition(g, 0, 1, _traj(0, 1, 3))
    assert replaced and e.count == 3 and (e.traj.src, e.traj.length) == (0, 3)
    e, _, replaced = record_transition(g, 1, 0, None)      # no replayable trajectory: count only
    assert not replaced and e.count == 4 and e.traj.length == 3
    assert g.neighbours(0) == [1] and g.neighbours(1) == [0]


def test_pruning_deletes_a_weak_shortcut_but_keeps_a_weak_bridge():
    # triangle 0-1-2 walked often, a once-seen shortcut 0-2, and a leaf 3 seen once
    g = _graph(4, {(0, 1): 40, (1, 2): 30, (0, 2): 1, (2, 3): 1})
    assert {e.key for e in weak_edges(g, 0.1)} == {(0, 2), (2, 3)}
    assert prune(g, 0.1) == [(0, 2)]
    assert set(g.edges) == {(0, 1), (1, 2), (2, 3)}
    assert len(g.components()) == 1


def test_pruning_never_disconnects_even_when_several_weak_edges_are_the_only_link():
    # two well-walked pairs joined only by two weak edges: one of them must stay
    g = _graph(4, {(0, 1): 50, (2, 3): 50, (1, 2): 1, (0, 3): 1})
    removed = prune(g, 0.1)
    assert len(removed) == 1 and len(g.components()) == 1


def test_pruning_preserves_components_on_random_graphs():
    rng = np.random.default_rng(0)
    for trial in range(30):
        n = int(rng.integers(5, 40))
        counts = {}
        for _ in range(int(rng.integers(n, 3 * n))):
            a, b = (int(v) for v in rng.integers(n, size=2))
            if a != b:
                counts[(min(a, b), max(a, b))] = int(rng.choice([1, 1, 2, 5, 20, 60]))
        g = _graph(n, counts)
        before = sorted(sorted(c) for c in g.components())
        forest = spanning_forest(g)
        prune(g, 0.2)
        assert sorted(sorted(c) for c in g.components()) == before, trial
        assert forest <= set(g.edges), "the maximum-count spanning forest is never pruned"


def test_dgmem_prunes_periodically_and_tells_the_store(cfg):
    deleted = []

    class Spy:
        def load(self):
            return None

        def add_node(self, g, i):
            pass

        def set_visits(self, g, i):
            pass

        def put_edge(self, e, traj_changed):
            pass

        def delete_edge(self, key):
            deleted.append(key)

        def flush(self):
            pass

        def close(self):
            pass

    mem = feature_mem(cfg, store=Spy(), prune_every=50, prune_ratio=0.2)
    f = orthogonal_features(3, 16)
    poses = [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (1.0, 0.8, 0.0)]
    # a triangle of places: 0 -> 2 once, then 0 <-> 1 30 times and 1 <-> 2 16 times
    route = [0, 2, 1] + [0, 1] * 15 + [2, 1] * 8 + [1]
    assert len(route) == 50
    node_of = {}
    for k in route[:49]:
        node_of[k] = mem.observe(mem.check("a", f[k], poses[k], 0)).node
    shortcut = tuple(sorted((node_of[0], node_of[2])))
    assert shortcut in mem.graph.edges and mem.stats()["pruned"] == 0
    mem.observe(mem.check("a", f[route[49]], poses[route[49]], 0))         # the 50th observation
    assert deleted == [shortcut] and shortcut not in mem.graph.edges
    assert mem.stats()["pruned"] == 1 and len(mem.graph.edges) == 2


def test_actors_sharing_a_graph_keep_their_own_localization_and_edges(cfg):
    """Two actors walk toward each other along a corridor of known places, interleaved; each
    localizes and links nodes exactly as it would alone."""
    f = orthogonal_features(12, 16)
    poses = np.array([(2.0 * k, 0.0, 0.0, 0.0) for k in range(12)])

    def walk(mem, order, actor):
        return [mem.observe(mem.check(actor, f[k], poses[k], 0)).node for k in order]

    alone_a, alone_b = feature_mem(cfg), feature_mem(cfg)
    for m in (alone_a, alone_b):
        m.bulk_load(f, poses)
    a_order, b_order = list(range(6)), list(range(11, 5, -1))
    solo_a, solo_b = walk(alone_a, a_order, "a"), walk(alone_b, b_order, "b")

    shared = feature_mem(cfg)
    shared.bulk_load(f, poses)
    got_a, got_b = [], []
    for ka, kb in zip(a_order, b_order):
        got_a.append(shared.observe(shared.check("a", f[ka], poses[ka], 0)).node)
        got_b.append(shared.observe(shared.check("b", f[kb], poses[kb], 0)).node)
    assert got_a == solo_a == a_order and got_b == solo_b == b_order
    assert shared.actor_node("a") == 5 and shared.actor_node("b") == 6
    assert set(shared.graph.edges) == set(alone_a.graph.edges) | set(alone_b.graph.edges)
    assert (5, 6) not in shared.graph.edges, "no edge between two actors' positions"


def test_feature_poor_views_take_no_part_in_graph_iteration_but_stay_in_trajectories(cfg):
    """Paper §III-B: views with C^o < d_c are discarded for graph iteration - no node, no
    localization change - yet the actor did pass them, so the edge trajectory keeps them."""
    mem = feature_mem(cfg)
    f = orthogonal_features(3, 16)
    d_c = mem.cfg.d_c
    a = mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0), None, score=d_c + 1))
    blank = mem.observe(mem.check("a", f[1], (0.4, 0.0, 0.0), 0, score=d_c - 1))   # a wall close-up
    blank2 = mem.observe(mem.check("a", f[1], (3.0, 0.0, 0.0), 0, score=0.0))  # far, still rejected
    b = mem.observe(mem.check("a", f[2], (3.0, 0.0, 0.0), 1, score=d_c))
    assert a.new_node and not blank.new_node and not blank2.new_node and b.new_node
    assert not blank.passed and blank.node == a.node == blank2.node, "localization stays"
    assert mem.graph.n == 2 and mem.stats()["semantic_rejects"] == 2
    t = mem.edge(a.node, b.node).traj
    assert t.actions.tolist() == [0, 0, 1]
    assert np.array_equal(t.features[1], f[1]) and np.array_equal(t.features[-1], f[2])


def test_a_trajectory_starts_where_the_actor_best_matched_node_i(cfg):
    mem = feature_mem(cfg)
    f = orthogonal_features(2, 16)
    mem.observe(mem.check("x", f[0], (0.0, 0.0, 0.0)))                  # another actor made node 0
    mem.observe(mem.check("a", f[0], (0.6, 0.0, 0.0)))                  # a localizes at 0, D = 0.4
    mem.observe(mem.check("a", f[0], (0.2, 0.0, 0.0), 0))  # closer, D = 0.0: start here
    mem.observe(mem.check("a", f[0], (0.6, 0.0, 0.0), 1))               # farther again: no restart
    b = mem.observe(mem.check("a", f[1], (2.0, 0.0, 0.0), 0))           # node 1
    t = mem.edge(0, b.node).traj
    assert t.actions.tolist() == [1, 0] and np.allclose(t.poses[0, :2], (0.2, 0.0))


def test_trajectories_longer_than_max_traj_len_are_not_stored(cfg):
    mem = feature_mem(cfg, max_traj_len=3)
    f = orthogonal_features(2, 16)
    mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0)))
    for x in (0.15, 0.3, 0.45, 0.6):                          # drifting away, same view
        mem.observe(mem.check("a", f[0], (x, 0.0, 0.0), 0))
    r = mem.observe(mem.check("a", f[1], (2.0, 0.0, 0.0), 0))            # 5 actions > max_traj_len
    e = mem.edge(0, r.node)
    assert e.count == 1 and e.traj is None
    mem.observe(mem.check("a", f[0], (0.0, 0.0, 0.0), 2))                # back in one step: stored
    assert e.count == 2 and e.traj.length == 1 and (e.traj.src, e.traj.dst) == (r.node, 0)
