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
``train_log.jsonl`` (one row per PPO update), and TensorBoard event files under
``tensorboard/`` (``train/``: this loop's rows and the learning curve; ``learner/``: the
learner service's losses; ``common/scalars.py``).
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, cast

import numpy as np
import torch

from dgmem.common.bus import LocalBus
from dgmem.common.config import (
    Config,
    SimChange,
    save_config,
    with_overrides,
    without_house_changes,
)
from dgmem.common.errors import InvalidInput
from dgmem.common.robot import Robot
from dgmem.common.runs import GRIDWORLD
from dgmem.common.scalars import Scalars, tb_dir
from dgmem.models.policy import policy_for
from dgmem.services.actor.core import ActorCore
from dgmem.services.actor.house_changes import HouseChanges, actor_file, house_change_events
from dgmem.services.actor.service import ActorService
from dgmem.services.learner.checkpoint import atomic_write
from dgmem.services.learner.service import LearnerService
from dgmem.services.memory.runs import open_memory
from dgmem.services.memory.service import MemoryService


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
    """``actors`` x ``sim.envs_per_actor`` robots, actor i's envs at indices
    ``i*K .. i*K + K-1`` (in a house each at the spawn, seeded as ``dgmem up``'s actor i seeds
    its env k: ``dgmem.services.actor.run.env_seed``; in the GridWorld K grids per actor)."""
    from dgmem.services.actor.run import env_seed
    envs = cfg.sim.envs_per_actor
    if scene == GRIDWORLD:
        from dgmem.services.actor.sim.gridworld import FourRooms
        g = cfg.gridworld
        grids = [FourRooms(g.size, (g.spawn[0], g.spawn[1]), g.cell_size)
                 for _ in range(actors * envs)]
        counts = np.zeros(grids[0].n_states, np.int64)
        counts[grids[0].state] += len(grids)

        def visit(i: int) -> None:
            counts[grids[i].state] += 1

        def reset(i: int) -> None:
            grids[i].place(grids[i].spawn[0] * g.size + grids[i].spawn[1])

        return World(cast(list[Robot], grids), lambda: float((counts > 0).mean()), visit, reset,
                     counts)
    from dgmem.services.actor.sim.groundtruth import Coverage, GroundTruth
    from dgmem.services.actor.sim.world import make_robot
    robots = []
    try:
        for i in range(actors):
            for k in range(envs):
                robots.append(make_robot(cfg.sim, seed=env_seed(seed + i, k)))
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
    of every actor, i.e. of each of its ``sim.envs_per_actor`` envs, then the memory, then the
    learner)."""

    def __init__(self, cfg: Config, run_dir: Path, world: World, scene: str) -> None:
        self.cfg, self.world = cfg, world
        self.step0 = 0                  # steps before this process: see ``env_steps``
        self.run_step0 = 0              # the run's steps before this process (its checkpoint)
        self.bus = LocalBus()
        lc, seed = cfg.learner, cfg.train.seed
        blind = without_house_changes(cfg)      # the memory and learner never see the schedule
        mem = open_memory(blind, run_dir, scene=scene, n_actions=world.n_actions)
        enc = mem.encoder
        self.actors: list[ActorService] = []
        try:
            self.memory = MemoryService(blind, self.bus, run_dir, mem=mem,
                                        n_actions=world.n_actions)
            # actors before the learner: they receive its first broadcast like every later one
            self.envs = K = cfg.sim.envs_per_actor
            for i in range(len(world.robots) // K):
                core = ActorCore(enc, policy_for(lc, enc.dim, world.n_actions),
                                 seed=seed + i, envs=K, explore_eps=lc.explore_eps)
                self.actors.append(ActorService(
                    cfg, self.bus, world.robots[i * K:(i + 1) * K], f"actor{i}", core,
                    after_step=functools.partial(self._visit, i * K)))
            self.learner = LearnerService(blind, self.bus, run_dir, feature_dim=enc.dim,
                                          n_actions=world.n_actions)
        except BaseException:
            mem.close()
            raise

    def split_budget(self, steps: int) -> None:
        """Give each actor its share of the ``steps`` env steps still to run, as ``dgmem up``
        splits ``--steps`` (the first ``steps % actors`` get one more), so that a run ends on
        exactly ``steps`` whatever ``sim.envs_per_actor`` is: an actor's last step steps
        only the envs within its share."""
        left = max(0, steps - self.env_steps)
        n = len(self.actors)
        for i, a in enumerate(self.actors):
            a.budget = a.steps + left // n + (i < left % n)

    def _visit(self, first: int, k: int) -> None:
        self.world.visit(first + k)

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
            for k in range(self.envs):
                self.world.reset(i * self.envs + k)
            a.rename(f"actor{i}-e{episode}")

    def schedule_changes(self, changes: Sequence[SimChange], run_dir: Path,
                         log: Callable[[str], None]) -> None:
        """Every actor applies the house's changes to its robots on the run's exact count
        (:mod:`dgmem.services.actor.house_changes`), as a stack's actor does on its clock."""
        for a in self.actors:
            a.changes = HouseChanges(changes, a.robots, run_dir, log, actor_file(a.ident))
            a.run_clock = lambda: self.run_steps

    @property
    def run_steps(self) -> int:
        """The run's global env-step count, a resumed run's earlier steps included: what a
        change's ``at_step`` counts."""
        return self.run_step0 + sum(a.steps for a in self.actors)

    @property
    def env_steps(self) -> int:
        """Steps of the run: ``step0`` (a resumed whole-length run, ``train(total=True)``:
        the steps its checkpoint holds) plus the actors' steps since this process started."""
        return self.step0 + sum(a.steps for a in self.actors)

    def bad_messages(self) -> dict[str, int]:
        """Messages dropped by the three services so far, by reason."""
        out: dict[str, int] = {}
        for bad in [self.memory.bad, self.learner.bad] + [a.bad for a in self.actors]:
            for reason, n in bad.counts.items():
                out[reason] = out.get(reason, 0) + n
        return out


    def close(self) -> None:
        try:
            for a in self.actors:
                a.close()
            self.learner.close()
        finally:
            self.memory.close()


class RewardTerms:
    """The parts of DGMem's reward (r^d distance, r^n novelty, r^s success; paper Eq. 3-5)
    summed since the last :meth:`take`: ``dgmem train`` only, tapped from its in-process
    DGMem's ``reward`` (the stack's memory publishes the total alone). A reading, never a
    change: the reward returned is DGMem's own."""

    def __init__(self, mem) -> None:  # noqa: ANN001 - a DGMem
        self.sums = {"distance": 0.0, "novelty": 0.0, "success": 0.0}
        self.n = 0
        inner = mem.reward

        def reward(actor_id, result):  # noqa: ANN001, ANN202 - DGMem.reward's signature
            r = inner(actor_id, result)
            self.sums["distance"] += r.distance
            self.sums["novelty"] += r.novelty
            self.sums["success"] += r.success
            self.n += 1
            return r

        mem.reward = reward

    def take(self) -> dict[str, float]:
        """Mean of each term per goal-directed step since the last call."""
        out = {f"reward_{k}": v / self.n for k, v in self.sums.items()} if self.n else {}
        self.sums = dict.fromkeys(self.sums, 0.0)
        self.n = 0
        return out


def train(cfg: Config, run_dir: Path, scene: str, steps: int,
          log: Callable[[str], None] = print, episode_steps: int = 0,
          on_world: Callable[[World], None] | None = None,
          eval_every: int = 0, progress: bool = False,
          progress_desc: str = "train", total: bool = False) -> dict[str, object]:
    """Train for ``steps`` environment steps (all actors); resume from ``run_dir`` if it holds
    a checkpoint. Returns the summary also written to ``run_dir/summary.json``.

    A resumed run trains ``steps`` *more* (``dgmem train --steps``), unless ``total``: then
    ``steps`` is the run's whole length, counted as the steps its checkpointed learner has
    consumed, and a resumed run trains only what is left, under the learning-rate schedule of
    the whole length (the experiment runner's cells: a killed cell ends on its budget, as one
    that ran in one go). Its summary's ``env_steps``, ``train_log.jsonl`` and scalars then
    count the whole run's steps, and ``resumed_at_steps`` says where this part began.

    ``eval_every`` > 0 (houses only): every so many environment steps, and at the end, the
    navigator is evaluated on the live graph and policy (:func:`curve_point`) and a row is
    appended to ``run_dir/eval_curve.jsonl``: the learning curve.

    ``progress``: a progress bar on stderr (a terminal), else plain periodic lines
    (:mod:`dgmem.ops.progressbar`); ``log`` lines are printed around it."""
    if eval_every < 0:
        raise InvalidInput(f"--eval-every must be >= 0, got {eval_every}")
    if eval_every and scene == "gridworld":
        raise InvalidInput("--eval-every evaluates houses; GridWorld runs use dgmem gridworld")
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = with_overrides(cfg, train={"steps": steps})     # the run's length: the lr schedule's
    save_config(cfg, run_dir / "config.toml")
    (run_dir / "scene.txt").write_text(scene + "\n")
    torch.set_num_threads(1)
    if cfg.sim.changes:
        if scene == GRIDWORLD:
            raise InvalidInput("sim.changes change a house; the GridWorld has none")
        from dgmem.services.actor.sim.world import check_schedule
        check_schedule(cfg.sim)
    world = make_world(cfg, scene, cfg.train.actors, cfg.train.seed)
    try:
        trainer = Trainer(cfg, run_dir, world, scene)
        try:
            trainer.run_step0 = trainer.learner.learner.c.env_steps
            if cfg.sim.changes:
                trainer.schedule_changes(cfg.sim.changes, run_dir, log)
            if total:
                trainer.step0 = trainer.learner.learner.c.env_steps
                _drop_log_rows_after(run_dir / "train_log.jsonl", trainer.step0)
            summary = _loop(cfg, run_dir, trainer, steps, log, episode_steps, eval_every,
                            scene, progress, progress_desc)
            if total:
                summary["resumed_at_steps"] = trainer.step0
            if cfg.sim.changes:
                summary["house_changes"] = house_change_events(run_dir)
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


def curve_point(cfg: Config, tr: Trainer, scene: str, run_dir: Path) -> dict[str, object]:
    """One point of the learning curve: ``eval.curve_episodes`` ImageNav episodes with the
    live graph and a copy of the live policy, in a robot of its own. The episodes are the
    first of the house's shipped episode set (``navigation/episodes/<scene>.json``) when it
    matches this layout, else drawn from ``eval.curve_seed``."""
    import copy

    from dgmem.evaluation.evaluate import _run_episodes
    from dgmem.navigation.episodes import EPISODE_DIR, load_episode_set
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.world import make_robot
    ec, sim = cfg.eval, cfg.sim
    t0 = time.time()
    policy = copy.deepcopy(tr.learner.learner.net)
    robot = make_robot(sim, seed=ec.curve_seed)
    try:
        fixed, source = None, f"seed {ec.curve_seed}"
        path = EPISODE_DIR / f"{scene}.json"
        if path.is_file():
            gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
            try:
                fixed = load_episode_set(path, gt, scene)[1][:ec.curve_episodes]
                source = str(path.name)
            except InvalidInput:
                fixed = None
        r = _run_episodes(cfg, sim, tr.memory.mem, policy, robot, ec.curve_episodes,
                          ec.curve_seed, None, frozenset(), run_dir, fixed, plots=False)
    finally:
        robot.close()
    return {"env_steps": tr.env_steps, "version": tr.learner.learner.c.version,
            "episodes": r["episodes"], "episode_source": source,
            **{k: round(float(r[k]), 4) for k in ("success", "spl", "dts")},  # type: ignore[arg-type]
            "nodes": tr.memory.mem.graph.n, "wall_s": round(time.time() - t0, 1)}


def _drop_log_rows_after(path: Path, steps: int) -> None:
    """Forget the rows a killed run logged after its last checkpoint: a whole-length resumed
    run steps them again, and its log stays one run's history."""
    if not path.is_file():
        return
    lines = path.read_text().splitlines(keepends=True)
    keep = [ln for ln in lines if ln.strip() and json.loads(ln)["env_steps"] <= steps]
    if len(keep) != len(lines):
        atomic_write(path, "".join(keep).encode())


def _last_curve_step(path: Path) -> int:
    """The env steps of the last point of a learning curve; 0 when it has none."""
    try:
        rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    except (OSError, ValueError):
        return 0
    return max((int(r.get("env_steps", 0)) for r in rows if isinstance(r, dict)), default=0)


def _loop(cfg: Config, run_dir: Path, tr: Trainer, steps: int, log: Callable[[str], None],
          episode_steps: int, eval_every: int = 0, scene: str = "", progress: bool = False,
          progress_desc: str = "train") -> dict[str, object]:
    from dgmem.ops.progressbar import ProgressBar
    bar = ProgressBar(steps, progress_desc, "step", initial=tr.env_steps, enabled=progress)
    scalars = Scalars(tb_dir(run_dir, "train"), purge_step=tr.env_steps)
    try:
        with bar:                       # an error: no closing progress line, only its own
            return _rounds(cfg, run_dir, tr, steps, bar.log(log), episode_steps, eval_every,
                           scene, bar, scalars, RewardTerms(tr.memory.mem))
    finally:
        scalars.close()


def _rounds(cfg: Config, run_dir: Path, tr: Trainer, steps: int, log: Callable[[str], None],
            episode_steps: int, eval_every: int, scene: str, bar, scalars: Scalars,
            terms: RewardTerms) -> dict[str, object]:
    lr, mem, coach = tr.learner.learner, tr.memory.mem, tr.memory.coach
    if lr.c.updates:
        log(f"resumed from {tr.learner.ckpt} at version {lr.c.version}, "
            f"{lr.c.env_steps} steps")
    t0 = time.time()
    rounds = 0
    reward_mark = tr.memory.reward_mark()
    next_eval = (tr.env_steps // eval_every + 1) * eval_every if eval_every else 0
    if eval_every and tr.step0:
        # a resumed whole-length run (``total``) counts from the run's start: the curve
        # already holds the points up to where it stopped (the learner's checkpointed count
        # can lag the last point by the steps of one round), so none is taken twice
        done = _last_curve_step(run_dir / "eval_curve.jsonl")
        next_eval = max(next_eval, (done // eval_every + 1) * eval_every)

    eval_s = 0.0

    def curve() -> None:
        nonlocal eval_s
        row = curve_point(cfg, tr, scene, run_dir)
        eval_s += float(row["wall_s"])  # type: ignore[arg-type]
        with open(run_dir / "eval_curve.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        scalars.add({k: row[k] for k in ("success", "spl", "dts", "episodes")},
                    int(row["env_steps"]), "eval")  # type: ignore[call-overload]
        log(f"eval at step {row['env_steps']}: success {row['success']:.3f} SPL "
            f"{row['spl']:.3f} DTS {row['dts']:.2f} m ({row['episodes']} episodes)")

    tr.split_budget(steps)
    with open(run_dir / "train_log.jsonl", "a") as log_f:
        while tr.env_steps < steps:
            if eval_every and tr.env_steps >= next_eval:
                mem.flush()
                curve()
                next_eval += eval_every
            if episode_steps and rounds and rounds % episode_steps == 0 and tr.world.reset:
                tr.reset_episode(rounds // episode_steps)
            rounds += 1
            updated = tr.round()
            bar.set(tr.env_steps)
            if not updated:
                continue
            stats = tr.learner.last_stats or {}
            reward_mean = tr.memory.reward_mean_since(reward_mark)
            reward_mark = tr.memory.reward_mark()
            st = mem.stats()
            row = {"env_steps": tr.env_steps, "version": lr.c.version,
                   "nodes": st["nodes"], "edges": st["edges"],
                   "coverage": round(tr.world.coverage(), 4),
                   "success_rate": round(coach.success_rate(), 3),
                   "goal_hops": coach.goal_hops,       # the curriculum's radius (0: off)
                   "reward_mean": round(reward_mean, 4),
                   "steps_per_s": round((tr.env_steps - tr.step0) / max(1e-9, time.time() - t0),
                                        1),
                   "imitation_batches": tr.learner.imitation_per_update[-1],
                   # edge trust (0 while memory.edge_fail_limit = 0): attempts failed, removed
                   "edge_failures": coach.trust.failures, "edges_distrusted": coach.trust.removed,
                   **{k: round(v, 4) for k, v in stats.items()
                      if k != "version" and math.isfinite(v)}}
            log_f.write(json.dumps(row) + "\n")
            log_f.flush()
            bad = tr.bad_messages()
            scalars.add({**{k: v for k, v in row.items() if k not in stats},  # learner's own
                         **terms.take(), "dropped_stale_total": lr.c.dropped_stale,
                         "bad_messages": sum(bad.values()),
                         **{f"bad_messages/{k}": v for k, v in bad.items()}},
                        tr.env_steps, "train")
            recent = tr.learner.recent
            learning = (f"entropy {recent.get('entropy', 0.0):.2f} IL acc "
                        f"{recent.get('il_accuracy', 0.0):.2f}")
            bar.set(tr.env_steps, note=f"v{lr.c.version} nodes {row['nodes']} coverage "
                                       f"{row['coverage']:.3f} {learning}")
            log(f"step {tr.env_steps}: v{lr.c.version} nodes {row['nodes']} edges "
                f"{row['edges']} coverage {row['coverage']:.3f} success "
                f"{row['success_rate']:.2f} {learning}")
    mem.flush()
    if eval_every:
        curve()                                  # the end of the run is always on the curve
    wall = time.time() - t0 - eval_s             # training only: the curve has its own time
    return {"env_steps": tr.env_steps, "wall_s": round(wall, 1),
            **({"eval_s": round(eval_s, 1)} if eval_every else {}),
            "steps_per_s": round((tr.env_steps - tr.step0) / max(1e-9, wall), 1),
            "nodes": 0, "edges": 0, "coverage": round(tr.world.coverage(), 4),
            "policy_version": lr.c.version, "success_rate": round(coach.success_rate(), 3),
            "dropped_stale": lr.c.dropped_stale,
            # steps the learner dropped as acted by a policy too old (learner.max_policy_lag):
            # K envs finish their segments together, so K x actors segments wait per round
            "dropped_stale_fraction": round(lr.c.dropped_stale / max(1, lr.c.env_steps), 4),
            "envs_per_actor": tr.envs, "encoder": mem.encoder.name}
