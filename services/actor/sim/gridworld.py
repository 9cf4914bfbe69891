"""GridWorld FourRooms, the paper's didactic environment (§IV, Didactic Example).

A 16 x 16 grid, so 256 discrete states, split into four rooms by one vertical and one
horizontal wall that run *between* cells (every cell is a state, hence 256) with one doorway
in each of the four wall halves. Four actions move one cell; a move into a wall or the border
leaves the agent in place and reports a collision. It implements the same
:class:`dgmem.common.robot.Robot` interface as the simulated houses: the image is a small top-down
rendering of the agent's neighbourhood in which walls hide the other rooms (a doorway beside
the agent shows a cone of the room beyond, as a camera in a doorway would), the pose is the
cell offset from the spawn (x = column, y = row) times ``cell_size`` metres, exact (no
odometry noise). docs/learning.md ("GridWorld check") has why the view is drawn this way.
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import Observation, Pose, StepResult, check_action

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
GRID_ACTIONS = ("up", "down", "left", "right")
_DELTA = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}
VIEW = 9                    # the image shows the VIEW x VIEW cells around the agent
ROOM_COLOURS = np.array([[200, 80, 80], [80, 170, 80], [80, 110, 200], [210, 180, 60]], np.uint8)
# Every floor cell has its own fixed shade, up to +-FLOOR_SHADE grey levels around its room's
# colour (a deterministic "floor texture", drawn once from FLOOR_SEED). With flat room colours
# the (then 7 x 7) crops of 112 of the 256 states had an exact twin (cosine 1 under `tiny`),
# so neither the graph nor the local policy could tell those states apart. With +-20 no two
# states look alike above cosine 0.997, while one-cell moves change the view about as much as
# before (mean neighbour cosine 0.78 vs 0.81), so node admission (d_s) behaves as it did:
# places look distinct, as rooms of a real house do. It is still images only.
FLOOR_SHADE = 20
FLOOR_SEED = 12345


class FourRooms:
    """The FourRooms grid; ``state = row * size + col``."""

    action_names = GRID_ACTIONS

    def __init__(self, size: int = 16, spawn: tuple[int, int] = (1, 1),
                 cell_size: float = 1.0) -> None:
        if size < 4 or size % 2:
            raise InvalidInput(f"FourRooms size must be an even number >= 4, got {size}")
        self.size = size
        self.n_states = size * size
        half = size // 2
        # blocked[(r, c), action] for moves crossing an interior wall
        self._blocked: set[tuple[int, int, int]] = set()
        door_rows = (max(1, half // 2), half + max(1, half // 2) + 1 if half > 2 else half)
        door_cols = (max(1, half // 2) + 1 if half > 2 else 1, half + max(1, half // 2))
        for r in range(size):               # vertical wall between columns half-1 | half
            if r not in door_rows:
                self._blocked.add((r, half - 1, RIGHT))
                self._blocked.add((r, half, LEFT))
        for c in range(size):               # horizontal wall between rows half-1 | half
            if c not in door_cols:
                self._blocked.add((half - 1, c, DOWN))
                self._blocked.add((half, c, UP))
        self.doors = {"vertical_rows": door_rows, "horizontal_cols": door_cols}
        self.spawn = (int(spawn[0]), int(spawn[1]))
        self.cell_size = float(cell_size)
        self.row, self.col = self.spawn
        shade = np.random.default_rng(FLOOR_SEED).integers(-FLOOR_SHADE, FLOOR_SHADE + 1,
                                                           size=(size, size))
        rooms = np.array([[self.room_of(r, c) for c in range(size)] for r in range(size)])
        self._rooms = rooms
        self._floor = np.clip(ROOM_COLOURS[rooms].astype(np.int64) + shade[..., None],
                              0, 255).astype(np.uint8)          # (size, size, 3)
        # A cell beside a doorway sees through it into the room beyond: a cone three cells
        # wide at the doorway, one cell wider on each side per cell further (a 90-degree view
        # through the opening); elsewhere the walls hide the other rooms. The cells either
        # side of a doorway then share part of their view (cosine 0.57-0.75 under `pyrtiny`)
        # without looking alike (docs/learning.md, "GridWorld check").
        self._through_door: dict[int, np.ndarray] = {}
        rows, cols = np.mgrid[0:size, 0:size]
        for r in door_rows:
            self._through_door[r * size + half - 1] = \
                (rooms == self.room_of(r, half)) & (np.abs(rows - r) <= cols - half + 1)
            self._through_door[r * size + half] = \
                (rooms == self.room_of(r, half - 1)) & (np.abs(rows - r) <= half - cols)
        for c in door_cols:
            self._through_door[(half - 1) * size + c] = \
                (rooms == self.room_of(half, c)) & (np.abs(cols - c) <= rows - half + 1)
            self._through_door[half * size + c] = \
                (rooms == self.room_of(half - 1, c)) & (np.abs(cols - c) <= half - rows)
        self._last_collided = False
        self.steps = 0

    # -- structure ----------------------------------------------------------------------
    def room_of(self, row: int, col: int) -> int:
        half = self.size // 2
        return (row >= half) * 2 + (col >= half)

    def move(self, row: int, col: int, action: int) -> tuple[int, int, bool]:
        """The cell reached from (row, col) by ``action`` and whether it was blocked."""
        dr, dc = _DELTA[action]
        nr, nc = row + dr, col + dc
        if not (0 <= nr < self.size and 0 <= nc < self.size) or (row, col, action) in self._blocked:
            return row, col, True
        return nr, nc, False

    def neighbours(self, state: int) -> list[int]:
        r, c = divmod(state, self.size)
        out = []
        for a in range(4):
            nr, nc, blocked = self.move(r, c, a)
            if not blocked:
                out.append(nr * self.size + nc)
        return out

    def distances_from(self, state: int) -> np.ndarray:
        """BFS step counts from ``state`` to every state (the ground-truth geodesic)."""
        dist = np.full(self.n_states, -1, dtype=np.int64)
        dist[state] = 0
        q = deque([state])
        while q:
            s = q.popleft()
            for t in self.neighbours(s):
                if dist[t] < 0:
                    dist[t] = dist[s] + 1
                    q.append(t)
        return dist

    # -- Robot interface ----------------------------------------------------------------
    @property
    def state(self) -> int:
        return self.row * self.size + self.col

    def image_of(self, state: int) -> np.ndarray:
        """VIEW x VIEW x 3 uint8 top-down view centred on ``state``: each cell of the agent's
        room its room's colour with its own floor shade; other rooms (behind the walls) and
        outside the grid black; the agent white."""
        r0, c0 = divmod(state, self.size)
        img = np.zeros((VIEW, VIEW, 3), np.uint8)
        k = VIEW // 2
        rs, cs = max(0, r0 - k), max(0, c0 - k)
        re, ce = min(self.size, r0 + k + 1), min(self.size, c0 + k + 1)
        crop = self._floor[rs:re, cs:ce].copy()
        # walls hide the other rooms, except what a doorway beside the agent shows
        hidden = self._rooms[rs:re, cs:ce] != self._rooms[r0, c0]
        cone = self._through_door.get(state)
        if cone is not None:
            hidden &= ~cone[rs:re, cs:ce]
        crop[hidden] = 0
        img[rs - r0 + k:re - r0 + k, cs - c0 + k:ce - c0 + k] = crop
        img[k, k] = (255, 255, 255)
        return img

    def observe(self) -> Observation:
        k = self.cell_size
        pose = Pose(k * (self.col - self.spawn[1]), k * (self.row - self.spawn[0]), 0.0, 0.0)
        return Observation(self.image_of(self.state), pose, time.time(), self._last_collided)

    def act(self, action: int) -> StepResult:
        action = check_action(action, GRID_ACTIONS)
        self.row, self.col, self._last_collided = self.move(self.row, self.col, action)
        self.steps += 1
        return StepResult(self.observe(), action)

    def place(self, state: int) -> Observation:
        """Put the agent on ``state`` (evaluation only)."""
        if not 0 <= state < self.n_states:
            raise InvalidInput(f"state {state} outside 0..{self.n_states - 1}")
        self.row, self.col = divmod(int(state), self.size)
        self._last_collided = False
        return self.observe()

    def health(self) -> dict[str, object]:
        return {"ok": True, "steps": self.steps}

    def stop(self) -> None:
        """Nothing moves between actions in simulation."""

    def close(self) -> None:
        pass
