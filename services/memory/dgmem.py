"""DGMem: the Dynamic Graph Memory that actors feed and the learner queries (paper §III).

The loop that uses it (one process; the memory service only wires it to Zenoh)::

    mem = DGMem(cfg.memory, make_encoder(cfg.memory), make_scorer(cfg.memory),
                SqliteStore(path, encoder.name, encoder.dim))
    goal = mem.sample_goal(rng)                       # §III-C, Eq. 2
    mem.set_goal("actor-0", goal)
    while running:
        res = mem.observe(mem.check("actor-0", obs.image, obs.pose, action))   # §III-B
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
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from dgmem.common.config import MemoryConfig
from dgmem.common.errors import InvalidInput
from dgmem.common.robot import Pose
from dgmem.models.encoders.base import Encoder
from dgmem.services.memory import admission, edges, exploration, imitation
from dgmem.services.memory.actors import ActorTable
from dgmem.services.memory.errors import BadFeature, BadImage, BadPose, UnknownNode
from dgmem.services.memory.graph import Edge, Graph, edge_key
from dgmem.services.memory.images import as_rgb, decode_jpeg, encode_jpeg
from dgmem.services.memory.record import Observation, Reading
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


_UNCHECKED = InvalidInput("not checked yet")    # a batch item's place while it is checked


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
        # everything kept per actor, one slot each (dgmem.services.memory.actors)
        self.actors = ActorTable(cfg.max_traj_len, cfg.max_actors)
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

    # -- input: one record, checked once -------------------------------------------------
    def _reject(self, exc: InvalidInput) -> None:
        kind = next((k for cls, k in ((BadPose, "pose"), (BadFeature, "feature"),
                                      (BadImage, "image"), (BadAction, "action"))
                     if isinstance(exc, cls)), "other")
        self.rejected[kind] += 1

    def _feature_of(self, obs: np.ndarray | bytes, score: float | None
                    ) -> tuple[np.ndarray, np.ndarray | None, float | None]:
        """(feature, RGB image or None, semantic score) of an image or a ready feature, for
        the queries (:meth:`localize_image`); observations go through :meth:`check`."""
        if isinstance(obs, np.ndarray) and obs.ndim == 1:
            return as_feature(obs, self.encoder.dim), None, score
        img = as_rgb(obs, self.cfg.max_image_pixels)
        f = as_feature(self.encoder.encode([img])[0], self.encoder.dim)
        if score is None and self.scorer is not None:
            score = float(self.scorer.score([img])[0])
        return f, img, score

    def check(self, actor_id: str, obs: np.ndarray | bytes,
              pose: Pose | Sequence[float] | np.ndarray,
              action: int | None = None, score: float | None = None,
              truth: Sequence[float] | None = None, image: bytes | None = None,
              seq: int | None = None) -> Observation:
        """The :class:`~dgmem.services.memory.record.Observation` of one actor's step, every
        value checked once (the rules below; :meth:`check_batch` for several), else the specific
        :class:`InvalidInput` (BadPose, BadFeature, BadImage, BadAction), counted in
        ``stats()['rejected']``, the graph unchanged.

        ``obs`` is an HxWx3 uint8 RGB image, JPEG/PNG bytes, or a ready 1-D feature (then
        ``score`` is the semantic score, and None means "passes"). ``action`` is the action
        executed just before this observation (None for an actor's first one). ``truth`` is a
        simulator's true pose (x, y, z, yaw), evaluation metadata stored with a node this
        observation admits (:meth:`node_truth`) so that evaluation can score the graph
        against the map at any odometry noise; it changes nothing else. ``image`` is the
        encoded view sent beside a feature (the actor's JPEG): a node it admits keeps those
        bytes as its view (:meth:`node_image`, ``dgmem graph node ID --out``); without it, a
        node made from an image keeps that image re-encoded, one made from a feature none.
        ``seq`` (the actor's step number) enables the odometry-jump check against the last
        pose the actor sent (``memory.max_pose_step_m`` per step)."""
        it = Reading(actor_id, obs, pose, action, score, truth, image, seq)
        try:
            parts = self._check_item(it, None, None)
            if parts[1] is None:
                parts = self._encoded(parts, self.encoder.encode([parts[6]])[0])
        except InvalidInput as exc:
            self._reject(exc)
            raise
        return Observation(*parts)

    def check_batch(self, items: Sequence[Reading]) -> list[Observation | InvalidInput]:
        """:meth:`check` of several observations (the envs of one ``obs_batch``): each
        item's record, or the :class:`InvalidInput` that refused it (counted; that item
        only), in order, by the same rules.

        What is batched is what pays for it: the checks of the poses and of the ready
        features run as one numpy pass over the batch (:func:`as_poses`, :func:`as_features`;
        a refused row gets :func:`as_pose`'s or :func:`as_feature`'s own error), and the
        images without a feature go through one encoder call. A batch of one takes
        :meth:`check`'s scalar checks, which cost less for one row."""
        if len(items) == 1:
            try:
                it = items[0]
                return [self.check(it.actor, it.obs, it.pose, it.action, it.score, it.truth,
                                   it.image, it.seq)]
            except InvalidInput as exc:
                return [exc]
        bound, dim = self.cfg.world_bound_m, self.encoder.dim
        poses, pose_ok = as_poses([it.pose if not isinstance(it.pose, Pose) else
                                   (it.pose.x, it.pose.y, it.pose.z, it.pose.yaw)
                                   for it in items], bound)
        ready = [i for i, it in enumerate(items)
                 if isinstance(it.obs, np.ndarray) and it.obs.ndim == 1 and it.obs.size == dim]
        feats, feat_ok = (as_features(np.stack([items[i].obs for i in ready]), dim) if ready
                          else (np.zeros((0, dim), np.float32), np.zeros(0, bool)))
        row = dict(zip(ready, range(len(ready))))
        out: list[Observation | InvalidInput] = []
        parts: list[tuple] = []
        for i, it in enumerate(items):
            j = row.get(i)
            try:
                parts.append(self._check_item(it, poses[i] if pose_ok[i] else None,
                                              feats[j] if j is not None and feat_ok[j]
                                              else None))
                out.append(_UNCHECKED)
            except InvalidInput as exc:
                self._reject(exc)
                parts.append(())
                out.append(exc)
        to_encode = [i for i, o in enumerate(out) if o is _UNCHECKED and parts[i][1] is None]
        if to_encode:
            encoded = self.encoder.encode([parts[i][6] for i in to_encode])
            for i, f_row in zip(to_encode, encoded):
                try:
                    parts[i] = self._encoded(parts[i], f_row)
                except InvalidInput as exc:
                    self._reject(exc)
                    out[i] = exc
        return [o if o is not _UNCHECKED else Observation(*parts[i])
                for i, o in enumerate(out)]

    def _check_item(self, it: Reading, pose: np.ndarray | None, feature: np.ndarray | None
                    ) -> tuple:
        """The :class:`Observation` fields of one reading (its feature None when it is an
        image still to encode), else the :class:`InvalidInput`; ``pose`` and ``feature``
        are the batch's checked values when it had them."""
        bound = self.cfg.world_bound_m
        p = pose if pose is not None else as_pose(it.pose, bound)
        given = feature is not None or (isinstance(it.obs, np.ndarray) and it.obs.ndim == 1)
        f = feature
        if given and f is None:
            f = as_feature(it.obs, self.encoder.dim)
        if it.seq is not None:      # judged on every pose received, refused or not
            self._check_step(str(it.actor), int(it.seq), p)
        t = None if it.truth is None else tuple(float(v) for v in as_pose(it.truth, bound))
        a = as_action(it.action, self.n_actions)
        score = as_score(it.score)
        sent = None if it.image is None or not len(it.image) else bytes(it.image)
        img = None
        if given:
            # a feature sent with its image is scored (the semantic scorer, when this memory
            # has one) from that image, decoded once here; the node view it may become is
            # then not decoded again
            if sent is not None and score is None and self.scorer is not None:
                img = as_rgb(sent, self.cfg.max_image_pixels)      # BadImage: refused
                score = float(self.scorer.score([img])[0])
        else:       # an image, encoded by the caller; sent as bytes, a node keeps those
            img = as_rgb(it.obs, self.cfg.max_image_pixels)
            sent = bytes(it.obs) if isinstance(it.obs, bytes) else None
        return (str(it.actor), f, p, a, score, t, img, sent)

    def _encoded(self, parts: tuple, f_row: np.ndarray) -> tuple:
        """``parts`` (:meth:`_check_item`) with the encoder's feature of its image, and its
        semantic score when it had none."""
        actor, _, p, a, score, t, img, sent = parts
        f = as_feature(f_row, self.encoder.dim)
        if score is None and self.scorer is not None:
            score = float(self.scorer.score([img])[0])
        return (actor, f, p, a, score, t, img, sent)

    def _check_step(self, actor: str, seq: int, pose: np.ndarray) -> None:
        """BadPose when ``pose`` is farther from the pose the actor sent before (refused or
        not) than ``memory.max_pose_step_m`` per step since: an odometry jump. Judged against
        the previous *received* pose, so a frame that moved once (an odometry reset) costs one
        observation, not every later one; a restarted actor (seq not increasing) starts anew."""
        slot = self.actors.slot(actor)
        prev, slot.seen = slot.seen, (seq, pose)
        if prev is None or seq <= prev[0]:
            return
        step = float(np.linalg.norm(pose[:3] - prev[1][:3]))
        allowed = self.cfg.max_pose_step_m * (seq - prev[0])
        if step > allowed:
            self.rejected["pose_step"] += 1
            raise BadPose(f"obs {seq} moved {step:.3g} m in {seq - prev[0]} step(s) "
                          f"(memory.max_pose_step_m = {self.cfg.max_pose_step_m:g})")

    # -- graph iteration (§III-B) -------------------------------------------------------
    def observe(self, ob: Observation) -> ObserveResult:
        """Ingest one checked observation (:meth:`check`): localize, admit, iterate edges.
        Nothing is checked again here."""
        if not isinstance(ob, Observation):
            raise TypeError(f"DGMem.observe takes the Observation DGMem.check returns, got "
                            f"{type(ob).__name__}")
        res = self._ingest(ob)
        if ob.truth is not None and res.new_node and res.node is not None:
            self._truth[res.node] = ob.truth
            self.store.add_truth(res.node, ob.truth)
        return res

    def _node_view(self, ob: Observation) -> bytes | None:
        """The JPEG a new node keeps: the bytes sent when they decode (already known when
        the scorer decoded them), else the decoded image re-encoded, else None."""
        if ob.sent_view is not None:
            if ob.rgb is not None:
                return ob.sent_view
            try:
                as_rgb(ob.sent_view, self.cfg.max_image_pixels)
                return ob.sent_view
            except InvalidInput:
                self.counts["node_images_refused"] += 1
                return None
        return None if ob.rgb is None else encode_jpeg(ob.rgb, self.cfg.jpeg_quality)

    def _ingest(self, ob: Observation) -> ObserveResult:
        cfg, g = self.cfg, self.graph
        actor_id, f, p, score = ob.actor, ob.feature, ob.pose, ob.score
        st = self.actors.slot(actor_id).trail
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
                node = g.add_node(f, p, self._node_view(ob), visits=0)
                d_node, new_node = -cfg.sim_alpha, True   # C^e = 0, C^s = -1
                self.store.add_node(g, node)
                self.counts["admitted"] += 1
            else:
                best, d_best = admission.best_match(nb, cfg.sim_alpha)
                if d_best < cfg.d_locate:                 # §III-B: else stay at v_{t-1}
                    node, d_node = best, d_best
        else:
            self.counts["semantic_rejects"] += 1
        st.push(f, ob.action, p)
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
        """Drop everything kept for ``actor_id`` (its one slot: localization, goal episode,
        the coach's track; the graph keeps what it admitted). True when there was something.
        The memory service calls it when the actor's liveliness token goes."""
        return self.actors.forget(str(actor_id)) is not None

    def actor_node(self, actor_id: str) -> int | None:
        st = self.actors.get(str(actor_id))
        return None if st is None else st.trail.node

    # -- exploration (§III-C) -----------------------------------------------------------
    def goal_probabilities(self) -> np.ndarray:
        """p_i of Eq. 2 for every node."""
        return exploration.goal_probabilities(self.graph.visits[:self.graph.n], self.cfg.gamma)

    def sample_goal(self, rng: np.random.Generator) -> int | None:
        """A goal node drawn with p_i ~ exp(-gamma c_i) (Eq. 2); None for an empty graph."""
        return exploration.sample_goal(self.graph, rng, self.cfg.gamma)

    def sample_goal_near(self, rng: np.random.Generator, actor_id: str, hops: int) -> int | None:
        """Eq. 2 among the nodes 1..``hops`` edges from where ``actor_id`` is localized; None
        when it is not localized or no node is that near (the caller falls back to
        :meth:`sample_goal`). Hop counts are symmetric (undirected edges), so the cached
        distances to the actor's node serve."""
        cur = self.actor_node(actor_id)
        if cur is None or cur not in self.graph:
            return None
        return exploration.sample_goal_near(self.graph, rng, self.cfg.gamma,
                                            self.distances_to(cur), int(hops))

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
        self.actors.slot(str(actor_id)).episode = ep

    def reward(self, actor_id: str, result: ObserveResult) -> Reward:
        """r_t = r^d + r^n + r^s for the transition ``result`` describes (Eq. 3-5)."""
        slot = self.actors.get(str(actor_id))
        ep = None if slot is None else slot.episode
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
