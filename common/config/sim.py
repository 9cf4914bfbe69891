"""[sim] and [gridworld]: the simulated house, robot and camera (paper §III-A), the house's
changes during a run, and the didactic GridWorld (paper §IV)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dgmem.common.config.schema import MAX_ENVS, Checks, doc
from dgmem.common.house_changes import OPTIONAL_PARAMS, check_change


@dataclass(frozen=True)
class SimChange:
    """One ``[[sim.changes]]`` table: a change of the simulated house at a step of the run
    (common/house_changes.py lists the kinds; docs/simulator.md, "Changing the house").
    The kind-specific fields are optional: each kind needs its own and allows no others."""

    at_step: int = doc("the run's global env-step count (all actors together, the learner's "
                       "and memory's count) at which the change applies")
    kind: str = doc("close_door, open_door, move_furniture, add_furniture or block")
    target: str = doc("what changes: door:N, wall:A-B, furniture:N, model:NAME or room:N "
                      "(`dgmem scene targets PRESET` lists a house's)")
    x: float | None = doc("move_furniture, add_furniture, block: world x of the centre, metres")
    y: float | None = doc("move_furniture, add_furniture, block: world y of the centre, metres")
    yaw_deg: float | None = doc("move_furniture, add_furniture: heading in degrees")
    width: float | None = doc("open_door of a wall: the new doorway's width, metres")
    offset: float | None = doc("open_door of a wall: its centre's distance from the shared "
                               "wall's midpoint along the wall, metres (signed)")
    size: list[float] | None = doc("block: the box's [sx, sy, sz] in metres")


def change_problems(where: str, ch: SimChange) -> list[str]:
    """One ``[[sim.changes]]`` item: its kind, target form and parameters
    (common/house_changes.py), and their ranges. Whether the target exists is the
    built house's to say (services/actor/sim/changes.py)."""
    given = {name: getattr(ch, name) for name in OPTIONAL_PARAMS
             if getattr(ch, name) is not None}
    errs = check_change(where, ch.kind, ch.target, given)
    if ch.at_step < 0:
        errs.append(f"{where}.at_step must be >= 0, got {ch.at_step}")
    for name in ("x", "y", "yaw_deg", "offset"):
        v = given.get(name)
        if isinstance(v, float) and not math.isfinite(v):
            errs.append(f"{where}.{name} must be finite, got {v}")
    if ch.width is not None and not 0.0 < ch.width < 1e3:
        errs.append(f"{where}.width must be > 0 metres, got {ch.width}")
    if ch.size is not None and (len(ch.size) != 3 or
                                not all(0.0 < v < 1e3 for v in ch.size)):
        errs.append(f"{where}.size must be [sx, sy, sz], each > 0 metres, got {ch.size}")
    return errs


@dataclass(frozen=True)
class SimConfig:
    """The simulated house and robot (paper §III-A); docs/simulator.md."""

    preset: str = doc("house preset name, see `dgmem scene list`")
    seed: int = doc("layout seed; -1 uses the preset's own seed")
    scene_file: str = doc("path to a user URDF/OBJ scene; empty uses the preset")
    renderer: str = doc("'tiny' (CPU TinyRenderer) or 'egl' (hardware, falls back to tiny)")
    width: int = doc("camera image width in pixels")
    height: int = doc("camera image height in pixels")
    hfov_deg: float = doc("camera horizontal field of view in degrees")
    camera_height: float = doc("camera height above the floor in metres")
    move_step: float = doc("MoveAhead distance in metres (paper §III-A: 0.25)")
    turn_deg: float = doc("TurnLeft/TurnRight angle in degrees (paper §III-A: 30)")
    robot_radius: float = doc("robot collision radius in metres")
    robot_height: float = doc("robot collision height in metres")
    odom_noise_tau: float = doc("odometry noise scale tau; 0 is exact (paper ablates 0.1-0.3)")
    odom_model: str = doc("how tau enters the pose estimate: 'drift' (motion-proportional, "
                          "accumulating) or 'reading' (Gaussian error per reading, m and rad)")
    occupancy_res: float = doc("ground-truth occupancy grid cell size in metres")
    coverage_cell: float = doc("coverage metric cell size in metres")
    envs_per_actor: int = doc("simulated robots K one actor process steps (GridWorld: grids), "
                              "each its own env `<actor id>-<k>` in DGMem, encoded and acted "
                              "on in one batched call and sent as one obs_batch message; a "
                              "real robot actor is always 1. Default 4: the most trained env "
                              "steps/s of 2 actors on 2 cores (`dgmem bench stack`, README)")
    trap_area_m2: float = doc("a change is refused when it would leave the robot less "
                              "navigable floor than this to reach, square metres (a trap; "
                              "cutting the house in two is allowed): below every preset "
                              "room's (the smallest, in the cottage, 4.7)")
    changes: list[SimChange] = doc("[[sim.changes]]: the house's changes during the run, each "
                                   "applied once at its step; [] (the paper's static house)")

    def problems(self) -> list[str]:
        """[sim]: the camera and the robot (paper §III-A)."""
        c = Checks("sim", self)
        c.within(8, 2048, "width", "height")
        c.within(10.0, 170.0, "hfov_deg")
        c.one_of("renderer", ("tiny", "egl"))
        c.one_of("odom_model", ("drift", "reading"))
        c.nonempty("preset")
        c.at_least(-1, "seed")
        c.positive("move_step", "turn_deg", "robot_radius", "robot_height", "camera_height",
                   "occupancy_res", "coverage_cell", "trap_area_m2")
        c.at_least(0.0, "odom_noise_tau")
        c.within(1, MAX_ENVS, "envs_per_actor")
        if self.turn_deg >= 360:
            c.fail(f"sim.turn_deg must be < 360, got {self.turn_deg}")
        for k, ch in enumerate(self.changes):
            c.errs += change_problems(f"sim.changes[{k}]", ch)
        if self.changes and self.scene_file:
            c.fail("sim.changes need a preset house (their targets are its doors, walls, rooms "
                   f"and furniture), not sim.scene_file = {self.scene_file!r}")
        return c.errs


@dataclass(frozen=True)
class GridWorldConfig:
    """The didactic FourRooms GridWorld (paper §IV, Didactic Example)."""

    size: int = doc("grid side; size*size states (16 gives the paper's 256)")
    spawn: list[int] = doc("fixed spawn cell [row, col]")
    cell_size: float = doc("metres per cell in the pose estimate, so memory.d_e keeps its meaning")
    encoder: str = doc("visual encoder for the 7x7 GridWorld views (see memory.encoder)")
    episode_steps: int = doc("the didactic example's limited episode time, in steps")
    budget: int = doc("environment steps of the GridWorld check, the same for DGMem and RND")

    def problems(self) -> list[str]:
        """[gridworld]: the FourRooms grid (paper §IV, Didactic Example)."""
        c = Checks("gridworld", self)
        if self.size < 4 or self.size % 2:
            c.fail(f"gridworld.size must be an even number >= 4, got {self.size}")
        if len(self.spawn) != 2 or not all(0 <= v < self.size for v in self.spawn):
            c.fail(f"gridworld.spawn must be [row, col] inside the grid, got {self.spawn}")
        c.positive("cell_size")
        c.nonempty("encoder")
        c.at_least(1, "episode_steps", "budget")
        return c.errs
