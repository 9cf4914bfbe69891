"""``dgmem train``: the stack minus the network, in one process.

The same three service objects as ``dgmem up`` — :class:`ActorService` per robot,
:class:`MemoryService`, :class:`LearnerService` — over an in-process :class:`LocalBus`, stepped
in turn: every actor one step, then the memory, then the learner. Every message goes through
the same codec and validation as on Zenoh, so the learning cadence (segments per update,
imitation batches per update, weights per version) has one code path, and a result measured
here carries over to the stack. What differs is only timing: here an actor always acts with the
newest weights and goal; in the stack they may lag.

The run directory holds what ``dgmem eval`` needs and what a restart resumes from:
``config.toml`` (resolved), ``scene.txt``, ``graph.db`` (DGMem, SQLite), ``policy.safetensors``
(weights and version), ``checkpoint.pt`` (model, optimiser, counters), ``summary.json`` and
``train_log.jsonl`` (one row per PPO update).
"""

from __future__ import annotations

import functools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, cast

import numpy as np
import torch

from common.bus import LocalBus
from common.config import Config, save_config, with_overrides
from common.robot import Robot
from services.actor.core import ActorCore
from services.actor.service import ActorService
from services.learner.checkpoint import atomic_write
from services.learner.policy import build_policy
from services.learner.service import LearnerService
from services.memory.runs import GRIDWORLD, open_memory
from services.memory.service import MemoryService


@dataclass
class World:
    """Robots plus the ground-truth coverage tracker (evaluation only, never fed back).

    ``reset`` puts robot i back at its spawn; only the GridWorld's didactic protocol uses it
    (a fixed spawn and limited episode time, paper §IV); house training never resets (§III-A).
    """

    robots: list[Robot]
    coverage: Callable[[], float]
    visit: Callable[[int], None]
    reset: Callable[[int], None] | None = None
    visits: np.ndarray | None = None        # per-state visit counts (GridWorld)

    @property
    def n_actions(self) -> int:
        """The robots' number of actions (every robot of a world shares one action set)."""
        return len(self.robots[0].action_names)


def make_world(cfg: Config, scene: str, actors: int, seed: int) -> World:
    if scene == GRIDWORLD:
        from services.actor.sim.gridworld import FourRooms
        g = cfg.gridworld
        grids = [FourRooms(g.size, (g.spawn[0], g.spawn[1]), g.cell_size) for _ in range(actors)]
        counts = np.zeros(grids[0].n_states, np.int64)
        counts[grids[0].state] += len(grids)

        def visit(i: int) -> None:
            counts[grids[i].state] += 1

        def reset(i: int) -> None:
            grids[i].place(grids[i].spawn[0] * g.size + grids[i].spawn[1])

        return World(cast(list[Robot], grids), lambda: float((counts > 0).mean()), visit, reset,
                     counts)
    from services.actor.sim.groundtruth import Coverage, GroundTruth
    from services.actor.sim.world import make_robot
    robots = []
    try:
        for i in range(actors):
            robots.append(make_robot(cfg.sim, seed=seed + i))
    except BaseException:
        for r in robots:
            r.close()
        raise
    s = cfg.sim
    gt = GroundTruth(robots[0].scene, s.occupancy_res, s.robot_radius, s.robot_height)
    cov = Coverage(gt, s.coverage_cell)
    return World(list(robots), lambda: cov.value,
                 lambda i: cov.visit(robots[i].x, robots[i].y))


class Trainer:
    """The three services over one :class:`LocalBus`, stepped in turn (one round = one step
    of every actor, then the memory, then the learner)."""

    def __init__(self, cfg: Config, run_dir: Path, world: World, scene: str) -> None:
        self.cfg, self.world = cfg, world
        self.bus = LocalBus()
        lc, seed = cfg.learner, cfg.train.seed
        mem = open_memory(cfg, run_dir, scene=scene, n_actions=world.n_actions)
        enc = mem.encoder
        self.actors: list[ActorService] = []
        try:
            self.memory = MemoryService(cfg, self.bus, run_dir, mem=mem,
                                        n_actions=world.n_actions)
            # actors before the learner: they receive its first broadcast like every later one
            for i, robot in enumerate(world.robots):
                core = ActorCore(enc, build_policy(enc.dim, world.n_actions, lc.fc_sizes,
                                                   lc.gru_size), seed=seed + i)
                self.actors.append(ActorService(cfg, self.bus, robot, f"actor{i}", core,
                                                after_step=functools.partial(world.visit, i)))
            self.learner = LearnerService(cfg, self.bus, run_dir, feature_dim=enc.dim,
                                          n_actions=world.n_actions)
        except BaseException:
            mem.close()
            raise

    def round(self) -> bool:
        """One step of every actor, then the memory and the learner; True when the learner
        made a PPO update in this round."""
        for a in self.actors:
            a.step()
        while self.memory.step():
            pass
        updates = self.learner.learner.c.updates
        self.learner.step()
        return self.learner.learner.c.updates != updates

    def reset_episode(self, episode: int) -> None:
        """The didactic protocol: every robot back at the fixed spawn as a fresh actor, so no
        edge joins the end of one episode to the start of the next."""
        assert self.world.reset is not None
        for i, a in enumerate(self.actors):
            self.world.reset(i)
            a.rename(f"actor{i}-e{episode}")

    @property
    def env_steps(self) -> int:
        return sum(a.steps for a in self.actors)

    def close(self) -> None:
        try:
            for a in self.actors:
                a.close()
            self.learner.close()
        finally:
            self.memory.close()


def train(cfg: Config, run_dir: Path, scene: str, steps: int,
          log: Callable[[str], None] = print, episode_steps: int = 0,
          on_world: Callable[[World], None] | None = None) -> dict[str, object]:
    """Train for ``steps`` environment steps (all actors); resume from ``run_dir`` if it holds
    a checkpoint. Returns the summary also written to ``run_dir/summary.json``."""
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = with_overrides(cfg, train={"steps": steps})     # the run's length: the lr schedule's
    save_config(cfg, run_dir / "config.toml")
    (run_dir / "scene.txt").write_text(scene + "\n")
    torch.set_num_threads(1)
    world = make_world(cfg, scene, cfg.train.actors, cfg.train.seed)
    try:
        trainer = Trainer(cfg, run_dir, world, scene)
        try:
            summary = _loop(cfg, run_dir, trainer, steps, log, episode_steps)
        finally:
            trainer.close()
        st = trainer.memory.mem.stats()
        summary.update(nodes=st["nodes"], edges=st["edges"])
        atomic_write(run_dir / "summary.json", (json.dumps(summary, indent=1) + "\n").encode())
        if on_world is not None:
            on_world(world)
        return summary
    finally:
        for r in world.robots:
            r.close()


def _loop(cfg: Config, run_dir: Path, tr: Trainer, steps: int, log: Callable[[str], None],
          episode_steps: int) -> dict[str, object]:
    lr, mem, coach = tr.learner.learner, tr.memory.mem, tr.memory.coach
    if lr.c.updates:
        log(f"resumed from {tr.learner.ckpt} at version {lr.c.version}, "
            f"{lr.c.env_steps} steps")
    t0 = time.time()
    rounds = 0
    reward_mark = tr.memory.reward_mark()
    with open(run_dir / "train_log.jsonl", "a") as log_f:
        while tr.env_steps < steps:
            if episode_steps and rounds and rounds % episode_steps == 0 and tr.world.reset:
                tr.reset_episode(rounds // episode_steps)
            rounds += 1
            if not tr.round():
                continue
            stats = tr.learner.last_stats or {}
            reward_mean = tr.memory.reward_mean_since(reward_mark)
            reward_mark = tr.memory.reward_mark()
            st = mem.stats()
            row = {"env_steps": tr.env_steps, "version": lr.c.version,
                   "nodes": st["nodes"], "edges": st["edges"],
                   "coverage": round(tr.world.coverage(), 4),
                   "success_rate": round(coach.success_rate(), 3),
                   "reward_mean": round(reward_mean, 4),
                   "steps_per_s": round(tr.env_steps / max(1e-9, time.time() - t0), 1),
                   "imitation_batches": tr.learner.imitation_per_update[-1],
                   **{k: round(v, 4) for k, v in stats.items()
                      if k != "version" and math.isfinite(v)}}
            log_f.write(json.dumps(row) + "\n")
            log_f.flush()
            log(f"step {tr.env_steps}: v{lr.c.version} nodes {row['nodes']} edges "
                f"{row['edges']} coverage {row['coverage']:.3f} success "
                f"{row['success_rate']:.2f}")
    mem.flush()
    wall = time.time() - t0
    return {"env_steps": tr.env_steps, "wall_s": round(wall, 1),
            "steps_per_s": round(tr.env_steps / max(1e-9, wall), 1),
            "nodes": 0, "edges": 0, "coverage": round(tr.world.coverage(), 4),
            "policy_version": lr.c.version, "success_rate": round(coach.success_rate(), 3),
            "dropped_stale": lr.c.dropped_stale, "encoder": mem.encoder.name}
