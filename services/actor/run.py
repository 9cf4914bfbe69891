"""An actor process: the robot it drives, its Zenoh bus and the :class:`ActorService` loop."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import torch

from common import heartbeat
from common.config import Config
from common.errors import InvalidInput
from common.service import run_service
from services.actor.core import ActorCore
from services.actor.service import ActorService
from services.learner.policy import build_policy
from services.memory.encoders import make_encoder


def make_robot_for(cfg: Config, robot: str, robot_key: str, connect: str | None, seed: int,  # noqa: ANN201
                   identity: str | None = None):
    """``sim``: the configured house; ``zenoh``: a real robot behind the Robot interface,
    whose session presents ``identity`` (the actor's id) when TLS or auth is on."""
    if robot == "sim":
        from services.actor.sim.world import make_robot
        return make_robot(cfg.sim, seed=seed)
    if robot == "zenoh":
        if not robot_key:
            raise InvalidInput("--robot zenoh needs --robot-key PREFIX")
        from services.actor.robots.factory import make_robot as make_zenoh_robot
        from services.actor.robots.spec import parse_robot_spec
        spec = parse_robot_spec(robot_key if connect is None or "connect=" in robot_key
                                else f"{robot_key},connect={connect}", cfg.robot)
        return make_zenoh_robot(spec, cfg, identity=identity)
    raise InvalidInput(f"unknown --robot {robot!r}: expected sim or zenoh")


def run_actor(cfg: Config, run_dir: Path, connect: str | None, ident: str,
              robot_kind: str = "sim", robot_key: str = "", seed: int = 0, max_steps: int = 0,
              stop: threading.Event | None = None) -> int:
    """Drive one robot until ``stop`` (or ``max_steps`` steps); the ground-truth coverage of
    a simulated robot is saved to ``run_dir/coverage/<id>.npy`` for the run's metrics only."""
    from common.keys import check_name
    from common.transport import ZenohBus
    check_name(ident, "actor id")
    torch.set_num_threads(1)
    stop = stop if stop is not None else threading.Event()
    with heartbeat.long_operation("loading the encoder and the robot"):
        enc = make_encoder(cfg.memory)
        robot = make_robot_for(cfg, robot_kind, robot_key, connect, seed, ident)
    try:
        core = ActorCore(enc, build_policy(enc.dim, len(robot.action_names), cfg.learner.fc_sizes,
                                           cfg.learner.gru_size), seed=seed)
        coverage = None
        if robot_kind == "sim":   # ground truth for the run's metrics only, never for learning
            from services.actor.sim.groundtruth import Coverage, GroundTruth
            s = cfg.sim
            with heartbeat.long_operation("building the ground truth"):
                coverage = Coverage(GroundTruth(robot.scene, s.occupancy_res, s.robot_radius,
                                                s.robot_height), s.coverage_cell)
        with ZenohBus.open(cfg.transport, connect, identity=ident) as bus:
            svc = ActorService(
                cfg, bus, robot, ident, core,
                after_step=None if coverage is None else lambda: coverage.visit(robot.x, robot.y),
                extra_metrics=None if coverage is None else lambda: {"coverage": coverage.value})
            run_service(svc, stop, idle_s=0.0, max_steps=max_steps)
        if coverage is not None:
            cov_dir = run_dir / "coverage"
            cov_dir.mkdir(parents=True, exist_ok=True)
            np.save(cov_dir / f"{ident}.npy", coverage.visited)
    finally:
        robot.close()
    return 0
