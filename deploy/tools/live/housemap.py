"""The house's top-down map for the live view: simulation ground truth only.

Built from the config's ``[sim]`` house (the stack's saved config.toml, so the same preset and
seed the actors drive) by the same occupancy grid ``dgmem scene show`` draws. Two messages: a
``foxglove.Grid`` (RGBA cells in the ``map`` frame, so the 3-D panel draws the graph over the
floor plan) and a PNG ``foxglove.CompressedImage`` (north up) for an image panel. Also the
spawn, which places the ``graph`` and ``odom_<actor>`` frames in the map. When an actor
reports a change of its house (``[[sim.changes]]``: a ``house`` message), the map is built
again with every change reported so far, and sent again.

The ground truth of a big house takes seconds of ray casts: :class:`MapBuilder` runs it on a
thread of its own (its own pybullet client; no transport), and the view serves the map once
it is there. Ground truth is never read by the memory or the learner; the view only draws it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from foxglove.messages import (
    CompressedImage,
    Grid,
    PackedElementField,
    PackedElementFieldNumericType,
    Pose,
    Vector2,
    Vector3,
)

from dgmem.common.config import SimChange, SimConfig
from dgmem.tools.live.scene import MAP_FRAME, stamp, yaw_quaternion

log = logging.getLogger("dgmem.live")


@dataclass
class HouseMap:
    grid: Grid
    image: CompressedImage
    spawn: tuple[float, float, float]
    pixels: np.ndarray          # the map image (RGB, north up) both messages were made from


def build_map(sim: SimConfig, t_ns: int, changes: Sequence[SimChange] = ()) -> HouseMap | None:
    """The map of ``sim``'s house with ``changes`` applied (in order), or None for a scene
    without a spawn (a user's file)."""
    from dgmem.services.actor.sim.changes import apply_change
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.scene import open_scene
    from dgmem.tools.scene_show import map_image
    scene = open_scene(sim.preset, sim.seed, sim.scene_file, sim.renderer)
    try:
        if scene.spawn is None:
            return None
        for k, ch in enumerate(changes):
            apply_change(scene, ch, None, f"change {k}")
        gt = GroundTruth(scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
        spawn = tuple(float(v) for v in scene.spawn)
    finally:
        scene.close()
    img = map_image(gt)                                # north up, PX_PER_M per metre
    rows, cols = gt.classes.shape
    # a Grid's rows run along +y from its origin: the map's rows, bottom first
    cells = cv2.resize(np.ascontiguousarray(img[::-1]), (cols, rows),
                       interpolation=cv2.INTER_NEAREST)
    rgba = np.concatenate([cells, np.full((rows, cols, 1), 255, np.uint8)], axis=2)
    fields = [PackedElementField(name=n, offset=i, type=PackedElementFieldNumericType.Uint8)
              for i, n in enumerate(("red", "green", "blue", "alpha"))]
    t = stamp(t_ns)
    grid = Grid(timestamp=t, frame_id=MAP_FRAME,
                pose=Pose(position=Vector3(x=gt.spec.x0, y=gt.spec.y0, z=-0.01),
                          orientation=yaw_quaternion(0.0)),
                column_count=cols, cell_size=Vector2(x=gt.res, y=gt.res),
                row_stride=cols * 4, cell_stride=4, fields=fields,
                data=np.ascontiguousarray(rgba).tobytes())
    ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    image = CompressedImage(timestamp=t, frame_id=MAP_FRAME, data=png.tobytes() if ok else b"",
                            format="png")
    return HouseMap(grid, image, spawn, img)  # type: ignore[arg-type]


class MapBuilder:
    """Builds the map on a daemon thread; :attr:`result` is set once (None on failure)."""

    def __init__(self, sim: SimConfig, t_ns: int, changes: Sequence[SimChange] = ()) -> None:
        self.result: HouseMap | None = None
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(sim, t_ns, tuple(changes)),
                                        daemon=True, name="dgmem-live-map")
        self._thread.start()

    def _run(self, sim: SimConfig, t_ns: int, changes: tuple[SimChange, ...]) -> None:
        try:
            self.result = build_map(sim, t_ns, changes)
        except Exception as exc:  # noqa: BLE001 - a map is an extra: the view goes on without
            log.warning("no house map for the live view: %s: %s", type(exc).__name__, exc)
        finally:
            self.done.set()

    def wait(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the build to end; True when it has. A process must
        not exit while the build runs: native code (pybullet, torch) still working on a daemon
        thread at interpreter exit aborts the process (SIGABRT, "terminate called without an
        active exception") instead of letting it exit 0."""
        self._thread.join(timeout)
        return not self._thread.is_alive()
