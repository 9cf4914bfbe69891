"""The Zenoh robot adapter: any robot that publishes a camera image and odometry, driven as a
:class:`dgmem.common.robot.Robot`. docs/robots.md is the contract it speaks.

One background thread (not a Zenoh callback: subscribers hand samples over bounded ring
channels) drains the robot's topics into :class:`RobotState`, runs the watchdog and obeys
e-stops; ``act`` runs in the caller's thread::

    wait for fresh camera + odometry (else RobotUnavailable; an e-stop: EStopped)
    → hold to the command rate → command (discrete action, or a velocity for a duration)
    → follow odometry until the motion has settled, or did not start (blocked)
    → stop → wait for an image taken after the motion → Observation(collided = blocked)

The actor's liveliness token ``PREFIX/actor`` tells the robot we are alive: when this
process or its link dies, the token vanishes and the robot halts (docs/robots.md, Safety).
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Callable

import msgpack
import numpy as np
import zenoh
import zenoh.ext

from dgmem.common.config import Config
from dgmem.common.errors import ConfigError
from dgmem.common.robot import (
    ACTION_NAMES,
    MOVE_AHEAD,
    TURN_LEFT,
    Observation,
    StepResult,
    check_action,
)
from dgmem.common.transport import open_client
from dgmem.services.actor.robots import ros2
from dgmem.services.actor.robots.errors import BadRobotMessage, EStopped, RobotUnavailable
from dgmem.services.actor.robots.messages import STOP, ActionCmd, CameraMsg, OdomMsg, VelocityCmd
from dgmem.services.actor.robots.safety import RECOVER, TRIP, MotionMonitor, RateLimiter
from dgmem.services.actor.robots.spec import RobotSpec
from dgmem.services.actor.robots.state import RobotState

log = logging.getLogger("dgmem.robot")
_POLL_S = 0.005          # the pump's idle sleep: bounds e-stop latency on our side
_ACTOR_QUERY_S = 0.5     # how long to look for another actor already driving the robot


def rmw_zenoh_attachment(seq: int, t_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh requires on every sample (it drops samples without one):
    int64 sequence number, int64 source timestamp (ns), 16-byte publisher GID, in Zenoh's
    own serialization (rmw_zenoh_cpp ``attachment_helpers.cpp``; 33 bytes)."""
    return zenoh.ext.z_serialize((zenoh.ext.Int64(seq), zenoh.ext.Int64(t_ns),
                                  bytes(gid))).to_bytes()


def parse_rmw_zenoh_attachment(att: bytes | None) -> tuple[int, int, bytes]:
    """(sequence, timestamp ns, GID) of an rmw_zenoh attachment; BadRobotMessage if absent or
    malformed (rmw_zenoh drops such samples, and so does the reference driver)."""
    try:
        seq, t_ns, gid = zenoh.ext.z_deserialize(tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes],
                                                 zenoh.ZBytes(att or b""))
    except zenoh.ext.ZDeserializeError:
        raise BadRobotMessage("bad_attachment", f"rmw_zenoh attachment {att!r} is not "
                                                f"(int64, int64, 16-byte GID)") from None
    if len(gid) != 16:
        raise BadRobotMessage("bad_attachment", f"rmw_zenoh GID has {len(gid)} bytes, not 16")
    return int(seq), int(t_ns), bytes(gid)


class ZenohRobot:
    """A robot on Zenoh, native or ROS 2, implementing :class:`dgmem.common.robot.Robot`.

    Beyond the protocol: ``stop()`` (zero motion now), ``estop()`` / ``clear_estop()``,
    ``wait_ready(timeout)``. ``act``/``observe`` raise :class:`RobotUnavailable` (or
    :class:`EStopped`) rather than act on stale data; the caller waits and retries.
    """

    action_names = ACTION_NAMES

    def __init__(self, spec: RobotSpec, cfg: Config, session: zenoh.Session | None = None,
                 identity: str | None = None):
        self.spec, self.cfg, self.rc = spec, cfg, cfg.robot
        self.keys = spec.keys()
        rc = self.rc
        self.width = rc.image_width or cfg.sim.width
        self.height = rc.image_height or cfg.sim.height
        self.state = RobotState(rc, self.width, self.height, spec.ros2, name=spec.key)
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._closed = False
        self._limiter = RateLimiter(rc.max_cmd_rate_hz)
        self._seq = int(time.time() * 1000)  # increases across restarts (docs/robots.md)
        self._gid = uuid.uuid4().bytes
        self._own_session = session is None
        self._thread: threading.Thread | None = None
        self._subs: list[zenoh.Subscriber] = []
        self._token = None
        self._pub = None
        self._stop_pub = None
        self.session = session if session is not None else \
            open_client(cfg.transport, spec.connect or None, identity)
        try:
            self._refuse_if_driven()
            self._token = self.session.liveliness().declare_token(self.keys.actor)
            self._pub = self.session.declare_publisher(
                self.keys.cmd, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=True)
            # stops have a publisher of their own at Zenoh's highest data priority (its own
            # transmission queue), and never wait for a motion command's put: a congested or
            # blocked motion publisher cannot delay the watchdog's or e-stop's zero motion
            self._stop_pub = self.session.declare_publisher(
                self.keys.cmd, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=True,
                priority=zenoh.Priority.REAL_TIME)
            ring = zenoh.handlers.RingChannel  # state streams: the newest matters, drop oldest
            k = self.keys
            self._estop_sub = self.session.declare_subscriber(k.estop, ring(4))
            self._release_sub = self.session.declare_subscriber(k.estop_release, ring(4))
            self._odom_sub = self.session.declare_subscriber(k.odom_sub, ring(64))
            self._cam_sub = self.session.declare_subscriber(k.camera_sub, ring(4))
            self._subs = [self._estop_sub, self._release_sub, self._odom_sub, self._cam_sub]
            self._thread = threading.Thread(target=self._pump, name=f"robot-{spec.key}",
                                            daemon=True)
            self._thread.start()
        except BaseException:
            self._teardown()
            raise
        log.info("robot %s: %s mode, %s commands, camera %s, odom %s, cmd %s", spec.key,
                 spec.mode, "velocity" if spec.velocity else "discrete", k.camera_sub,
                 k.odom_sub, k.cmd)

    def _refuse_if_driven(self) -> None:
        """Two actors commanding one robot would fight; refuse to be the second."""
        replies = self.session.liveliness().get(self.keys.actor, timeout=_ACTOR_QUERY_S)
        if any(r.ok is not None for r in replies):
            raise ConfigError(f"robot {self.spec.key!r} is already driven by another actor "
                              f"(liveliness token {self.keys.actor})")

    # -- the pump thread ----------------------------------------------------------------
    def _decode(self, stream: str, payload: bytes) -> CameraMsg | OdomMsg | None:
        if len(payload) > self.cfg.transport.max_message_bytes:
            self.state.reject(stream, BadRobotMessage(
                "too_large", f"{len(payload)} bytes > transport.max_message_bytes"))
            return None
        try:
            if stream == "camera":
                return ros2.decode_camera(self.spec.camera_type, payload) if self.spec.ros2 \
                    else CameraMsg.decode(payload)
            return ros2.decode_odometry(payload) if self.spec.ros2 else OdomMsg.decode(payload)
        except BadRobotMessage as exc:
            self.state.reject(stream, exc)
            return None

    def _drain(self, sub: zenoh.Subscriber) -> list[bytes]:
        out = []
        while (s := sub.try_recv()) is not None:
            out.append(s.payload.to_bytes())
        return out

    def _pump(self) -> None:
        while not self._closed:
            try:
                self._pump_once()
            except Exception:  # keep the watchdog alive whatever a message did to us
                log.exception("robot %s: pump error", self.spec.key)
                with self._cond:
                    self.state.counters["pump_errors"] += 1
                time.sleep(_POLL_S)

    def _pump_once(self) -> None:
        """Drain every topic once, update the state, run the watchdog, send stops."""
        estops, releases = self._drain(self._estop_sub), self._drain(self._release_sub)
        odoms, cams = self._drain(self._odom_sub), self._drain(self._cam_sub)
        now = time.time()
        send_stop = ""
        with self._cond:
            if self._closed:
                return
            if releases and not estops and self.state.estopped:
                self.state.estopped = False
                log.warning("robot %s: e-stop released", self.spec.key)
            if estops:
                if not self.state.estopped:
                    log.warning("robot %s: E-STOP", self.spec.key)
                self.state.estopped = True
                self.state.counters["estops"] += len(estops)
                send_stop = "e-stop"
            for p in odoms:
                m = self._decode("odom", p)
                if m is not None:
                    self.state.on_odom(m, now)  # type: ignore[arg-type]
            # only the newest image is decoded; older ones in the same drain are stale
            if len(cams) > 1:
                self.state.counters["camera_superseded"] += len(cams) - 1
            if cams:
                m = self._decode("camera", cams[-1])
                if m is not None:
                    self.state.on_camera(m, now)  # type: ignore[arg-type]
            event = self.state.watchdog.check(now)
            if event == TRIP:
                silent = ", ".join(self.state.watchdog.silent(now))
                log.warning("robot %s: watchdog: no %s for %.2f s, commanding zero motion",
                            self.spec.key, silent, self.rc.watchdog_s)
                send_stop = send_stop or "watchdog"
            elif event == RECOVER:
                log.warning("robot %s: observations are back", self.spec.key)
            if estops or releases or odoms or cams or event:
                self._cond.notify_all()
        if send_stop:
            self._send_stop(send_stop)
        if not (estops or releases or odoms or cams):
            time.sleep(_POLL_S)

    # -- commands -----------------------------------------------------------------------
    def _put(self, build: Callable[[int, float], bytes], stop: bool = False) -> None:
        """Publish ``build(seq, t)`` on the command key. Only the sequence number is taken
        under a lock (a short one: never held across a put), so a motion put that blocks
        cannot hold up a stop; a stop sent meanwhile has the higher number, and the robot
        drops the older motion command if it arrives after it (docs/robots.md, ordering)."""
        with self._send_lock:
            self._seq += 1
            seq = self._seq
        now = time.time()
        att = None
        if self.spec.mode == "rmw_zenoh":
            att = rmw_zenoh_attachment(seq, time.time_ns(), self._gid)
        pub = self._stop_pub if stop else self._pub
        assert pub is not None
        pub.put(build(seq, now), attachment=att)

    @contextmanager
    def _unlocked(self) -> Iterator[None]:
        """Release the state lock (held once, by ``act``) around a put: the pump thread --
        watchdog, e-stops -- must never wait for a publisher (a blocked put once stalled it
        for up to 5 s while a motion command went out)."""
        self._cond.release()
        try:
            yield
        finally:
            self._cond.acquire()

    def _send_motion(self, action: int, twist: tuple[float, float, float]) -> None:
        """Command motion; called by ``act`` with the state lock held, published without."""
        with self._unlocked():
            if self.spec.ros2:
                self._put(lambda seq, t: ros2.encode_cmd(self.spec.cmd_type, twist[0], twist[1],
                                                         t))
            elif self.spec.velocity:
                self._put(lambda seq, t: VelocityCmd(seq, t, *twist).encode())
            else:
                self._put(lambda seq, t: ActionCmd(seq, t, ACTION_NAMES[action]).encode())
        self._limiter.mark(time.time())
        self.state.counters["commands_sent"] += 1

    def _send_stop(self, reason: str) -> None:
        """Zero motion now; never rate-limited. ROS 2 gets three zero twists (cmd_vel is
        often best-effort on the robot's DDS side)."""
        if self._stop_pub is None:
            return
        try:
            if self.spec.ros2:
                for _ in range(3):
                    self._put(lambda seq, t: ros2.encode_cmd(self.spec.cmd_type, 0.0, 0.0, t),
                              stop=True)
            elif self.spec.velocity:
                self._put(lambda seq, t: VelocityCmd(seq, t, 0.0, 0.0, 0.0).encode(), stop=True)
            else:
                self._put(lambda seq, t: ActionCmd(seq, t, STOP).encode(), stop=True)
        except zenoh.ZError as exc:  # the session is gone: the robot's own timeouts act
            log.warning("robot %s: stop (%s) could not be sent: %s", self.spec.key, reason, exc)
            return
        self.state.counters[f"stops_{reason.replace('-', '').replace(' ', '_')}"] += 1

    def _plan(self, action: int) -> tuple[float, float, tuple[float, float, float]]:
        """(expected forward m, expected turn rad, twist [linear, angular, duration])."""
        rc = self.rc
        if self.spec.velocity:
            tw = (rc.move_ahead_twist, rc.turn_left_twist, rc.turn_right_twist)[action]
            lin, ang, dur = (float(v) for v in tw)
            return lin * dur, (0.0 if lin else ang * dur), (lin, ang, dur)
        turn = float(np.radians(rc.turn_deg))
        if action == MOVE_AHEAD:
            return rc.move_step, 0.0, (0.0, 0.0, 0.0)
        return 0.0, (turn if action == TURN_LEFT else -turn), (0.0, 0.0, 0.0)

    # -- waiting ------------------------------------------------------------------------
    def _check_live(self) -> None:
        """Raise if we must not (go on) commanding motion; call with the lock held."""
        if self._closed:
            raise RobotUnavailable(f"robot {self.spec.key!r} is closed")
        if self.state.estopped:
            raise EStopped(f"robot {self.spec.key!r}: e-stop latched (clear_estop() or a "
                           f"message on {self.keys.estop_release} releases it)")
        if self.state.watchdog.tripped:
            raise RobotUnavailable(
                f"robot {self.spec.key!r}: watchdog stopped the robot, no "
                f"{', '.join(self.state.watchdog.silent(time.time())) or 'data'} for "
                f"{self.rc.watchdog_s} s")

    def _wait_fresh(self) -> None:
        start = time.time()
        limit = self.rc.watchdog_s if self.state.has_data() else self.rc.startup_timeout_s
        with self._cond:
            while True:
                now = time.time()
                if self._closed or self.state.estopped:
                    self._check_live()
                if self.state.fresh(now):
                    return
                if now - start >= limit:
                    silent = ", ".join(self.state.watchdog.silent(now))
                    raise RobotUnavailable(
                        f"robot {self.spec.key!r}: no {silent} within {limit} s (listening on "
                        f"{self.keys.camera_sub} and {self.keys.odom_sub})")
                self._cond.wait(0.05)

    def wait_ready(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for fresh camera and odometry and no e-stop."""
        deadline = time.time() + timeout
        with self._cond:
            while not (self.state.fresh(time.time()) and not self.state.estopped) \
                    and not self._closed:
                left = deadline - time.time()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))
            return not self._closed

    # -- the Robot interface ------------------------------------------------------------
    def observe(self) -> Observation:
        self._wait_fresh()
        with self._cond:
            return self.state.observation()

    def act(self, action: int) -> StepResult:
        action = check_action(action)
        rc = self.rc
        self._wait_fresh()
        fwd, turn, twist = self._plan(action)
        delay = self._limiter.wait(time.time())
        if delay:
            time.sleep(delay)
        with self._cond:
            self._check_live()
            start = self.state.odom
            assert start is not None
            t_cmd = time.time()
            self._send_motion(action, twist)
            mon = MotionMonitor(start, fwd, turn, rc.motion_eps_m, rc.motion_eps_rad,
                                rc.settle_s)
            end_motion = t_cmd + twist[2]
            start_deadline = t_cmd + rc.confirm_timeout_s
            hard_deadline = t_cmd + max(twist[2], rc.max_cmd_duration_s) \
                + rc.confirm_timeout_s + rc.settle_s
            next_twist = t_cmd + 1.0 / rc.cmd_rate_hz
            twist_over = not self.spec.ros2
            fed = t_cmd
            outcome = ""
            try:
                while not outcome:
                    self._check_live()
                    now = time.time()
                    for recv, m in self.state.odom_log:
                        if recv > fed:
                            mon.update(m, recv)
                    fed = self.state.odom_recv
                    if not mon.moved and now >= start_deadline:
                        outcome = "blocked"
                    elif mon.settled(now):
                        outcome = "settled"
                    elif now >= hard_deadline:
                        outcome = "timeout"
                        self.state.count("motion_timeout", f"action {ACTION_NAMES[action]}")
                    elif not twist_over and now >= end_motion:
                        with self._unlocked():
                            self._send_stop("end")
                        twist_over = True
                    elif not twist_over and now >= next_twist:
                        self._send_motion(action, twist)  # cmd_vel is a level command
                        next_twist += 1.0 / rc.cmd_rate_hz
                    self._cond.wait(0.01)
            finally:
                if outcome != "settled" or not twist_over:
                    with self._unlocked():
                        self._send_stop(outcome or "abort")
            frac = rc.min_move_fraction if fwd else rc.min_turn_fraction
            collided = mon.progress() < frac
            self.state.last_collided = collided
            self.state.counters["actions"] += 1
            if collided:
                self.state.counters["blocked"] += 1
            # the observation must be seen after the motion, not during it
            t_end = time.time()
            while self.state.image_recv <= t_end:
                self._check_live()
                if time.time() - t_end > rc.watchdog_s:
                    raise RobotUnavailable(f"robot {self.spec.key!r}: no image after the "
                                           f"motion within {rc.watchdog_s} s")
                self._cond.wait(0.01)
            return StepResult(self.state.observation(), action)

    def stop(self) -> None:
        """Command zero motion now (not rate-limited); the actor may call it at any time."""
        self._send_stop("requested")

    def estop(self) -> None:
        """Latch an e-stop here and on the robot (a message on ``PREFIX/estop``)."""
        with self._cond:
            self.state.estopped = True
        self._send_stop("e-stop")
        self.session.put(self.keys.estop, msgpack.packb({"v": 1, "t": time.time(),
                                                         "source": "actor"}))

    def clear_estop(self) -> None:
        """Release a latched e-stop here and on the robot (``PREFIX/estop_release``)."""
        self.session.put(self.keys.estop_release, msgpack.packb({"v": 1, "t": time.time()}))
        with self._cond:
            self.state.estopped = False
            self._cond.notify_all()

    def health(self) -> dict[str, object]:
        with self._cond:
            h = self.state.health(time.time())
        return {"robot": self.spec.key, "mode": self.spec.mode,
                "command": "velocity" if self.spec.velocity else "discrete",
                "closed": self._closed, **h}

    def close(self) -> None:
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._send_stop("close")
        self._teardown()

    def _teardown(self) -> None:
        entities = [*self._subs, self._pub, self._stop_pub, self._token]
        self._subs, self._pub, self._stop_pub, self._token = [], None, None, None
        for e in entities:
            if e is not None:
                try:
                    e.undeclare()
                except zenoh.ZError:  # a shared session closed under us: nothing to undo
                    pass
        if self._own_session:
            self.session.close()

    def __enter__(self) -> "ZenohRobot":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
