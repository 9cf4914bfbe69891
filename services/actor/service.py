"""The actor service: steps a robot (or K simulated ones) with the current policy and streams
every step.

Each :meth:`ActorService.step`: drain the goal and weights queues (a new version is
reassembled from its chunks, or fetched from the learner's queryable when a chunk was missed;
a bad blob leaves the old weights) → the policy's decisions on the current observations
(``ActorCore``: one batched encoder call and policy forward over the K envs) → publish the
:class:`~dgmem.common.messages.Obs` (one env) or :class:`~dgmem.common.messages.ObsBatch` (K envs),
reliable
→ act → metrics once a second. Draining before deciding means the decision uses the freshest
goal and weights: in ``dgmem train`` (services stepped in turn) the goal the memory computed
from the previous step and the weights of the update that just ran. With the memory or
learner away the actor keeps stepping with the goal and weights it has.
"""

from __future__ import annotations

import logging
import time
from typing import Callable, TypeVar

import cv2

from dgmem.common import heartbeat, keys, wire
from dgmem.common.bus import Bus, Replies, Subscription, routed
from dgmem.common.config import Config
from dgmem.common.errors import InvalidInput, RobotUnavailable
from dgmem.common.messages import (
    Goal,
    HouseChange,
    Metrics,
    Obs,
    ObsBatch,
    WeightsAnnounce,
    WeightsChunk,
    env_ids,
)
from dgmem.common.robot import Observation
from dgmem.common.service import BadInput, Every, QueueDrops
from dgmem.services.actor.core import ActorCore, Decision
from dgmem.services.actor.house_changes import HouseChanges
from dgmem.services.actor.weights_rx import WINDOW, WeightsReceiver

log = logging.getLogger("dgmem.actor")

WEIGHTS_MAX_BYTES = 32 << 20
FETCH_TIMEOUT_S = 5.0


def encode_image(image, quality: int) -> bytes:  # noqa: ANN001 - an RGB uint8 array
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise InvalidInput("the camera image could not be JPEG-encoded")
    return jpg.tobytes()


W = TypeVar("W", WeightsAnnounce, WeightsChunk, Goal)


def _drain(sub: Subscription, cls: type[W], sink: Callable[[W], None], bad: BadInput) -> None:
    """Decode every waiting message of ``sub`` into ``sink``; a bad one is counted in ``bad``
    (logged once per key) and dropped (the actor keeps its goal and weights)."""
    s = sub.try_recv()
    while s is not None:
        try:
            sink(wire.decode(cls, s.payload, WEIGHTS_MAX_BYTES))
        except wire.WireError as exc:
            bad.drop(s.key, exc.reason, f"bad {cls.__name__} message: {exc}")
        s = sub.try_recv()


class WeightsSync:
    """An actor's side of the weight broadcast: announcements and chunks drained from the bus
    into a :class:`WeightsReceiver`; a version stalled by a missed chunk (or announced before
    this actor subscribed) is fetched from the learner's queryable without blocking."""

    def __init__(self, bus: Bus, ns: str, window: int = WINDOW,
                 bad: BadInput | None = None, queue_bytes: int | None = None) -> None:
        self.bus, self.ns = bus, ns
        self.rx = WeightsReceiver(window)
        self.bad = bad if bad is not None else BadInput()
        self._ann = bus.subscribe(keys.weights_announce(ns), 64, queue_bytes)
        self._chunks = bus.subscribe(keys.weights_chunks(ns), 1024, queue_bytes)
        self.queue_drops = QueueDrops(self.bad)
        self.queue_drops.watch(keys.weights_announce(ns), self._ann)
        self.queue_drops.watch(keys.weights_chunks(ns), self._chunks)
        self._fetching: Replies | None = None
        self._served: set[int] = set()

    def drain(self, core: ActorCore) -> int:
        """Feed what arrived to the receiver; apply a complete version to ``core`` (1) or
        not (0; a refused blob leaves the old weights)."""
        self.queue_drops.sync()
        _drain(self._ann, WeightsAnnounce, self.rx.announce, self.bad)
        _drain(self._chunks, WeightsChunk, self.rx.chunk, self.bad)
        blob = self.rx.ready()
        if blob is None:
            blob = self._poll_fetch()
        if blob is None:
            return 0
        try:
            core.apply_weights(blob)
            return 1
        except InvalidInput as exc:    # complete and as announced, but not for this policy
            self.rx.dropped["refused"] += 1
            if self.rx.dropped["refused"] == 1:
                log.warning("weights refused: %s (further ones are only counted)", exc)
            return 0

    def _poll_fetch(self) -> bytes | None:
        rx, want = self.rx, self.rx.announced
        if self._fetching is None:
            if rx.stalled() and want is not None:      # missed a chunk, or a late joiner
                self._fetching = self.bus.get(keys.weights_fetch(self.ns),
                                              timeout=FETCH_TIMEOUT_S)
            return None
        for payload in self._fetching.poll():
            try:
                c = wire.decode(WeightsChunk, payload, WEIGHTS_MAX_BYTES)
            except wire.WireError as exc:
                self.bad.drop("weights/fetch", exc.reason, f"bad fetched chunk: {exc}")
                continue
            self._served.add(c.version)
            rx.chunk(c)
        if not self._fetching.done:
            return None
        self._fetching = None
        blob = rx.ready()
        if blob is None:
            rx.fetch_done(self._served)      # drop what the learner does not serve; retry
        self._served = set()
        return blob

    def undeclare(self) -> None:
        self._ann.undeclare()
        self._chunks.undeclare()


class ActorService:
    """One actor process acting with the learner's policy toward the memory's subgoals, for
    one robot or K simulated ones (``sim.envs_per_actor``).

    ``robot`` is any :class:`dgmem.common.robot.Robot`, or a sequence of K of them (one env each);
    the caller owns them (and closes them). With one robot the actor is its own env: its obs
    messages carry its id, as always (a real robot actor is K = 1). With K > 1, env k is
    ``<id>-<k>`` in DGMem (its own localization track, goal episodes, rollout segments and
    ``seq``), its goals arrive on this actor's goal key, and each step publishes one
    ``obs_batch`` message with the K observations (docs/protocol.md says why a batch and not
    K messages). ``after_step(k)`` runs after env k executed an action (ground-truth coverage
    in simulation). ``budget`` > 0: the env steps this actor runs in all (``dgmem up
    --steps`` quotas); the last step steps only the envs still within it, so quotas add up.
    """

    def __init__(self, cfg: Config, bus: Bus, robot, ident: str, core: ActorCore, *,  # noqa: ANN001
                 after_step: Callable[[int], None] | None = None,
                 extra_metrics: Callable[[], dict[str, float]] | None = None,
                 budget: int = 0, changes: HouseChanges | None = None,
                 run_clock: Callable[[], int] | None = None) -> None:
        self.robots: list = list(robot) if isinstance(robot, (list, tuple)) else [robot]
        if len(self.robots) != core.envs:
            raise InvalidInput(f"{len(self.robots)} robots for an actor core of {core.envs} envs")
        self.cfg, self.bus, self.core = cfg, bus, core
        self.after_step, self.extra_metrics = after_step, extra_metrics
        # the house's [[sim.changes]], applied on the run's env-step clock: ``run_clock``
        # (``dgmem train`` counts exactly), else the count in the newest weights applied
        self.changes = changes
        self.run_clock = run_clock if run_clock is not None else lambda: self.core.run_steps
        self.budget = max(0, int(budget))
        self.ns = cfg.transport.namespace
        self.bad = BadInput()
        self.weights = WeightsSync(bus, self.ns, cfg.transport.weights_window, self.bad,
                                   cfg.transport.queue_bytes)
        self.steps = self.applied = 0
        self._beat = heartbeat.current()
        self.t0 = time.time()
        self._tick = Every(1.0)
        self._declare(ident)
        self._closed = False

    @property
    def robot(self):  # noqa: ANN201 - a Robot
        """Env 0's robot (the one robot of an actor with one env)."""
        return self.robots[0]

    @property
    def envs(self) -> int:
        return len(self.robots)

    @property
    def done(self) -> bool:
        """It ran its ``budget`` of env steps (never, without one)."""
        return bool(self.budget) and self.steps >= self.budget

    @property
    def seq(self) -> int:
        """Env 0's next ``seq``."""
        return self.seqs[0]

    @property
    def obs(self) -> Observation | None:
        """Env 0's current observation."""
        return self.observations[0]

    def _declare(self, ident: str) -> None:
        keys.check_name(ident, "actor id")
        ids = env_ids(ident, self.envs)
        for e in ids:
            keys.check_name(e, "env id")             # <id>-<k> must still be one key chunk
        self.ident, self.env_ids = ident, ids
        self._env_index = {e: k for k, e in enumerate(ids)}
        self.seqs = [0] * self.envs
        self.unrouted = 0                     # obs sent while no route to the memory existed
        self.unrouted_since = 0.0             # when the route went (0.0: it is there)
        self.prevs = [-1] * self.envs
        self.observations: list[Observation | None] = [None] * self.envs
        self._token = self.bus.token(keys.alive(self.ns, "actor", ident))
        self._obs_pub = self.bus.publisher(keys.obs(self.ns, ident))
        self._house_pub = self.bus.publisher(keys.house(self.ns, ident))
        self._goal_sub = self.bus.subscribe(keys.goal(self.ns, ident), 64 * self.envs,
                                            self.cfg.transport.queue_bytes)
        self.weights.queue_drops.watch(keys.goal(self.ns, ident), self._goal_sub, "goal")
        self._metrics = self.bus.publisher(keys.metrics(self.ns, "actor", ident), reliable=False)

    def rename(self, ident: str) -> None:
        """Appear to the memory as a fresh actor ``ident`` (a new localization track, goal
        episodes and segments for every env) while keeping this policy state: the didactic
        GridWorld protocol's episodes, each from the fixed spawn. The next observations are
        re-read."""
        self._goal_sub.undeclare()
        self._token.undeclare()
        self._declare(ident)

    # -- one step ---------------------------------------------------------------------------
    def step(self) -> bool:
        """One decision and action of every env (of those within ``budget``); False when no
        robot was available (waited out)."""
        self._drain_goals()
        self.applied += self.weights.drain(self.core)
        if self.changes is not None:
            self._apply_changes()
        n = self.envs if not self.budget else min(self.envs, self.budget - self.steps)
        if n <= 0:
            return False
        envs = [k for k in range(n) if self.observations[k] is not None or self._observe(k)]
        if not envs:
            return False
        frames = [self.observations[k] for k in envs]
        images = [o.image for o in frames]  # type: ignore[union-attr]
        ds = ([self.core.decide(images[0])] if self.envs == 1
              else self.core.decide_batch(images, envs))
        quality = self.cfg.transport.jpeg_quality
        recs = [self._record(k, o, d, quality)  # type: ignore[arg-type]
                for k, o, d in zip(envs, frames, ds)]
        if not routed(self._obs_pub):
            # no route to the memory (a partition): the observations are dropped, deliberately
            # and counted, not buffered; the memory sees the gap in seq (obs_gaps) and loses
            # only the transitions across it
            if not self.unrouted_since:
                log.warning("no route to the memory: observations are dropped, and counted "
                            "(obs_unrouted), until it returns")
                self.unrouted_since = time.time()
            self.unrouted += len(recs)
        elif self.unrouted_since:
            log.warning("the route to the memory is back after %.1f s; %d observations "
                        "dropped in all", time.time() - self.unrouted_since, self.unrouted)
            self.unrouted_since = 0.0
        self._obs_pub.put(wire.encode(recs[0] if self.envs == 1
                                      else ObsBatch(actor=self.ident, obs=recs)))
        acted = False
        for k, d in zip(envs, ds):
            self.seqs[k] += 1
            try:
                self.observations[k] = self.robots[k].act(d.action).observation
            except RobotUnavailable as exc:
                log.warning("robot unavailable (%s): stopping it and waiting", exc)
                self.robots[k].stop()
                self.observations[k], self.prevs[k] = None, -1     # the transition is unknown
                continue
            self.prevs[k] = d.action
            self.steps += 1
            acted = True
            if self.after_step is not None:
                self.after_step(k)
        self._beat.counters["env_steps"] = self.steps     # what the supervisor counts
        self._beat.counters["obs_unrouted"] = self.unrouted
        if self._tick():
            self._publish_metrics()
        return acted

    def _apply_changes(self) -> None:
        """The house changes due on the run's clock: applied, published for recorders and
        viewers, and the changed robots' views read again before deciding."""
        assert self.changes is not None
        events = self.changes.step(self.run_clock())
        for e in events:
            self._house_pub.put(wire.encode(HouseChange(
                actor=self.ident, robot=e["robot"], t=time.time(), env_step=e["env_step"],
                index=e["index"], at_step=e["at_step"], kind=e["kind"], target=e["target"])))
        for k in sorted({e["robot"] for e in events}):
            if self.observations[k] is not None:
                self._observe(k)

    def _record(self, k: int, obs: Observation, d: Decision, quality: int) -> Obs:
        """Env ``k``'s observation and the policy's decision there, as the memory takes it."""
        p = obs.pose
        return Obs(
            actor=self.env_ids[k], seq=self.seqs[k], t=obs.t,
            image=encode_image(obs.image, quality),
            width=obs.image.shape[1], height=obs.image.shape[0],
            pose=[p.x, p.y, p.z, p.yaw], prev_action=self.prevs[k], collided=obs.collided,
            action=d.action, logp=min(0.0, d.logp), value=d.value, version=d.version,
            episode=d.episode, subgoal=d.subgoal, start=d.start, hidden=d.hidden,
            feature=d.feature,
            true_pose=None if obs.true_pose is None else [float(v) for v in obs.true_pose])

    def _observe(self, k: int, wait_s: float = 1.0) -> bool:
        """Read env ``k``'s observation, waiting out stale data (a real robot whose camera
        paused) for at most ``wait_s``."""
        robot = self.robots[k]
        try:
            self.observations[k] = robot.observe()
            return True
        except RobotUnavailable as exc:
            log.warning("robot unavailable (%s); waiting", exc)
            robot.stop()
            wait = getattr(robot, "wait_ready", None)
            if wait is not None:
                wait(wait_s)
            else:
                time.sleep(wait_s)
            return False

    def _drain_goals(self) -> None:
        _drain(self._goal_sub, Goal, self._take_goal, self.bad)

    def _take_goal(self, m: Goal) -> None:
        """Take a goal meant for one of this actor's envs with a feature of this encoder's
        length; any other is counted (bad_shape, bad_field) and dropped (it once went
        uncounted)."""
        k = self._env_index.get(m.actor)
        if k is None:
            self.bad.drop(keys.goal(self.ns, self.ident), "bad_field",
                          f"a goal for actor {m.actor!r} on {self.ident!r}'s key")
        elif m.feature.shape != (self.core.encoder.dim,):
            self.bad.drop(keys.goal(self.ns, self.ident), "bad_shape",
                          f"goal feature of shape {m.feature.shape}, this encoder gives "
                          f"({self.core.encoder.dim},)")
        else:
            self.core.set_goal(m, k)

    def _publish_metrics(self, final: bool = False) -> None:
        values = {"env_steps": self.steps, "envs": self.envs, "version": self.core.version,
                  "weights_applied": self.applied, "bad_messages": self.bad.total,
                  "weights_dropped": sum(self.weights.rx.dropped.values()),
                  "obs_unrouted": self.unrouted,
                  "steps_per_s": self.steps / max(1e-9, time.time() - self.t0)}
        if final:
            values["final"] = 1.0
        if self.extra_metrics is not None:
            values.update(self.extra_metrics())
        self._metrics.put(wire.encode(Metrics(role="actor", id=self.ident, t=time.time(),
                                              values=values)))

    def close(self) -> None:
        """Publish the final metrics and leave the bus (the robot stays the caller's)."""
        if self._closed:
            return
        self._closed = True
        self._publish_metrics(final=True)
        self._beat.beat(force=True)                  # the final count
        self.weights.undeclare()
        self._goal_sub.undeclare()
        self._token.undeclare()
        log.info("actor %s stopped after %d steps at version %d", self.ident, self.steps,
                 self.core.version)
