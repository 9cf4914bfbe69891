"""Procedural house layouts: rooms on a jittered grid of slots, joined by doorways.

Pure Python and numpy, no pybullet, so the layout is testable and deterministic by itself:
the same (preset, seed) always gives the same rooms, doors and furniture plan.

The method: a grid of ``cols x rows`` slots gets random column widths and row heights; a
connected set of slots grows from a random start and becomes rooms (an optional corridor row
becomes one long narrow room); some neighbouring slots fuse into open-plan rooms; a random
spanning tree over the rooms that share a wall gets a door on each shared wall, so every room
is reachable, and a few extra doors add loops.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dgmem.services.actor.sim.presets import Preset

WALL_T = 0.1          # thickness of one room's wall skin; shared walls are two skins back to back
DOOR_MARGIN = 0.35    # minimum distance from a door jamb to a wall corner
CORRIDOR_W = 1.8      # corridor width in metres


@dataclass(frozen=True)
class Room:
    """An axis-aligned room, [x0, x1] x [y0, y1] in metres (walls lie inside this box)."""

    id: int
    x0: float
    y0: float
    x1: float
    y1: float
    kind: str = "room"          # "room" or "corridor"

    @property
    def center(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2)

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass(frozen=True)
class Door:
    """A doorway between two rooms: a gap of ``width`` centred at (x, y) in a wall.

    ``axis`` is the axis the wall runs along: "y" for a wall at constant x, "x" for one at
    constant y.
    """

    a: int
    b: int
    x: float
    y: float
    axis: str
    width: float


@dataclass(frozen=True)
class WallSegment:
    """One straight piece of one room's wall skin, as a box centre and half extents."""

    room: int
    cx: float
    cy: float
    hx: float
    hy: float


@dataclass
class HouseLayout:
    rooms: list[Room]
    doors: list[Door]
    spawn: tuple[float, float, float]            # x, y, yaw of the robot's start (room 0)
    seed: int
    walls: list[WallSegment] = field(default_factory=list)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (min(r.x0 for r in self.rooms), min(r.y0 for r in self.rooms),
                max(r.x1 for r in self.rooms), max(r.y1 for r in self.rooms))


def _grow_slots(rng: np.random.Generator, cols: int, rows: int, n: int,
                allowed: set[tuple[int, int]]) -> list[tuple[int, int]]:
    """A connected set of ``n`` allowed slots grown from a random start (frontier expansion)."""
    order = sorted(allowed)
    start = order[int(rng.integers(len(order)))]
    chosen = [start]
    taken = {start}
    while len(chosen) < min(n, len(allowed)):
        frontier = sorted({(c + dc, r + dr) for c, r in chosen
                           for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1))
                           if (c + dc, r + dr) in allowed and (c + dc, r + dr) not in taken})
        if not frontier:
            break
        nxt = frontier[int(rng.integers(len(frontier)))]
        chosen.append(nxt)
        taken.add(nxt)
    return chosen


def shared_wall(a: Room, b: Room, eps: float = 1e-6) -> tuple[str, float, float, float] | None:
    """(axis, fixed coordinate, lo, hi) of the wall ``a`` and ``b`` share, if long enough."""
    if abs(a.x1 - b.x0) < eps or abs(b.x1 - a.x0) < eps:
        x = a.x1 if abs(a.x1 - b.x0) < eps else a.x0
        lo, hi = max(a.y0, b.y0), min(a.y1, b.y1)
        if hi - lo > 1.0 + 2 * DOOR_MARGIN + 2 * WALL_T:
            return ("y", x, lo, hi)
    if abs(a.y1 - b.y0) < eps or abs(b.y1 - a.y0) < eps:
        y = a.y1 if abs(a.y1 - b.y0) < eps else a.y0
        lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
        if hi - lo > 1.0 + 2 * DOOR_MARGIN + 2 * WALL_T:
            return ("x", y, lo, hi)
    return None


def _make_door(rng: np.random.Generator, a: Room, b: Room) -> Door:
    axis, fixed, lo, hi = shared_wall(a, b)  # type: ignore[misc]
    width = float(rng.uniform(0.95, 1.2))
    width = min(width, hi - lo - 2 * DOOR_MARGIN - 2 * WALL_T)
    pos = float(rng.uniform(lo + WALL_T + DOOR_MARGIN + width / 2,
                            hi - WALL_T - DOOR_MARGIN - width / 2))
    if axis == "y":
        return Door(a.id, b.id, fixed, pos, "y", width)
    return Door(a.id, b.id, pos, fixed, "x", width)


def _walls(rooms: list[Room], doors: list[Door]) -> list[WallSegment]:
    """Each room's four wall skins, inset by half a thickness, cut open at its doors."""
    out: list[WallSegment] = []
    h = WALL_T / 2
    for r in rooms:
        # (axis, fixed coordinate of the skin centre line, side coordinate on the room box, lo, hi)
        sides = [("x", r.y0 + h, r.y0, r.x0, r.x1), ("x", r.y1 - h, r.y1, r.x0, r.x1),
                 ("y", r.x0 + h, r.x0, r.y0, r.y1), ("y", r.x1 - h, r.x1, r.y0, r.y1)]
        for axis, fixed, side, lo, hi in sides:
            gaps = []
            for d in doors:
                if r.id not in (d.a, d.b) or d.axis != axis:
                    continue
                on = (abs(d.y - side) < 1e-6) if axis == "x" else (abs(d.x - side) < 1e-6)
                if on:
                    c = d.x if axis == "x" else d.y
                    gaps.append((c - d.width / 2, c + d.width / 2))
            cur = lo
            for g0, g1 in sorted(gaps) + [(hi, hi)]:
                if g0 - cur > 1e-6:
                    mid, half = (cur + g0) / 2, (g0 - cur) / 2
                    if axis == "x":
                        out.append(WallSegment(r.id, mid, fixed, half, h))
                    else:
                        out.append(WallSegment(r.id, fixed, mid, h, half))
                cur = g1
    return out


def generate_layout(preset: Preset, seed: int | None = None) -> HouseLayout:
    """The deterministic layout of ``preset`` for ``seed`` (the preset's own seed if None)."""
    seed = preset.seed if seed is None or seed < 0 else int(seed)
    rng = np.random.default_rng(seed)
    widths = rng.uniform(preset.slot_min, preset.slot_max, size=preset.cols)
    heights = rng.uniform(preset.slot_min, preset.slot_max, size=preset.rows)
    if preset.corridor_row >= 0:
        heights[preset.corridor_row] = CORRIDOR_W
    xs = np.concatenate([[0.0], np.cumsum(widths)])
    ys = np.concatenate([[0.0], np.cumsum(heights)])
    xs, ys = np.round(xs, 3), np.round(ys, 3)

    allowed = {(c, r) for c in range(preset.cols) for r in range(preset.rows)
               if r != preset.corridor_row}
    if preset.corridor_row >= 0:
        # Every room must touch the corridor or a room that does; growing from slots adjacent
        # to the corridor keeps the choice connected through it.
        allowed_near = {(c, r) for c, r in allowed if abs(r - preset.corridor_row) == 1}
        slots = sorted(allowed_near)
        rng.shuffle(slots)
        slots = slots[:preset.rooms]
    else:
        slots = _grow_slots(rng, preset.cols, preset.rows, preset.rooms, allowed)

    # Fuse some neighbouring slot pairs into one open room (loft-style).
    groups: dict[tuple[int, int], int] = {s: i for i, s in enumerate(slots)}
    if preset.merge_prob > 0:
        pairs = sorted({tuple(sorted((s, (s[0] + dc, s[1] + dr))))
                        for s in slots for dc, dr in ((1, 0), (0, 1))
                        if (s[0] + dc, s[1] + dr) in groups})
        order = rng.permutation(len(pairs))
        merged: set[tuple[int, int]] = set()
        for k in order:
            s, t = pairs[k]
            if s in merged or t in merged or rng.random() >= preset.merge_prob:
                continue
            groups[t] = groups[s]
            merged.update((s, t))

    rooms: list[Room] = []
    by_group: dict[int, list[tuple[int, int]]] = {}
    for s in slots:
        by_group.setdefault(groups[s], []).append(s)
    for members in by_group.values():
        c0 = min(c for c, _ in members)
        c1 = max(c for c, _ in members) + 1
        r0 = min(r for _, r in members)
        r1 = max(r for _, r in members) + 1
        rooms.append(Room(len(rooms), float(xs[c0]), float(ys[r0]), float(xs[c1]), float(ys[r1])))
    if preset.corridor_row >= 0:
        used_cols = sorted({c for c, _ in slots})
        r = preset.corridor_row
        rooms.append(Room(len(rooms), float(xs[used_cols[0]]), float(ys[r]),
                          float(xs[used_cols[-1] + 1]), float(ys[r + 1]), kind="corridor"))

    # Doors: a random spanning tree over shared walls (connectivity), then loops.
    pairs_ab = [(a, b) for a in range(len(rooms)) for b in range(a + 1, len(rooms))
                if shared_wall(rooms[a], rooms[b]) is not None]
    parent = list(range(len(rooms)))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    doors: list[Door] = []
    corridor_pairs = [p for p in pairs_ab if "corridor" in (rooms[p[0]].kind, rooms[p[1]].kind)]
    rest = [p for p in pairs_ab if p not in corridor_pairs]
    perm = rng.permutation(len(rest))
    for a, b in corridor_pairs + [rest[k] for k in perm]:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            doors.append(_make_door(rng, rooms[a], rooms[b]))
        elif rng.random() < preset.loop_prob:
            doors.append(_make_door(rng, rooms[a], rooms[b]))
    if len({find(i) for i in range(len(rooms))}) != 1:  # pragma: no cover - guarded by tests
        raise AssertionError(f"layout {preset.name}/{seed} is not connected")

    start = rooms[0]
    spawn = (start.center[0], start.center[1], float(rng.uniform(-np.pi, np.pi)))
    layout = HouseLayout(rooms, doors, spawn, seed)
    layout.walls = _walls(rooms, doors)
    return layout
