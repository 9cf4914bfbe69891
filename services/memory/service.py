"""The memory service: DGMem behind Zenoh (issue 5; pure logic in ``coach.py``/``dgmem.py``).

Loop: drain the bounded observation queue, validate each message (``common.wire``), hand it to
the :class:`Coach`, publish what comes back (goals to the actor, rollout segments and
imitation batches to the learner, graph changes), answer graph queries, publish metrics once a
second, notice processes that come and go (liveliness). Bad messages are logged once per
sender, counted and dropped; the graph is never touched by them.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from common import keys, wire
from common.config import Config
from common.errors import InvalidInput
from common.records import StepRecord
from common.service import BadInput, Every, StopFlag
from common.transport import channel_subscriber, open_client, reliable_publisher
from services.memory.coach import Coach
from services.memory.dgmem import DGMem
from services.memory.encoders import make_encoder
from services.memory.images import encode_jpeg
from services.memory.scorers import make_scorer
from services.memory.store import SqliteStore

log = logging.getLogger("dgmem.memory")


def open_memory(cfg: Config, run_dir: Path) -> DGMem:
    enc = make_encoder(cfg.memory)
    store = SqliteStore(run_dir / "graph.db", enc.name, enc.dim, cfg.memory.commit_interval_s)
    return DGMem(cfg.memory, enc, make_scorer(cfg.memory), store)


class QueryHandler:
    """Graph queries (``dgmem graph ...``): a MessagePack map in, a MessagePack map out."""

    def __init__(self, mem: DGMem) -> None:
        self.mem = mem

    def answer(self, name: str, params: dict) -> dict:
        mem, g = self.mem, self.mem.graph
        if name == "stats":
            st = mem.stats()
            st["rejected"] = dict(st.get("rejected", {}))
            return st
        if name == "nodes":
            n = g.n
            return {"nodes": [{"id": i, "pose": [float(v) for v in g.poses[i]],
                               "visits": int(g.visits[i])} for i in range(n)]}
        if name == "edges":
            return {"edges": [{"a": int(a), "b": int(b), "count": int(e.count),
                               "trajectory": 0 if e.traj is None else int(e.traj.length)}
                              for (a, b), e in g.edges.items()]}
        if name == "node":
            node = int(params.get("id", -1))
            img = mem.node_image(node)
            return {"id": node, "pose": [float(v) for v in mem.node_pose(node)],
                    "visits": int(g.visits[node]),
                    "jpeg": b"" if img is None else encode_jpeg(img, 95)}
        if name == "path":
            # optional radius / min_cos / hops: the navigator's plan with shortcuts (DGMem.plan)
            p = mem.plan(int(params.get("a", -1)), int(params.get("b", -1)),
                         float(params.get("radius", 0.0)), float(params.get("min_cos", 1.0)),
                         int(params.get("hops", 2)))
            return {"path": p}
        if name == "localize":
            loc = mem.localize_image(bytes(params.get("image", b"")))
            return {"node": loc.node, "cos": None if np.isnan(loc.cos) else float(loc.cos)}
        raise InvalidInput(f"unknown query {name!r}")


def run(cfg: Config, run_dir: Path, connect: str | None, ident: str = "main") -> int:
    ns = cfg.transport.namespace
    stop = StopFlag()
    mem = open_memory(cfg, run_dir)
    coach = Coach(mem, cfg.learner.nsteps, cfg.train.goal_timeout, cfg.learner.gru_size,
                  cfg.train.seed)
    bad = BadInput()
    counts = {"obs": 0, "segments": 0, "imitation": 0, "goals": 0, "queries": 0}
    with open_client(cfg.transport, connect) as session:
        token = session.liveliness().declare_token(keys.alive(ns, "memory", ident))
        alive = session.liveliness().declare_subscriber(keys.alive_all(ns),
                                                        zenoh.handlers.FifoChannel(256),
                                                        history=True)
        obs_sub = channel_subscriber(session, keys.obs_all(ns), cfg.transport.queue_size)
        queryables = {q: session.declare_queryable(keys.query(ns, q),
                                                   zenoh.handlers.FifoChannel(64))
                      for q in keys.QUERIES}
        rollout_pub = reliable_publisher(session, keys.rollout(ns))
        il_pub = reliable_publisher(session, keys.imitation(ns))
        graph_pub = reliable_publisher(session, keys.graph_changes(ns))
        metrics_pub = session.declare_publisher(keys.metrics(ns, "memory", ident))
        goal_pubs: dict[str, zenoh.Publisher] = {}
        handler = QueryHandler(mem)
        live: set[str] = set()
        tick = Every(1.0)
        rewards: list[float] = []
        log.info("memory service up: %d nodes loaded from %s", mem.graph.n, run_dir / "graph.db")
        try:
            while not stop:
                busy = False
                for _ in range(256):
                    sample = obs_sub.try_recv()
                    if sample is None:
                        break
                    busy = True
                    sender = str(sample.key_expr)
                    try:
                        m = wire.decode("obs", sample.payload.to_bytes(),
                                        cfg.transport.max_message_bytes)
                        if f"{ns}/obs/{m['actor']}" not in sender:
                            raise wire.WireError("bad_field", "actor id differs from its key")
                        rec = StepRecord(m["actor"], m["seq"], tuple(m["pose"]), m["prev_action"],
                                         m["collided"], m["action"], m["logp"], m["value"],
                                         m["version"], m["episode"], m["subgoal"], m["start"],
                                         m["hidden"] if m["hidden"] is not None
                                         else np.zeros(cfg.learner.gru_size, np.float32),
                                         m["feature"], m["image"])
                        out = coach.ingest(rec)
                    except wire.WireError as exc:
                        bad.drop(sender, exc.reason, str(exc))
                        continue
                    except InvalidInput as exc:
                        bad.drop(sender, type(exc).__name__, str(exc))
                        continue
                    counts["obs"] += 1
                    rewards.append(out.reward)
                    res = out.result
                    if res.new_node:
                        graph_pub.put(wire.encode(
                            "graph", event="node", t=time.time(), node=res.node,
                            pose=list(map(float, mem.node_pose(res.node)))[:4], a=-1, b=-1,
                            count=0, nodes=mem.graph.n, edges=len(mem.graph.edges)))
                    if res.edge is not None:
                        e = mem.edge(*res.edge)
                        graph_pub.put(wire.encode(
                            "graph", event="edge", t=time.time(), node=-1, pose=[0.0] * 4,
                            a=res.edge[0], b=res.edge[1], count=0 if e is None else e.count,
                            nodes=mem.graph.n, edges=len(mem.graph.edges)))
                    for g in out.goals:
                        pub = goal_pubs.get(g.actor)
                        if pub is None:
                            pub = goal_pubs[g.actor] = reliable_publisher(session,
                                                                          keys.goal(ns, g.actor))
                        pub.put(wire.encode("goal", actor=g.actor, episode=g.episode,
                                            goal=g.goal, subgoal=g.subgoal, feature=g.feature))
                        counts["goals"] += 1
                    for seg in out.segments:
                        rollout_pub.put(wire.encode(
                            "rollout", actor=seg.actor, obs=seg.obs, goal=seg.goal,
                            actions=seg.actions, logp=seg.logp, values=seg.values,
                            rewards=seg.rewards, starts=seg.starts, dones=seg.dones,
                            truncs=seg.truncs, versions=seg.versions, h0=seg.h0,
                            bootstrap=seg.bootstrap))
                        counts["segments"] += 1
                        for _b in range(cfg.train.imitation_batches):
                            b = coach.imitation(cfg.learner.il_batch_size)
                            if b is not None:
                                il_pub.put(wire.encode("imitation", obs=b.obs, goal=b.goal,
                                                       actions=b.actions, mask=b.mask))
                                counts["imitation"] += 1
                for name, q in queryables.items():
                    query = q.try_recv()
                    while query is not None:
                        busy = True
                        counts["queries"] += 1
                        _reply(query, name, handler)
                        query = q.try_recv()
                ev = alive.try_recv()
                while ev is not None:
                    who = str(ev.key_expr)
                    if ev.kind == zenoh.SampleKind.PUT:
                        live.add(who)
                    else:
                        live.discard(who)
                        log.warning("process gone: %s", who)
                    ev = alive.try_recv()
                if tick():
                    st = mem.stats()
                    metrics_pub.put(wire.encode("metrics", role="memory", id=ident, t=time.time(),
                                                values={"nodes": st["nodes"], "edges": st["edges"],
                                                        "observations": counts["obs"],
                                                        "segments": counts["segments"],
                                                        "success_rate": coach.success_rate(),
                                                        "reward_mean": float(np.mean(rewards))
                                                        if rewards else 0.0,
                                                        "bad_messages": bad.total,
                                                        "live_processes": len(live)}))
                    rewards = []
                if not busy:
                    time.sleep(0.002)
        finally:
            mem.close()                       # commits the graph
            for q in queryables.values():
                q.undeclare()
            token.undeclare()
    log.info("memory service stopped: %s, bad %s", counts, dict(bad.counts))
    return 0


def _reply(query: zenoh.Query, name: str, handler: QueryHandler) -> None:
    try:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        params = msgpack.unpackb(payload, raw=False) if payload else {}
        if not isinstance(params, dict):
            raise InvalidInput("query parameters must be a map")
        answer = {"ok": True, **handler.answer(name, params)}
    except Exception as exc:  # a bad query must never stop the service
        answer = {"ok": False, "error": str(exc).splitlines()[0] if str(exc) else type(exc).__name__}
    query.reply(query.key_expr, msgpack.packb(answer, use_bin_type=True))
    query.drop()                      # finalize: the asker stops waiting for more replies
