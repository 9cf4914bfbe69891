"""DGMem: the Dynamic Graph Memory that actors feed and the learner queries (paper §III).

The loop that uses it (one process; the memory service only wires it to Zenoh)::

    mem = DGMem(cfg.memory, make_encoder(cfg.memory), make_scorer(cfg.memory),
                SqliteStore(path, encoder.name, encoder.dim))
    goal = mem.sample_goal(rng)                       # §III-C, Eq. 2
    mem.set_goal("actor-0", goal)
    while running:
        res = mem.observe("actor-0", obs.image, obs.pose, action)   # §III-B iteration
        r = mem.reward("actor-0", res)                # §III-D, Eq. 3-5
        sub = mem.next_subgoal("actor-0", goal)       # BFS on the graph
        if r.arrived: goal = mem.sample_goal(rng); mem.set_goal("actor-0", goal)
    batch = mem.sample_imitation_batch(rng, 32)       # §III-D, IL from edge trajectories
    mem.close()

Every observation is localized, checked for admission and may change one edge; see
``admission.py`` for the rule and why it is a conjunction.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterator, Sequence
from typing import NamedTuple

import numpy as np

from dgmem.common.config import MemoryConfig
from dgmem.common.errors import InvalidInput
from dgmem.common.robot import Pose
from dgmem.models.encoders.base import Encoder
from dgmem.services.memory import admission, edges, exploration, imitation
from dgmem.services.memory.actors import ActorState
from dgmem.services.memory.errors import BadFeature, BadImage, BadPose, UnknownNode
from dgmem.services.memory.graph import Edge, Graph, edge_key
from dgmem.services.memory.images import as_rgb, decode_jpeg, encode_jpeg
from dgmem.services.memory.rewards import GoalEpisode, Reward, transition_reward
from dgmem.services.memory.scorers import Scorer
from dgmem.services.memory.store import GraphStore, NullStore
from dgmem.services.memory.validate import (
    BadAction,
    as_action,
    as_feature,
    as_features,
    as_pose,
    as_poses,
    as_score,
)
from dgmem.services.memory.visual_index import VisualIndex

log = logging.getLogger(__name__)


BatchItem = tuple[str, np.ndarray | bytes, Pose | Sequence[float], int | None, float | None,
                  Sequence[float] | None, bytes | None]
"""One item of :meth:`DGMem.observe_batch`: the arguments of :meth:`DGMem.observe`, in order."""


class ObserveResult(NamedTuple):
    """What one observation did to the graph and to its actor's localization."""

    actor: str
    node: int | None          # localized node after this observation (None: never localized)
    prev_node: int | None     # localized node before it
    new_node: bool            # the observation was admitted as ``node``
    edge: tuple[int, int] | None   # edge created or counted (prev_node, node), if any
    edge_created: bool
    score: float | None       # semantic score C^o (None: given a feature without a score)
    passed: bool              # C^o >= d_c (or no score): took part in graph iteration
    distance: float           # combined distance D to ``node`` (inf when not localized now)
    feature: np.ndarray       # the observation's feature
    pruned: tuple[tuple[int, int], ...] = ()   # edges a pruning pass after it removed


class Localization(NamedTuple):
    """The best node for a view: ``node`` None when nothing qualifies."""

    node: int | None
    distance: float           # combined D with a pose; -cos without one
    cos: float


class DGMem:
    """The shared graph, the actors' localization states and the queries on them."""

    def __init__(self, cfg: MemoryConfig, encoder: Encoder, scorer: Scorer | None = None,
                 store: GraphStore | None = None, n_actions: int = 3) -> None:
        self.cfg = cfg
        self.n_actions = int(n_actions)      # 3 in the houses (§III-A), 4 in the GridWorld
        self.encoder = encoder
        self.scorer = scorer
        self.store: GraphStore = store if store is not None else NullStore()
        if cfg.d_locate < cfg.d_e + cfg.sim_alpha * cfg.d_s:
            log.warning("memory.d_locate = %s < d_e + sim_alpha * d_s = %.3f: some observations "
                        "declined as redundant will not localize (docs/memory.md)",
                        cfg.d_locate, cfg.d_e + cfg.sim_alpha * cfg.d_s)
        self.radius = admission.search_radius(cfg.d_e, cfg.d_locate, cfg.sim_alpha)
        self.graph = Graph(encoder.dim, self.radius)
        self.visual = VisualIndex(self.graph, cfg.ann_threshold)
        self.actors: dict[str, ActorState] = {}
        self.episodes: dict[str, GoalEpisode] = {}
        self.rejected: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self._dist_cache: dict[int, tuple[int, int, np.ndarray]] = {}
        # evaluation metadata only (a simulator's true pose of each node when admitted): kept
        # beside the graph, never read by localization, admission, planning or rewards
        self._truth: dict[int, tuple[float, float, float, float]] = {}
        snap = self.store.load()
        if snap is not None:
            self.graph.add_nodes(snap.features, snap.poses, snap.visits, snap.images)
            for e in snap.edges:
                self.graph.add_edge(e)
            self._truth = dict(snap.truth)

    # -- input --------------------------------------------------------------------------
    def _reject(self, exc: InvalidInput) -> None:
        kind = next((k for cls, k in ((BadPose, "pose"), (BadFeature, "feature"),
                                      (BadImage, "image"), (BadAction, "action"))
                     if isinstance(exc, cls)), "other")
        self.rejected[kind] += 1

    def check_pose(self, pose: Pose | Sequence[float] | np.ndarray) -> np.ndarray:
        """``pose`` as (x, y, z, yaw) within the world bound (``memory.world_bound_m``), else
        BadPose, counted in ``stats()['rejected']``."""
        try:
            return as_pose(pose, self.cfg.world_bound_m)
        except BadPose as exc:
            self._reject(exc)
            raise

    def _feature_of(self, obs: np.ndarray | bytes, score: float | None
                    ) -> tuple[np.ndarray, np.ndarray | None, float | None]:
        """(feature, RGB image or None, semantic score) of an image or a ready feature."""
        if isinstance(obs, np.ndarray) and obs.ndim == 1:
            return as_feature(obs, self.encoder.dim), None, score
        img = as_rgb(obs, self.cfg.max_image_pixels)
        f = as_feature(self.encoder.encode([img])[0], self.encoder.dim)
        if score is None and self.scorer is not None:
            score = float(self.scorer.score([img])[0])
        return f, img, score

    # -- graph iteration (§III-B) -------------------------------------------------------
    def observe(self, actor_id: str, obs: np.ndarray | bytes, pose: Pose | Sequence[float],
                action: int | None = None, score: float | None = None,
                truth: Sequence[float] | None = None,
                image: bytes | None = None) -> ObserveResult:
        """Ingest one observation of ``actor_id``: localize, admit, iterate edges.

        ``obs`` is an HxWx3 uint8 RGB image, JPEG/PNG bytes, or a ready 1-D feature (then
        ``score`` is the semantic score, and None means "passes"). ``action`` is the action
        executed just before this observation (None for an actor's first one). Bad input raises
        a specific :class:`InvalidInput` (BadPose, BadFeature, BadImage, BadAction), is counted
        in ``stats()['rejected']`` and leaves the graph and the actor unchanged.

        ``truth`` is a simulator's true pose (x, y, z, yaw), evaluation metadata: when this
        observation is admitted it is stored with the new node (:meth:`node_truth`) so that
        evaluation can score the graph against the map at any odometry noise. It changes
        nothing else, and is ignored for observations that admit no node.

        ``image`` is the encoded view the observation came with (the actor's JPEG, sent beside
        its feature): a node it admits keeps those bytes as its view (:meth:`node_image`,
        ``dgmem graph node ID --out``). They are decoded once, only then, and a view that
        does not decode is not kept (counted as ``node_images_refused``); without ``image``, a
        node made from an image keeps that image re-encoded, one made from a feature none.
        """
        try:
            p = as_pose(pose, self.cfg.world_bound_m)
            t = None if truth is None else tuple(float(v) for v in as_pose(
                truth, self.cfg.world_bound_m))
            a = as_action(action, self.n_actions)
            score = as_score(score)
            f, img, score = self._feature_of(obs, score)
        except InvalidInput as exc:
            self._reject(exc)
            raise
        res = self._ingest(str(actor_id), f, p, a, score, img, image)
        if t is not None and res.new_node and res.node is not None:
            self._truth[res.node] = t              # type: ignore[assignment]
            self.store.add_truth(res.node, t)      # type: ignore[arg-type]
        return res

    def observe_batch(self, items: Sequence[BatchItem]
                      ) -> Iterator[ObserveResult | InvalidInput]:
        """:meth:`observe` for a batch of ``(actor_id, obs, pose, action, score, truth)``
        items, each optionally with the encoded ``image`` as a seventh (the envs of one
        ``obs_batch``), yielding each item's result (or the
        :class:`InvalidInput` that refused it, counted and changing nothing) in order.

        What is batched is what pays for it: the checks of the poses and of the ready
        features run as one numpy pass over the batch (:func:`as_poses`, :func:`as_features`;
        a refused row gets :func:`as_pose`'s or :func:`as_feature`'s own error), and the
        images without a feature go through one encoder call. Localization and admission
        then run item by item (paper §III-B), so that an earlier env's new node is a later
        env's neighbour and the graph is the one observing them one by one builds: finding
        the batch's neighbourhoods at once was measured slower (its cost is gathering the
        near nodes' features, the same either way; docs/memory.md). A generator, so the
        caller can finish item i (its goal, reward, segment) before item i+1 changes the
        graph, exactly as one by one."""
        bound, dim = self.cfg.world_bound_m, self.encoder.dim
        poses, pose_ok = as_poses([p if not isinstance(p, Pose) else
                                   (p.x, p.y, p.z, p.yaw) for _, _, p, _, _, _, _ in items], bound)
        ready = [i for i, it in enumerate(items)
                 if isinstance(it[1], np.ndarray) and it[1].ndim == 1 and it[1].size == dim]
        feats, feat_ok = (as_features(np.stack([items[i][1] for i in ready]), dim) if ready
                          else (np.zeros((0, dim), np.float32), np.zeros(0, bool)))
        row = dict(zip(ready, range(len(ready))))
        checked: list = []
        to_encode: list[int] = []
        for i, (actor_id, obs, pose, action, score, truth, sent) in enumerate(items):
            try:
                p = poses[i] if pose_ok[i] else as_pose(pose, bound)
                t = None if truth is None else tuple(float(v) for v in as_pose(truth, bound))
                a = as_action(action, self.n_actions)
                score = as_score(score)
                j = row.get(i)
                if j is not None:
                    f, img = (feats[j] if feat_ok[j] else as_feature(obs, dim)), None
                elif isinstance(obs, np.ndarray) and obs.ndim == 1:
                    f, img = as_feature(obs, dim), None          # raises: the wrong length
                else:
                    f, img = None, as_rgb(obs, self.cfg.max_image_pixels)
                    to_encode.append(i)
                checked.append([str(actor_id), f, p, a, score, img, t, sent])
            except InvalidInput as exc:
                self._reject(exc)
                checked.append(exc)
        if to_encode:
            encoded = self.encoder.encode([checked[i][5] for i in to_encode])
            for i, f_row in zip(to_encode, encoded):
                c = checked[i]
                try:
                    c[1] = as_feature(f_row, dim)
                except InvalidInput as exc:
                    self._reject(exc)
                    checked[i] = exc
                    continue
                if c[4] is None and self.scorer is not None:
                    c[4] = float(self.scorer.score([c[5]])[0])
        for c in checked:
            if isinstance(c, InvalidInput):
                yield c
                continue
            actor_id, f, p, a, score, img, t, sent_image = c
            res = self._ingest(actor_id, f, p, a, score, img, sent_image)
            if t is not None and res.new_node and res.node is not None:
                self._truth[res.node] = t
                self.store.add_truth(res.node, t)
            yield res

    def _node_view(self, img: np.ndarray | None, image: bytes | None) -> bytes | None:
        """The JPEG a new node keeps: the bytes sent when they decode, else the decoded
        image re-encoded, else None."""
        if image is not None:
            try:
                as_rgb(image, self.cfg.max_image_pixels)
                return bytes(image)
            except InvalidInput:
                self.counts["node_images_refused"] += 1
        return None if img is None else encode_jpeg(img, self.cfg.jpeg_quality)

    def _ingest(self, actor_id: str, f: np.ndarray, p: np.ndarray, a: int,
                score: float | None, img: np.ndarray | None,
                image: bytes | None = None) -> ObserveResult:
        cfg, g = self.cfg, self.graph
        st = self.actors.get(actor_id)
        if st is None:
            st = self.actors[actor_id] = ActorState(cfg.max_traj_len)
        self.counts["observations"] += 1
        prev = st.node
        passed = score is None or score >= cfg.d_c       # §III-B: C^o < d_c is discarded
        nb = admission.neighbourhood(g, f, p, self.radius)
        d_all = nb.combined(cfg.sim_alpha)
        node, d_node, new_node = prev, float("inf"), False
        if prev is not None:
            hit = np.nonzero(nb.ids == prev)[0]
            if len(hit):
                d_node = float(d_all[hit[0]])
        if passed:
            if not admission.is_redundant(nb, cfg.d_e, cfg.d_s):
                node = g.add_node(f, p, self._node_view(img, image), visits=0)
                d_node, new_node = -cfg.sim_alpha, True   # C^e = 0, C^s = -1
                self.store.add_node(g, node)
                self.counts["admitted"] += 1
            else:
                best, d_best = admission.best_match(nb, cfg.sim_alpha)
                if d_best < cfg.d_locate:                 # §III-B: else stay at v_{t-1}
                    node, d_node = best, d_best
        else:
            self.counts["semantic_rejects"] += 1
        st.push(f, a, p)
        edge_key, created = None, False
        if node is not None and node != prev:
            g.visits[node] += 1                          # c_i counts arrivals
            self.store.set_visits(g, node)
            if prev is not None:
                traj = st.trajectory(prev, node)
                e, created, replaced = edges.record_transition(g, prev, node, traj)
                self.store.put_edge(e, replaced or created)
                edge_key = (prev, node)
            st.enter(node, d_node)
        elif node is not None and passed and d_node <= st.best_d:
            st.restart_here(d_node)                      # a better start for tau from here
        pruned: tuple[tuple[int, int], ...] = ()
        if cfg.prune_every and self.counts["observations"] % cfg.prune_every == 0:
            pruned = tuple(self.prune())
        return ObserveResult(actor_id, node, prev, new_node, edge_key, created, score, passed,
                             d_node if node is not None else float("inf"), f, pruned)

    def prune(self) -> list[tuple[int, int]]:
        """Delete weak edges that are not needed for connectivity (``edges.prune``)."""
        removed = edges.prune(self.graph, self.cfg.prune_ratio)
        for key in removed:
            self.store.delete_edge(key)
        self.counts["pruned"] += len(removed)
        return removed

    def remove_edge(self, a: int, b: int) -> bool:
        """Delete the edge (a, b), whatever its count and even if the graph splits: a robot
        kept failing to walk it (:mod:`dgmem.services.memory.trust`). True when it existed."""
        if self.graph.edge(a, b) is None:
            return False
        self.graph.remove_edge(a, b)
        self.store.delete_edge(edge_key(a, b))
        self.counts["distrusted"] += 1
        return True

    def bulk_load(self, features: np.ndarray, poses: np.ndarray,
                  visits: np.ndarray | None = None) -> np.ndarray:
        """Append nodes without admission checks (benchmarks, imports); returns their ids.

        Nodes go to the store too. Features must be unit rows of the encoder's length.
        """
        feats = np.asarray(features, np.float32)
        if feats.ndim != 2 or feats.shape[1] != self.encoder.dim:
            raise BadFeature(f"bulk features must be (N, {self.encoder.dim}), got {feats.shape}")
        ps = np.asarray(poses, np.float64)
        if ps.shape != (len(feats), 4) or not np.all(np.isfinite(ps)):
            raise BadPose(f"bulk poses must be finite (N, 4), got {ps.shape}")
        v = np.ones(len(feats), np.int64) if visits is None else np.asarray(visits, np.int64)
        ids = self.graph.add_nodes(feats, ps, v)
        for i in ids:
            self.store.add_node(self.graph, int(i))
        return ids

    # -- queries ------------------------------------------------------------------------
    def localize_image(self, obs: np.ndarray | bytes, pose: Pose | Sequence[float] | None = None
                       ) -> Localization:
        """The node for a view, changing nothing. With a pose: lowest combined distance under
        d_locate (§III-B); without: the most similar node's feature, accepted when -cos < d_s."""
        f, _, _ = self._feature_of(obs, 0.0)    # a given score skips the (unused) scorer
        if pose is not None:
            p = as_pose(pose, self.cfg.world_bound_m)
            nb = admission.neighbourhood(self.graph, f, p, self.radius)
            node, d = admission.best_match(nb, self.cfg.sim_alpha)
            if node is None or d >= self.cfg.d_locate:
                return Localization(None, d, float("nan"))
            return Localization(node, d, float(self.graph.features[node] @ f))
        ids, cos = self.visual.search(f, 1)
        if len(ids) == 0 or -float(cos[0]) >= self.cfg.d_s:
            return Localization(None, -float(cos[0]) if len(ids) else float("inf"),
                                float(cos[0]) if len(ids) else float("nan"))
        return Localization(int(ids[0]), -float(cos[0]), float(cos[0]))

    def _check_node(self, node: int) -> int:
        if node not in self.graph:
            raise UnknownNode(f"unknown node {node!r} (the graph has {self.graph.n} nodes)")
        return int(node)

    def node_image(self, node: int) -> np.ndarray | None:
        """The node's RGB image (decoded JPEG), or None when it was added from a feature."""
        jpeg = self.graph.images[self._check_node(node)]
        return None if jpeg is None else decode_jpeg(jpeg)

    def node_feature(self, node: int) -> np.ndarray:
        return self.graph.features[self._check_node(node)].copy()

    def node_pose(self, node: int) -> np.ndarray:
        return self.graph.poses[self._check_node(node)].copy()

    def node_truth(self, node: int) -> tuple[float, float, float, float] | None:
        """The node's true pose (x, y, z, yaw) when a simulator recorded it, else None.
        Evaluation only: nothing that learns or navigates may use it."""
        return self._truth.get(self._check_node(node))

    def nodes_truth(self) -> dict[int, tuple[float, float, float, float]]:
        """Every recorded true pose by node id (a copy; nodes without one are absent)."""
        return dict(self._truth)

    def edge(self, a: int, b: int) -> Edge | None:
        return self.graph.edge(self._check_node(a), self._check_node(b))

    def forget_actor(self, actor_id: str) -> bool:
        """Drop everything kept for ``actor_id`` (its localization track and goal episode; the
        graph keeps what it admitted). True when there was something. The memory service calls
        it when the actor's liveliness token goes or ``memory.max_actors`` is exceeded."""
        a = str(actor_id)
        had = self.actors.pop(a, None) is not None
        return (self.episodes.pop(a, None) is not None) or had

    def actor_node(self, actor_id: str) -> int | None:
        st = self.actors.get(str(actor_id))
        return None if st is None else st.node

    # -- exploration (§III-C) -----------------------------------------------------------
    def goal_probabilities(self) -> np.ndarray:
        """p_i of Eq. 2 for every node."""
        return exploration.goal_probabilities(self.graph.visits[:self.graph.n], self.cfg.gamma)

    def sample_goal(self, rng: np.random.Generator) -> int | None:
        """A goal node drawn with p_i ~ exp(-gamma c_i) (Eq. 2); None for an empty graph."""
        return exploration.sample_goal(self.graph, rng, self.cfg.gamma)

    def node_features(self) -> tuple[np.ndarray, np.ndarray]:
        """(node ids [N], unit features [N, D]): ``dgmem.common.graphview.GraphView`` for
        navigators."""
        n = self.graph.n
        return np.arange(n, dtype=np.int64), self.graph.features[:n].copy()

    def path(self, a: int, b: int) -> list[int] | None:
        """A fewest-edges path a -> b (BFS), or None when b is not reachable from a."""
        return exploration.shortest_path(self.graph, self._check_node(a), self._check_node(b))

    def plan(self, a: int, b: int, radius: float, min_cos: float, hops: int = 2,
             deadline: float | None = None) -> list[int] | None:
        """The navigator's path a -> b: fewest steps over the edges plus shortcuts to nodes
        within ``hops`` edges, ``radius`` m and cosine ``min_cos`` (``exploration.planning_path``;
        ``radius <= 0``: BFS over the edges, as :meth:`path`); :class:`Busy` when the search
        runs past ``deadline`` (``time.monotonic``; None: no limit)."""
        return exploration.planning_path(self.graph, self._check_node(a), self._check_node(b),
                                         radius, min_cos, hops, deadline)

    def distances_to(self, goal: int) -> np.ndarray:
        """Hop counts from every node to ``goal`` (-1: no path); cached per edge-set version."""
        goal = self._check_node(goal)
        g = self.graph
        hit = self._dist_cache.get(goal)
        if hit is None or hit[0] != g.version or hit[1] != g.n:
            if len(self._dist_cache) > 64:
                self._dist_cache.clear()
            hit = (g.version, g.n, exploration.bfs_distances(g, goal))
            self._dist_cache[goal] = hit
        return hit[2]

    def next_subgoal(self, actor_id: str, goal: int) -> int | None:
        """The next node on a shortest path from the actor's node to ``goal`` (the goal itself
        when there or adjacent); None when the actor is not localized or has no path."""
        cur = self.actor_node(actor_id)
        if cur is None:
            return None
        p = self.path(cur, goal)
        if p is None:
            return None
        return p[1] if len(p) > 1 else p[0]

    # -- rewards (§III-D) ---------------------------------------------------------------
    def set_goal(self, actor_id: str, goal: int, goal_feature: np.ndarray | None = None) -> None:
        """Start ``actor_id``'s episode towards ``goal``; its current node counts as passed.

        ``goal_feature`` is the goal image's feature for the arrival test (default: the node's)."""
        goal = self._check_node(goal)
        gf = self.graph.features[goal].copy() if goal_feature is None \
            else as_feature(goal_feature, self.encoder.dim)
        ep = GoalEpisode(goal, gf)
        cur = self.actor_node(actor_id)
        if cur is not None:
            ep.passed.add(cur)
        self.episodes[str(actor_id)] = ep

    def reward(self, actor_id: str, result: ObserveResult) -> Reward:
        """r_t = r^d + r^n + r^s for the transition ``result`` describes (Eq. 3-5)."""
        ep = self.episodes.get(str(actor_id))
        if ep is None:
            raise InvalidInput(f"actor {actor_id!r} has no goal: call set_goal first")
        c = self.cfg
        return transition_reward(ep, result.prev_node, result.node, result.feature,
                                 self.distances_to(ep.goal), c.alpha, c.c, c.r_success, c.d_s)

    # -- imitation (§III-D) -------------------------------------------------------------
    def sample_imitation_batch(self, rng: np.random.Generator, batch_size: int,
                               max_len: int | None = None) -> imitation.ImitationBatch | None:
        """(feature sequence, goal feature, action sequence) demonstrations from edges."""
        return imitation.sample_batch(self.graph, rng, batch_size, max_len)

    # -- bookkeeping --------------------------------------------------------------------
    def stats(self) -> dict[str, object]:
        g = self.graph
        return {"nodes": g.n, "edges": len(g.edges),
                "edges_with_trajectory": sum(e.traj is not None for e in g.edges.values()),
                "actors": len(self.actors), "observations": self.counts["observations"],
                "admitted": self.counts["admitted"],
                "semantic_rejects": self.counts["semantic_rejects"],
                "pruned": self.counts["pruned"], "distrusted": self.counts["distrusted"],
                "rejected": dict(self.rejected),
                "visual_index": "hnsw" if self.visual.uses_ann else "exact",
                # a store without stats (an older GraphStore) reports none
                "store": getattr(self.store, "stats", dict)()}

    def flush(self) -> None:
        """Commit every change to the store now."""
        self.store.flush()

    def close(self) -> None:
        self.store.close()
