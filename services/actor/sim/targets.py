"""What a change of a house can name, listed for a user (``dgmem scene targets PRESET``).

The ids are those ``changes.py`` resolves: ``door:N`` (the layout's doors, then doorways the
changes opened), ``wall:A-B`` (a wall rooms A and B share, long enough for a doorway; its
offsets run along it from its midpoint), ``room:N``, ``furniture:N`` and ``model:NAME``. The
same preset and layout seed always give the same ids.
"""

from __future__ import annotations

from dgmem.services.actor.sim.changes import doors
from dgmem.services.actor.sim.furniture import CATALOG
from dgmem.services.actor.sim.layout import WALL_T, shared_wall
from dgmem.services.actor.sim.scene import Scene


def list_targets(scene: Scene) -> list[tuple[str, str]]:
    """(id, one-line description) of every target of ``scene``, in id order per kind."""
    if scene.layout is None:
        return []
    layout = scene.layout
    out: list[tuple[str, str]] = []
    for k, d in enumerate(doors(scene)):
        state = "closed" if k in scene.closed_doors else "open"
        made = ", opened by a change" if k >= len(layout.doors) else ""
        out.append((f"door:{k}", f"rooms {d.a}-{d.b} at ({d.x:.2f}, {d.y:.2f}), "
                                 f"{d.width:.2f} m wide, {state}{made}"))
    for a in range(len(layout.rooms)):
        for b in range(a + 1, len(layout.rooms)):
            sw = shared_wall(layout.rooms[a], layout.rooms[b])
            if sw is None:
                continue
            axis, fixed, lo, hi = sw
            where = f"x = {fixed:.2f}, y {lo:.2f}..{hi:.2f}" if axis == "y" else \
                f"y = {fixed:.2f}, x {lo:.2f}..{hi:.2f}"
            out.append((f"wall:{a}-{b}", f"{where} ({hi - lo:.2f} m; offsets within "
                                         f"±{(hi - lo) / 2 - WALL_T:.2f} less half a width)"))
    for r in layout.rooms:
        out.append((f"room:{r.id}", f"{r.kind} [{r.x0:.2f}, {r.x1:.2f}] x "
                                    f"[{r.y0:.2f}, {r.y1:.2f}]"))
    for k, pl in enumerate(scene.furniture):
        out.append((f"furniture:{k}", f"{pl.model.name} in room {pl.room} at "
                                      f"({pl.x:.2f}, {pl.y:.2f})"))
    for m in CATALOG:
        out.append((f"model:{m.name}", f"{m.sx:.2f} x {m.sy:.2f} x {m.sz:.2f} m"))
    return out
