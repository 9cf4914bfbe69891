"""GridWorld FourRooms, the paper's didactic environment."""

import numpy as np
import pytest

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import Robot
from dgmem.services.actor.sim.gridworld import DOWN, LEFT, RIGHT, UP, FourRooms


def test_256_states_all_reachable_through_four_doorways():
    g = FourRooms()
    assert g.n_states == 256
    d = g.distances_from(g.state)
    assert (d >= 0).all()
    # four rooms: crossing from room 0 to room 3 needs two doorways
    assert d[15 * 16 + 15] >= 28


def test_walls_block_and_report_collision():
    g = FourRooms()
    g.place(0 * 16 + 7)               # top row, just left of the vertical wall (no door there)
    res = g.act(RIGHT)
    assert res.observation.collided and g.state == 7
    res = g.act(LEFT)
    assert not res.observation.collided and g.state == 6
    g.place(0)
    assert g.act(UP).observation.collided      # the border
    door_row = g.doors["vertical_rows"][0]
    g.place(door_row * 16 + 7)
    assert not g.act(RIGHT).observation.collided and g.state == door_row * 16 + 8


def test_same_robot_interface_and_pose_relative_to_spawn():
    g = FourRooms(spawn=(1, 1))
    assert isinstance(g, Robot)
    assert g.observe().pose.x == 0 and g.observe().pose.y == 0
    g.act(DOWN)
    obs = g.act(RIGHT).observation
    assert (obs.pose.x, obs.pose.y) == (1.0, 1.0)
    assert obs.image.dtype == np.uint8 and obs.image.ndim == 3


def test_images_differ_between_rooms_and_invalid_actions_fail():
    g = FourRooms()
    assert not np.array_equal(g.image_of(2 * 16 + 2), g.image_of(13 * 16 + 13))
    with pytest.raises(InvalidInput):
        g.act(4)
    with pytest.raises(InvalidInput):
        FourRooms(size=7)


def test_every_state_has_its_own_view_and_rooms_keep_their_colour():
    from dgmem.models.encoders.handcrafted import TinyImageEncoder
    from dgmem.services.actor.sim.gridworld import FLOOR_SHADE, ROOM_COLOURS, VIEW
    g = FourRooms()
    feats = TinyImageEncoder().encode([g.image_of(s) for s in range(g.n_states)])
    sims = feats @ feats.T
    np.fill_diagonal(sims, -1.0)
    assert sims.max() < 0.999                      # no two states look alike
    k = VIEW // 2
    for s in (0, 2 * 16 + 2, 13 * 16 + 13):
        r, c = divmod(s, 16)
        cell = g.image_of(s)[k, k + 1].astype(int)  # the floor just right of the agent
        assert np.abs(cell - ROOM_COLOURS[g.room_of(r, c + 1)]).max() <= FLOOR_SHADE
    # deterministic: another instance renders the same views
    assert np.array_equal(FourRooms().image_of(37), g.image_of(37))


def test_walls_hide_other_rooms_except_through_a_doorway():
    from dgmem.services.actor.sim.gridworld import VIEW
    g = FourRooms()
    k = VIEW // 2
    # (2, 7) is beside the vertical wall, no door: the right room is hidden (black)
    img = g.image_of(2 * 16 + 7)
    assert (img[:, k + 1:] == 0).all() and (img[:, :k] > 0).any()
    # (4, 7) is beside the doorway at row 4: the room beyond it shows
    img = g.image_of(4 * 16 + 7)
    assert (img[:, k + 1:] > 0).any()
    # cells either side of a wall without a door no longer look alike (they did, through it)
    from dgmem.models.encoders.handcrafted import TinyImageEncoder
    f = TinyImageEncoder().encode([g.image_of(2 * 16 + 7), g.image_of(2 * 16 + 8)])
    assert float(f[0] @ f[1]) < 0.5
