"""Key expressions of both ROS 2 bridges and the native wire, and the one-line robot spec."""

from __future__ import annotations

import pytest
import zenoh

from dgmem.common.errors import ConfigError
from dgmem.services.actor.robots import keys as K
from dgmem.services.actor.robots.spec import RobotSpec, parse_robot_spec


def test_native_keys(cfg):
    k = parse_robot_spec("lab/bot1", cfg.robot).keys()
    assert (k.camera, k.odom, k.cmd) == ("lab/bot1/camera", "lab/bot1/odom", "lab/bot1/cmd")
    assert (k.estop, k.estop_release, k.actor) == \
        ("lab/bot1/estop", "lab/bot1/estop_release", "lab/bot1/actor")


def test_ros2dds_maps_a_topic_to_its_name_without_the_slash_under_the_namespace(cfg):
    k = parse_robot_spec("tb4,mode=ros2dds", cfg.robot).keys()
    assert (k.camera, k.odom, k.cmd) == ("tb4/camera/image_raw/compressed", "tb4/odom",
                                         "tb4/cmd_vel")
    bare = parse_robot_spec("tb4,mode=ros2dds,namespace=", cfg.robot).keys()
    assert (bare.odom, bare.cmd) == ("odom", "cmd_vel")
    assert bare.estop == "tb4/estop"  # control keys always live under the robot key


def test_rmw_zenoh_keys_carry_domain_dds_type_and_hash(cfg):
    k = parse_robot_spec("tb4,mode=rmw_zenoh,namespace=,domain_id=7", cfg.robot).keys()
    assert k.cmd == ("7/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
                     "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a")
    assert k.odom_sub == "7/odom/nav_msgs::msg::dds_::Odometry_/*"
    assert k.camera_sub == \
        "7/camera/image_raw/compressed/sensor_msgs::msg::dds_::CompressedImage_/*"
    humble = parse_robot_spec("tb4,mode=rmw_zenoh,type_hash=none", cfg.robot).keys()
    assert humble.cmd == "0/tb4/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"


def test_the_rihs01_hash_is_the_one_ros2_publishes():
    # the well-known hash of std_msgs/msg/String as it appears in rmw_zenoh keys
    assert K.type_hash("std_msgs/msg/String", "rihs01") == \
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    assert K.dds_type_name("sensor_msgs/msg/Image") == "sensor_msgs::msg::dds_::Image_"


@pytest.mark.parametrize("mode", ["native", "ros2dds", "rmw_zenoh"])
def test_every_key_is_a_valid_zenoh_key_expression(cfg, mode):
    k = RobotSpec.from_config("tb4", cfg.robot, mode=mode).keys()
    for name, key in vars(k).items():
        assert str(zenoh.KeyExpr(key)) == key, name  # canonical: zenoh would not rewrite it
        if not name.endswith("_sub"):
            assert "*" not in key, name  # we publish on concrete keys only


def test_cli_spec_overrides_and_types(cfg):
    s = parse_robot_spec(" tb4 , mode=rmw_zenoh , domain_id=3, connect=tcp/10.0.0.2:7447,"
                         "camera_type=Image,camera_topic=/oakd/rgb/preview/image_raw", cfg.robot)
    assert (s.key, s.mode, s.domain_id, s.connect, s.camera_type) == \
        ("tb4", "rmw_zenoh", 3, "tcp/10.0.0.2:7447", "Image")
    assert s.velocity  # ROS 2 robots are always driven by velocity
    assert not parse_robot_spec("r", cfg.robot).velocity
    assert parse_robot_spec("r,command=velocity", cfg.robot).velocity


@pytest.mark.parametrize("text,needle", [
    ("", "invalid robot key"),
    ("a/*", "invalid robot key"),
    ("a//b", "invalid robot key"),
    ("/a", "invalid robot key"),
    ("a,mode", "expected field=value"),
    ("a,colour=red", "unknown field 'colour'"),
    ("a,key=b", "unknown field 'key'"),
    ("a,domain_id=zero", "domain_id must be an integer"),
    ("a,domain_id=-1", "domain_id must be an integer >= 0"),
    ("a,mode=ros1", "mode must be one of"),
    ("a,command=fly", "command must be one of"),
    ("a,mode=ros2dds,camera_type=Depth", "camera_type must be one of"),
    ("a,mode=ros2dds,cmd_topic=/cmd/**", "invalid ROS 2 topic key"),
])
def test_bad_specs_are_one_line_config_errors(cfg, text, needle):
    with pytest.raises(ConfigError) as exc:
        parse_robot_spec(text, cfg.robot)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
