"""Node admission (paper §III-B) on rendered observations: cases (a)-(d), tests test_a..test_d.

The rule (services/memory/admission.py): an observation is redundant iff some node is both
within d_e in pose and more similar than -d_s in appearance; otherwise (and if its semantic
score passes) it becomes a node.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.common.config import with_overrides
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.layout import WALL_T
from dgmem.services.actor.sim.world import make_robot
from dgmem.services.memory import DGMem
from dgmem.services.memory.admission import violates
from tests.unit.memory.walk import park_body


@pytest.fixture(scope="module")
def house(cfg):
    c = with_overrides(cfg, sim={"preset": "apartment"})
    robot = make_robot(c.sim)
    gt = GroundTruth(robot.scene, c.sim.occupancy_res, c.sim.robot_radius, c.sim.robot_height)
    yield robot, gt
    robot.close()


@pytest.fixture
def mem(mcfg, encoder, scorer):
    return DGMem(mcfg, encoder, scorer)


def _free(robot, gt, x, y):
    free = gt.is_reachable(x, y) and not robot.collides(x, y)
    park_body(robot)
    return free


def _open_segment(robot, gt, scorer, d_c, length=1.5):
    """(x, y, yaw) with the point ``length`` m ahead reachable and both views structured."""
    for room in robot.scene.layout.rooms:
        cx, cy = room.center
        for yaw in np.radians([0, 90, 180, 270, 45, 135, 225, 315]):
            x0, y0 = cx - length / 2 * math.cos(yaw), cy - length / 2 * math.sin(yaw)
            x1, y1 = x0 + length * math.cos(yaw), y0 + length * math.sin(yaw)
            if not (_free(robot, gt, x0, y0) and _free(robot, gt, x1, y1)):
                continue
            views = [robot.render_at(x0, y0, yaw), robot.render_at(x1, y1, yaw),
                     robot.render_at(x0, y0, yaw + math.pi)]
            if np.all(scorer.score(views) >= d_c):
                return float(x0), float(y0), float(yaw)
    raise AssertionError("no open 1.5 m segment with structured views in this house")


def test_a_the_same_place_and_view_adds_nothing(house, mem, scorer, mcfg):
    robot, gt = house
    x, y, yaw = _open_segment(robot, gt, scorer, mcfg.d_c)
    first = mem.observe(mem.check("a", robot.render_at(x, y, yaw), (x, y, yaw)))
    assert first.new_node and mem.graph.n == 1
    again = mem.observe(mem.check("a", robot.render_at(x, y, yaw), (x, y, yaw)))
    nudged = mem.observe(mem.check("a", robot.render_at(x + 0.05, y - 0.03, yaw + math.radians(4)),
                         (x + 0.05, y - 0.03, yaw + math.radians(4))))
    assert not again.new_node and not nudged.new_node
    assert again.node == nudged.node == first.node and mem.graph.n == 1


def test_b_a_view_one_and_a_half_metres_on_adds_a_node(house, mem, scorer, mcfg):
    robot, gt = house
    x, y, yaw = _open_segment(robot, gt, scorer, mcfg.d_c)
    x1, y1 = x + 1.5 * math.cos(yaw), y + 1.5 * math.sin(yaw)
    a = mem.observe(mem.check("a", robot.render_at(x, y, yaw), (x, y, yaw)))
    b = mem.observe(mem.check("a", robot.render_at(x1, y1, yaw), (x1, y1, yaw), action=0))
    assert a.new_node and b.new_node and b.node != a.node and mem.graph.n == 2
    assert b.edge == (a.node, b.node), "moving between the two places created their edge"


def test_c_turning_around_in_place_adds_a_node_for_the_new_view(house, mem, scorer, mcfg):
    robot, gt = house
    x, y, yaw = _open_segment(robot, gt, scorer, mcfg.d_c)
    a = mem.observe(mem.check("a", robot.render_at(x, y, yaw), (x, y, yaw)))
    back = mem.observe(mem.check("a", robot.render_at(x, y, yaw + math.pi),
                                 (x, y, yaw + math.pi), 1))
    assert back.new_node and mem.graph.n == 2
    assert float(a.feature @ back.feature) < -mcfg.d_s, "the two views are not alike"
    # ...and facing the first way again is the first node, not a third one
    again = mem.observe(mem.check("a", robot.render_at(x, y, yaw), (x, y, yaw), 1))
    assert not again.new_node and again.node == a.node


def _rooms_either_side_of_a_wall(robot, scorer, d_c, gap=0.3):
    """Two poses 2 * (gap + WALL_T) apart through a shared wall, away from doors, both views
    looking along the wall and structured."""
    rooms, doors = robot.scene.layout.rooms, robot.scene.layout.doors
    for a in rooms:
        for b in rooms:
            if abs(a.x1 - b.x0) > 1e-6:
                continue
            lo, hi = max(a.y0, b.y0) + 0.6, min(a.y1, b.y1) - 0.6
            for y in np.linspace(lo, hi, 9):
                if any(abs(d.x - a.x1) < 0.3 and abs(d.y - y) < d.width / 2 + 0.5 for d in doors):
                    continue
                pa, pb = (a.x1 - WALL_T - gap, y), (b.x0 + WALL_T + gap, y)
                blocked = robot.collides(*pa) or robot.collides(*pb)
                park_body(robot)
                if blocked:
                    continue
                yaw = math.pi / 2 if y < (lo + hi) / 2 else -math.pi / 2   # the longer way
                va, vb = robot.render_at(*pa, yaw), robot.render_at(*pb, yaw)
                if np.all(scorer.score([va, vb]) >= d_c):
                    return (pa, va), (pb, vb), yaw
    raise AssertionError("no pair of rooms sharing a wall found")


def test_d_rooms_either_side_of_a_wall_get_separate_nodes(house, mem, scorer, mcfg):
    robot, _ = house
    (pa, va), (pb, vb), yaw = _rooms_either_side_of_a_wall(robot, scorer, mcfg.d_c)
    assert math.dist(pa, pb) < mcfg.d_e, "close in pose: the pose test alone would merge them"
    ra = mem.observe(mem.check("a", va, (*pa, yaw)))
    rb = mem.observe(mem.check("b", vb, (*pb, yaw)))
    assert ra.new_node and rb.new_node and mem.graph.n == 2
    # a second look from each side localizes to its own room's node
    for (x, y), want in ((pa, ra.node), (pb, rb.node)):
        loc = mem.localize_image(robot.render_at(x, y + 0.1, yaw + 0.1), (x, y + 0.1, yaw + 0.1))
        assert loc.node == want


def test_why_not_the_linear_reading_of_the_paper(mcfg):
    """'C^e + a*C^s < d_p' with d_p = d_e + a*d_s would make (c) and (d) impossible: with
    a = 0.2 the visual term shifts the sum by at most 0.4 m. Our conjunction admits both."""
    a, d_p = mcfg.sim_alpha, mcfg.d_e + mcfg.sim_alpha * mcfg.d_s
    turned_around = (0.0, -0.1)          # same spot, cos 0.1
    through_wall = (0.8, -0.3)           # 0.8 m apart, cos 0.3
    for e, s in (turned_around, through_wall):
        assert e + a * s < d_p                       # linear reading: redundant
        assert not violates(e, s, mcfg.d_e, mcfg.d_s)  # ours: a new node
    assert violates(0.3, -0.95, mcfg.d_e, mcfg.d_s)    # near and alike: redundant in both
    assert 0.3 + a * -0.95 < d_p
