"""Built pybullet houses: deterministic, passable doorways, rooms that look different."""

import numpy as np
import pytest

from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.presets import PRESETS
from dgmem.services.actor.sim.robot import SimRobot
from dgmem.services.actor.sim.scene import build_house
from tests.conftest import sim_cfg


@pytest.fixture(params=list(PRESETS))
def preset(request):
    return request.param


def _body_poses(scene):
    c = scene.client
    return [c.getBasePositionAndOrientation(b) for b in scene.obstacle_bodies]


def test_scene_is_deterministic_for_its_seed(cfg, preset):
    a, b = build_house(preset), build_house(preset)
    try:
        assert len(a.obstacle_bodies) == len(b.obstacle_bodies)
        assert np.allclose(np.array([p for p, _ in _body_poses(a)]),
                           np.array([p for p, _ in _body_poses(b)]))
        ra = SimRobot(a, cfg.sim, a.spawn)
        rb = SimRobot(b, cfg.sim, b.spawn)
        assert np.array_equal(ra.observe().image, rb.observe().image)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("seed", [None, 5])
def test_every_room_and_doorway_is_reachable(cfg, preset, seed):
    scene = build_house(preset, seed)
    try:
        gt = GroundTruth(scene, cfg.sim.occupancy_res, cfg.sim.robot_radius, cfg.sim.robot_height)
        for room in scene.layout.rooms:
            assert gt.is_reachable(*room.center), f"room {room.id} centre not reachable"
        for d in scene.layout.doors:
            assert gt.is_reachable(d.x, d.y), f"door {d} not reachable"
        # nearly all navigable floor is one component: doorways connect everything
        assert gt.reachable.sum() >= 0.98 * gt.navigable.sum()
        # and a geodesic between any two room centres is finite
        first = scene.layout.rooms[0].center
        for room in scene.layout.rooms[1:]:
            assert np.isfinite(gt.geodesic(first, room.center))
    finally:
        scene.close()


def test_furniture_from_pybullet_data_is_placed(cfg):
    scene = build_house("manor")
    try:
        sources = {pl.model.source for pl in scene.furniture}
        assert any(s.endswith((".urdf", ".sdf")) for s in sources), sources
        assert len(scene.furniture) >= 8
    finally:
        scene.close()


def test_rooms_look_different(cfg):
    """The view of each room's walls differs in colour from the other rooms' views."""
    scene = build_house("bungalow")
    try:
        robot = SimRobot(scene, sim_cfg(cfg, width=32, height=32).sim, scene.spawn)
        means = []
        for room in scene.layout.rooms:
            x, y = room.center
            views = [robot.render_at(x, y, a).reshape(-1, 3).mean(0) for a in (0, 1.57, 3.14, 4.71)]
            means.append(np.mean(views, axis=0))
        means = np.array(means)
        d = np.linalg.norm(means[:, None] - means[None], axis=-1)
        d += np.eye(len(means)) * 1e9
        assert d.min() > 4.0, d.min()
    finally:
        scene.close()
