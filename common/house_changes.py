"""The kinds of change a simulated house may undergo while a run goes on, and what each needs.

A home is not static: doors close and open, furniture moves, a box ends up in a corridor. The
paper's memory is *dynamic* (DGMem §III-B, Edge Iteration: edges keep their best trajectory and
weak ones are pruned), and a house that changes is what puts that to the test. A change is
declared in the config as one ``[[sim.changes]]`` table (:class:`dgmem.common.config.SimChange`)
and applied by the simulator (``services/actor/sim/changes.py``).

This table lives in ``common`` because the config loader checks every declared change against
it (kind, target form, the parameters that kind needs) before anything is built; whether the
target exists in the house is checked later, against the built house, at load.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

OPTIONAL_PARAMS = ("x", "y", "yaw_deg", "width", "offset", "size")
"""The kind-specific fields of a ``[[sim.changes]]`` table; each kind needs some, allows no
others."""


@dataclass(frozen=True)
class ChangeForm:
    """One accepted (kind, target form): the target's pattern and the parameters it needs."""

    kind: str
    target: str            # a regular expression the whole target must match
    example: str           # a target of this form, for messages
    params: tuple[str, ...]
    doc: str


FORMS: tuple[ChangeForm, ...] = (
    ChangeForm("close_door", r"door:\d+", "door:2", (),
               "a panel fills the doorway's gap, through both wall skins"),
    ChangeForm("open_door", r"door:\d+", "door:2", (),
               "the panel an earlier close_door put in the doorway goes again"),
    ChangeForm("open_door", r"wall:\d+-\d+", "wall:1-3", ("width", "offset"),
               "a new doorway, width metres wide, cut through the wall rooms A and B share, "
               "centred offset metres from the shared wall's midpoint along it"),
    ChangeForm("move_furniture", r"furniture:\d+", "furniture:4", ("x", "y", "yaw_deg"),
               "the piece stands at (x, y) facing yaw_deg instead"),
    ChangeForm("add_furniture", r"model:[a-z_]+", "model:sofa", ("x", "y", "yaw_deg"),
               "a new piece of the furniture catalogue at (x, y), facing yaw_deg; it gets the "
               "next furniture id"),
    ChangeForm("block", r"room:\d+", "room:5", ("x", "y", "size"),
               "an obstacle box of size [sx, sy, sz] metres centred at (x, y) inside the room "
               "(a corridor is a room too)"),
)

KINDS: tuple[str, ...] = tuple(dict.fromkeys(f.kind for f in FORMS))


def form_of(kind: str, target: str) -> ChangeForm | None:
    """The form ``(kind, target)`` has, or None when the kind takes no target like it."""
    for f in FORMS:
        if f.kind == kind and re.fullmatch(f.target, target):
            return f
    return None


def check_change(where: str, kind: str, target: str, given: dict[str, object]) -> list[str]:
    """Every problem of one declared change: an unknown kind, a target of the wrong form, a
    parameter its form needs and lacks or does not use. ``given``: its kind-specific
    parameters that are set (not None)."""
    if kind not in KINDS:
        return [f"{where}.kind: unknown kind {kind!r} (known: {', '.join(KINDS)})"]
    form = form_of(kind, target)
    if form is None:
        examples = " or ".join(repr(f.example) for f in FORMS if f.kind == kind)
        return [f"{where}.target: {kind} takes a target like {examples}, got {target!r}"]
    errs = []
    missing = [p for p in form.params if p not in given]
    if missing:
        errs.append(f"{where}: {kind} {target} needs {', '.join(missing)}")
    unused = [p for p in given if p not in form.params]
    if unused:
        errs.append(f"{where}: {kind} {target} does not use {', '.join(unused)}")
    return errs
