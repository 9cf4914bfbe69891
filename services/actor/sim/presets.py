"""The eight named house presets: size, layout style and appearance, each with its own seed."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from dgmem.common.config import Config, with_overrides
from dgmem.common.errors import SceneError

C = TypeVar("C", bound=Config)


@dataclass(frozen=True)
class Preset:
    """Parameters of the procedural house generator (``layout.generate_layout``)."""

    name: str
    summary: str
    seed: int
    cols: int                 # slots along x
    rows: int                 # slots along y
    rooms: int                # how many slots become rooms (corridor excluded)
    slot_min: float           # slot side range in metres
    slot_max: float
    corridor_row: int = -1    # a row of narrow corridor joining the rooms on either side; -1 none
    merge_prob: float = 0.0   # chance that two neighbouring slots fuse into one open room
    loop_prob: float = 0.15   # chance of an extra door between already-connected rooms
    objects_per_m2: float = 0.15
    palette: str = "warm"     # texture colour family, see textures.PALETTES


PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("studio", "two-room flat: living room and bedroom", 11, 2, 1, 2, 3.5, 4.5,
           palette="warm"),
    Preset("apartment", "four rooms around a small hall", 23, 3, 2, 4, 3.0, 4.2,
           palette="cool"),
    Preset("bungalow", "five rooms on one floor, one loop", 37, 3, 2, 5, 3.0, 4.5,
           loop_prob=0.3, palette="earth"),
    Preset("loft", "open plan: few large merged rooms", 41, 3, 2, 6, 3.5, 5.0,
           merge_prob=0.6, loop_prob=0.4, objects_per_m2=0.1, palette="mono"),
    Preset("townhouse", "six rooms stacked in a narrow plot", 53, 2, 3, 6, 2.8, 4.0,
           palette="pastel"),
    Preset("cottage", "seven irregular small rooms", 67, 3, 3, 7, 2.6, 3.6,
           loop_prob=0.25, objects_per_m2=0.18, palette="earth"),
    Preset("villa", "eight rooms off a central corridor", 79, 4, 3, 8, 3.2, 4.8,
           corridor_row=1, loop_prob=0.1, palette="vivid"),
    Preset("manor", "twelve rooms off a long corridor", 97, 6, 3, 12, 3.0, 4.6,
           corridor_row=1, loop_prob=0.1, palette="mixed"),
)}


def get_preset(name: str) -> Preset:
    """The preset called ``name``; a :class:`SceneError` naming the known ones otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise SceneError(
            f"unknown preset {name!r} (known: {', '.join(PRESETS)})") from None


def scene_config(cfg: C, scene: str | None, seed: int | None) -> C:
    """Interpret a PRESET-or-FILE argument (and a layout seed) as ``sim`` overrides (the CLI and
    the Gymnasium env share it)."""
    sim: dict[str, object] = {}
    if scene:
        if scene.lower().endswith((".urdf", ".obj", ".sdf")) or Path(scene).exists():
            sim["scene_file"] = scene
        else:
            get_preset(scene)  # one-line error for an unknown name
            sim["preset"] = scene
            sim["scene_file"] = ""
    if seed is not None:
        sim["seed"] = seed
    return with_overrides(cfg, sim=sim) if sim else cfg
