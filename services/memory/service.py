"""The memory service: DGMem and its coach behind a bus (the pure logic is ``coach.py`` and
``dgmem.py``).

Each :meth:`MemoryService.step` drains the bounded observation queue (each message decoded
and validated into an :class:`~dgmem.common.messages.Obs`, or an
:class:`~dgmem.common.messages.ObsBatch`
holding the K envs' observations of one step of an actor with ``sim.envs_per_actor = K``,
each env id checked against the sending actor's key), hands every observation to the
:class:`Coach` (a batch at once: ``Coach.ingest_batch``), publishes what comes back (goals
to the actor, on its process's key, rollout segments and imitation batches to the learner,
graph changes), answers graph queries, notices processes that come and go (liveliness) and
publishes metrics once a second. Bad messages are logged once per
sender, counted and dropped; the graph is never touched by them.

Imitation cadence (paper §III-D): ``train.imitation_batches`` batches for every
``train.actors`` segments, i.e. for every PPO update the learner makes (it updates on that many
segments), published before the segment that completes the group so they reach the learner
with it. ``dgmem train`` and ``dgmem up`` run this same object, so both train on the same
amount of imitation data per update.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections import Counter
from pathlib import Path
from typing import Callable

import msgspec
import numpy as np

from dgmem.common import heartbeat, keys, wire
from dgmem.common.bus import Bus
from dgmem.common.config import Config, refuse_house_changes
from dgmem.common.errors import InvalidInput
from dgmem.common.imageheader import view_refusal
from dgmem.common.messages import (
    EdgeInfo,
    EdgesReply,
    GraphChange,
    ImitationBatch,
    LocalizeReply,
    Metrics,
    NodeInfo,
    NodeReply,
    NodesReply,
    Obs,
    ObsBatch,
    PathReply,
    QueryError,
    Reply,
    StatsReply,
    env_owner,
)
from dgmem.common.service import BadInput, Every, QueueDrops
from dgmem.services.memory.coach import Coach, CoachOutput
from dgmem.services.memory.dgmem import DGMem
from dgmem.services.memory.errors import Busy
from dgmem.services.memory.images import encode_jpeg
from dgmem.services.memory.runs import open_memory
from dgmem.services.memory.store import WriterLock

log = logging.getLogger("dgmem.memory")

OBS_MESSAGES = (Obs, ObsBatch)  # what an actor sends on obs/<actor>: one env's step, or K envs'
DRAIN_PER_STEP = 256           # observations one step ingests at most (then queries get a turn)
QUERIES_PER_STEP = 16          # queries one step answers at most (then observations get a turn)


def _page(params: object, total: int) -> tuple[int, int, int | None]:
    """(first, end, next offset or None) of the page ``params`` (a PageQuery) asks for."""
    lo = min(params.offset, total)  # type: ignore[attr-defined]
    hi = min(lo + params.limit, total)  # type: ignore[attr-defined]
    return lo, hi, hi if hi < total else None


class QueryHandler:
    """Graph queries (``dgmem graph ...``): typed parameters in, a typed reply out."""

    def __init__(self, mem: DGMem, dropped: BadInput | None = None,
                 evicted: Counter[str] | None = None, timeout_s: float | None = None) -> None:
        self.mem = mem
        self.timeout_s = timeout_s            # a path search's time budget (None: unbounded)
        self.busy = 0                         # queries cut off by it
        self.errors: Counter[str] = Counter()  # error replies by reason (stats.query_errors)
        self.dropped = dropped if dropped is not None else BadInput()
        self.evicted = evicted if evicted is not None else Counter()

    def answer(self, name: str, params: object) -> Reply:
        mem, g = self.mem, self.mem.graph
        if name == "stats":
            return msgspec.convert({**mem.stats(), "dropped": dict(self.dropped.counts),
                                    "evicted": dict(self.evicted),
                                    "query_errors": dict(self.errors)}, StatsReply)
        if name == "nodes":
            lo, hi, nxt = _page(params, g.n)
            return NodesReply(nodes=[NodeInfo(id=i, pose=[float(v) for v in g.poses[i]][:4],
                                              visits=int(g.visits[i])) for i in range(lo, hi)],
                              total=g.n, next=nxt)
        if name == "edges":
            lo, hi, nxt = _page(params, len(g.edges))
            return EdgesReply(edges=[EdgeInfo(a=int(a), b=int(b), count=int(e.count),
                                              trajectory=0 if e.traj is None
                                              else int(e.traj.length))
                                     for (a, b), e in itertools.islice(g.edges.items(), lo, hi)],
                              total=len(g.edges), next=nxt)
        if name == "node":
            node = params.id  # type: ignore[attr-defined]
            if node not in g:
                raise InvalidInput(f"no node {node} (the graph has {g.n})")
            img = mem.node_image(node)
            return NodeReply(id=node, pose=[float(v) for v in mem.node_pose(node)][:4],
                             visits=int(g.visits[node]),
                             jpeg=b"" if img is None else encode_jpeg(img, 95))
        if name == "path":
            p = params  # the navigator's plan, with optional shortcuts (DGMem.plan)
            deadline = None if self.timeout_s is None else time.monotonic() + self.timeout_s
            path = mem.plan(p.a, p.b, p.radius, p.min_cos, p.hops,  # type: ignore[attr-defined]
                            deadline=deadline)
            return PathReply(path=None if path is None else [int(n) for n in path])
        if name == "localize":
            loc = mem.localize_image(params.image)  # type: ignore[attr-defined]
            return LocalizeReply(node=loc.node,
                                 cos=None if np.isnan(loc.cos) else float(loc.cos))
        raise InvalidInput(f"unknown query {name!r}")

    def reply_bytes(self, name: str, payload: bytes) -> bytes:
        """The encoded reply to one query; a bad query is an ``ok: false`` reply, never an
        exception (it must not stop the service)."""
        try:
            answer: Reply = self.answer(name, wire.decode_query(name, payload))
        except Exception as exc:  # noqa: BLE001 - any failure is the asker's answer
            if isinstance(exc, Busy):
                self.busy += 1
            self.errors[str(getattr(exc, "reason", None) or type(exc).__name__)] += 1
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            answer = QueryError(error=text[:400])
        return wire.encode(answer)


class MemoryService:
    """DGMem behind a bus: construct with a config and a bus, call :meth:`step` in a loop,
    then :meth:`close` (which commits the graph)."""

    def __init__(self, cfg: Config, bus: Bus, run_dir: Path, ident: str = "main", *,
                 scene: str | None = None, n_actions: int, mem: DGMem | None = None,
                 clock: Callable[[], float] = time.time) -> None:
        refuse_house_changes(cfg, "memory service")
        self.cfg, self.bus, self.ident, self.clock = cfg, bus, ident, clock
        self.ns = ns = cfg.transport.namespace
        # the one writer of run_dir/graph.db: a second memory service on it exits here
        self._writer = WriterLock(Path(run_dir) / "graph.db")
        try:
            with heartbeat.long_operation("loading the graph"):
                self.mem = mem if mem is not None else open_memory(cfg, run_dir, scene=scene,
                                                                   n_actions=n_actions)
        except BaseException:
            self._writer.release()
            raise
        self.coach = Coach.from_config(self.mem, cfg)
        self.bad = BadInput()
        self.counts = {"obs": 0, "segments": 0, "imitation": 0, "goals": 0, "queries": 0}
        self.segments_per_update = max(1, int(cfg.train.actors))
        self.live: set[str] = set()
        # per-actor state lives in one slot per env in DGMem's actor table (at most
        # memory.max_actors, the least recently seen evicted first); an actor process's goal
        # publisher goes with its last env. Evictions are counted by reason
        self.max_actors = int(cfg.memory.max_actors)
        self.evicted: Counter[str] = Counter()
        self.reward_sum, self.reward_count = 0.0, 0     # over the service's life
        self._metrics_mark = (0.0, 0)
        self._tick = Every(1.0)
        self._token = bus.token(keys.alive(ns, "memory", ident))
        self._alive = bus.liveliness(keys.alive_all(ns), 256)
        self._obs = bus.subscribe(keys.obs_all(ns), cfg.transport.queue_size,
                                  cfg.transport.queue_bytes)
        self._queue_drops = QueueDrops(self.bad)
        self._queue_drops.watch(keys.obs_all(ns), self._obs)
        self._queries = {q: bus.queryable(keys.query(ns, q), 64) for q in keys.QUERIES}
        self._rollout = bus.publisher(keys.rollout(ns))
        self._imitation = bus.publisher(keys.imitation(ns))
        self._graph = bus.publisher(keys.graph_changes(ns))
        self._metrics = bus.publisher(keys.metrics(ns, "memory", ident), reliable=False)
        self._goals: dict[str, object] = {}          # goal publishers by actor process
        self._handler = QueryHandler(self.mem, self.bad, self.evicted,
                                     cfg.memory.query_timeout_s)
        self.query_budget_s = float(cfg.memory.query_budget_s)
        self._next_query = 0
        self._closed = False
        log.info("memory service up: %d nodes loaded", self.mem.graph.n)

    # -- one step ---------------------------------------------------------------------------
    def step(self) -> bool:
        """Drain inputs, feed the coach, emit outputs; True when there was work."""
        busy = False
        for _ in range(DRAIN_PER_STEP):
            sample = self._obs.try_recv()
            if sample is None:
                break
            busy = True
            self._ingest(sample.key, sample.payload)
        self._queue_drops.sync()
        busy = self._answer_queries() or busy
        ev = self._alive.try_recv()
        while ev is not None:
            if ev.alive:
                if len(self.live) < 4 * self.max_actors:      # a count only: bounded too
                    self.live.add(ev.key)
            else:
                self.live.discard(ev.key)
                log.info("process gone: %s", ev.key)
                who = keys.parse_alive(ev.key)
                if who is not None and who[0] == "actor":
                    self._forget(who[1], "gone")
            ev = self._alive.try_recv()
        if self._tick():
            self._publish_metrics()
        return busy

    def _answer_queries(self) -> bool:
        """Answer at most QUERIES_PER_STEP waiting queries and for at most
        memory.query_budget_s (the query under way finishes; a path search is cut off at
        memory.query_timeout_s with a "busy, retry" reply), taking the queryables in turn from
        where the last step stopped, so a flood of queries, or slow ones on a huge graph,
        starves neither the other queries nor ingest; True when there were any."""
        names = list(self._queries)
        answered, idle = 0, 0
        t0 = time.monotonic()
        while (answered < QUERIES_PER_STEP and idle < len(names)
               and time.monotonic() - t0 < self.query_budget_s):
            name = names[self._next_query % len(names)]
            self._next_query += 1
            query = self._queries[name].try_recv()
            if query is None:
                idle += 1
                continue
            idle = 0
            answered += 1
            self.counts["queries"] += 1
            query.reply(self._handler.reply_bytes(name, query.payload))
            query.finish()
        return answered > 0

    def _ingest(self, sender: str, payload: bytes) -> None:
        """One message from ``obs/<actor>``: an ``obs`` (an actor with one env) or an
        ``obs_batch`` (the K envs of one actor step). Every env id must belong to the key's
        actor (its own id; in a batch ``<actor>-<k>``), else the message is dropped and
        counted; then each observation is checked and ingested as its own env."""
        try:
            msg = wire.decode_any(OBS_MESSAGES, payload, self.cfg.transport.max_message_bytes)
            if isinstance(msg, ObsBatch):
                if sender != keys.obs(self.ns, msg.actor):
                    raise wire.WireError("bad_field", "actor id differs from its key")
                for rec in msg.obs:           # the record checked this; a service keeps its word
                    if not env_owner(rec.actor, msg.actor):
                        raise wire.WireError("bad_field", f"env {rec.actor!r} is not one of "
                                                          f"actor {msg.actor!r}'s")
                owner, recs = msg.actor, msg.obs
            else:
                assert isinstance(msg, Obs)
                if sender != keys.obs(self.ns, msg.actor):
                    raise wire.WireError("bad_field", "actor id differs from its key")
                owner, recs = msg.actor, [msg]
        except wire.WireError as exc:
            self.bad.drop(sender, exc.reason, str(exc))
            return
        taken = []
        for rec in recs:
            try:
                claimed = self.mem.actors.owner(rec.actor) or owner
                if claimed != owner:     # "a-1" of actor "a" vs a one-env actor named "a-1"
                    raise wire.WireError("bad_field", f"env {rec.actor!r} belongs to actor "
                                                      f"{claimed!r}")
                refused = view_refusal(rec.image, rec.width, rec.height,   # before decoding
                                       self.cfg.memory.max_image_pixels)        # (a bomb)
                if refused is not None:
                    raise refused
            except (wire.WireError, InvalidInput) as exc:
                self.bad.drop(sender, getattr(exc, "reason", None) or type(exc).__name__,
                              str(exc))
                continue
            self._seen(rec.actor, owner)  # before the coach: even a refused obs may start a track
            taken.append(rec)
        if not taken:
            return
        outs: list[CoachOutput | InvalidInput]
        if len(taken) == 1:
            try:
                outs = [self.coach.ingest(taken[0])]
            except InvalidInput as exc:
                outs = [exc]
        else:
            outs = self.coach.ingest_batch(taken)
        for out in outs:
            if isinstance(out, InvalidInput):
                self.bad.drop(sender, getattr(out, "reason", type(out).__name__), str(out))
                continue
            self.counts["obs"] += 1
            self.reward_sum += out.reward
            self.reward_count += 1
            self._emit(out)

    def _seen(self, env: str, owner: str) -> None:
        """Mark env ``env`` (of actor process ``owner``) most recently seen; past
        memory.max_actors envs, the least recently seen one is evicted (a flood of made-up ids
        costs the envs it displaces one transition and their goal episode, never the graph,
        and never grows the state)."""
        self.mem.actors.slot(env, owner)
        for gone, gone_owner in self.mem.actors.take_evicted():
            self._evicted(gone, gone_owner, "lru")

    def _forget(self, actor: str, reason: str) -> None:
        """Drop every piece of per-env state of actor process ``actor``'s envs (the graph
        keeps their nodes): its liveliness token went."""
        envs = self.mem.actors.owned_by(actor) or [actor]
        for e in envs:
            owner = self.mem.actors.owner(e) or e
            if self.coach.forget(e):
                self._evicted(e, owner, reason)
            else:
                self._drop_route(owner)

    def _evicted(self, env: str, owner: str, reason: str) -> None:
        """``env``'s slot went: count it; its actor's goal publisher goes with the actor's
        last env."""
        self._drop_route(owner)
        self.evicted[reason] += 1
        log.debug("env %s of actor %s forgotten (%s)", env, owner, reason)

    def _drop_route(self, owner: str) -> None:
        if self.mem.actors.owned_by(owner):
            return
        pub = self._goals.pop(owner, None)
        undeclare = getattr(pub, "undeclare", None)
        if undeclare is not None:
            undeclare()

    def _emit(self, out: CoachOutput) -> None:
        mem, res = self.mem, out.result
        if res.new_node and res.node is not None:
            self._graph.put(wire.encode(GraphChange(
                event="node", t=self.clock(), node=res.node,
                pose=[float(v) for v in mem.node_pose(res.node)][:4], a=-1, b=-1, count=0,
                nodes=mem.graph.n, edges=len(mem.graph.edges))))
        if res.edge is not None:
            e = mem.edge(*res.edge)
            self._graph.put(wire.encode(GraphChange(
                event="edge", t=self.clock(), node=-1, pose=[0.0] * 4, a=res.edge[0],
                b=res.edge[1], count=0 if e is None else e.count, nodes=mem.graph.n,
                edges=len(mem.graph.edges))))
        for ea, eb in res.pruned:    # Edge Iteration's pruning: the live view drops the line
            self._graph.put(wire.encode(GraphChange(
                event="edge_removed", t=self.clock(), node=-1, pose=[0.0] * 4, a=ea, b=eb,
                count=0, nodes=mem.graph.n, edges=len(mem.graph.edges))))
        for g in out.goals:          # on the env's actor's key (an env's own key for K = 1)
            owner = self.mem.actors.owner(g.actor) or g.actor
            pub = self._goals.get(owner)
            if pub is None:
                pub = self._goals[owner] = self.bus.publisher(keys.goal(self.ns, owner))
            pub.put(wire.encode(g))  # type: ignore[attr-defined]
            self.counts["goals"] += 1
        for seg in out.segments:
            self.counts["segments"] += 1
            if self.counts["segments"] % self.segments_per_update == 0:
                for b in self.imitation_batches():
                    self._imitation.put(wire.encode(b))
                    self.counts["imitation"] += 1
            self._rollout.put(wire.encode(seg))

    def imitation_batches(self) -> list[ImitationBatch]:
        """The imitation batches of one PPO update (none while DGMem has no trajectories)."""
        out = []
        for _ in range(self.cfg.train.imitation_batches):
            b = self.coach.imitation(self.cfg.learner.il_batch_size)
            if b is not None:
                out.append(b)
        return out

    def _publish_metrics(self) -> None:
        st = self.mem.stats()
        self._metrics.put(wire.encode(Metrics(
            role="memory", id=self.ident, t=self.clock(),
            values={"nodes": float(st["nodes"]), "edges": float(st["edges"]),  # type: ignore[arg-type]
                    "observations": self.counts["obs"], "segments": self.counts["segments"],
                    "imitation_batches": self.counts["imitation"],
                    "success_rate": self.coach.success_rate(),
                    "goal_hops": float(self.coach.goal_hops),
                    "reward_mean": self.reward_mean_since(self._metrics_mark),
                    "bad_messages": self.bad.total, "live_processes": len(self.live),
                    "actors_tracked": len(self.mem.actors),
                    "queries": self.counts["queries"], "queries_busy": self._handler.busy,
                    "obs_gaps": self.coach.obs_gaps,
                    "edge_failures": self.coach.trust.failures,
                    "edges_distrusted": self.coach.trust.removed,
                    "store_commit_failures": st["store"].get("commit_failures", 0),  # type: ignore[attr-defined]
                    "store_pending_nodes": st["store"].get("pending_nodes", 0),  # type: ignore[attr-defined]
                    "actors_evicted": sum(self.evicted.values())})))
        self._metrics_mark = self.reward_mark()

    def reward_mark(self) -> tuple[float, int]:
        return self.reward_sum, self.reward_count

    def reward_mean_since(self, mark: tuple[float, int]) -> float:
        """The mean reward of the transitions ingested since ``mark`` (0 when none)."""
        n = self.reward_count - mark[1]
        return (self.reward_sum - mark[0]) / n if n else 0.0

    def close(self) -> None:
        """Commit the graph and leave the bus (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.mem.close()
        finally:
            self._writer.release()
        for q in self._queries.values():
            q.undeclare()
        self._obs.undeclare()
        self._alive.undeclare()
        self._token.undeclare()
        log.info("memory service stopped: %s, bad %s", self.counts, dict(self.bad.counts))
