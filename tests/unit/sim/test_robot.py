"""The simulated robot: actions, collisions, camera and odometry."""

import math

import numpy as np
import pytest

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT, Robot, wrap_angle
from dgmem.services.actor.sim.groundtruth import FLOOR, GroundTruth
from dgmem.services.actor.sim.odometry import to_start_frame
from dgmem.services.actor.sim.world import make_robot
from tests.conftest import sim_cfg


@pytest.fixture
def robot(cfg):
    r = make_robot(sim_cfg(cfg, width=16, height=16).sim, seed=1)
    yield r
    r.close()


def test_implements_the_robot_interface(robot):
    assert isinstance(robot, Robot)
    assert robot.action_names == ("move_ahead", "turn_left", "turn_right")


def test_actions_move_and_turn_by_the_configured_amounts(robot):
    x, y, yaw = robot.x, robot.y, robot.yaw
    robot.act(TURN_LEFT)
    assert math.isclose(robot.yaw, wrap_angle(yaw + math.pi / 6))
    robot.act(TURN_RIGHT)
    assert math.isclose(math.cos(robot.yaw - yaw), 1.0)
    # find a free heading then step
    for _ in range(12):
        res = robot.act(MOVE_AHEAD)
        if not res.observation.collided:
            break
        robot.act(TURN_LEFT)
    assert not res.observation.collided
    assert math.isclose(math.dist((x, y), (robot.x, robot.y)), 0.25, abs_tol=1e-9)


def test_blocked_move_stays_in_place_and_reports_collision(robot, cfg):
    # face a wall from close by: the room's west wall, 0.3 m away
    room = robot.scene.layout.rooms[0]
    x, y = room.x0 + 0.1 + cfg.sim.robot_radius + 0.12, room.center[1]
    robot.place(x, y, math.pi)
    res = robot.act(MOVE_AHEAD)
    assert res.observation.collided
    assert (robot.x, robot.y) == (x, y)
    assert res.observation.pose == robot.observe().pose
    res = robot.act(TURN_LEFT)      # turning in place never collides
    assert not res.observation.collided


def test_never_enters_an_occupied_cell_over_10000_random_actions(cfg):
    c = sim_cfg(cfg, width=8, height=8, preset="apartment")
    robot = make_robot(c.sim, seed=3)
    try:
        gt = GroundTruth(robot.scene, 0.05, c.sim.robot_radius, c.sim.robot_height)
        rng = np.random.default_rng(0)
        collisions = 0
        for a in rng.choice(3, size=10_000, p=[0.6, 0.2, 0.2]):
            obs = robot.act(int(a)).observation
            collisions += obs.collided
            i, j = gt.spec.cell(robot.x, robot.y)
            assert gt.classes[i, j] == FLOOR, (robot.x, robot.y)
            assert gt.reachable[i, j] or gt.navigable[i, j] or _near_navigable(gt, i, j)
        assert collisions > 100, "the walk should have hit walls"
    finally:
        robot.close()


def _near_navigable(gt, i, j):
    # the robot may stand where its disc just clears an obstacle; the conservative navigable
    # mask then sits within one cell of it
    return bool(gt.navigable[max(0, i - 1):i + 2, max(0, j - 1):j + 2].any())


def test_camera_resolution_and_fov_are_configurable(cfg):
    r = make_robot(sim_cfg(cfg, width=48, height=32, hfov_deg=60.0).sim)
    try:
        img = r.observe().image
        assert img.shape == (32, 48, 3) and img.dtype == np.uint8
        wide = r.camera.projection
    finally:
        r.close()
    r = make_robot(sim_cfg(cfg, width=48, height=32, hfov_deg=120.0).sim)
    try:
        assert r.camera.projection[0] < wide[0]   # focal term shrinks as the fov widens
    finally:
        r.close()


@pytest.mark.parametrize("bad", [-1, 3, 1.5, "move", True, None])
def test_invalid_action_is_rejected(robot, bad):
    with pytest.raises(InvalidInput, match="invalid action"):
        robot.act(bad)


def _walk_error(cfg, tau, steps, seed):
    r = make_robot(sim_cfg(cfg, width=8, height=8, odom_noise_tau=tau).sim, seed=seed)
    try:
        start = (r.x, r.y, r.yaw)
        rng = np.random.default_rng(seed)
        errs = []
        for a in rng.choice(3, size=steps, p=[0.6, 0.2, 0.2]):
            obs = r.act(int(a)).observation
            truth = to_start_frame(start, r.x, r.y, r.yaw)
            errs.append(math.dist((obs.pose.x, obs.pose.y), (truth.x, truth.y)))
        return np.array(errs)
    finally:
        r.close()


def test_odometry_is_exact_at_tau_zero(cfg):
    assert _walk_error(cfg, 0.0, 300, 0).max() < 1e-9


def test_odometry_drift_grows_with_tau_and_with_time(cfg):
    final = {tau: np.mean([_walk_error(cfg, tau, 300, s)[-1] for s in range(4)])
             for tau in (0.1, 0.3)}
    assert 0 < final[0.1] < final[0.3]
    errs = np.mean([_walk_error(cfg, 0.3, 300, s) for s in range(4)], axis=0)
    assert errs[200:].mean() > errs[:50].mean()   # drift accumulates


def test_place_is_refused_inside_an_obstacle(robot):
    room = robot.scene.layout.rooms[0]
    with pytest.raises(InvalidInput, match="inside an obstacle"):
        robot.place(room.x0, room.center[1], 0.0)


def test_the_robot_never_sees_its_own_body(cfg):
    """A blocked move probes ahead; the probe must not show up in the next view."""
    r = make_robot(sim_cfg(cfg, width=32, height=32).sim)
    try:
        room = r.scene.layout.rooms[0]
        x, y = room.x0 + 0.1 + cfg.sim.robot_radius + 0.12, room.center[1]
        r.place(x, y, math.pi)
        before = r.observe().image.copy()
        r.act(MOVE_AHEAD)                       # blocked: the probe touched the wall ahead
        assert r.observe().collided
        np.testing.assert_array_equal(r.observe().image, before)
        r.collides(x - 0.05, y)                 # a probe elsewhere leaves no trace either
        np.testing.assert_array_equal(r.render_at(x, y, math.pi), before)
    finally:
        r.close()
