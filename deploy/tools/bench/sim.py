"""``dgmem bench sim``: robot steps per second against a bare getCameraImage loop.

The robot's step is action + swept collision check + odometry + render. The baseline renders
the *same* views (the poses the robot visited, view matrices precomputed) with bare
``getCameraImage`` on the same scene and resolution, so the ratio isolates what the robot adds
to the renderer's own cost. The two are interleaved in rounds so machine noise hits both.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from dgmem.common.config import Config, with_overrides
from dgmem.services.actor.sim.pb import p
from dgmem.services.actor.sim.world import make_robot


def bench_resolution(cfg: Config, size: int, steps: int, rounds: int = 20, seed: int = 0
                     ) -> dict[str, float]:
    sim_cfg = with_overrides(cfg, sim={"width": size, "height": size}).sim
    robot = make_robot(sim_cfg, seed=seed)
    try:
        rng = np.random.default_rng(seed)
        cam = robot.camera
        client = robot.client
        per_round = max(1, steps // rounds)
        robot_time = raw_time = 0.0
        for _ in range(rounds):
            # mostly forward, as an exploring robot moves
            actions = rng.choice(3, size=per_round, p=[0.6, 0.2, 0.2])
            poses = []
            t0 = time.perf_counter()
            for a in actions:
                robot.act(int(a))
                poses.append((robot.x, robot.y, robot.yaw))
            robot_time += time.perf_counter() - t0
            views = [cam.view(*q) for q in poses]
            t0 = time.perf_counter()
            for v in views:
                client.getCameraImage(size, size, v, cam.projection, renderer=cam.renderer,
                                      flags=p.ER_NO_SEGMENTATION_MASK, shadow=0)
            raw_time += time.perf_counter() - t0
        n = per_round * rounds
        steps_per_s = n / robot_time
        raw_per_s = n / raw_time
        return {"steps_per_s": round(steps_per_s, 1), "raw_per_s": round(raw_per_s, 1),
                "ratio": round(steps_per_s / raw_per_s, 3), "steps": n}
    finally:
        robot.close()


def run(cfg: Config, sizes: list[int], steps: int,
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """``progress(done, total)``: called between resolutions, never inside a timed loop."""
    results = {}
    for k, s in enumerate(sizes):
        results[str(s)] = bench_resolution(cfg, s, steps)
        if progress is not None:
            progress(k + 1, len(sizes))
    default = str(cfg.sim.width) if str(cfg.sim.width) in results else str(sizes[0])
    top = results[default]
    return {"bench": "sim", "preset": cfg.sim.scene_file or cfg.sim.preset,
            "resolution": int(default), "steps_per_s": top["steps_per_s"],
            "raw_per_s": top["raw_per_s"], "ratio": top["ratio"], "by_resolution": results}
