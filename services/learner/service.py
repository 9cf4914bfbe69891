"""The learner service: trains on the memory's segments and publishes weights (issue 5).

Cadence: one PPO update as soon as a segment from every actor is waiting (``train.actors``
segments; fewer after ``WAIT_S`` seconds, so a vanished actor never stalls learning), with
the imitation batches received since the last update; each update is a new policy version,
announced at once on ``weights/announce`` and published once in chunks on ``weights/chunk``
(the router fans them out; never one unbounded message), float16 on the wire by default
(``transport.weights_dtype``; the learner and ``policy.safetensors`` keep float32). The
``weights/fetch`` queryable serves the latest version's chunks to late joiners and to actors
that missed a chunk. A checkpoint is written every ``train.checkpoint_every`` updates and on
exit; on start the learner resumes from it.
"""

from __future__ import annotations

import hashlib
import logging
import time
from pathlib import Path

import torch
import zenoh

from common import keys, wire
from common.config import Config, TransportConfig
from common.rollout import ImitationBatch, Segment
from common.service import BadInput, Every, StopFlag
from common.transport import channel_subscriber, open_client, reliable_publisher
from services.learner.checkpoint import atomic_write, restore_learner, save_checkpoint
from services.learner.learner import Learner
from services.learner.weights import encode_weights

log = logging.getLogger("dgmem.learner")
WAIT_S = 20.0


def chunk(blob: bytes, size: int) -> list[bytes]:
    return [blob[i:i + size] for i in range(0, len(blob), size)] or [b""]


class Broadcast:
    """One policy version as it goes on the wire: the blob (float16 tensors when
    ``transport.weights_dtype = "float16"``; the learner itself keeps float32), its chunks,
    and the announcement, encoded once per version rather than once per (re)announce."""

    def __init__(self, net: torch.nn.Module, version: int, tcfg: TransportConfig,
                 **meta: int) -> None:
        self.version = version
        self.blob = encode_weights(net, version, half=tcfg.weights_dtype == "float16", **meta)
        parts = chunk(self.blob, tcfg.chunk_bytes)
        self.chunks = [wire.encode("weights_chunk", version=version, index=i, chunks=len(parts),
                                   data=c) for i, c in enumerate(parts)]
        self.announcement = wire.encode("weights", version=version, size=len(self.blob),
                                        chunks=len(parts),
                                        sha256=hashlib.sha256(self.blob).hexdigest())

    def publish(self, announce: zenoh.Publisher, chunk_pub: zenoh.Publisher | None) -> None:
        """Announce; with ``chunk_pub``, publish every chunk once (the router fans them out)."""
        announce.put(self.announcement)
        if chunk_pub is not None:
            for c in self.chunks:
                chunk_pub.put(c)

    def reply(self, query: zenoh.Query) -> None:
        """Serve every chunk to a ``weights/fetch`` query (a late joiner, a missed chunk)."""
        for c in self.chunks:
            query.reply(query.key_expr, c)
        query.drop()


def run(cfg: Config, run_dir: Path, connect: str | None, ident: str = "main",
        feature_dim: int | None = None) -> int:
    ns = cfg.transport.namespace
    stop = StopFlag()
    torch.set_num_threads(1)
    if feature_dim is None:
        from services.memory.encoders import make_encoder
        feature_dim = make_encoder(cfg.memory).dim
    learner = Learner(cfg.learner, feature_dim, 3, cfg.memory.beta, cfg.train.seed)
    ckpt = run_dir / "checkpoint.pt"
    if ckpt.exists():
        restore_learner(learner, ckpt)
        log.info("resumed from %s at version %d", ckpt, learner.c.version)
    bad = BadInput()

    def publish_blob() -> Broadcast:
        meta = {"feature_dim": feature_dim, "n_actions": 3, "gru_size": learner.net.gru_size}
        atomic_write(run_dir / "policy.safetensors",      # on disk: full float32
                     encode_weights(learner.net, learner.c.version, **meta))
        return Broadcast(learner.net, learner.c.version, cfg.transport, **meta)

    with open_client(cfg.transport, connect) as session:
        token = session.liveliness().declare_token(keys.alive(ns, "learner", ident))
        seg_sub = channel_subscriber(session, keys.rollout(ns), 1024)
        il_sub = channel_subscriber(session, keys.imitation(ns), 1024)
        fetch = session.declare_queryable(keys.weights_fetch(ns), zenoh.handlers.FifoChannel(64))
        announce = reliable_publisher(session, keys.weights_announce(ns))
        chunk_pub = reliable_publisher(session, keys.weights_chunks(ns))
        metrics_pub = session.declare_publisher(keys.metrics(ns, "learner", ident))
        current = publish_blob()
        current.publish(announce, chunk_pub)
        segments: list[Segment] = []
        imitation: list[ImitationBatch] = []
        first_wait = None
        tick = Every(1.0)
        reannounce = Every(2.0)       # late joiners learn the version without waiting
        try:
            while not stop:
                busy = False
                s = seg_sub.try_recv()
                while s is not None:
                    busy = True
                    try:
                        m = wire.decode("rollout", s.payload.to_bytes(),
                                        cfg.transport.max_message_bytes)
                        segments.append(Segment(m["obs"], m["goal"], m["actions"], m["logp"],
                                                m["values"], m["rewards"], m["starts"],
                                                m["dones"], m["truncs"], m["versions"], m["h0"],
                                                m["bootstrap"], m["actor"]))
                        first_wait = first_wait or time.monotonic()
                    except wire.WireError as exc:
                        bad.drop(str(s.key_expr), exc.reason, str(exc))
                    s = seg_sub.try_recv()
                s = il_sub.try_recv()
                while s is not None:
                    busy = True
                    try:
                        m = wire.decode("imitation", s.payload.to_bytes(),
                                        cfg.transport.max_message_bytes)
                        imitation = (imitation + [ImitationBatch(m["obs"], m["goal"], m["actions"],
                                                                 m["mask"])])[-8:]
                    except wire.WireError as exc:
                        bad.drop(str(s.key_expr), exc.reason, str(exc))
                    s = il_sub.try_recv()
                ready = len(segments) >= cfg.train.actors or (
                    segments and first_wait and time.monotonic() - first_wait > WAIT_S)
                if ready:
                    stats = learner.update(segments, imitation)
                    segments, imitation, first_wait = [], [], None
                    current = publish_blob()
                    current.publish(announce, chunk_pub)
                    log.info("version %d: %s", learner.c.version,
                             {k: round(v, 4) for k, v in stats.items()})
                    if learner.c.updates % max(1, cfg.train.checkpoint_every) == 0:
                        save_checkpoint(ckpt, learner.state_dict())
                q = fetch.try_recv()
                while q is not None:
                    busy = True
                    current.reply(q)
                    q = fetch.try_recv()
                if reannounce():
                    current.publish(announce, None)   # late joiners then fetch
                if tick():
                    metrics_pub.put(wire.encode("metrics", role="learner", id=ident, t=time.time(),
                                                values={"version": learner.c.version,
                                                        "updates": learner.c.updates,
                                                        "env_steps": learner.c.env_steps,
                                                        "dropped_stale": learner.c.dropped_stale,
                                                        "bad_messages": bad.total}))
                if not busy:
                    time.sleep(0.005)
        finally:
            save_checkpoint(ckpt, learner.state_dict())
            fetch.undeclare()
            token.undeclare()
    log.info("learner stopped at version %d", learner.c.version)
    return 0
