"""An actor process: the robot it drives, its Zenoh bus and the :class:`ActorService` loop."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import numpy as np
import torch

from dgmem.common import heartbeat
from dgmem.common.config import Config
from dgmem.common.errors import InvalidInput
from dgmem.common.service import run_service
from dgmem.models.encoders import make_encoder
from dgmem.models.policy import policy_for
from dgmem.services.actor.core import ActorCore
from dgmem.services.actor.service import ActorService

log = logging.getLogger("dgmem.actor")


def make_robot_for(cfg: Config, robot: str, robot_key: str, connect: str | None, seed: int,  # noqa: ANN201
                   identity: str | None = None):
    """``sim``: the configured house; ``zenoh``: a real robot behind the Robot interface,
    whose session presents ``identity`` (the actor's id) when TLS or auth is on."""
    if robot == "sim":
        from dgmem.services.actor.sim.world import make_robot
        return make_robot(cfg.sim, seed=seed)
    if robot == "zenoh":
        if not robot_key:
            raise InvalidInput("--robot zenoh needs --robot-key PREFIX")
        from dgmem.services.actor.robots.factory import make_robot as make_zenoh_robot
        from dgmem.services.actor.robots.spec import parse_robot_spec
        spec = parse_robot_spec(robot_key if connect is None or "connect=" in robot_key
                                else f"{robot_key},connect={connect}", cfg.robot)
        return make_zenoh_robot(spec, cfg, identity=identity)
    raise InvalidInput(f"unknown --robot {robot!r}: expected sim or zenoh")


def env_seed(seed: int, k: int) -> int:
    """The seed of env ``k`` of an actor seeded ``seed``: env 0 keeps the actor's own (a
    one-env actor is as before), the others are spaced far enough apart that actor i's env k
    never shares a seed with actor j's env l (actor seeds are ``train.seed + i``)."""
    return seed + 100_003 * k


def run_actor(cfg: Config, run_dir: Path, connect: str | None, ident: str,
              robot_kind: str = "sim", robot_key: str = "", seed: int = 0, max_steps: int = 0,
              stop: threading.Event | None = None) -> int:
    """Drive one robot (a simulated actor: ``sim.envs_per_actor`` of them, each starting at
    the house's spawn, so all share the pose frame, with its own seed) until ``stop`` (or
    ``max_steps`` env steps); the ground-truth coverage of the simulated robots is saved to
    ``run_dir/coverage/<id>.npy`` for the run's metrics only."""
    from dgmem.common.keys import check_name
    from dgmem.common.transport import ZenohBus
    check_name(ident, "actor id")
    torch.set_num_threads(1)
    stop = stop if stop is not None else threading.Event()
    envs = cfg.sim.envs_per_actor if robot_kind == "sim" else 1    # a real robot is one env
    robots: list = []
    try:
        with heartbeat.long_operation("loading the encoder and the robot"):
            enc = make_encoder(cfg.memory)
            for k in range(envs):
                robots.append(make_robot_for(cfg, robot_kind, robot_key, connect,
                                             env_seed(seed, k), ident))
        robot = robots[0]
        core = ActorCore(enc, policy_for(cfg.learner, enc.dim, len(robot.action_names)),
                         seed=seed, envs=envs, explore_eps=cfg.learner.explore_eps)
        coverage = None
        if robot_kind == "sim":   # ground truth for the run's metrics only, never for learning
            from dgmem.services.actor.sim.groundtruth import Coverage, GroundTruth
            s = cfg.sim
            with heartbeat.long_operation("building the ground truth"):
                coverage = Coverage(GroundTruth(robot.scene, s.occupancy_res, s.robot_radius,
                                                s.robot_height), s.coverage_cell)

        def visit(k: int) -> None:
            assert coverage is not None
            coverage.visit(robots[k].x, robots[k].y)

        changes = None
        if robot_kind == "sim" and cfg.sim.changes:
            from dgmem.services.actor.house_changes import HouseChanges, actor_file
            from dgmem.services.actor.sim.world import check_schedule
            check_schedule(cfg.sim)
            changes = HouseChanges(cfg.sim.changes, robots, run_dir, log.info,
                                   actor_file(ident))
        with ZenohBus.open(cfg.transport, connect, identity=ident) as bus:
            svc = ActorService(
                cfg, bus, robots, ident, core, budget=max_steps, changes=changes,
                after_step=None if coverage is None else visit,
                extra_metrics=None if coverage is None else lambda: {"coverage": coverage.value})
            # service steps: each steps every env (the last only those within the budget)
            run_service(svc, stop, idle_s=0.0, max_steps=-(-max_steps // envs))
        if coverage is not None:
            cov_dir = run_dir / "coverage"
            cov_dir.mkdir(parents=True, exist_ok=True)
            np.save(cov_dir / f"{ident}.npy", coverage.visited)
    finally:
        for r in robots:
            r.close()
    return 0
