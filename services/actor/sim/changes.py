"""Changing a built house: a door closes or opens, furniture moves or arrives, a box blocks a way.

A home is not static, and the paper's memory is meant to follow it (DGMem §III-B, Edge
Iteration: edges keep their best trajectory, weak ones are pruned). A change, declared as a
``[[sim.changes]]`` table (:class:`~dgmem.common.config.SimChange`; the kinds are in
``common/house_changes.py``), is applied here to the pybullet world: bodies are added,
moved or removed. Everything derived from the geometry follows because it is derived again:
the ground truth's occupancy and reachable grids are ray-cast from the world
(``groundtruth.GroundTruth(scene, ...)`` after the change), and the expert plans on those.

Targets are named from the house itself, so a user can read them off ``dgmem scene targets``:
``door:N`` (the layout's doors, then the doorways changes opened, in the order they opened),
``wall:A-B`` (the wall rooms A and B share), ``furniture:N`` (the furniture plan, then pieces
changes added), ``room:N`` and ``model:NAME`` (the furniture catalogue).

A change is refused, and the world left as it was, when its target does not exist, when it
would put an object on the robot (:class:`RobotInTheWay`: at run time the caller tries again
at its next step, the robot will have moved), or when it would trap the robot: after it, the
navigable floor the robot can reach must be at least ``sim.trap_area_m2`` (a pocket is a
trap; every preset room is larger). A change that cuts the house in two is allowed.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from dgmem.common.config import SimChange, SimConfig
from dgmem.common.errors import InvalidInput
from dgmem.services.actor.sim.furniture import CATALOG, Placement
from dgmem.services.actor.sim.groundtruth import OBSTACLE, GroundTruth
from dgmem.services.actor.sim.layout import WALL_T, Door, Room, WallSegment, shared_wall
from dgmem.services.actor.sim.scene import (
    WALL_HEIGHT,
    Scene,
    box_body,
    lintel_body,
    place_model,
    pose_body,
    wall_body,
)

PANEL_RGBA = (0.55, 0.38, 0.22, 1.0)      # a closed door reads as a wooden door
BLOCK_RGBA = (0.85, 0.55, 0.2, 1.0)       # an obstacle box: a crate
PANEL_TOP = WALL_HEIGHT - 0.4             # under the lintel (which is visual only)


class RobotInTheWay(InvalidInput):
    """The change would put an object where the robot stands; nothing was changed. At run
    time this passes: the schedule tries again at the robot's next step."""


class Occupant(Protocol):
    """The robot a change must not land on or trap (``SimRobot``)."""

    x: float
    y: float
    cfg: SimConfig

    def collides(self, x: float, y: float) -> bool: ...


@dataclass
class _Edit:
    """What one change does to the world, prepared before anything is touched."""

    create: list[Callable[[], int]] = field(default_factory=list)   # new solid bodies
    remove: list[int] = field(default_factory=list)                 # bodies that go
    move: Callable[[], None] | None = None                          # a body posed anew ...
    unmove: Callable[[], None] | None = None                        # ... and back
    visual: list[Callable[[], int]] = field(default_factory=list)   # lintels
    can_trap: bool = True
    commit: Callable[[list[int]], None] = lambda bodies: None       # bookkeeping


def doors(scene: Scene) -> list[Door]:
    """Every doorway ``door:N`` names: the layout's, then those the changes opened."""
    assert scene.layout is not None
    return list(scene.layout.doors) + list(scene.new_doors)


def room_at(scene: Scene, x: float, y: float) -> Room | None:
    """The room whose box holds (x, y), if any."""
    assert scene.layout is not None
    for r in scene.layout.rooms:
        if r.x0 < x < r.x1 and r.y0 < y < r.y1:
            return r
    return None


def _index(target: str, count: int, what: str, name: str) -> int:
    k = int(target.split(":", 1)[1])
    if k >= count:
        known = f"{what}:0..{what}:{count - 1}" if count else f"no {what}"
        raise InvalidInput(f"{name}: unknown target {target!r} (the house has {known}; "
                           f"`dgmem scene targets` lists them)")
    return k


def _close_door(scene: Scene, ch: SimChange, name: str) -> _Edit:
    all_doors = doors(scene)
    k = _index(ch.target, len(all_doors), "door", name)
    if k in scene.closed_doors:
        raise InvalidInput(f"{name}: {ch.target} is closed already")
    d = all_doors[k]
    # through both skins of the shared wall, the full gap between the jambs
    hx, hy = (WALL_T, d.width / 2) if d.axis == "y" else (d.width / 2, WALL_T)

    def commit(bodies: list[int]) -> None:
        scene.closed_doors[k] = bodies[0]
    return _Edit(create=[lambda: box_body(scene.client, d.x, d.y, hx, hy, PANEL_TOP,
                                          PANEL_RGBA)], commit=commit)


def _reopen_door(scene: Scene, ch: SimChange, name: str) -> _Edit:
    k = _index(ch.target, len(doors(scene)), "door", name)
    if k not in scene.closed_doors:
        raise InvalidInput(f"{name}: {ch.target} is open (only a door a change closed opens)")

    def commit(bodies: list[int]) -> None:
        del scene.closed_doors[k]
    return _Edit(remove=[scene.closed_doors[k]], can_trap=False, commit=commit)


def _split(w: WallSegment, axis: str, a: float, b: float) -> list[WallSegment]:
    """The parts of skin ``w`` (running along ``axis``) outside [a, b]."""
    c, half = (w.cx, w.hx) if axis == "x" else (w.cy, w.hy)
    out = []
    for lo, hi in ((c - half, a), (b, c + half)):
        if hi - lo > 1e-6:
            mid, h = (lo + hi) / 2, (hi - lo) / 2
            out.append(replace(w, cx=mid, hx=h) if axis == "x" else replace(w, cy=mid, hy=h))
    return out


def _new_doorway(scene: Scene, ch: SimChange, name: str) -> _Edit:
    assert scene.layout is not None and ch.width is not None and ch.offset is not None
    rooms = scene.layout.rooms
    ids = sorted(int(v) for v in ch.target.split(":", 1)[1].split("-"))
    if any(i >= len(rooms) for i in ids) or ids[0] == ids[1]:
        raise InvalidInput(f"{name}: unknown target {ch.target!r} (the house has rooms "
                           f"0..{len(rooms) - 1}; `dgmem scene targets` lists its walls)")
    ra, rb = rooms[ids[0]], rooms[ids[1]]
    shared = shared_wall(ra, rb)
    if shared is None:
        raise InvalidInput(f"{name}: unknown target {ch.target!r}: rooms {ra.id} and {rb.id} "
                           f"share no wall long enough for a doorway")
    axis, fixed, lo, hi = shared
    c = (lo + hi) / 2 + ch.offset
    a, b = c - ch.width / 2, c + ch.width / 2
    if a < lo + WALL_T or b > hi - WALL_T:
        raise InvalidInput(f"{name}: a {ch.width:g} m doorway at offset {ch.offset:g} runs past "
                           f"the shared wall ({hi - lo:.2f} m long, offsets within "
                           f"±{(hi - lo) / 2 - WALL_T - ch.width / 2:.2f})")
    pieces = []
    for room in (ra, rb):
        found = None
        for w, body in scene.wall_pieces:
            cross, along, half = (w.cy, w.cx, w.hx) if axis == "x" else (w.cx, w.cy, w.hy)
            if w.room == room.id and abs(cross - fixed) <= WALL_T and \
                    along - half <= a + 1e-9 and b - 1e-9 <= along + half:
                found = (w, body)
        if found is None:
            raise InvalidInput(f"{name}: the doorway at offset {ch.offset:g} overlaps a doorway "
                               f"of the wall {ch.target}")
        pieces.append(found)
    x, y = (c, fixed) if axis == "x" else (fixed, c)
    door = Door(ra.id, rb.id, x, y, axis, float(ch.width))
    rest = [(w.room, part) for w, _ in pieces for part in _split(w, axis, a, b)]

    def commit(bodies: list[int]) -> None:
        gone = {body for _, body in pieces}
        scene.wall_pieces[:] = [(w, body) for w, body in scene.wall_pieces if body not in gone]
        scene.wall_pieces.extend((part, body) for (_, part), body in zip(rest, bodies))
        scene.new_doors.append(door)
    return _Edit(create=[functools.partial(wall_body, scene.client, part,
                                           scene.wall_textures[room]) for room, part in rest],
                 remove=[body for _, body in pieces],
                 visual=[lambda: lintel_body(scene.client, door)], can_trap=False,
                 commit=commit)


def _in_a_room(scene: Scene, ch: SimChange, name: str) -> Room:
    assert ch.x is not None and ch.y is not None
    room = room_at(scene, ch.x, ch.y)
    if room is None:
        raise InvalidInput(f"{name}: ({ch.x:g}, {ch.y:g}) lies in no room of the house")
    return room


def _move_furniture(scene: Scene, ch: SimChange, name: str) -> _Edit:
    k = _index(ch.target, len(scene.furniture), "furniture", name)
    room = _in_a_room(scene, ch, name)
    old = scene.furniture[k]
    new = replace(old, room=room.id, x=float(ch.x or 0.0), y=float(ch.y or 0.0),
                  yaw=math.radians(ch.yaw_deg or 0.0))
    body = scene.furniture_bodies[k]

    def commit(bodies: list[int]) -> None:
        scene.furniture[k] = new
    return _Edit(move=lambda: pose_body(scene.client, body, new.x, new.y, new.yaw),
                 unmove=lambda: pose_body(scene.client, body, old.x, old.y, old.yaw),
                 commit=commit)


def _add_furniture(scene: Scene, ch: SimChange, name: str) -> _Edit:
    model_name = ch.target.split(":", 1)[1]
    models = {m.name: m for m in CATALOG}
    if model_name not in models:
        raise InvalidInput(f"{name}: unknown target {ch.target!r} (models: "
                           f"{', '.join('model:' + m for m in models)})")
    room = _in_a_room(scene, ch, name)
    m = models[model_name]
    pl = Placement(m, room.id, float(ch.x or 0.0), float(ch.y or 0.0),
                   math.radians(ch.yaw_deg or 0.0), m.sx / 2, m.sy / 2)

    def commit(bodies: list[int]) -> None:
        scene.furniture.append(pl)
        scene.furniture_bodies.append(bodies[0])
    return _Edit(create=[lambda: place_model(scene.client, pl)], commit=commit)


def _block(scene: Scene, ch: SimChange, name: str) -> _Edit:
    assert scene.layout is not None and ch.size is not None
    k = _index(ch.target, len(scene.layout.rooms), "room", name)
    room = scene.layout.rooms[k]
    x, y = float(ch.x or 0.0), float(ch.y or 0.0)
    if not (room.x0 < x < room.x1 and room.y0 < y < room.y1):
        raise InvalidInput(f"{name}: ({x:g}, {y:g}) is not inside room {k} "
                           f"([{room.x0:.2f}, {room.x1:.2f}] x [{room.y0:.2f}, {room.y1:.2f}])")
    sx, sy, sz = ch.size
    return _Edit(create=[lambda: box_body(scene.client, x, y, sx / 2, sy / 2, sz, BLOCK_RGBA)])


def _prepare(scene: Scene, ch: SimChange, name: str) -> _Edit:
    if ch.kind == "close_door":
        return _close_door(scene, ch, name)
    if ch.kind == "open_door":
        return _reopen_door(scene, ch, name) if ch.target.startswith("door:") \
            else _new_doorway(scene, ch, name)
    if ch.kind == "move_furniture":
        return _move_furniture(scene, ch, name)
    if ch.kind == "add_furniture":
        return _add_furniture(scene, ch, name)
    if ch.kind == "block":
        return _block(scene, ch, name)
    raise InvalidInput(f"{name}: unknown kind {ch.kind!r}")   # the config loader refuses it


def trapped(scene: Scene, cfg: SimConfig, x: float, y: float) -> bool:
    """True when the robot at (x, y) could reach less than ``cfg.trap_area_m2`` of navigable
    floor (ground truth, ray-cast now): a pocket, not a part of the house."""
    try:
        gt = GroundTruth(scene, cfg.occupancy_res, cfg.robot_radius, cfg.robot_height,
                         spawn_xy=(x, y))
    except ValueError:               # no navigable floor near the robot at all
        return True
    return float(gt.reachable.sum()) * gt.res ** 2 < cfg.trap_area_m2


def apply_change(scene: Scene, ch: SimChange, occupant: Occupant | None = None,
                 name: str = "change") -> None:
    """Change ``scene``'s world as ``ch`` says, or raise (one line, naming ``name``) and
    leave it as it was. ``occupant``: the robot that must not be hit or trapped."""
    if scene.layout is None:
        raise InvalidInput(f"{name}: changes need a preset house, not a scene file")
    edit = _prepare(scene, ch, name)
    c = scene.client
    new = [make() for make in edit.create]
    if edit.move is not None:
        edit.move()

    def undo() -> None:
        for b in new:
            c.removeBody(b)
        if edit.unmove is not None:
            edit.unmove()
    if occupant is not None and occupant.collides(occupant.x, occupant.y):
        undo()
        raise RobotInTheWay(f"{name} ({ch.kind} {ch.target}) would put an object on the robot "
                            f"at ({occupant.x:.2f}, {occupant.y:.2f})")
    if occupant is not None and edit.can_trap and \
            trapped(scene, occupant.cfg, occupant.x, occupant.y):
        undo()
        raise InvalidInput(f"{name} ({ch.kind} {ch.target}) would trap the robot at "
                           f"({occupant.x:.2f}, {occupant.y:.2f}): less than "
                           f"sim.trap_area_m2 = {occupant.cfg.trap_area_m2:g} m2 of floor left "
                           f"within its reach")
    for b in edit.remove:
        c.removeBody(b)
    gone = set(edit.remove)
    scene.obstacle_bodies[:] = [b for b in scene.obstacle_bodies if b not in gone] + new
    scene.floor_bodies.extend(make() for make in edit.visual)
    edit.commit(new)
    scene.applied_changes.append(ch)


def application_order(changes: Sequence[SimChange]) -> list[int]:
    """Indices of ``changes`` in the order they apply: by ``at_step``, ties as listed (a
    later change may name what an earlier one made: ``door:N`` of a new doorway)."""
    return sorted(range(len(changes)), key=lambda i: (changes[i].at_step, i))


class ChangeSchedule:
    """Which of a run's changes are due at a global env step, each applied once.

    "At step N" is the run's global env-step count (all actors together: the learner's and
    memory's count). The actor calls :meth:`step` with that count before each env step;
    every due change is applied once, in :func:`application_order`; one whose robot stands
    in the way (:class:`RobotInTheWay`) waits for the next step, and so do those after it,
    so the order holds. ``applied``: the indices a previous life of the actor applied (kept
    by the caller across a restart); :meth:`restore` replays them on a freshly built house.
    """

    def __init__(self, changes: Sequence[SimChange], applied: Iterable[int] = ()) -> None:
        self.changes = list(changes)
        self.order = application_order(self.changes)
        self.applied: set[int] = set()
        self._restore = [i for i in self.order if i in set(applied)]
        bad = set(applied) - set(range(len(self.changes)))
        if bad:
            raise InvalidInput(f"applied change indices {sorted(bad)} are not in the schedule "
                               f"of {len(self.changes)}")

    def restore(self, robot: ChangeTarget) -> list[int]:
        """Re-apply the changes a previous life applied (a restart builds the original
        house); returns their indices."""
        for i in self._restore:
            robot.apply_change(self.changes[i], name=f"sim.changes[{i}]")
            self.applied.add(i)
        done, self._restore = self._restore, []
        return done

    def due(self, env_step: int) -> list[int]:
        """Indices not yet applied whose ``at_step`` has come, in application order."""
        return [i for i in self.order
                if i not in self.applied and self.changes[i].at_step <= env_step]

    def step(self, robot: ChangeTarget, env_step: int) -> list[int]:
        """Apply what is due at ``env_step``; the indices applied now (for the summary, the
        recording, the live view)."""
        self.restore(robot)
        done = []
        for i in self.due(env_step):
            try:
                robot.apply_change(self.changes[i], name=f"sim.changes[{i}]")
            except RobotInTheWay:
                break
            self.applied.add(i)
            done.append(i)
        return done


class ChangeTarget(Protocol):
    """What the schedule drives: ``SimRobot.apply_change``."""

    def apply_change(self, change: SimChange, name: str = "change") -> None: ...


def check_changes(robot: ChangeTarget, changes: Sequence[SimChange]) -> None:
    """Apply every change of ``changes`` in order to ``robot``'s house, the robot at its
    start: what the config's load checks (an unknown target, an object on the robot, a
    trapped robot), one :class:`InvalidInput` line on the first problem."""
    for i in application_order(changes):
        try:
            robot.apply_change(changes[i], name=f"sim.changes[{i}]")
        except RobotInTheWay as exc:
            raise InvalidInput(f"{exc} (its start pose)") from None


def new_openings(scene: Scene) -> list[Door]:
    """The doorways changes opened that are open now (a reopened door of the layout is not
    new: the house had it)."""
    base = len(scene.layout.doors) if scene.layout is not None else 0
    return [d for k, d in enumerate(scene.new_doors) if base + k not in scene.closed_doors]


def walled_up(gt: GroundTruth, scene: Scene, cfg: SimConfig,
              openings: Sequence[Door]) -> GroundTruth:
    """``gt`` with ``openings`` walled up again (their gaps marked obstacle), from the same
    spawn: the house as it would be without them, to tell which paths need them."""
    classes = gt.classes.copy()
    s = gt.spec
    jj, ii = np.meshgrid(np.arange(s.cols), np.arange(s.rows))
    xs, ys = s.x0 + (jj + 0.5) * s.res, s.y0 + (ii + 0.5) * s.res
    for d in openings:
        across, along = WALL_T + s.res / 2, d.width / 2 + s.res / 2
        hx, hy = (across, along) if d.axis == "y" else (along, across)
        classes[(np.abs(xs - d.x) <= hx) & (np.abs(ys - d.y) <= hy)] = OBSTACLE
    spawn = scene.spawn[:2] if scene.spawn is not None else None
    return GroundTruth(None, gt.res, cfg.robot_radius, cfg.robot_height, classes=classes,
                       spec=s, spawn_xy=spawn)
