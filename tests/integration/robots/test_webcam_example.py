"""examples/webcam_robot.py: runs without a camera for --help, and a video file stands in for
the webcam to show that the adapter can observe through it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from dgmem.common.robot import MOVE_AHEAD
from dgmem.services.actor.robots.factory import make_robot
from dgmem.services.actor.robots.spec import RobotSpec

ROOT = Path(__file__).resolve().parents[3]
EXAMPLE = ROOT / "examples" / "webcam_robot.py"
pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]


def test_help_runs_without_a_camera():
    res = subprocess.run([sys.executable, str(EXAMPLE), "--help"], capture_output=True,
                         text=True, timeout=30)
    assert res.returncode == 0 and "--robot-key" in res.stdout and "--odom" in res.stdout


def test_a_missing_camera_is_a_one_line_error():
    res = subprocess.run([sys.executable, str(EXAMPLE), "--robot-key", "x", "--device",
                          "/nonexistent.avi"], capture_output=True, text=True, timeout=30)
    assert res.returncode == 2 and "cannot open camera" in res.stderr


def test_the_adapter_observes_through_the_example(tmp_path, fast_cfg, router, robot_key):
    video = tmp_path / "walk.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 15, (160, 120))
    for i in range(150):
        w.write(np.full((120, 160, 3), (i * 2) % 255, np.uint8))
    w.release()
    proc = subprocess.Popen([sys.executable, str(EXAMPLE), "--robot-key", robot_key,
                             "--device", str(video), "--connect", router],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        spec = RobotSpec.from_config(robot_key, fast_cfg.robot, connect=router, mode="native")
        with make_robot(spec, fast_cfg) as robot:
            obs = robot.observe()
            assert obs.image.shape == (64, 64, 3)
            # a camera nobody pushes: the action is asked for, and reported blocked
            assert robot.act(MOVE_AHEAD).observation.collided
    finally:
        proc.terminate()
        try:
            out, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate(timeout=10)
    assert "actor connected" in out and "actor asks: move_ahead" in out, out
