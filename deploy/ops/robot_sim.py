"""The reference robot driver: a pybullet robot that talks only through the robot topics.

    python -m dgmem.ops.robot_sim --robot-key PREFIX [--ros2 [--bridge ros2dds|rmw_zenoh]
                               [--image compressed|raw]] [--connect ENDPOINT] [--preset P]

The stand-in for hardware in tests and demos (docs/robots.md). Natively it
publishes PREFIX/camera (JPEG) and PREFIX/odom as MessagePack and obeys PREFIX/cmd in both
forms (discrete actions and velocities); with ``--ros2`` it looks like a ROS 2 robot behind
zenoh-bridge-ros2dds (namespace PREFIX) or rmw_zenoh: sensor_msgs CompressedImage or Image,
nav_msgs Odometry, and a geometry_msgs Twist cmd_vel that lapses after
``robot.driver_cmd_timeout_s``. Always: PREFIX/estop halts and latches (PREFIX/estop_release
releases); natively, the actor's liveliness token PREFIX/actor vanishing halts it too.

Test hooks: SIGUSR1 pauses/resumes the camera, SIGUSR2 the odometry (to exercise watchdogs).
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
import uuid

import cv2
import zenoh

from dgmem.common.config import Config, with_overrides
from dgmem.common.errors import DgmemError
from dgmem.common.transport import open_client
from dgmem.ops.config import load_full_config
from dgmem.services.actor.robots import ros2
from dgmem.services.actor.robots.adapter import parse_rmw_zenoh_attachment, rmw_zenoh_attachment
from dgmem.services.actor.robots.driver import DriverCore
from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import ActionCmd, CameraMsg, OdomMsg, decode_cmd
from dgmem.services.actor.robots.ordering import DUPLICATE, LATE, SequenceFilter
from dgmem.services.actor.robots.spec import RobotSpec
from dgmem.services.actor.sim.world import make_robot


def _say(text: str) -> None:
    print(f"robot_sim: {text}", flush=True)


class _Flags:
    """Set by signal handlers, read by the loop (handlers never touch Zenoh)."""

    def __init__(self) -> None:
        self.stop = False
        self.camera_paused = False
        self.odom_paused = False


def _drain(sub) -> list:
    out = []
    while (s := sub.try_recv()) is not None:
        out.append(s)
    return out


def run(cfg: Config, key: str, mode: str, image: str, connect: str | None, seed: int,
        identity: str | None = None, trace: str | None = None) -> int:
    rc = cfg.robot
    spec = RobotSpec.from_config(key, rc, mode=mode,
                                 camera_type="Image" if image == "raw" else "CompressedImage")
    keys = spec.keys()
    flags = _Flags()
    signal.signal(signal.SIGTERM, lambda *_: setattr(flags, "stop", True))
    signal.signal(signal.SIGINT, lambda *_: setattr(flags, "stop", True))
    signal.signal(signal.SIGUSR1, lambda *_: setattr(flags, "camera_paused",
                                                     not flags.camera_paused))
    signal.signal(signal.SIGUSR2, lambda *_: setattr(flags, "odom_paused", not flags.odom_paused))
    robot = make_robot(cfg.sim, seed=seed)
    core = DriverCore(robot, rc, cfg.sim.move_step, math.radians(cfg.sim.turn_deg))
    gid = uuid.uuid4().bytes
    try:
        with open_client(cfg.transport, connect, identity) as session:
            cmd_sub = session.declare_subscriber(keys.cmd_sub, zenoh.handlers.FifoChannel(256))
            estop_sub = session.declare_subscriber(keys.estop, zenoh.handlers.RingChannel(4))
            release_sub = session.declare_subscriber(keys.estop_release,
                                                     zenoh.handlers.RingChannel(4))
            # a ROS 2 robot knows nothing of our token; it relies on its cmd_vel timeout
            actor_sub = None if spec.ros2 else session.liveliness().declare_subscriber(
                keys.actor, zenoh.handlers.FifoChannel(16), history=True)
            cam_pub = session.declare_publisher(keys.camera)
            odom_pub = session.declare_publisher(keys.odom)
            cmd_order = SequenceFilter(rc.seq_restart_gap)
            seq = int(time.time() * 1000)  # increasing across restarts (docs/robots.md)

            def put(pub, payload: bytes) -> None:
                att = rmw_zenoh_attachment(seq, time.time_ns(), gid) \
                    if spec.mode == "rmw_zenoh" else None
                pub.put(payload, attachment=att)

            def command(payload: bytes, attachment: bytes | None, now: float) -> None:
                try:
                    if spec.mode == "rmw_zenoh":  # as rmw_zenoh: no attachment, no sample
                        parse_rmw_zenoh_attachment(attachment)
                    if spec.ros2:
                        core.twist(*ros2.decode_cmd(spec.cmd_type, payload), now)
                        return
                    cmd = decode_cmd(payload)
                except BadRobotMessage as exc:
                    core.counters[f"cmd_{exc.reason}"] += 1
                    _say(f"bad command ignored: {exc}")
                    return
                verdict = cmd_order.admit(cmd.seq)
                if verdict in (DUPLICATE, LATE):  # never execute a command twice
                    core.counters[f"cmd_{verdict}"] += 1
                    return
                if isinstance(cmd, ActionCmd):
                    core.action(cmd.action, now)
                else:
                    core.velocity(cmd.linear, cmd.angular, cmd.duration, now)

            _say(f"ready {spec.mode} {keys.camera} {keys.odom} {keys.cmd_sub}")
            period, cam_period = 1.0 / rc.driver_rate_hz, 1.0 / rc.driver_camera_hz
            last = time.time()
            next_cam = last
            img, img_stale = robot.observe().image, False
            tracer = _Trace(trace)
            while not flags.stop:
                now = time.time()
                # safety inputs first, then commands, then physics
                if _drain(estop_sub):
                    if not core.estopped:
                        _say("E-STOP")
                    core.estop()
                if _drain(release_sub) and core.estopped:
                    core.release()
                    _say("e-stop released")
                for s in _drain(actor_sub) if actor_sub is not None else ():
                    if s.kind == zenoh.SampleKind.DELETE:
                        core.halt("actor gone")
                        _say("actor gone: halted")
                    else:
                        cmd_order.reset()  # a new actor numbers its commands afresh
                for s in _drain(cmd_sub):
                    command(s.payload.to_bytes(),
                            s.attachment.to_bytes() if s.attachment is not None else None, now)
                img_stale |= core.tick(now, now - last)
                tracer.pose(now, core.odom_pose())
                last = now
                seq += 1
                if not flags.odom_paused:
                    put(odom_pub, _odom_payload(spec, core, seq, now))
                if now >= next_cam and not flags.camera_paused:
                    next_cam = now + cam_period
                    if img_stale:
                        img, img_stale = robot.render_at(robot.x, robot.y, robot.yaw), False
                    put(cam_pub, _camera_payload(spec, image, img, seq, now,
                                                 rc.driver_jpeg_quality))
                time.sleep(max(0.0, last + period - time.time()))
            core.halt("shutdown")
            tracer.close()
    finally:
        robot.close()
    _say(f"stopped; {dict(core.counters)}")
    return 0


class _Trace:
    """``--trace FILE``: one line ``t x y yaw`` each time the pose changes, on the driver's
    own clock and disk (what a test sees of the robot's motion while its link is cut)."""

    def __init__(self, path: str | None) -> None:
        self.fh = open(path, "a") if path else None
        self.last: tuple[float, float, float] | None = None

    def pose(self, t: float, p) -> None:  # noqa: ANN001 - a Pose
        if self.fh is None:
            return
        now = (round(p.x, 4), round(p.y, 4), round(p.yaw, 4))
        if now != self.last:
            self.last = now
            self.fh.write(f"{t:.3f} {now[0]} {now[1]} {now[2]}\n")
            self.fh.flush()

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def _odom_payload(spec: RobotSpec, core: DriverCore, seq: int, t: float) -> bytes:
    p = core.odom_pose()
    if spec.ros2:
        v, w = core.velocity_now
        return ros2.RosOdometry.from_pose(t, p.x, p.y, p.z, p.yaw, v, w).encode()
    return OdomMsg(seq, t, p.x, p.y, p.z, p.yaw).encode()


def _camera_payload(spec: RobotSpec, image: str, rgb, seq: int, t: float, quality: int) -> bytes:
    if spec.ros2 and image == "raw":
        return ros2.RosImage.from_rgb(t, rgb).encode()
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok, "JPEG encoding of a rendered image failed"
    if spec.ros2:
        sec, ns = ros2.t_to_stamp(t)
        return ros2.RosCompressedImage(sec, ns, "camera", "jpeg", buf.tobytes()).encode()
    h, w = rgb.shape[:2]
    return CameraMsg(seq, t, "jpeg", w, h, buf.tobytes()).encode()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dgmem.ops.robot_sim", description=__doc__.split(
        "\n\n")[0])
    ap.add_argument("--robot-key", required=True, metavar="PREFIX",
                    help="key prefix of the robot topics (ROS 2: the bridge namespace)")
    ap.add_argument("--ros2", action="store_true", help="speak ROS 2 types (CDR) instead")
    ap.add_argument("--bridge", choices=("ros2dds", "rmw_zenoh"), default="ros2dds",
                    help="with --ros2: which bridge's key expressions to use")
    ap.add_argument("--image", choices=("compressed", "raw"), default="compressed",
                    help="with --ros2: sensor_msgs CompressedImage (JPEG) or raw Image (rgb8)")
    ap.add_argument("--connect", metavar="ENDPOINT", help="Zenoh router, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--identity", default="robot", metavar="NAME",
                    help="whose certificate and user it presents when TLS or auth is on "
                         "(one of transport.acl.robots; default robot)")
    ap.add_argument("--trace", metavar="FILE",
                    help="append 't x y yaw' to FILE each time the pose changes (tests)")
    ap.add_argument("--preset", help="house preset (default: [sim] preset)")
    ap.add_argument("--seed", type=int, default=0, help="robot seed (odometry noise)")
    ap.add_argument("--config", metavar="FILE", help="a TOML file overlaying the defaults")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one config value (repeatable)")
    a = ap.parse_args(argv)
    try:
        cfg = load_full_config(a.config, a.set)
        if a.preset:
            cfg = with_overrides(cfg, sim={"preset": a.preset})
        return run(cfg, a.robot_key, a.bridge if a.ros2 else "native", a.image, a.connect,
                   a.seed, a.identity, a.trace)
    except DgmemError as exc:
        print(f"robot_sim: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
