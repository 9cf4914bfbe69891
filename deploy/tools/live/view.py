"""The live view: a read-only Zenoh client of a running stack that serves what it hears as a
Foxglove WebSocket (``foxglove-sdk``), on 127.0.0.1:8765 by default.

What it reads is what the stack already says, no new wire message: ``obs/*`` (camera, pose;
only while a viewer watches them), ``goal/*`` (each actor's goal and subgoal node),
``graph/changes`` (nodes admitted, edges counted or pruned), ``metrics/**``, and the memory
service's ``nodes`` and ``edges`` queries (``dgmem.ops.graph_client``'s, asked without waiting)
to refresh its model every ``live.snapshot_s`` seconds (visits, anything it missed). The
whole graph is re-sent whenever a viewer subscribes to the scene, so a late joiner gets all
of it at once, and after a refresh at most every ``live.snapshot_s`` (every entities/500 s
for a big graph, whose snapshot costs O(graph) to build); the refresh's differences go out
as a delta otherwise.

Channels (the layout ``deploy/tools/live/foxglove_layout.json`` opens them); ``<actor>`` is a robot:
an
actor id, or an env id ``<actor>-<k>`` of an actor process stepping K > 1 envs (whose steps
arrive as ``obs_batch`` messages):

| topic | schema |
|---|---|
| ``/dgmem/<actor>/camera`` | ``foxglove.CompressedImage`` (JPEG as the actor sent it) |
| ``/dgmem/<actor>/pose`` | ``foxglove.PoseInFrame`` (frame ``odom_<actor>``) |
| ``/dgmem/<actor>/goal`` | JSON: ``episode``, ``goal``, ``subgoal`` |
| ``/dgmem/graph/scene`` | ``foxglove.SceneUpdate`` (``dgmem.tools.live.scene``) |
| ``/dgmem/actors/scene`` | ``foxglove.SceneUpdate``: actor arrows, goal and subgoal spheres |
| ``/tf`` | ``foxglove.FrameTransforms``: map -> graph -> odom_<actor> -> base_<actor> |
| ``/dgmem/map/grid``, ``/dgmem/map/image`` | ``foxglove.Grid``, a PNG (simulation only) |
| ``/dgmem/metrics/<role>/<id>`` | JSON: the process's metrics, flat (plottable) |
| ``/dgmem/training`` | JSON: reward, success, nodes, edges, steps/s, env steps, version |
| ``/dgmem/live/stats`` | JSON: this view's own counts (received, skipped, dropped) |

Cost, and why a viewer never slows the stack: every Zenoh subscription appends to a bounded
queue in its callback (``dgmem.common.bus.BoundedQueue``: full means dropped and counted, the
session's thread never waits), and this process's loop drains them; it never calls Zenoh
from a callback, and foxglove-sdk's listener callbacks only append to a deque. Camera frames
are sent at most ``live.camera_hz`` per actor (the rest skipped, counted); each viewer has an
outbox of ``live.backlog`` messages in foxglove-sdk, which drops the oldest when a viewer does
not read (the SDK logs that, at most every 30 s; the view counts those lines as
``outbox_full``: foxglove-sdk 0.30 exposes no count of its drops). With no viewer on the
camera channels the view does not even subscribe to ``obs``: the stack's only extra cost is a
subscriber of graph changes and metrics.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import foxglove
from foxglove.channels import (
    CompressedImageChannel,
    FrameTransformsChannel,
    GridChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import CompressedImage
from foxglove.websocket import ServerListener

from dgmem.common import heartbeat, keys, wire
from dgmem.common.bus import Sample
from dgmem.common.errors import InvalidInput
from dgmem.common.imageheader import view_refusal
from dgmem.common.messages import (
    MAX_PAGE,
    EdgesReply,
    Goal,
    GraphChange,
    HouseChange,
    Metrics,
    NodesReply,
    Obs,
    ObsBatch,
    env_ids,
)
from dgmem.common.service import BadInput, run_main
from dgmem.common.signals import stop_on_signals
from dgmem.ops.config import FullConfig, load_full_config
from dgmem.tools.live.housemap import MapBuilder
from dgmem.tools.live.scene import GraphModel, marker_update, pose_in_frame, stamp, transforms

log = logging.getLogger("dgmem.live")
_CHUNK = re.compile(keys.CHUNK_PATTERN)

SCENE_TOPIC = "/dgmem/graph/scene"
ACTORS_TOPIC = "/dgmem/actors/scene"
TRAINING_TOPIC = "/dgmem/training"
STATS_TOPIC = "/dgmem/live/stats"
MAX_ACTORS = 64
"""Actors (and metrics senders) given channels; more are counted, not served: a flood of
made-up ids must not grow the server."""
MAX_SENDERS = 64
QUEUE = {"obs": 256, "graph": 65536, "goal": 1024, "metrics": 1024, "house": 256}
"""Receive queue of each subscription, in messages (obs: only the newest frames matter)."""
QUEUE_BYTES = 64 << 20
SDK_LOSSY_LOGGER = "foxglove.websocket.connected_client.send_lossy"

_NUMBER = {"type": "number"}
TRAINING_SCHEMA = {
    "title": "dgmem.Training", "type": "object",
    "description": "the stack's training state, from the processes' metrics",
    "properties": {k: {**_NUMBER, "description": d} for k, d in {
        "reward": "mean DGMem reward per transition since the memory's last report",
        "success": "goal success rate of the goal episodes (memory)",
        "nodes": "graph nodes", "edges": "graph edges",
        "steps_per_s": "env steps per second, all actors (their own reports)",
        "env_steps": "env steps, all actors", "version": "newest policy version (learner)",
        "actors": "actors heard from"}.items()}}
METRICS_SCHEMA = {"title": "dgmem.Metrics", "type": "object",
                  "description": "one process's metrics (the wire's Metrics.values, flat)",
                  "additionalProperties": _NUMBER}
GOAL_SCHEMA = {"title": "dgmem.Goal", "type": "object", "properties": {
    "episode": {"type": "integer"}, "goal": {"type": "integer"},
    "subgoal": {"type": "integer"}}}
STATS_SCHEMA = {"title": "dgmem.LiveStats", "type": "object",
                "description": "the live view's own counts", "additionalProperties": _NUMBER}


class _Listener(ServerListener):
    """foxglove-sdk's server listener. Its callbacks run on the SDK's threads: they only
    append to deques (bounded) for the loop, never touch Zenoh or block."""

    def __init__(self) -> None:
        self.subscribed: deque[str] = deque(maxlen=1024)
        self.clients = 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscribed.append(channel.topic)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None


class _LossyCounter(logging.Handler):
    """Counts foxglove-sdk's "outbox for client ... full" lines (it dropped a viewer's oldest
    queued message; the SDK writes the line at most once per 30 s)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "full" in record.getMessage():
            self.count += 1


@dataclass
class _Actor:
    ident: str
    camera: CompressedImageChannel | None = None
    pose: PoseInFrameChannel | None = None
    goal: foxglove.Channel | None = None
    last_sent: float = 0.0
    latest: Sample | None = None
    """The newest observation not yet sent, as received (decoded only when sent)."""
    pose_xyzyaw: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])
    goal_node: int = -1
    subgoal_node: int = -1
    markers_dirty: bool = True
    process: bool = False
    """An actor process stepping K > 1 envs: its ``obs_batch`` messages arrive under its key
    and each entry is drawn as its own env ``<actor>-<k>``; the process itself has no camera
    or pose to draw."""

    def declare(self, ctx: foxglove.Context) -> _Actor:
        """Its camera, pose and goal channels, created when first needed (an actor process
        stepping K > 1 envs never needs them: its envs are drawn)."""
        if self.camera is None:
            self.camera = CompressedImageChannel(f"/dgmem/{self.ident}/camera", context=ctx)
            self.pose = PoseInFrameChannel(f"/dgmem/{self.ident}/pose", context=ctx)
            self.goal = foxglove.Channel(f"/dgmem/{self.ident}/goal", schema=GOAL_SCHEMA,
                                         context=ctx)
        return self


class _Snapshot:
    """The memory's ``nodes`` then ``edges``, page by page, asked without waiting: ``poll``
    advances on whatever replies arrived and says when the snapshot is complete."""

    def __init__(self, bus: Any, ns: str, timeout: float) -> None:
        self.bus, self.ns, self.timeout = bus, ns, timeout
        self.nodes: list[Any] = []
        self.edges: list[Any] = []
        self.stage = "nodes"
        self.since: list[GraphChange] = []       # changes heard while it was being asked
        self.failed = ""
        self._ask(0)

    def _ask(self, offset: int) -> None:
        params = wire.encode(_page(offset))
        self.pending = self.bus.get(keys.query(self.ns, self.stage), params, self.timeout)

    def poll(self) -> bool:
        """True when done (complete, or ``failed`` says why not)."""
        for payload in self.pending.poll():
            cls = NodesReply if self.stage == "nodes" else EdgesReply
            try:
                page = wire.decode(cls, payload, 64 << 20)
            except wire.WireError as exc:
                self.failed = f"bad {self.stage} reply ({exc.reason})"
                return True
            if self.stage == "nodes":
                self.nodes += page.nodes  # type: ignore[attr-defined]
            else:
                self.edges += page.edges  # type: ignore[attr-defined]
            nxt = page.next  # type: ignore[attr-defined]
            if nxt is not None:
                self._ask(nxt)
            elif self.stage == "nodes":
                self.stage = "edges"
                self._ask(0)
            else:
                self.stage = "done"
                return True
            return False
        if self.pending.done:
            self.failed = f"no memory service answered '{self.stage}'"
            return True
        return False


def _page(offset: int) -> Any:
    from dgmem.common.messages import PageQuery
    return PageQuery(offset=offset, limit=MAX_PAGE)


class LiveView:
    """The view's state and its loop body (:meth:`step`); :func:`run` drives it."""

    def __init__(self, cfg: FullConfig, bus: Any, port: int | None = None,
                 clock: Any = time.time, actors: Sequence[str] = (),
                 robots: Sequence[str] = ()) -> None:
        """``actors`` (simulated, ``sim.envs_per_actor`` robots each) and ``robots`` (one
        robot each) are the actor processes the supervisor starts: their channels are
        declared before the server listens (see below)."""
        self.cfg, self.bus, self.clock = cfg, bus, clock
        self.live = cfg.live
        self.ns = cfg.transport.namespace
        self.lossy = _LossyCounter()
        sdk_log = logging.getLogger(SDK_LOSSY_LOGGER)
        sdk_log.setLevel(logging.INFO)
        sdk_log.addHandler(self.lossy)
        sdk_log.propagate = False
        foxglove.set_log_level("INFO")          # the SDK's lines reach Python logging
        self.ctx = foxglove.Context()
        self.listener = _Listener()
        c = self.ctx
        self.scene = SceneUpdateChannel(SCENE_TOPIC, context=c)
        self.actor_scene = SceneUpdateChannel(ACTORS_TOPIC, context=c)
        self.tf = FrameTransformsChannel("/tf", context=c)
        self.training = foxglove.Channel(TRAINING_TOPIC, schema=TRAINING_SCHEMA, context=c)
        self.stats_ch = foxglove.Channel(STATS_TOPIC, schema=STATS_SCHEMA, context=c)
        self.actors: dict[str, _Actor] = {}
        self.metric_channels: dict[tuple[str, str], foxglove.Channel] = {}
        self.bad = BadInput()
        self.counts: Counter[str] = Counter()
        self.map_builder = MapBuilder(cfg.sim, time.time_ns()) if self.live.map else None
        self.map_grid: GridChannel | None = None
        self.map_image: CompressedImageChannel | None = None
        if self.map_builder is not None:
            self.map_grid = GridChannel("/dgmem/map/grid", context=c)
            self.map_image = CompressedImageChannel("/dgmem/map/image", context=c)
        self.map_origin = False
        self.map_sent = False
        self.house_changes: set[int] = set()     # indices into sim.changes reported applied
        self.map_stale = False                   # a change came: build the map again
        # Channels known in advance are declared before the server listens. foxglove-sdk
        # 0.30 sends a new channel's advertisement to connected clients before it registers
        # the channel for them, so a client that subscribes at once can be refused ("unknown
        # channel") and never hear that channel; a channel declared before it connected is
        # in its first advertisement and safe. Channels of ids not named here (a robot that
        # joins later, ``dgmem view``) are still created when they first appear.
        k = cfg.sim.envs_per_actor
        for a in actors:
            self._metric_channel(("actor", a))
            for ident in env_ids(a, k):
                self._actor(ident)
        for r in robots:
            self._metric_channel(("actor", r))
            self._actor(r)
        if actors or robots:
            self._metric_channel(("memory", "main"))
            self._metric_channel(("learner", "main"))
        self.server = foxglove.start_server(
            name=f"dgmem {self.ns}", host=self.live.host,
            port=self.live.port if port is None else port, context=self.ctx,
            server_listener=self.listener, message_backlog_size=self.live.backlog)
        self.port = self.server.port
        self.model = GraphModel()
        self.latest_metrics: dict[tuple[str, str], dict[str, float]] = {}
        self.origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.subs = {"graph": bus.subscribe(keys.graph_changes(self.ns), QUEUE["graph"],
                                            QUEUE_BYTES),
                     "goal": bus.subscribe(keys.goal_all(self.ns), QUEUE["goal"], QUEUE_BYTES),
                     "metrics": bus.subscribe(keys.metrics_all(self.ns), QUEUE["metrics"],
                                              QUEUE_BYTES),
                     "house": bus.subscribe(keys.house_all(self.ns), QUEUE["house"],
                                            QUEUE_BYTES)}
        self.obs_sub: Any = None
        self.obs_dropped = 0               # by obs subscriptions already undeclared
        self.snap: _Snapshot | None = None
        now = self.clock()
        self.next_snapshot = now
        self.next_scene = now
        self.next_stats = now
        self.next_tf = now
        self.last_full = 0.0

    # -- input -----------------------------------------------------------------------------

    def _drain(self, name: str, sub: Any, limit: int) -> int:
        n = 0
        while n < limit:
            s: Sample | None = sub.try_recv()
            if s is None:
                break
            n += 1
            self.counts[f"received_{name}"] += 1
            try:
                self._take(name, s)
            except wire.WireError as exc:
                self.bad.drop(s.key, exc.reason, str(exc))
        return n

    def _take(self, name: str, s: Sample) -> None:
        mx = self.cfg.transport.max_message_bytes
        if name == "graph":
            ch = wire.decode(GraphChange, s.payload, mx)
            self.model.apply(ch)
            if self.snap is not None:
                self.snap.since.append(ch)
        elif name == "goal":
            g = wire.decode(Goal, s.payload, mx)
            a = self._actor(g.actor)
            if a is not None:
                a.goal_node, a.subgoal_node, a.markers_dirty = g.goal, g.subgoal, True
                assert a.goal is not None
                a.goal.log(json.dumps({"episode": g.episode, "goal": g.goal,
                                       "subgoal": g.subgoal}).encode(), log_time=time.time_ns())
        elif name == "metrics":
            m = wire.decode(Metrics, s.payload, mx)
            self._metrics(m)
        elif name == "house":
            self._house(wire.decode(HouseChange, s.payload, mx), s.key)
        else:
            # kept undecoded: only the newest of each actor is decoded, when its frame is due
            # (the key names the actor; the decode checks that the message agrees)
            ident = s.key.rsplit("/", 1)[-1]
            a = self._actor(ident, declare=False) if _CHUNK.match(ident) else None
            if a is not None:
                if a.latest is not None:
                    self.counts["camera_skipped"] += 1
                a.latest = s

    def _actor(self, ident: str, declare: bool = True) -> _Actor | None:
        """The robot (or actor process) ``ident``; with ``declare`` its channels exist."""
        a = self.actors.get(ident)
        if a is None:
            if len(self.actors) >= MAX_ACTORS:
                self.counts["actors_refused"] += 1
                return None
            a = self.actors[ident] = _Actor(ident)
        return a.declare(self.ctx) if declare else a

    def _metric_channel(self, key: tuple[str, str]) -> foxglove.Channel | None:
        ch = self.metric_channels.get(key)
        if ch is None:
            if len(self.metric_channels) >= MAX_SENDERS or not (
                    _CHUNK.match(key[0]) and _CHUNK.match(key[1])):
                self.counts["metrics_refused"] += 1
                return None
            ch = self.metric_channels[key] = foxglove.Channel(
                f"/dgmem/metrics/{key[0]}/{key[1]}", schema=METRICS_SCHEMA, context=self.ctx)
        return ch

    def _metrics(self, m: Metrics) -> None:
        key = (m.role, m.id)
        ch = self._metric_channel(key)
        if ch is None:
            return
        self.latest_metrics[key] = dict(m.values)
        ch.log(json.dumps(dict(m.values)).encode(), log_time=time.time_ns())
        self._training()

    def _training(self) -> None:
        mem = self.latest_metrics.get(("memory", "main"), {})
        actors = [v for (r, _), v in self.latest_metrics.items() if r == "actor"]
        learner = self.latest_metrics.get(("learner", "main"), {})
        versions = [v.get("version", 0.0) for v in actors] + [learner.get("version", 0.0)]
        out = {"reward": mem.get("reward_mean", 0.0), "success": mem.get("success_rate", 0.0),
               "nodes": mem.get("nodes", float(len(self.model.nodes))),
               "edges": mem.get("edges", float(len(self.model.edges))),
               "steps_per_s": sum(v.get("steps_per_s", 0.0) for v in actors),
               "env_steps": sum(v.get("env_steps", 0.0) for v in actors),
               "version": max(versions), "actors": float(len(actors))}
        self.training.log(json.dumps(out).encode(), log_time=time.time_ns())

    # -- output ----------------------------------------------------------------------------

    def _watching_actors(self) -> bool:
        return any(a.camera is not None and a.pose is not None and (
            a.camera.has_sinks() or a.pose.has_sinks()) for a in self.actors.values()) \
            or self.tf.has_sinks() or self.actor_scene.has_sinks()

    def _update_obs_subscription(self) -> None:
        """Subscribe to ``obs`` only while someone watches cameras, poses or transforms (and
        once at the start, to learn which actors there are)."""
        want = self._watching_actors() or not self.actors
        if want and self.obs_sub is None:
            self.obs_sub = self.bus.subscribe(keys.obs_all(self.ns), QUEUE["obs"], QUEUE_BYTES)
        elif not want and self.obs_sub is not None:
            self.obs_dropped += self.obs_sub.dropped
            self.obs_sub.undeclare()
            self.obs_sub = None

    def _send_actors(self, now: float) -> None:
        period = 1.0 / self.live.camera_hz if self.live.camera_hz > 0 else 0.0
        poses: dict[str, list[float]] = {}
        for ident, a in list(self.actors.items()):
            for o in self._due(ident, a, now, period):
                env = a.declare(self.ctx) if o.actor == ident else self._actor(o.actor)
                if env is None:
                    continue
                assert env.camera is not None and env.pose is not None
                t_ns = round(o.t * 1e9)
                env.camera.log(CompressedImage(timestamp=stamp(t_ns),
                                               frame_id=f"camera_{o.actor}", data=o.image,
                                               format=_image_format(o.image)),
                               log_time=time.time_ns())
                env.pose.log(pose_in_frame(o.actor, list(o.pose), t_ns), log_time=time.time_ns())
                env.pose_xyzyaw = list(o.pose)
                self.counts["camera_sent"] += 1
        for ident, a in self.actors.items():
            if a.process:
                continue
            poses[ident] = a.pose_xyzyaw
            if a.markers_dirty:
                a.markers_dirty = False
                self.actor_scene.log(marker_update(ident, a.goal_node, a.subgoal_node,
                                                   self.model, time.time_ns()),
                                     log_time=time.time_ns())
        if poses and now >= self.next_tf:
            self.next_tf = now + (period or 0.05)
            self.tf.log(transforms(self.origin, poses, time.time_ns()), log_time=time.time_ns())

    def _due(self, ident: str, a: _Actor, now: float, period: float) -> list[Obs]:
        """The actor process's newest step, decoded and checked, when a frame is due: its
        ``obs``, or the K entries of its ``obs_batch`` (each an env ``<ident>-<k>``)."""
        s = a.latest
        if s is None or now - a.last_sent < period:
            return []
        a.latest, a.last_sent = None, now
        try:
            m = wire.decode_any((Obs, ObsBatch), s.payload, self.cfg.transport.max_message_bytes)
            assert isinstance(m, (Obs, ObsBatch))
            if m.actor != ident:
                raise wire.WireError("bad_field", f"actor {m.actor!r} differs from key {s.key}")
        except wire.WireError as exc:
            self.bad.drop(s.key, exc.reason, str(exc))
            return []
        if isinstance(m, ObsBatch):             # checked: every entry is one of ident's envs
            a.process = True
        return [o for o in (m.obs if isinstance(m, ObsBatch) else [m]) if self._view_ok(s.key, o)]

    def _view_ok(self, key: str, o: Obs) -> bool:
        """The memory service's header check of the image (as the recorder does): a frame the
        memory would refuse for its image is counted and not shown."""
        refused = view_refusal(o.image, o.width, o.height, self.cfg.memory.max_image_pixels)
        if refused is not None:
            self.bad.drop(key, refused.reason, str(refused))
        return refused is None

    def _house(self, h: HouseChange, key: str) -> None:
        """An actor applied ``sim.changes[h.index]``: the map is built again with it. One the
        config does not hold (another schedule, a forged index) is counted and dropped."""
        changes = self.cfg.sim.changes
        if h.index >= len(changes) or (changes[h.index].kind, changes[h.index].target) != (
                h.kind, h.target) or key.rsplit("/", 1)[-1] != h.actor:
            self.bad.drop(key, "bad_field", f"house change {h.index} ({h.kind} {h.target}) "
                                            f"is not this run's sim.changes[{h.index}]")
            return
        if h.index not in self.house_changes:
            self.house_changes.add(h.index)
            self.map_stale = self.map_builder is not None

    def _rebuild_map(self) -> None:
        """Start the map's build with every change reported, once the last build ended."""
        b = self.map_builder
        if not self.map_stale or b is None or not b.done.is_set():
            return
        self.map_stale = False
        from dgmem.services.actor.sim.changes import application_order
        changes = self.cfg.sim.changes
        order = [i for i in application_order(changes) if i in self.house_changes]
        self.map_builder = MapBuilder(self.cfg.sim, time.time_ns(), [changes[i] for i in order])
        self.map_sent = False
        self.counts["map_rebuilds"] += 1

    def _send_map(self) -> None:
        b = self.map_builder
        if b is None or not b.done.is_set() or b.result is None:
            return
        if not self.map_origin:
            self.origin, self.map_origin = b.result.spawn, True
        if not self.map_sent:
            self.map_sent = True
            assert self.map_grid is not None
            self.map_grid.log(b.result.grid, log_time=time.time_ns())
            assert self.map_image is not None
            self.map_image.log(b.result.image, log_time=time.time_ns())

    def _publish_snapshot(self) -> None:
        self.last_full = self.clock()
        self.scene.log(self.model.snapshot(time.time_ns()), log_time=time.time_ns())
        for a in self.actors.values():
            a.markers_dirty = True
        self.counts["snapshots_sent"] += 1

    def _subscriptions(self) -> None:
        """New subscriptions (the SDK's listener queued them): a scene subscriber gets the
        whole graph now, a map subscriber the map."""
        q = self.listener.subscribed
        while q:
            topic = q.popleft()
            if topic == SCENE_TOPIC:
                self._publish_snapshot()
            elif topic.startswith("/dgmem/map/"):
                self.map_sent = False
            elif topic == ACTORS_TOPIC:
                for a in self.actors.values():
                    a.markers_dirty = True

    def stats(self) -> dict[str, float]:
        """The view's own counts: what it received, skipped and dropped, by reason."""
        dropped = sum(s.dropped for s in self.subs.values()) + self.obs_dropped + (
            self.obs_sub.dropped if self.obs_sub is not None else 0)
        out = {k: float(v) for k, v in self.counts.items()}
        out.update({"queue_dropped": float(dropped), "outbox_full": float(self.lossy.count),
                    "bad_messages": float(self.bad.total), "nodes": float(len(self.model.nodes)),
                    "edges": float(len(self.model.edges)), "actors": float(len(self.actors)),
                    "watching_obs": float(self.obs_sub is not None)})
        return out

    def step(self) -> bool:
        """One pass of the loop: drain, publish what is due. True when anything happened."""
        now = self.clock()
        n = self._drain("graph", self.subs["graph"], 4096)
        n += self._drain("goal", self.subs["goal"], 1024)
        n += self._drain("metrics", self.subs["metrics"], 1024)
        n += self._drain("house", self.subs["house"], 256)
        self._rebuild_map()
        self._update_obs_subscription()
        if self.obs_sub is not None:
            n += self._drain("obs", self.obs_sub, 1024)
        self._subscriptions()
        if self.snap is None and now >= self.next_snapshot:
            self.snap = _Snapshot(self.bus, self.ns, min(5.0, self.live.snapshot_s))
            self.next_snapshot = now + self.live.snapshot_s
        if self.snap is not None and self.snap.poll():
            snap, self.snap = self.snap, None
            if snap.failed:
                self.counts["snapshots_failed"] += 1
                log.debug("graph snapshot: %s", snap.failed)
            else:
                self.model.replace(snap.nodes, snap.edges)
                for ch in snap.since:          # heard after the memory answered, maybe
                    self.model.apply(ch)
                # the whole graph again now and then (it heals what a viewer's full outbox
                # dropped), less often for a big graph: building one is O(graph) here
                if now - self.last_full >= max(self.live.snapshot_s, self.model.size() / 500):
                    self._publish_snapshot()
                # else the next delta carries what the snapshot changed
        if now >= self.next_scene:
            self.next_scene = now + 1.0 / self.live.scene_hz
            delta = self.model.take_delta(time.time_ns())
            if delta is not None:
                self.scene.log(delta, log_time=time.time_ns())
                self.counts["scene_updates"] += 1
        self._send_map()
        self._send_actors(now)
        if now >= self.next_stats:
            self.next_stats = now + 1.0
            self.stats_ch.log(json.dumps(self.stats()).encode(), log_time=time.time_ns())
        return n > 0

    def close(self) -> None:
        for s in self.subs.values():
            s.undeclare()
        if self.obs_sub is not None:
            self.obs_sub.undeclare()
        self.server.stop()
        logging.getLogger(SDK_LOSSY_LOGGER).removeHandler(self.lossy)
        if self.map_builder is not None:     # a stop during the map's build waits for it
            self.map_builder.wait(self.cfg.stack.stop_deadline_s)


def _image_format(data: bytes) -> str:
    from dgmem.ops.recorder import image_format
    return image_format(data)


def run(cfg: FullConfig, connect: str | None = None, port: int | None = None,
        stop: threading.Event | None = None, actors: Sequence[str] = (),
        robots: Sequence[str] = ()) -> dict[str, float]:
    """Serve the view until ``stop`` (SIGINT/SIGTERM by default). Prints ``live view on
    ws://HOST:PORT`` once it listens (the supervisor and tests wait for it) and its counts as
    one JSON line on exit."""
    from dgmem.common.errors import TransportError
    from dgmem.common.transport import ZenohBus
    if stop is None:
        stop = stop_on_signals(threading.Event(), cfg.stack.stop_deadline_s)
    with ZenohBus.open(cfg.transport, connect) as bus:
        try:
            view = LiveView(cfg, bus, port, actors=actors, robots=robots)
        except RuntimeError as exc:          # foxglove-sdk: the port is taken, ...
            raise TransportError(f"cannot serve the live view on {cfg.live.host}:"
                                 f"{cfg.live.port if port is None else port}: {exc}") from None
        print(f"live view on ws://{cfg.live.host}:{view.port}", flush=True)
        try:
            while not stop.is_set():
                heartbeat.beat()
                if not view.step():
                    time.sleep(0.005)
        finally:
            out = view.stats()
            view.close()
    print(json.dumps({"live": out}), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.tools.live",
                                description="serve a running stack as a Foxglove WebSocket")
    p.add_argument("--connect", metavar="ENDPOINT", default=None,
                   help="router endpoint (default: transport.connect or transport.router)")
    p.add_argument("--port", type=int, default=None, help="WebSocket port (live.port)")
    p.add_argument("--config", metavar="FILE")
    p.add_argument("--set", metavar="SECTION.KEY=VALUE", action="append", default=[])
    p.add_argument("--actors", default="", metavar="ID,ID",
                   help="simulated actor processes to expect (their channels are declared "
                        "before the first viewer can connect)")
    p.add_argument("--robots", default="", metavar="ID,ID",
                   help="real-robot actor processes to expect (one robot each)")
    p.add_argument("-v", "--verbose", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    cfg = load_full_config(args.config, args.set)
    ids = [[i for i in v.split(",") if i] for v in (args.actors, args.robots)]
    bad = [i for v in ids for i in v if not _CHUNK.match(i)]
    if bad:
        raise InvalidInput(f"--actors/--robots: bad actor id {bad[0]!r}")
    run(cfg, args.connect, args.port, actors=ids[0], robots=ids[1])
    return 0


if __name__ == "__main__":
    run_main(main)

