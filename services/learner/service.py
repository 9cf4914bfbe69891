"""The learner service: trains on the memory's segments and publishes versioned weights.

Cadence, one code path for ``dgmem train`` and the stack: one PPO update on exactly
``train.actors`` segments as soon as that many are waiting (fewer after
``learner.segment_wait_s`` seconds, so a vanished actor never stalls learning), with the
imitation batches the memory sent for that update (``train.imitation_batches`` for every
``train.actors`` segments, published before the group's last segment; the learner takes
them oldest first, draining its imitation queue again once a group is complete, so batches
that arrived while it read the segments are not left for the next update). Each update is a new
policy version, announced at once on ``weights/announce`` and published once in chunks on
``weights/chunk`` (the router fans them out; never one unbounded message), float16 on the wire
by default (``transport.weights_dtype``; the learner and ``policy.safetensors`` keep float32).
The ``weights/fetch`` queryable serves the latest version's chunks to late joiners and to
actors that missed a chunk. A checkpoint is written every ``train.checkpoint_every`` updates
and on close; on start the learner resumes from it. ``learner_log.jsonl`` in the run directory
gets one row per update (version, env steps, segments, imitation batches received and trained
on, and :data:`LOGGED_STATS`: entropy, KL, clip fraction, losses, imitation accuracy on the
trained and on unseen batches, goal sensitivity, learning rate, each a mean over the update),
and ``tensorboard/learner/`` the same update's scalars against env steps
(``common/scalars.py``), with the behaviour value and DGMem reward of the segments, policy
lag,
dropped stale steps and bad messages by reason.

A full disk (or any I/O error) under the run directory never stops the learner: updates and
broadcasts go on, a write that fails leaves the previous file whole (checkpoints and
``policy.safetensors`` are written atomically), is counted by file (``write_failures``) and
logged (the first, then once a minute), and the next one retries.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import time
from collections import Counter, deque
from pathlib import Path
from typing import Callable, TypeVar

import numpy as np
import torch

from dgmem.common import heartbeat, keys, wire
from dgmem.common.bus import Bus, Query, Subscription
from dgmem.common.config import Config, TransportConfig, learner_config, refuse_house_changes
from dgmem.common.messages import ImitationBatch, Metrics, Segment, WeightsAnnounce, WeightsChunk
from dgmem.common.scalars import Scalars, tb_dir
from dgmem.common.service import BadInput, Every, QueueDrops
from dgmem.models.weights import encode_weights
from dgmem.services.learner.checkpoint import atomic_write, restore_learner, save_checkpoint
from dgmem.services.learner.learner import Learner

log = logging.getLogger("dgmem.learner")
M = TypeVar("M", Segment, ImitationBatch)


FEATURE_BOUND = 1e3
"""|feature| bound of segments and imitation batches (the encoders' features are unit rows)."""
VALUE_BOUND = 1e6
"""|value|, |bootstrap| and |reward| bound (the obs message's value bound; DGMem's rewards are
a few units); beyond, a segment is refused at receipt: huge finite numbers once turned the
policy's weights into NaN, which every actor would then have loaded (found by the fuzzer)."""


def _bounded(a: np.ndarray, lo: float, hi: float) -> bool:
    return a.size == 0 or (float(a.min()) >= lo and float(a.max()) <= hi)


def check_segment(s: Segment, feature_dim: int, hidden: int, n_actions: int) -> None:
    """:class:`wire.WireError` unless ``s`` fits this learner and its numbers are in bounds."""
    try:
        s.validate(feature_dim, hidden, n_actions)
    except ValueError as exc:
        raise wire.WireError("bad_shape", str(exc)) from None
    if not (_bounded(s.obs, -FEATURE_BOUND, FEATURE_BOUND)
            and _bounded(s.goal, -FEATURE_BOUND, FEATURE_BOUND)
            and _bounded(s.h0, -FEATURE_BOUND, FEATURE_BOUND)):
        raise wire.WireError("bad_number", f"segment features beyond +-{FEATURE_BOUND:g}")
    if not (_bounded(s.values, -VALUE_BOUND, VALUE_BOUND)
            and _bounded(s.rewards, -VALUE_BOUND, VALUE_BOUND)
            and abs(s.bootstrap) <= VALUE_BOUND):
        raise wire.WireError("bad_number", f"segment values, rewards or bootstrap beyond "
                                           f"+-{VALUE_BOUND:g}")
    if not _bounded(s.logp, -50.0, 0.0):
        raise wire.WireError("bad_number", "segment logp outside [-50, 0] (as obs.logp)")
    if not _bounded(s.versions, 0, 2 ** 62):
        raise wire.WireError("bad_number", "segment versions must be >= 0")


def check_imitation(b: ImitationBatch, feature_dim: int, n_actions: int) -> None:
    """:class:`wire.WireError` unless ``b`` fits this learner (feature length, actions)."""
    B, T, D = b.obs.shape
    if B < 1 or T < 1 or D != feature_dim:
        raise wire.WireError("bad_shape", f"imitation batch of shape {b.obs.shape}, this "
                                          f"learner takes (B >= 1, T >= 1, {feature_dim})")
    if not (_bounded(b.obs, -FEATURE_BOUND, FEATURE_BOUND)
            and _bounded(b.goal, -FEATURE_BOUND, FEATURE_BOUND)):
        raise wire.WireError("bad_number", f"imitation features beyond +-{FEATURE_BOUND:g}")
    if not _bounded(b.actions[b.mask], 0, n_actions - 1):
        raise wire.WireError("bad_field", f"imitation actions outside 0..{n_actions - 1}")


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
        self.chunks = [wire.encode(WeightsChunk(version=version, index=i, chunks=len(parts),
                                                data=c)) for i, c in enumerate(parts)]
        self.announcement = wire.encode(WeightsAnnounce(
            version=version, size=len(self.blob), chunks=len(parts),
            sha256=hashlib.sha256(self.blob).hexdigest()))

    def publish(self, announce, chunk_pub) -> None:  # noqa: ANN001 - bus publishers
        """Announce; with ``chunk_pub``, publish every chunk once (the router fans them out)."""
        announce.put(self.announcement)
        if chunk_pub is not None:
            for c in self.chunks:
                chunk_pub.put(c)

    def reply(self, query: Query) -> None:
        """Serve every chunk to a ``weights/fetch`` query (a late joiner, a missed chunk)."""
        for c in self.chunks:
            query.reply(c)
        query.finish()


class LearnerService:
    """PPO + imitation behind a bus: construct, :meth:`step` in a loop, :meth:`close`."""

    def __init__(self, cfg: Config, bus: Bus, run_dir: Path, ident: str = "main", *,
                 feature_dim: int, n_actions: int,
                 clock: Callable[[], float] = time.monotonic) -> None:
        refuse_house_changes(cfg, "learner")
        self.cfg, self.bus, self.run_dir, self.ident, self.clock = cfg, bus, run_dir, ident, clock
        ns = cfg.transport.namespace
        self.feature_dim, self.n_actions = int(feature_dim), int(n_actions)
        self.learner = Learner(learner_config(cfg), feature_dim, n_actions, cfg.learner.beta,
                               cfg.train.seed)
        self.ckpt = run_dir / "checkpoint.pt"
        if self.ckpt.exists():
            restore_learner(self.learner, self.ckpt)
            log.info("resumed from %s at version %d", self.ckpt, self.learner.c.version)
        self.bad = BadInput()
        self.segments_per_update = max(1, int(cfg.train.actors))
        self.wait_s = float(cfg.learner.segment_wait_s)
        self.segments: list[Segment] = []
        self.imitation_batches = int(cfg.train.imitation_batches)
        # received, not yet trained on; bounded (a learner far behind keeps the newest groups).
        # Actors with K envs finish K segments each at once, so K groups' batches arrive
        # together: the bound holds 4 rounds of them, or updates would go without
        self.imitation: deque[ImitationBatch] = deque(
            maxlen=max(1, 4 * self.imitation_batches * cfg.sim.envs_per_actor))
        self.imitation_per_update: list[int] = []    # batches each update trained on
        self.last_stats: dict[str, float] | None = None
        self.recent: dict[str, float] = {}
        """The latest value of each progress figure (entropy, imitation accuracy, goal
        sensitivity): the imitation ones come from the last update that had a phase."""
        self.nonfinite_updates = 0
        self.write_failures: Counter[str] = Counter()     # by file: a full disk, an I/O error
        self._write_logged = -float("inf")
        self._first_wait: float | None = None
        self._token = bus.token(keys.alive(ns, "learner", ident))
        qb = cfg.transport.queue_bytes
        self._seg_sub = bus.subscribe(keys.rollout(ns), 1024, qb)
        self._il_sub = bus.subscribe(keys.imitation(ns), 1024, qb)
        self._queue_drops = QueueDrops(self.bad)
        self._queue_drops.watch(keys.rollout(ns), self._seg_sub)
        self._queue_drops.watch(keys.imitation(ns), self._il_sub)
        self._fetch = bus.queryable(keys.weights_fetch(ns), 64)
        self._announce = bus.publisher(keys.weights_announce(ns))
        self._chunks = bus.publisher(keys.weights_chunks(ns))
        self._metrics = bus.publisher(keys.metrics(ns, "learner", ident), reliable=False)
        self._tick = Every(1.0)
        self._reannounce = Every(2.0)       # late joiners learn the version without waiting
        self.current = self._publish_blob()
        self.current.publish(self._announce, self._chunks)
        self.scalars = Scalars(tb_dir(run_dir, "learner"), purge_step=self.learner.c.env_steps)
        self._closed = False

    def _publish_blob(self) -> Broadcast:
        lr = self.learner
        # env_steps: the run's count at this version, the clock the actors' house changes
        # keep (it arrives inside the blob the announcement's digest checks)
        meta = {"feature_dim": self.feature_dim, "n_actions": self.n_actions,
                "gru_size": lr.net.gru_size, "env_steps": lr.c.env_steps}
        blob = encode_weights(lr.net, lr.c.version, half=False, **meta)   # on disk: float32
        self._write("policy", lambda: atomic_write(self.run_dir / "policy.safetensors", blob))
        return Broadcast(lr.net, lr.c.version, self.cfg.transport, **meta)

    @property
    def checkpoint_failures(self) -> int:
        return self.write_failures["checkpoint"]

    def _write(self, what: str, write: Callable[[], object]) -> bool:
        """Run one file write; an OSError (a full disk) is counted and logged, never raised:
        the learner and the broadcast go on, the previous file stays whole."""
        try:
            write()
            return True
        except OSError as exc:
            self.write_failures[what] += 1
            now = time.monotonic()
            if now - self._write_logged >= 60.0:
                self._write_logged = now
                log.error("cannot write the %s in %s (%s); the previous one is kept and the "
                          "learner goes on (failures so far: %s)", what, self.run_dir,
                          exc.strerror or exc, dict(self.write_failures))
            return False

    def step(self) -> bool:
        """Drain segments and imitation batches, update when enough are waiting, serve
        fetches; True when there was work."""
        busy = self._drain_imitation()
        self._queue_drops.sync()
        if self._drain(self._seg_sub, Segment, self._take_segment):
            busy = True
            if self.segments and self._first_wait is None:
                self._first_wait = self.clock()
        if len(self.segments) >= self.segments_per_update:
            # a group's imitation batches were published before its last segment, so they are
            # here now even if they arrived while the segments were being drained
            self._drain_imitation()
        while len(self.segments) >= self.segments_per_update:
            self._update(self.segments[:self.segments_per_update])
            self.segments = self.segments[self.segments_per_update:]
            busy = True
        if (self.segments and self._first_wait is not None
                and self.clock() - self._first_wait > self.wait_s):
            self._update(self.segments)            # an actor went away: do not stall
            self.segments = []
        q = self._fetch.try_recv()
        while q is not None:
            busy = True
            self.current.reply(q)
            q = self._fetch.try_recv()
        if self._reannounce():
            self.current.publish(self._announce, None)   # late joiners then fetch
        if self._tick():
            c = self.learner.c
            self._metrics.put(wire.encode(Metrics(
                role="learner", id=self.ident, t=time.time(),
                values={"version": c.version, "updates": c.updates, "env_steps": c.env_steps,
                        "dropped_stale": c.dropped_stale, "bad_messages": self.bad.total,
                        "nonfinite_updates": self.nonfinite_updates,
                        "write_failures": sum(self.write_failures.values()),
                        **self.recent})))
        return busy

    def _drain_imitation(self) -> bool:
        return self._drain(self._il_sub, ImitationBatch, self._take_imitation)

    def _take_segment(self, s: Segment) -> None:
        check_segment(s, self.feature_dim, self.learner.net.gru_size, self.n_actions)
        self.segments.append(s)

    def _take_imitation(self, b: ImitationBatch) -> None:
        check_imitation(b, self.feature_dim, self.n_actions)
        self.imitation.append(b)

    def _drain(self, sub: Subscription, cls: type[M], sink: Callable[[M], None]) -> bool:
        """Decode every waiting message of ``sub`` into ``sink``; bad ones are dropped and
        counted. True when something arrived (a valid message or not)."""
        max_bytes = self.cfg.transport.max_message_bytes
        busy = False
        s = sub.try_recv()
        while s is not None:
            busy = True
            try:
                sink(wire.decode(cls, s.payload, max_bytes))
            except wire.WireError as exc:
                self.bad.drop(s.key, exc.reason, str(exc))
            s = sub.try_recv()
        return busy

    def _update(self, segments: list[Segment]) -> None:
        # the batches of this update: the oldest received (each group's come in order)
        n = min(len(self.imitation), self.imitation_batches)
        il = [self.imitation.popleft() for _ in range(n)]
        self.imitation_per_update.append(len(il))
        self._first_wait = self.clock() if len(segments) < len(self.segments) else None
        behaviour = self._behaviour(segments)      # before the update: its version counts
        lr = self.learner
        before = copy.deepcopy((lr.net.state_dict(), lr.opt.state_dict()))
        with heartbeat.long_operation("a learner update"):
            stats = self.learner.update(segments, il)
        if not all(bool(torch.isfinite(p).all()) for p in self.learner.net.parameters()):
            # never broadcast NaN weights: back to the weights before, counted (the version
            # still moves on, so the cadence and the actors' versions stay as they were)
            version = self.learner.c.version
            lr.net.load_state_dict(before[0])
            lr.opt.load_state_dict(before[1])
            self.nonfinite_updates += 1
            log.error("version %d: the update made the weights non-finite; kept the previous "
                      "weights (%d such updates)", version, self.nonfinite_updates)
        self.last_stats = stats
        self.recent.update({k: float(stats[k]) for k in ("entropy", "il_accuracy",
                                                         "il_accuracy_heldout",
                                                         "goal_sensitivity") if k in stats})
        c = self.learner.c
        row = json.dumps({"version": c.version, "updates": c.updates, "env_steps": c.env_steps,
                          "segments": len(segments), "imitation_batches": len(il),
                          "imitation_trained": int(stats.get("il_batches_trained", 0)),
                          "dropped_stale": c.dropped_stale,
                          **{k: round(behaviour[k], 3) for k in ("policy_lag_mean",
                                                                 "policy_lag_max")
                             if k in behaviour},
                          **{k: round(float(stats[k]), 6) for k in LOGGED_STATS
                             if k in stats}}) + "\n"
        self._write("log", lambda: _append(self.run_dir / "learner_log.jsonl", row))
        self.scalars.add({**stats, **behaviour, "segments": len(segments),
                          "imitation_batches": len(il), "dropped_stale_total": c.dropped_stale,
                          "rejected_segments": c.rejected_segments,
                          "bad_messages": self.bad.total,
                          **{f"bad_messages/{k}": v for k, v in self.bad.counts.items()}},
                         c.env_steps, "learner")
        self.current = self._publish_blob()
        self.current.publish(self._announce, self._chunks)
        log.info("version %d: %s", self.learner.c.version,
                 {k: round(v, 4) for k, v in stats.items()})
        if self.learner.c.updates % max(1, self.cfg.train.checkpoint_every) == 0:
            state = self.learner.state_dict()
            self._write("checkpoint", lambda: save_checkpoint(self.ckpt, state))

    def _behaviour(self, segments: list[Segment]) -> dict[str, float]:
        """What the segments say before the update: the behaviour policy's value estimates,
        the DGMem rewards, and how many versions behind the learner each step's policy was."""
        if not segments:
            return {}
        v = self.learner.c.version
        lag = np.concatenate([v - np.asarray(s.versions, np.int64) for s in segments])
        values = np.concatenate([np.asarray(s.values, np.float64) for s in segments])
        rewards = np.concatenate([np.asarray(s.rewards, np.float64) for s in segments])
        if not len(lag):
            return {}
        return {"value_mean": float(values.mean()), "reward_mean": float(rewards.mean()),
                "reward_sum_per_segment": float(rewards.sum()) / len(segments),
                "policy_lag_mean": float(lag.mean()), "policy_lag_max": float(lag.max())}

    def close(self) -> None:
        """Write the checkpoint and the policy, leave the bus (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.scalars.close()
        state = self.learner.state_dict()
        self._write_logged = -float("inf")          # the last word on it is always logged
        self._write("checkpoint", lambda: save_checkpoint(self.ckpt, state))
        self._publish_blob()
        self._fetch.undeclare()
        self._seg_sub.undeclare()
        self._il_sub.undeclare()
        self._token.undeclare()
        log.info("learner stopped at version %d", self.learner.c.version)


LOGGED_STATS = ("entropy", "approx_kl", "clipfrac", "policy_loss", "value_loss", "il_ce",
                "il_kl", "il_accuracy", "il_accuracy_heldout", "goal_sensitivity", "lr")
"""What each ``learner_log.jsonl`` row carries of an update's statistics: means over the
update's minibatches and imitation steps (``dgmem.services.learner.learner``), absent where that
part did not run (no imitation phase in this update: no ``il_*``)."""


def _append(path: Path, text: str) -> None:
    with open(path, "a") as f:
        f.write(text)
