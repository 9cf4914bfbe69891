"""Ground truth: occupancy from ray casts, geodesics on a hand-built map, coverage."""

import math
import textwrap

import numpy as np
import pytest

from dgmem.common.errors import SceneError
from dgmem.services.actor.sim.groundtruth import FLOOR, OBSTACLE, Coverage, GridSpec, GroundTruth
from dgmem.services.actor.sim.scene import load_scene_file
from dgmem.services.actor.sim.world import make_robot
from tests.conftest import sim_cfg


def _hand_map():
    """A 10 x 20 cell map (0.1 m cells): a wall at column 10 with a 3-cell gap at rows 7..9."""
    cls = np.full((10, 20), FLOOR, np.uint8)
    cls[:, 10] = OBSTACLE
    cls[7:10, 10] = FLOOR
    return GridSpec(0.0, 0.0, 0.1, 10, 20), cls


def test_geodesic_on_a_hand_built_map():
    spec, cls = _hand_map()
    gt = GroundTruth(None, 0.1, 0.0, 1.0, classes=cls, spec=spec, spawn_xy=(0.05, 0.05))
    # straight line within one side: 5 cells
    assert gt.geodesic((0.05, 0.05), (0.55, 0.05)) == pytest.approx(0.5)
    # diagonal steps cost sqrt(2) cells
    assert gt.geodesic((0.05, 0.05), (0.35, 0.35)) == pytest.approx(0.3 * math.sqrt(2))
    # around the wall: from (row 0, col 9) to (row 0, col 11) must go through the gap at row 7
    d = gt.geodesic((0.95, 0.05), (1.15, 0.05))
    # hand count: down 7 rows to the gap (no diagonal may cut the wall's corner), two cells
    # across, 7 rows back up
    expected = 0.1 * (7 + 2 + 7)
    assert d == pytest.approx(expected, rel=1e-6)
    assert d > math.dist((0.95, 0.05), (1.15, 0.05))


def test_unreachable_pocket_is_excluded():
    spec, cls = _hand_map()
    cls[7:10, 10] = OBSTACLE          # close the gap: the right half is cut off
    gt = GroundTruth(None, 0.1, 0.0, 1.0, classes=cls, spec=spec, spawn_xy=(0.05, 0.05))
    assert not gt.is_reachable(1.5, 0.5)
    assert gt.geodesic((0.05, 0.05), (0.55, 0.05)) == pytest.approx(0.5)
    assert gt.geodesic((0.05, 0.05), (1.5, 0.5)) == math.inf


def test_ray_cast_occupancy_of_a_user_urdf(tmp_path, cfg):
    """A 4 x 3 m walled room with a partition that leaves a 1 m gap, as a user URDF."""
    def box(name, x, y, sx, sy):
        return f"""
        <link name="{name}">
          <collision><origin xyz="{x} {y} 1.0"/>
            <geometry><box size="{sx} {sy} 2.0"/></geometry></collision>
          <visual><origin xyz="{x} {y} 1.0"/>
            <geometry><box size="{sx} {sy} 2.0"/></geometry></visual></link>"""
    links = [box("w", 0.05, 1.5, 0.1, 3.0), box("e", 3.95, 1.5, 0.1, 3.0),
             box("s", 2.0, 0.05, 4.0, 0.1), box("n", 2.0, 2.95, 4.0, 0.1),
             box("part", 2.0, 1.0, 0.1, 2.0)]              # partition from y=0 to y=2
    def joint(k, child):
        return (f'<joint name="j{k}" type="fixed"><parent link="base"/>'
                f'<child link="{child}"/></joint>')
    joints = "".join(joint(k, n) for k, n in enumerate("wesn")) + joint(9, "part")
    urdf = tmp_path / "room.urdf"
    urdf.write_text(textwrap.dedent(f"""<?xml version="1.0"?>
        <robot name="room"><link name="base"/>{''.join(links)}{joints}</robot>"""))
    scene = load_scene_file(urdf)
    try:
        gt = GroundTruth(scene, 0.05, 0.18, 1.2)
        assert gt.classes[gt.spec.cell(2.0, 1.0)] == OBSTACLE      # the partition (tall solid)
        assert gt.classes[gt.spec.cell(1.0, 1.0)] == FLOOR
        assert gt.classes[gt.spec.cell(1.0, 0.05)] == OBSTACLE     # the south wall
        # from (1, 1) to (3, 1): up through the gap above the partition's end at y=2.0
        d = gt.geodesic((1.0, 1.0), (3.0, 1.0))
        r = 0.18 + 0.05
        corner = (2.0, 2.05 + r)
        hand = 2 * math.dist((1.0, 1.0), corner)
        assert hand - 0.1 < d < hand + 0.35, (d, hand)
    finally:
        scene.close()


def test_user_obj_scene_loads_and_bad_files_fail_clearly(tmp_path, cfg):
    obj = tmp_path / "slab.obj"
    obj.write_text("v 0 0 0\nv 3 0 0\nv 3 3 0\nv 0 3 0\nv 0 0 1\nv 3 0 1\n"
                   "f 1 2 3\nf 1 3 4\nf 1 2 6\nf 1 6 5\n")
    r = make_robot(sim_cfg(cfg, scene_file=str(obj), width=16, height=16).sim)
    try:
        assert r.observe().image.shape == (16, 16, 3)
    finally:
        r.close()
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link")
    with pytest.raises(SceneError, match="does not load"):
        load_scene_file(bad)
    with pytest.raises(SceneError, match="not found"):
        load_scene_file(tmp_path / "missing.obj")
    txt = tmp_path / "scene.txt"
    txt.write_text("x")
    with pytest.raises(SceneError, match="must be"):
        load_scene_file(txt)


def test_sampled_poses_are_reachable_and_seeded(cfg):
    r = make_robot(sim_cfg(cfg, width=8, height=8).sim)
    try:
        gt = GroundTruth(r.scene, cfg.sim.occupancy_res, cfg.sim.robot_radius, cfg.sim.robot_height)
        a = [gt.sample_pose(np.random.default_rng(7)) for _ in range(3)]
        b = [gt.sample_pose(np.random.default_rng(7)) for _ in range(3)]
        assert a == b
        rng = np.random.default_rng(1)
        for _ in range(50):
            x, y, yaw = gt.sample_pose(rng)
            assert gt.is_reachable(x, y)
            assert not r.collides(x, y)
    finally:
        r.close()


def test_coverage_starts_at_the_first_cell_and_never_decreases(cfg):
    r = make_robot(sim_cfg(cfg, width=8, height=8).sim, seed=2)
    try:
        gt = GroundTruth(r.scene, cfg.sim.occupancy_res, cfg.sim.robot_radius, cfg.sim.robot_height)
        cov = Coverage(gt, cfg.sim.coverage_cell)
        assert cov.value == 0.0
        cov.visit(r.x, r.y)
        assert cov.value == pytest.approx(1 / cov.total)
        rng = np.random.default_rng(0)
        last = cov.value
        for a in rng.choice(3, size=600, p=[0.7, 0.15, 0.15]):
            r.act(int(a))
            cov.visit(r.x, r.y)
            assert cov.value >= last
            last = cov.value
        assert last > 2 / cov.total
        assert last <= 1.0
    finally:
        r.close()
