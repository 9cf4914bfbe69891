"""Build a pybullet world: a procedural house from a preset, or a user's URDF/OBJ/SDF file.

pybullet runs in DIRECT mode (no window). Nothing is ever stepped: the world is static and the
robot moves kinematically (see ``robot.py``), which keeps a step cheap beside the renderer.
"""

from __future__ import annotations

import functools
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from dgmem.common.config import SimChange
from dgmem.common.errors import SceneError
from dgmem.services.actor.sim.furniture import Placement, plan_furniture
from dgmem.services.actor.sim.layout import (
    WALL_T,
    Door,
    HouseLayout,
    WallSegment,
    generate_layout,
)
from dgmem.services.actor.sim.pb import p, pybullet_data, quiet_native_output
from dgmem.services.actor.sim.presets import get_preset
from dgmem.services.actor.sim.textures import SIZE, room_textures

log = logging.getLogger(__name__)


class Client:
    """A pybullet connection whose methods carry its ``physicsClientId`` automatically.

    (``pybullet_utils.bullet_client`` does the same but prints to stdout on connect.)
    """

    def __init__(self) -> None:
        self.id = p.connect(p.DIRECT)

    def __getattr__(self, name: str):
        attr = getattr(p, name)
        if callable(attr):
            return functools.partial(attr, physicsClientId=self.id)
        return attr

    def disconnect(self) -> None:
        p.disconnect(physicsClientId=self.id)

WALL_HEIGHT = 2.5
FLOOR_T = 0.1


@dataclass
class Scene:
    """A loaded world. ``client`` is the pybullet client every query must use."""

    client: Client
    name: str
    bounds: tuple[float, float, float, float]      # x0, y0, x1, y1 of the area to map
    spawn: tuple[float, float, float] | None       # x, y, yaw; None: pick a navigable one
    layout: HouseLayout | None = None
    furniture: list[Placement] = field(default_factory=list)
    obstacle_bodies: list[int] = field(default_factory=list)   # walls, furniture, user scene
    floor_bodies: list[int] = field(default_factory=list)
    agent_bodies: list[int] = field(default_factory=list)      # robots; not part of the map
    height_limit: float = WALL_HEIGHT + 1.0        # ground-truth rays start here, going down
    renderer: int = p.ER_TINY_RENDERER
    # What a change of the house (changes.py) needs to find and redo bodies: the wall skins
    # standing now, each with its body; each room's wall texture; the body of each furniture
    # piece (parallel to ``furniture``); the panel closing each closed door; the doorways the
    # changes opened; and the changes applied so far, in order.
    wall_pieces: list[tuple[WallSegment, int]] = field(default_factory=list)
    wall_textures: list[int] = field(default_factory=list)
    furniture_bodies: list[int] = field(default_factory=list)
    closed_doors: dict[int, int] = field(default_factory=dict)
    new_doors: list[Door] = field(default_factory=list)
    applied_changes: list[SimChange] = field(default_factory=list)

    def close(self) -> None:
        try:
            self.client.disconnect()
        except Exception:  # already gone
            pass


def _connect(renderer: str) -> tuple[Client, int]:
    client = Client()
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    chosen = p.ER_TINY_RENDERER
    if renderer == "egl":
        try:
            import importlib.util
            egl = importlib.util.find_spec("eglRenderer")
            with quiet_native_output():   # the plugin chats about GL versions on stdout
                plugin = client.loadPlugin(egl.origin, "_eglRendererPlugin") \
                    if egl and egl.origin else -1
            if plugin >= 0:
                chosen = p.ER_BULLET_HARDWARE_OPENGL
            else:
                log.warning("EGL renderer not available; using the CPU TinyRenderer")
        except Exception as exc:  # no EGL driver on this host
            log.warning("EGL renderer failed to load (%s); using the CPU TinyRenderer", exc)
    return client, chosen


def _box(client: Client, cx: float, cy: float, cz: float,
         hx: float, hy: float, hz: float, texture: int | None = None,
         rgba: tuple[float, float, float, float] = (1, 1, 1, 1), yaw: float = 0.0,
         solid: bool = True) -> int:
    """A static box; ``solid=False`` makes it visual only (ceiling, lintels)."""
    col = client.createCollisionShape(p.GEOM_BOX, halfExtents=[hx, hy, hz]) if solid else -1
    vis = client.createVisualShape(p.GEOM_BOX, halfExtents=[hx, hy, hz], rgbaColor=list(rgba))
    body = client.createMultiBody(0, col, vis, [cx, cy, cz],
                                  client.getQuaternionFromEuler([0, 0, yaw]))
    if texture is not None:
        client.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1])
    return body


def _load_texture(client: Client, tmpdir: str, name: str,
                  img: np.ndarray) -> int:
    path = os.path.join(tmpdir, f"{name}.png")
    cv2.imwrite(path, cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return client.loadTexture(path)


def place_model(client: Client, pl: Placement) -> int:
    """Load one planned furniture piece, its footprint centred on the plan, on the floor."""
    m = pl.model
    if m.source == "box":
        return _box(client, pl.x, pl.y, m.sz / 2, m.sx / 2, m.sy / 2, m.sz / 2, rgba=m.rgba,
                    yaw=pl.yaw)
    src = m.source.format(idx=pl.variant)
    if src.endswith(".sdf"):
        body = client.loadSDF(src, globalScaling=m.scale)[0]
    else:
        body = client.loadURDF(src, [0, 0, 0], useFixedBase=True, globalScaling=m.scale)
    pose_body(client, body, pl.x, pl.y, pl.yaw)
    return body


def pose_body(client: Client, body: int, x: float, y: float, yaw: float) -> None:
    """Stand ``body`` on the floor facing ``yaw``, its footprint (bounding box) centred on
    (x, y): how furniture is placed, and moved by a change of the house."""
    quat = client.getQuaternionFromEuler([0, 0, yaw])
    client.resetBasePositionAndOrientation(body, [0, 0, 0], quat)
    lo, hi = _body_aabb(client, body)
    dx = x - (lo[0] + hi[0]) / 2
    dy = y - (lo[1] + hi[1]) / 2
    dz = -lo[2] + 0.001
    client.resetBasePositionAndOrientation(body, [dx, dy, dz], quat)


def _body_aabb(client: Client, body: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (np.array(v) for v in client.getAABB(body, -1))
    for j in range(client.getNumJoints(body)):
        a, b = client.getAABB(body, j)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi


def build_house(preset_name: str, seed: int | None = None, renderer: str = "tiny") -> Scene:
    """The procedural house of ``preset_name`` for ``seed`` (preset's own seed if None or <0)."""
    preset = get_preset(preset_name)
    layout = generate_layout(preset, seed)
    client, chosen = _connect(renderer)
    # pybullet reads a texture file once, at loadTexture: the files live only while the house
    # is built, so nothing is left behind even if the process is killed later
    tmpdir = tempfile.mkdtemp(prefix="dgmem-tex-")
    try:
        return _build_house(client, chosen, preset, layout, tmpdir)
    except BaseException:
        client.disconnect()
        raise
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _build_house(client: Client, chosen: int, preset, layout: HouseLayout, tmpdir: str) -> Scene:
    scene = Scene(client, preset.name, layout.bounds, layout.spawn, layout=layout,
                  renderer=chosen)
    rng = np.random.default_rng(layout.seed + 104729)
    textures = room_textures(len(layout.rooms), rng, preset.palette)
    tex_ids = []
    for i, (wall, floor) in enumerate(textures):
        tex_ids.append((_load_texture(client, tmpdir, f"wall{i}", wall),
                        _load_texture(client, tmpdir, f"floor{i}", floor)))
    for room in layout.rooms:
        _, ftex = tex_ids[room.id]
        cx, cy = room.center
        scene.floor_bodies.append(_box(client, cx, cy, -FLOOR_T / 2, (room.x1 - room.x0) / 2,
                                       (room.y1 - room.y0) / 2, FLOOR_T / 2, texture=ftex))
    scene.wall_textures = [wtex for wtex, _ in tex_ids]
    for w in layout.walls:
        body = wall_body(client, w, scene.wall_textures[w.room])
        scene.obstacle_bodies.append(body)
        scene.wall_pieces.append((w, body))
    # Door lintels make doorways read as doorways in the images (above the robot's reach).
    for d in layout.doors:
        scene.floor_bodies.append(lintel_body(client, d))
    x0, y0, x1, y1 = layout.bounds
    ceil = np.clip(232 + rng.normal(0, 4, (SIZE, SIZE, 3)), 0, 255).astype(np.uint8)
    ctex = _load_texture(client, tmpdir, "ceiling", ceil)
    scene.floor_bodies.append(_box(client, (x0 + x1) / 2, (y0 + y1) / 2, WALL_HEIGHT + 0.05,
                                   (x1 - x0) / 2, (y1 - y0) / 2, 0.05, texture=ctex,
                                   solid=False))
    scene.furniture = plan_furniture(layout, preset.objects_per_m2, layout.seed)
    for pl in scene.furniture:
        body = place_model(client, pl)
        scene.obstacle_bodies.append(body)
        scene.furniture_bodies.append(body)
    return scene


def wall_body(client: Client, w: WallSegment, texture: int) -> int:
    """The solid body of one wall skin, full height, in its room's texture."""
    return _box(client, w.cx, w.cy, WALL_HEIGHT / 2, w.hx, w.hy, WALL_HEIGHT / 2,
                texture=texture)


def lintel_body(client: Client, d: Door) -> int:
    """The visual-only lintel above a doorway (it never blocks the robot or the rays)."""
    along = d.width / 2
    hx, hy = (WALL_T, along) if d.axis == "y" else (along, WALL_T)
    return _box(client, d.x, d.y, WALL_HEIGHT - 0.2, hx, hy, 0.2,
                rgba=(0.95, 0.95, 0.92, 1), solid=False)


def box_body(client: Client, cx: float, cy: float, hx: float, hy: float, height: float,
             rgba: tuple[float, float, float, float], yaw: float = 0.0,
             solid: bool = True, z0: float = 0.0) -> int:
    """A plain box standing on ``z0`` (a door panel, an obstacle, a lintel)."""
    return _box(client, cx, cy, z0 + height / 2, hx, hy, height / 2, rgba=rgba, yaw=yaw,
                solid=solid)


def load_scene_file(path: str | Path, renderer: str = "tiny") -> Scene:
    """A user's scene: a URDF, SDF or OBJ file in metres, z up, floor at z = 0.

    OBJ meshes load as concave triangle meshes for collision. The scene's extent comes from its
    bounding box; the spawn is chosen later as a navigable cell (see ``groundtruth``).
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"scene file not found: {path}")
    suffix = path.suffix.lower()
    if suffix not in (".urdf", ".obj", ".sdf"):
        raise SceneError(f"scene file {path} must be .urdf, .sdf or .obj, got {suffix!r}")
    client, chosen = _connect(renderer)
    try:
        with quiet_native_output():
            if suffix == ".urdf":
                bodies = [client.loadURDF(str(path), useFixedBase=True)]
            elif suffix == ".sdf":
                bodies = list(client.loadSDF(str(path)))
            else:
                col = client.createCollisionShape(p.GEOM_MESH, fileName=str(path),
                                                  flags=p.GEOM_FORCE_CONCAVE_TRIMESH)
                vis = client.createVisualShape(p.GEOM_MESH, fileName=str(path))
                if col < 0 or vis < 0:
                    raise p.error("mesh did not load")
                bodies = [client.createMultiBody(0, col, vis)]
    except p.error as exc:
        client.disconnect()
        raise SceneError(f"scene file {path} does not load: {exc}") from None
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for b in bodies:
        a, c = _body_aabb(client, b)
        lo, hi = np.minimum(lo, a), np.maximum(hi, c)
    if not np.all(np.isfinite(lo)) or np.any(hi[:2] - lo[:2] < 0.5):
        client.disconnect()
        raise SceneError(f"scene file {path} is empty or smaller than 0.5 m across")
    # A user scene may lack a floor; add one under its footprint so the robot has ground.
    cx, cy = (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2
    floor = _box(client, cx, cy, -FLOOR_T / 2, (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2,
                 FLOOR_T / 2, rgba=(0.7, 0.7, 0.7, 1))
    return Scene(client, path.stem, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                 None, obstacle_bodies=bodies, floor_bodies=[floor],
                 height_limit=float(hi[2]) + 0.5, renderer=chosen)


def open_scene(preset: str = "", seed: int | None = None, scene_file: str = "",
               renderer: str = "tiny") -> Scene:
    """A user scene file when given, else the preset house."""
    if scene_file:
        return load_scene_file(scene_file, renderer)
    return build_house(preset, seed, renderer)

