"""RobotState: every bad-input path is counted and never becomes the robot's state."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from dgmem.services.actor.robots.errors import BadRobotMessage
from dgmem.services.actor.robots.messages import CameraMsg, OdomMsg
from dgmem.services.actor.robots.state import RobotState


@pytest.fixture
def st(cfg) -> RobotState:
    return RobotState(cfg.robot, 64, 64, ros2=False, name="t")


def jpeg(w=320, h=240, value=128) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((h, w, 3), value, np.uint8))
    return buf.tobytes()


def cam(seq, t, data=None, w=320, h=240, fmt="jpeg") -> CameraMsg:
    return CameraMsg(seq, t, fmt, w, h, jpeg(w, h) if data is None else data)


def od(seq, t, x=0.0, y=0.0, yaw=0.0) -> OdomMsg:
    return OdomMsg(seq, t, x, y, 0.0, yaw)


def test_images_of_another_size_are_resized_and_counted(st):
    assert st.on_camera(cam(1, 10.0), 10.0)
    assert st.image.shape == (64, 64, 3)
    assert st.counters["camera_resized"] == 1 and st.counters["camera_frames"] == 1


def test_duplicate_and_late_images_are_dropped(st):
    assert st.on_camera(cam(5, 10.0, jpeg(value=10)), 10.0)
    assert not st.on_camera(cam(5, 10.0, jpeg(value=200)), 10.1)
    assert not st.on_camera(cam(4, 9.9, jpeg(value=200)), 10.2)
    assert st.counters["camera_duplicate"] == 1 and st.counters["camera_late"] == 1
    assert st.image.mean() < 50  # still the first image
    assert st.image_recv == 10.0  # and the watchdog saw only the accepted one
    assert st.watchdog.last["camera"] == 10.0


def test_a_restarted_camera_is_followed(st):
    st.on_camera(cam(1000, 10.0), 10.0)
    assert st.on_camera(cam(1, 11.0), 11.0)  # far below: the driver restarted
    assert st.counters["camera_restart"] == 1


def test_undecodable_image_is_counted_and_the_last_good_one_kept(st):
    st.on_camera(cam(1, 10.0), 10.0)
    before = st.image
    assert not st.on_camera(cam(2, 10.1, data=b"\xff\xd8garbage"), 10.1)
    assert st.image is before and st.counters["camera_bad_image"] == 1
    st.reject("camera", BadRobotMessage("bad_msgpack", "x"))
    assert st.counters["camera_bad_msgpack"] == 1


def test_odometry_jumps_are_rejected_and_the_pose_kept(st):
    assert st.on_odom(od(1, 10.0, x=2.0, y=1.0), 10.0)
    assert st.on_odom(od(2, 10.1, x=2.05, y=1.0), 10.1)
    assert not st.on_odom(od(3, 10.2, x=30.0, y=1.0), 10.2)
    assert st.counters["odom_jump"] == 1
    assert st.pose().x == pytest.approx(0.05)  # relative to the first odometry


def test_an_odometry_reset_is_rebased_so_the_pose_continues(st, cfg):
    st.on_odom(od(1, 10.0, x=5.0, y=5.0, yaw=1.0), 10.0)
    st.on_odom(od(2, 10.05, x=5.0 + 0.03 * math.cos(1.0), y=5.0 + 0.03 * math.sin(1.0),
                  yaw=1.0), 10.05)
    before = st.pose()
    n = cfg.robot.odom_reset_after
    for i in range(n):  # the robot's odometry restarted from zero
        st.on_odom(od(3 + i, 10.1 + 0.01 * i, x=0.0, y=0.0, yaw=0.0), 10.1 + 0.01 * i)
    assert st.counters["odom_jump"] == n - 1 and st.counters["odom_reset"] == 1
    after = st.pose()
    assert (after.x, after.y, after.yaw) == pytest.approx((before.x, before.y, before.yaw))
    st.on_odom(od(99, 10.3, x=0.1, y=0.0, yaw=0.0), 10.3)  # moving on in the new frame
    assert st.pose().x == pytest.approx(before.x + 0.1)


def test_clock_jumps_are_rejected_and_skew_is_flagged(st, cfg):
    for i in range(8):  # robot clock 2 s ahead of ours
        assert st.on_odom(od(i, 12.0 + 0.05 * i), 10.0 + 0.05 * i)
    assert st.health(10.4)["clock_skewed"] and st.counters["clock_skewed"] == 1
    assert not st.on_odom(od(9, 500.0), 10.45)   # a garbage stamp
    assert st.counters["odom_clock_jump"] == 1
    for i in range(8):
        st.on_camera(cam(i, 12.0 + 0.05 * i), 10.01 + 0.05 * i)
    assert st.image_t == pytest.approx(12.35 - 2.0 + 0.01, abs=1e-6)  # on our clock


def test_the_watchdog_is_fed_only_by_accepted_messages(st):
    st.on_camera(cam(1, 10.0), 10.0)
    st.on_odom(od(1, 10.0), 10.0)
    assert st.fresh(10.5)
    for k in range(2, 30):  # a stream of rejected odometry keeps nothing alive
        st.on_odom(od(k, 10.0 + 0.05 * k, x=100.0 * (-1) ** k), 10.0 + 0.05 * k)
    assert not st.fresh(11.5) and st.watchdog.silent(11.5) == ["camera", "odom"]


def test_observation_reports_pose_image_time_and_collision(st):
    st.on_camera(cam(1, 10.0), 10.0)
    st.on_odom(od(1, 10.0, x=1.0), 10.0)
    st.on_odom(od(2, 10.1, x=1.05), 10.1)
    st.last_collided = True
    obs = st.observation()
    assert obs.image.shape == (64, 64, 3) and obs.collided
    assert obs.pose.x == pytest.approx(0.05) and obs.t == 10.0
