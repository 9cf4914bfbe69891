"""[robot]: the robot adapter, its safety layer and the reference driver (docs/robots.md)."""

from __future__ import annotations

from dataclasses import dataclass

from dgmem.common.config.schema import doc


@dataclass(frozen=True)
class RobotConfig:
    """The Zenoh robot adapter, its safety layer and the reference driver; docs/robots.md."""

    mode: str = doc("default robot wire: 'native' (MessagePack), 'ros2dds' or 'rmw_zenoh'")
    command: str = doc("default native command mode: 'discrete' or 'velocity' (ROS 2: velocity)")
    image_width: int = doc("width images are resized to; 0 uses [sim] width (one policy input)")
    image_height: int = doc("height images are resized to; 0 uses [sim] height")
    max_image_side: int = doc("images wider or taller than this are rejected")
    watchdog_s: float = doc("zero motion when camera or odometry is silent this long, seconds")
    startup_timeout_s: float = doc("longest wait for a robot's first image and odometry, seconds")
    max_cmd_rate_hz: float = doc("most motion commands per second (stops are never held back)")
    cmd_rate_hz: float = doc("ROS 2: a twist is re-sent at this rate while its command lasts")
    move_step: float = doc("discrete: distance MoveAhead is expected to travel, m (paper §III-A)")
    turn_deg: float = doc("discrete: angle a turn is expected to rotate, degrees (paper §III-A)")
    min_move_fraction: float = doc("a move advancing less than this fraction of it is blocked")
    min_turn_fraction: float = doc("a turn rotating less than this fraction of it is blocked")
    confirm_timeout_s: float = doc("no odometry motion this soon after a command: blocked")
    settle_s: float = doc("motion is over when odometry has not changed for this long, seconds")
    motion_eps_m: float = doc("odometry changes below this many metres count as standing still")
    motion_eps_rad: float = doc("odometry changes below this many radians count as standing still")
    move_ahead_twist: list[float] = doc("velocity mode: MoveAhead as [m/s, rad/s, duration s]")
    turn_left_twist: list[float] = doc("velocity mode: TurnLeft as [m/s, rad/s, duration s]")
    turn_right_twist: list[float] = doc("velocity mode: TurnRight as [m/s, rad/s, duration s]")
    max_speed: float = doc("physical bound, m/s: faster odometry is a jump; commands are clamped")
    max_turn_rate: float = doc("physical bound, rad/s: faster odometry is a jump; commands clamped")
    odom_slack_m: float = doc("odometry jump bound is max_speed * dt + this, metres")
    odom_slack_rad: float = doc("odometry jump bound is max_turn_rate * dt + this, radians")
    odom_reset_after: int = doc("this many consistent jumped odometry messages are a reset")
    max_cmd_duration_s: float = doc("longest motion one command may ask for; longer is clamped")
    clock_skew_bound_s: float = doc("clock offsets beyond this are flagged; stamp outliers dropped")
    seq_restart_gap: int = doc("a seq this far below the last is a restarted sender, not late")
    stamp_restart_gap_s: float = doc("ROS 2: a stamp this far behind the last is a restart")
    ros2_camera_topic: str = doc("ROS 2 camera topic (TurtleBot 4: /oakd/rgb/preview/image_raw)")
    ros2_camera_type: str = doc("ROS 2 camera message: 'CompressedImage' or 'Image' (sensor_msgs)")
    ros2_odom_topic: str = doc("ROS 2 odometry topic, nav_msgs/msg/Odometry")
    ros2_cmd_topic: str = doc("ROS 2 velocity command topic")
    ros2_cmd_type: str = doc("ROS 2 command message: 'Twist' or 'TwistStamped' (geometry_msgs)")
    ros2_domain_id: int = doc("rmw_zenoh: the ROS_DOMAIN_ID, first chunk of every key")
    rmw_zenoh_type_hash: str = doc("rmw_zenoh: 'rihs01' (Iron and later) or 'none' (Humble)")
    driver_rate_hz: float = doc("reference driver: physics and odometry rate")
    driver_camera_hz: float = doc("reference driver: camera rate")
    driver_action_s: float = doc("reference driver: time one discrete action takes, seconds")
    driver_cmd_timeout_s: float = doc("reference driver, ROS 2: a twist older than this stops it")
    driver_jpeg_quality: int = doc("reference driver: JPEG quality of published images")

    def problems(self) -> list[str]:
        """[robot]: the robot adapter, its safety layer and the reference driver; docs/robots.md."""
        errs = []
        choices = {"mode": ("native", "ros2dds", "rmw_zenoh"), "command": ("discrete", "velocity"),
                   "ros2_camera_type": ("CompressedImage", "Image"),
                   "ros2_cmd_type": ("Twist", "TwistStamped"),
                   "rmw_zenoh_type_hash": ("rihs01", "none")}
        for name, allowed in choices.items():
            v = getattr(self, name)
            if v not in allowed:
                errs.append(f"robot.{name} must be one of {', '.join(allowed)}, got {v!r}")
        for name in ("image_width", "image_height"):
            v = getattr(self, name)
            if v != 0 and not 8 <= v <= 2048:
                errs.append(f"robot.{name} must be 0 (use [sim]) or in [8, 2048], got {v}")
        if self.max_image_side < 8:
            errs.append(f"robot.max_image_side must be >= 8, got {self.max_image_side}")
        for name in ("watchdog_s", "startup_timeout_s", "max_cmd_rate_hz", "cmd_rate_hz",
                     "move_step", "turn_deg", "confirm_timeout_s", "settle_s", "motion_eps_m",
                     "motion_eps_rad", "max_speed", "max_turn_rate", "max_cmd_duration_s",
                     "clock_skew_bound_s", "stamp_restart_gap_s", "driver_rate_hz",
                     "driver_camera_hz", "driver_action_s", "driver_cmd_timeout_s"):
            if not getattr(self, name) > 0:
                errs.append(f"robot.{name} must be > 0, got {getattr(self, name)}")
        for name in ("min_move_fraction", "min_turn_fraction"):
            if not 0.0 < getattr(self, name) <= 1.0:
                errs.append(f"robot.{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("odom_slack_m", "odom_slack_rad"):
            if getattr(self, name) < 0:
                errs.append(f"robot.{name} must be >= 0, got {getattr(self, name)}")
        if self.cmd_rate_hz > self.max_cmd_rate_hz:
            errs.append(f"robot.cmd_rate_hz ({self.cmd_rate_hz}) must not exceed "
                        f"robot.max_cmd_rate_hz ({self.max_cmd_rate_hz})")
        # a ROS 2 base stops on a quiet cmd_vel (the reference driver after driver_cmd_timeout_s):
        # twists must come faster than that, or a long command stutters
        if self.cmd_rate_hz > 0 and 1.0 / self.cmd_rate_hz >= self.driver_cmd_timeout_s:
            errs.append(f"robot.cmd_rate_hz ({self.cmd_rate_hz}) must re-send a twist within "
                        f"robot.driver_cmd_timeout_s ({self.driver_cmd_timeout_s})")
        # the watchdog must outlast the settle wait, or it would trip on every action
        if self.watchdog_s <= self.settle_s:
            errs.append(f"robot.watchdog_s ({self.watchdog_s}) must exceed robot.settle_s "
                        f"({self.settle_s})")
        for name in ("move_ahead_twist", "turn_left_twist", "turn_right_twist"):
            v = getattr(self, name)
            if len(v) != 3 or v[2] <= 0 or v[2] > self.max_cmd_duration_s:
                errs.append(f"robot.{name} must be [linear, angular, duration] with 0 < "
                            f"duration <= robot.max_cmd_duration_s, got {v}")
            elif abs(v[0]) > self.max_speed or abs(v[1]) > self.max_turn_rate:
                errs.append(f"robot.{name} exceeds robot.max_speed / robot.max_turn_rate, got {v}")
        if len(self.move_ahead_twist) == 3 and self.move_ahead_twist[0] <= 0:
            errs.append(f"robot.move_ahead_twist must drive forward (linear > 0), "
                        f"got {self.move_ahead_twist}")
        if len(self.turn_left_twist) == 3 and self.turn_left_twist[1] <= 0:
            errs.append(f"robot.turn_left_twist must turn counter-clockwise (angular > 0), "
                        f"got {self.turn_left_twist}")
        if len(self.turn_right_twist) == 3 and self.turn_right_twist[1] >= 0:
            errs.append(f"robot.turn_right_twist must turn clockwise (angular < 0), "
                        f"got {self.turn_right_twist}")
        for name in ("odom_reset_after", "seq_restart_gap"):
            if getattr(self, name) < 1:
                errs.append(f"robot.{name} must be >= 1, got {getattr(self, name)}")
        if self.ros2_domain_id < 0:
            errs.append(f"robot.ros2_domain_id must be >= 0, got {self.ros2_domain_id}")
        for name in ("ros2_camera_topic", "ros2_odom_topic", "ros2_cmd_topic"):
            v = getattr(self, name)
            if not v.strip("/") or any(c in v for c in "*$?#"):
                errs.append(f"robot.{name} must be a ROS topic name like /odom, got {v!r}")
        if not 1 <= self.driver_jpeg_quality <= 100:
            errs.append(f"robot.driver_jpeg_quality must be in [1, 100], got "
                        f"{self.driver_jpeg_quality}")
        return errs
