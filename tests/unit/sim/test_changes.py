"""Changing a built house: doors close and open, furniture moves, boxes block; the robot, the
ground truth and the expert follow; bad changes are refused and leave the house as it was."""

import math

import numpy as np
import pytest

from dgmem.common.config import SimChange
from dgmem.common.errors import InvalidInput
from dgmem.common.robot import MOVE_AHEAD
from dgmem.services.actor.sim.changes import (
    ChangeSchedule,
    RobotInTheWay,
    application_order,
    check_changes,
)
from dgmem.services.actor.sim.expert import Expert
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.layout import shared_wall
from dgmem.services.actor.sim.world import make_robot
from tests.conftest import sim_cfg


def change(kind, target, at_step=0, **params) -> SimChange:
    fields = dict(x=None, y=None, yaw_deg=None, width=None, offset=None, size=None)
    fields.update(params)
    return SimChange(at_step, kind, target, **fields)


@pytest.fixture
def studio(cfg):
    r = make_robot(sim_cfg(cfg, width=16, height=16, preset="studio").sim)
    yield r
    r.close()


@pytest.fixture
def bungalow(cfg):
    r = make_robot(sim_cfg(cfg, width=16, height=16, preset="bungalow").sim)
    yield r
    r.close()


def ground_truth(robot) -> GroundTruth:
    s = robot.cfg
    return GroundTruth(robot.scene, s.occupancy_res, s.robot_radius, s.robot_height)


def approach(x, y, axis, back=0.6):
    """A pose ``back`` metres before a doorway at (x, y) in a wall along ``axis``, facing it."""
    return (x - back, y, 0.0) if axis == "y" else (x, y - back, math.pi / 2)


def drive(robot, pose, moves=5) -> int:
    """Collisions of ``moves`` MoveAheads from ``pose``."""
    robot.place(*pose)
    return sum(robot.act(MOVE_AHEAD).observation.collided for _ in range(moves))


def free_offset(robot, a, b, width=1.0):
    """An offset along the wall rooms a and b share where a doorway of ``width`` fits, clear
    of the existing doors, with free floor 0.6 m either side of its centre."""
    axis, fixed, lo, hi = shared_wall(robot.scene.layout.rooms[a], robot.scene.layout.rooms[b])
    mid = (lo + hi) / 2
    busy = [(d.x if axis == "x" else d.y, d.width) for d in robot.scene.layout.doors
            if {d.a, d.b} == {a, b}]
    for off in np.arange(-(hi - lo) / 2 + 0.2 + width / 2, (hi - lo) / 2 - 0.2 - width / 2, 0.05):
        c = mid + off
        if any(abs(c - dc) < (dw + width) / 2 + 0.3 for dc, dw in busy):
            continue
        pts = [(fixed + s, c) if axis == "y" else (c, fixed + s) for s in (-0.6, 0.6)]
        if not any(robot.collides(*p) for p in pts):
            return float(off), axis, fixed, c
    raise AssertionError("no free stretch of wall")


def test_a_closed_doorway_stops_the_robot_that_passed_it_before(studio):
    d = studio.scene.layout.doors[0]
    pose = approach(d.x, d.y, d.axis)
    assert drive(studio, pose) == 0                      # through the open doorway
    studio.apply_change(change("close_door", "door:0"))
    assert drive(studio, pose) > 0                       # bumps into the panel
    near = studio.x < d.x if d.axis == "y" else studio.y < d.y
    assert near                                          # and never got through
    studio.apply_change(change("open_door", "door:0"))
    assert drive(studio, pose) == 0                      # the panel is gone again
    assert studio.house_version == 2


def test_a_new_doorway_lets_the_robot_through_a_wall(studio):
    off, axis, fixed, c = free_offset(studio, 0, 1)
    x, y = (fixed, c) if axis == "y" else (c, fixed)
    pose = approach(x, y, axis)
    gt0 = ground_truth(studio)
    far = (x + 0.6, y) if axis == "y" else (x, y + 0.6)
    assert drive(studio, pose, 3) > 0                     # a wall
    studio.apply_change(change("open_door", "wall:0-1", width=1.0, offset=off))
    assert drive(studio, pose, 3) == 0                    # now a doorway
    gt1 = ground_truth(studio)
    assert gt1.geodesic(pose[:2], far) < gt0.geodesic(pose[:2], far) - 1.0
    # the new doorway is door:1 and closes like any other
    assert len(studio.scene.new_doors) == 1
    studio.place(*pose)                                   # out of the doorway first
    studio.apply_change(change("close_door", "door:1"))
    assert drive(studio, pose, 3) > 0


def test_ground_truth_and_expert_follow_a_closed_loop_door(bungalow):
    """The bungalow's loop: closing a door of it leaves a longer way round."""
    gt0 = ground_truth(bungalow)
    d = bungalow.scene.layout.doors[0]
    a = approach(d.x, d.y, d.axis)[:2]
    b = (d.x + 0.6, d.y) if d.axis == "y" else (d.x, d.y + 0.6)
    before = gt0.geodesic(a, b)
    bungalow.apply_change(change("close_door", "door:0"))
    gt1 = ground_truth(bungalow)
    after = gt1.geodesic(a, b)
    assert before < 1.5 and math.isfinite(after) and after > before + 3.0
    short = Expert.from_ground_truth(gt0).plan((*a, 0.0), b, 0.3)
    around = Expert.from_ground_truth(gt1).plan((*a, 0.0), b, 0.3)
    assert short is not None and around is not None and len(around) > len(short) + 10


def test_closing_the_only_door_cuts_the_house_and_that_is_allowed(studio):
    gt0 = ground_truth(studio)
    studio.apply_change(change("close_door", "door:0"))
    gt1 = ground_truth(studio)
    assert gt1.reachable.sum() < 0.8 * gt0.reachable.sum()
    assert gt1.n_components == 2
    other = studio.scene.layout.rooms[1].center
    assert math.isinf(gt1.geodesic(studio.scene.spawn[:2], other))
    expert = Expert.from_ground_truth(gt1)
    assert expert.plan(studio.scene.spawn, other, 0.3) is None


def test_a_change_onto_the_robot_is_refused_and_changes_nothing(studio):
    d = studio.scene.layout.doors[0]
    studio.place(d.x, d.y, 0.0)                           # standing in the doorway
    bodies = list(studio.scene.obstacle_bodies)
    with pytest.raises(RobotInTheWay, match="would put an object on the robot"):
        studio.apply_change(change("close_door", "door:0"))
    assert studio.scene.obstacle_bodies == bodies and studio.scene.closed_doors == {}
    assert drive(studio, approach(d.x, d.y, d.axis)) == 0
    assert studio.house_version == 0


def test_boxing_the_robot_in_is_a_trap_and_refused(studio):
    x, y = studio.x, studio.y
    walls = [(x, y + 0.6, 1.3, 0.1), (x, y - 0.6, 1.3, 0.1), (x - 0.6, y, 0.1, 1.3)]
    for bx, by, sx, sy in walls:
        studio.apply_change(change("block", "room:0", x=bx, y=by, size=[sx, sy, 1.0]))
    bodies = list(studio.scene.obstacle_bodies)
    with pytest.raises(InvalidInput, match="would trap the robot"):
        studio.apply_change(change("block", "room:0", x=x + 0.6, y=y, size=[0.1, 1.3, 1.0]))
    assert studio.scene.obstacle_bodies == bodies
    assert not studio.collides(x + 0.6, y)                # the refused box is not there


@pytest.mark.parametrize("ch, message", [
    (change("close_door", "door:7"), "unknown target 'door:7' (the house has door:0..door:0"),
    (change("open_door", "door:0"), "door:0 is open"),
    (change("move_furniture", "furniture:99", x=1.0, y=1.0, yaw_deg=0.0),
     "unknown target 'furniture:99'"),
    (change("add_furniture", "model:piano", x=1.0, y=1.0, yaw_deg=0.0),
     "unknown target 'model:piano' (models: model:table"),
    (change("block", "room:5", x=1.0, y=1.0, size=[1.0, 1.0, 1.0]), "unknown target 'room:5'"),
    (change("block", "room:0", x=-5.0, y=1.0, size=[1.0, 1.0, 1.0]), "is not inside room 0"),
    (change("add_furniture", "model:sofa", x=-5.0, y=1.0, yaw_deg=0.0), "lies in no room"),
    (change("open_door", "wall:0-9", width=1.0, offset=0.0), "unknown target 'wall:0-9'"),
    (change("open_door", "wall:0-1", width=1.0, offset=9.0), "runs past the shared wall"),
])
def test_bad_targets_are_one_line_and_change_nothing(studio, ch, message):
    bodies = list(studio.scene.obstacle_bodies)
    with pytest.raises(InvalidInput, match=message.replace("(", r"\(").replace(")", r"\)")):
        studio.apply_change(ch)
    assert studio.scene.obstacle_bodies == bodies
    assert studio.scene.applied_changes == []


def test_a_doorway_over_a_doorway_is_refused(studio):
    d = studio.scene.layout.doors[0]
    axis, fixed, lo, hi = shared_wall(*studio.scene.layout.rooms[:2])
    off = (d.y if axis == "y" else d.x) - (lo + hi) / 2
    with pytest.raises(InvalidInput, match="overlaps a doorway"):
        studio.apply_change(change("open_door", "wall:0-1", width=1.0, offset=off))


def test_moved_furniture_frees_its_spot_and_fills_the_new_one(bungalow):
    pl = bungalow.scene.furniture[0]
    room = bungalow.scene.layout.rooms[pl.room]
    target = (room.center[0], room.center[1] + 0.9)      # beside the free centre square
    assert bungalow.collides(pl.x, pl.y) and not bungalow.collides(*target)
    bungalow.apply_change(change("move_furniture", "furniture:0", x=target[0], y=target[1],
                                 yaw_deg=90.0))
    assert bungalow.collides(*target) and not bungalow.collides(pl.x, pl.y)
    assert (bungalow.scene.furniture[0].x, bungalow.scene.furniture[0].y) == target


def test_an_added_piece_gets_the_next_furniture_id(bungalow):
    n = len(bungalow.scene.furniture)
    room = bungalow.scene.layout.rooms[1]
    spot = (room.center[0], room.center[1])
    bungalow.apply_change(change("add_furniture", "model:cabinet", x=spot[0], y=spot[1],
                                 yaw_deg=0.0))
    assert len(bungalow.scene.furniture) == n + 1 and bungalow.collides(*spot)
    bungalow.apply_change(change("move_furniture", f"furniture:{n}", x=spot[0] + 0.9,
                                 y=spot[1], yaw_deg=0.0))
    assert not bungalow.collides(*spot)


def test_the_same_changes_give_the_same_house(cfg):
    c = sim_cfg(cfg, width=16, height=16, preset="bungalow").sim
    chs = [change("close_door", "door:2"),
           change("block", "room:1", x=5.0, y=3.5, size=[0.6, 0.6, 1.0])]
    grids = []
    for _ in range(2):
        r = make_robot(c)
        try:
            for ch in chs:
                r.apply_change(ch)
            grids.append(ground_truth(r).classes)
        finally:
            r.close()
    assert np.array_equal(grids[0], grids[1])


def test_the_schedule_applies_each_change_once_at_its_step_in_order(studio):
    d = studio.scene.layout.doors[0]
    chs = [change("open_door", "door:0", at_step=20), change("close_door", "door:0", at_step=10)]
    assert application_order(chs) == [1, 0]
    sched = ChangeSchedule(chs)
    assert sched.step(studio, 9) == []
    assert sched.step(studio, 10) == [1]
    assert sched.step(studio, 15) == []                   # never twice
    assert studio.house_version == 1 and 0 in studio.scene.closed_doors
    assert sched.step(studio, 25) == [0] and studio.scene.closed_doors == {}
    assert sched.step(studio, 10_000) == [] and studio.house_version == 2
    assert drive(studio, approach(d.x, d.y, d.axis)) == 0


def test_a_change_waits_while_the_robot_stands_in_the_way(studio):
    d = studio.scene.layout.doors[0]
    sched = ChangeSchedule([change("close_door", "door:0", at_step=5),
                            change("block", "room:0", at_step=5, x=studio.x, y=studio.y + 1.0,
                                   size=[0.3, 0.3, 1.0])])
    studio.place(d.x, d.y, 0.0)
    assert sched.step(studio, 5) == []                    # both wait: the order holds
    studio.place(*approach(d.x, d.y, d.axis, back=1.0))
    assert sched.step(studio, 6) == [0, 1]


def test_a_restarted_actor_replays_what_was_applied(cfg, studio):
    chs = [change("close_door", "door:0", at_step=3),
           change("block", "room:1", at_step=50, x=studio.scene.layout.rooms[1].center[0],
                  y=studio.scene.layout.rooms[1].center[1] + 1.0, size=[0.5, 0.5, 1.0])]
    first = ChangeSchedule(chs)
    assert first.step(studio, 10) == [0]
    fresh = make_robot(studio.cfg)                        # the restart: the original house
    try:
        again = ChangeSchedule(chs, applied=first.applied)
        assert again.step(fresh, 11) == []                # replayed, not reported anew
        assert np.array_equal(ground_truth(fresh).classes, ground_truth(studio).classes)
        assert again.step(fresh, 50) == [1] and first.step(studio, 50) == [1]
        assert np.array_equal(ground_truth(fresh).classes, ground_truth(studio).classes)
    finally:
        fresh.close()
    with pytest.raises(InvalidInput, match="not in the schedule"):
        ChangeSchedule(chs, applied=[5])


def test_checking_a_schedule_at_load_refuses_a_change_on_the_start(cfg):
    c = sim_cfg(cfg, width=8, height=8, preset="studio").sim
    r = make_robot(c)
    try:
        with pytest.raises(InvalidInput, match=r"sim.changes\[1\] \(block room:0\) would put an "
                                               r"object on the robot .*\(its start pose\)"):
            check_changes(r, [change("close_door", "door:0", at_step=9),
                              change("block", "room:0", x=r.x, y=r.y, size=[0.5, 0.5, 1.0])])
    finally:
        r.close()
