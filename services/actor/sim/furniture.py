"""The furniture plan of a house: which objects go where, decided before anything loads.

Objects come from ``pybullet_data`` (tables, a teddy, a red ball, toys, a duck, a mug, a tray)
plus a few plain box pieces (bed, sofa, cabinet, bookcase, shelf) that pybullet_data lacks.
pybullet_data's kiva shelf and soccer ball are left out on purpose: their meshes cost the CPU
TinyRenderer about 1.5 ms a frame each, wherever they stand (it does no culling), which alone
would halve a large house's frame rate. Placement keeps
every doorway passable: nothing goes within a keep-out zone in front of either side of a door,
nothing within ``2 * robot radius`` plus a margin of another object, and each room keeps a free
disc at its centre (the spawn point of room 0, and a guaranteed waypoint in every room).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgmem.services.actor.sim.layout import WALL_T, HouseLayout, Room

PASSAGE = 0.5           # free gap kept between footprints (robot diameter 0.36 + slack)
DOOR_KEEPOUT_ALONG = 0.55
DOOR_KEEPOUT_DEPTH = 1.2
CENTER_KEEPOUT = 0.45
RENDER_BUDGET_MS = 1.5  # per house: the detailed meshes may add at most this to every frame


@dataclass(frozen=True)
class Model:
    """A placeable object: a pybullet_data file (or a box) and its nominal footprint/height."""

    name: str
    source: str            # pybullet_data-relative URDF/SDF path, or "box"
    sx: float              # footprint along the model's own x, metres (after scaling)
    sy: float
    sz: float
    scale: float = 1.0
    against_wall: bool = True
    rgba: tuple[float, float, float, float] = (0.6, 0.5, 0.4, 1.0)
    render_ms: float = 0.0  # measured TinyRenderer cost per frame, whatever the camera sees


CATALOG: tuple[Model, ...] = (
    Model("table", "table/table.urdf", 1.5, 1.0, 0.63),
    Model("side_table", "table_square/table_square.urdf", 0.6, 0.6, 0.64, against_wall=False),
    Model("teddy", "teddy_large.urdf", 0.7, 0.85, 0.57, scale=0.3,
          against_wall=False, render_ms=0.4),
    Model("mug", "objects/mug.urdf", 0.4, 0.4, 0.45, scale=4.5,
          against_wall=False, render_ms=0.18),
    Model("duck", "duck_vhacd.urdf", 0.45, 0.45, 0.33, scale=5.0,
          against_wall=False, render_ms=0.7),
    Model("tray", "tray/traybox.urdf", 0.6, 0.6, 0.13, against_wall=False),
    Model("big_sphere", "sphere2red.urdf", 0.45, 0.45, 0.45, scale=0.45,
          against_wall=False, render_ms=0.34),
    Model("toy", "random_urdfs/{idx:03d}/{idx:03d}.urdf", 0.5, 0.6, 0.2, scale=5.0,
          against_wall=False, render_ms=0.05),
    Model("bed", "box", 2.0, 1.4, 0.5, rgba=(0.75, 0.75, 0.85, 1.0)),
    Model("sofa", "box", 1.8, 0.8, 0.8, rgba=(0.35, 0.45, 0.6, 1.0)),
    Model("cabinet", "box", 0.6, 0.5, 1.2, rgba=(0.55, 0.35, 0.2, 1.0)),
    Model("bookcase", "box", 1.0, 0.35, 1.8, rgba=(0.45, 0.3, 0.2, 1.0)),
    Model("shelf", "box", 0.55, 0.55, 1.4, rgba=(0.3, 0.3, 0.35, 1.0)),
)


@dataclass(frozen=True)
class Placement:
    """One object to load: model, centre of its footprint, yaw, and the footprint as placed."""

    model: Model
    room: int
    x: float
    y: float
    yaw: float
    half_x: float          # world-aligned half extents of the planned footprint
    half_y: float
    variant: int = 0       # which random_urdfs entry, for "toy"


def _door_keepouts(layout: HouseLayout) -> list[tuple[float, float, float, float]]:
    """World rectangles (x0, y0, x1, y1) in front of every doorway, on both sides."""
    boxes = []
    for d in layout.doors:
        a = d.width / 2 + DOOR_KEEPOUT_ALONG
        if d.axis == "y":   # wall at constant x
            boxes.append((d.x - DOOR_KEEPOUT_DEPTH, d.y - a, d.x + DOOR_KEEPOUT_DEPTH, d.y + a))
        else:
            boxes.append((d.x - a, d.y - DOOR_KEEPOUT_DEPTH, d.x + a, d.y + DOOR_KEEPOUT_DEPTH))
    return boxes


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _fits(room: Room, box: tuple[float, float, float, float]) -> bool:
    """Inside the room's inner wall faces, leaving a passage to the opposite wall."""
    ix0, iy0 = room.x0 + WALL_T + 0.02, room.y0 + WALL_T + 0.02
    ix1, iy1 = room.x1 - WALL_T - 0.02, room.y1 - WALL_T - 0.02
    if box[0] < ix0 or box[1] < iy0 or box[2] > ix1 or box[3] > iy1:
        return False
    # never shrink the room's free width below a passage in either direction
    return (ix1 - ix0) - (box[2] - box[0]) >= PASSAGE + 0.3 and \
        (iy1 - iy0) - (box[3] - box[1]) >= PASSAGE + 0.3


def plan_furniture(layout: HouseLayout, objects_per_m2: float, seed: int) -> list[Placement]:
    """A deterministic furniture plan for ``layout``."""
    rng = np.random.default_rng(seed + 7919)
    keepouts = _door_keepouts(layout)
    placed: list[tuple[float, float, float, float]] = []
    plan: list[Placement] = []
    budget = RENDER_BUDGET_MS
    for room in layout.rooms:
        if room.kind == "corridor":
            n = int(rng.integers(0, 2))
        else:
            n = max(1, int(round(objects_per_m2 * room.area + rng.uniform(-0.5, 0.5))))
        cx, cy = room.center
        ko = CENTER_KEEPOUT
        centre = (cx - ko, cy - ko, cx + ko, cy + ko)
        for _ in range(n):
            for _try in range(40):
                model = CATALOG[int(rng.integers(len(CATALOG)))]
                if model.render_ms > budget:
                    continue
                quarter = int(rng.integers(4))
                yaw = quarter * np.pi / 2
                hx, hy = (model.sx / 2, model.sy / 2) if quarter % 2 == 0 else \
                    (model.sy / 2, model.sx / 2)
                if model.against_wall:
                    side = int(rng.integers(4))
                    inset = WALL_T + 0.03
                    if side == 0:
                        x, y = rng.uniform(room.x0, room.x1), room.y0 + inset + hy
                    elif side == 1:
                        x, y = rng.uniform(room.x0, room.x1), room.y1 - inset - hy
                    elif side == 2:
                        x, y = room.x0 + inset + hx, rng.uniform(room.y0, room.y1)
                    else:
                        x, y = room.x1 - inset - hx, rng.uniform(room.y0, room.y1)
                else:
                    x = rng.uniform(room.x0 + 0.5, room.x1 - 0.5)
                    y = rng.uniform(room.y0 + 0.5, room.y1 - 0.5)
                    yaw = float(rng.uniform(-np.pi, np.pi)) if model.source != "box" else yaw
                    # a free-standing object may be rotated: plan with its bounding disc
                    r = float(np.hypot(model.sx, model.sy)) / 2
                    hx = hy = r
                box = (x - hx, y - hy, x + hx, y + hy)
                grown = (box[0] - PASSAGE, box[1] - PASSAGE, box[2] + PASSAGE, box[3] + PASSAGE)
                if not _fits(room, box) or _overlap(box, centre):
                    continue
                if any(_overlap(box, k) for k in keepouts):
                    continue
                if any(_overlap(grown, q) for q in placed):
                    continue
                placed.append(box)
                budget -= model.render_ms
                plan.append(Placement(model, room.id, float(x), float(y), float(yaw),
                                      float(hx), float(hy), int(rng.integers(0, 30))))
                break
    return plan
