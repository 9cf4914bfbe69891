"""Exploration cells (paper §IV, its coverage figure): DGMem against four baselines.

Every method drives the same robots (``train.actors`` of them, made by
``dgmem.ops.train.make_world`` with the same seeds, at the house's spawn) through the same
:class:`dgmem.common.robot.Robot` interface, for the same number of environment steps (all actors
together). Coverage is the paper's metric: the share of the house's reachable 0.25 m cells
(``sim.coverage_cell``) that any robot has entered, sampled every
``experiment.coverage_every`` steps into a curve.

- ``random``: a uniformly random action every step.
- ``straight``: MoveAhead always; after a collision, a random rotation -- a uniformly random
  number of turns (1 to one short of a full circle) in a random direction, one turn per step
  (the paper's definition: "always MoveAhead, a random rotation on collision").
- ``rnd`` / ``dp``: PPO on a curiosity reward (``deploy/research/baselines/rnd.py``,
  ``deploy/research/baselines/curiosity.py``) with DGMem's policy network and encoder, the goal
  input held at zero; one endless episode, like DGMem (paper §III-A).
- ``dgmem``: ``dgmem train`` itself; its curve is the coverage the run logs after every PPO
  update (``train_log.jsonl``).

The coverage ground truth only measures; no method reads it.
"""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dgmem.common.config import with_overrides
from dgmem.common.messages import Segment
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.models.encoders import make_encoder
from dgmem.ops.config import FullConfig
from dgmem.ops.progressbar import ProgressBar
from dgmem.ops.train import World, make_world, train
from dgmem.research.baselines.curiosity import ForwardDynamics
from dgmem.research.baselines.rnd import RND
from dgmem.research.experiments.navigate import ppo_learner_config, ran_lr
from dgmem.services.learner.learner import Learner

EXPLORE_METHODS = ("random", "straight", "rnd", "dp", "dgmem")


class Straight:
    """The ``straight`` baseline's rule, for one robot: MoveAhead until a collision, then a
    random rotation of 1 to ``turns_per_circle - 1`` turns in one random direction."""

    def __init__(self, turns_per_circle: int, rng: np.random.Generator) -> None:
        if turns_per_circle < 2:
            raise ValueError(f"turns_per_circle must be >= 2, got {turns_per_circle}")
        self.turns_per_circle = int(turns_per_circle)
        self.rng = rng
        self.pending: list[int] = []

    def act(self, collided: bool) -> int:
        """The next action, given whether the last one collided."""
        if collided and not self.pending:
            k = int(self.rng.integers(1, self.turns_per_circle))
            self.pending = [TURN_LEFT if self.rng.random() < 0.5 else TURN_RIGHT] * k
        return self.pending.pop(0) if self.pending else MOVE_AHEAD


class Curve:
    """Coverage samples every ``every`` environment steps (and the first and last)."""

    def __init__(self, every: int, coverage: Callable[[], float]) -> None:
        self.every, self.coverage = int(every), coverage
        self.points: list[list[float]] = [[0, round(coverage(), 5)]]
        self.next = self.every

    def at(self, steps: int, force: bool = False) -> None:
        if steps >= self.next or (force and self.points[-1][0] != steps):
            self.points.append([steps, round(self.coverage(), 5)])
            while self.next <= steps:
                self.next += self.every


def _scene_cfg(cfg: FullConfig, preset: str, seed: int) -> FullConfig:
    return with_overrides(cfg, sim={"preset": preset, "scene_file": ""}, train={"seed": seed})


def explore_cell(cfg: FullConfig, preset: str, method: str, steps: int, seed: int, run_dir: Path,
                 progress: bool = False, log: Callable[[str], None] = print
                 ) -> dict[str, object]:
    """One exploration cell: ``method`` in ``preset`` for ``steps`` environment steps with
    ``train.seed = seed``; returns the row (final coverage and the curve)."""
    if method not in EXPLORE_METHODS:
        raise ValueError(f"unknown exploration method {method!r}")
    cfg = _scene_cfg(cfg, preset, seed)
    t0 = time.time()
    if method == "dgmem":
        # A resumed run restarts its robots at the spawn and its coverage raster empty: its
        # curve is not one run's coverage. So a run is read only if it ran in one go (the
        # navigation table's run of the same key, or this cell's own); else this cell trains
        # its own run from the start, leaving the navigation table's partial one as it is.
        own = run_dir.with_name(run_dir.name + "__coverage")
        for d in (run_dir, own):
            summary = _summary(d)
            if int(summary.get("env_steps", 0)) >= steps and \
                    not summary.get("resumed_at_steps"):
                run_dir = d
                log(f"{d}: trained already ({summary['env_steps']} steps), reading its log")
                break
        else:
            if any((run_dir / f).exists() for f in ("checkpoint.pt", "summary.json", "graph.db")):
                run_dir = own
                if own.exists():
                    log(f"{own}: an interrupted coverage run, starting it again")
                    shutil.rmtree(own)
            summary = train(cfg, run_dir, preset, steps, log=log, progress=progress,
                            progress_desc=f"explore dgmem {preset}", total=True)
        points = [[0, 0.0]]
        with open(run_dir / "train_log.jsonl") as f:
            for line in f:
                row = json.loads(line)
                points.append([int(row["env_steps"]), float(row["coverage"])])
        final = float(summary["coverage"])
        if points[-1][0] != summary["env_steps"]:
            points.append([int(summary["env_steps"]), final])
        extra = {"nodes": summary["nodes"], "run_dir": str(run_dir)}
    else:
        world = make_world(cfg, preset, cfg.train.actors, seed)
        try:
            points, stats = _run_baseline(cfg, world, method, steps, seed, progress, preset)
        finally:
            for r in world.robots:
                r.close()
        final = points[-1][1]
        extra = dict(stats)
    return {"method": method, "preset": preset, "seed": seed, "steps": steps,
            "actors": cfg.train.actors, "coverage": round(final, 4),
            "curve": points, "wall_s": round(time.time() - t0, 1), **extra}


def _summary(run_dir: Path) -> dict[str, Any]:
    path = run_dir / "summary.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _run_baseline(cfg: FullConfig, world: World, method: str, steps: int, seed: int,
                  progress: bool, preset: str) -> tuple[list[list[float]], dict[str, Any]]:
    """Step every robot in turn (as ``dgmem train`` does) until ``steps`` are spent; the
    curve, and for a curiosity baseline ``lr_ran`` (its policy's rate, :func:`ran_lr`) and
    ``policy`` (what its policy did along the run, :func:`_curiosity`)."""
    rng = np.random.default_rng(seed)
    robots = world.robots
    n = len(robots)
    curve = Curve(cfg.experiment.coverage_every, world.coverage)
    bar = ProgressBar(steps, f"explore {method} {preset}", "step", enabled=progress)
    done = 0
    stats: dict[str, Any] = {}
    with bar:
        if method in ("random", "straight"):
            turns = max(2, round(360.0 / cfg.sim.turn_deg))
            rules = [Straight(turns, np.random.default_rng([seed, i])) for i in range(n)]
            collided = [False] * n
            n_actions = world.n_actions
            while done < steps:
                for i, r in enumerate(robots):
                    a = int(rng.integers(n_actions)) if method == "random" \
                        else rules[i].act(collided[i])
                    collided[i] = r.act(a).observation.collided
                    world.visit(i)
                    done += 1
                curve.at(done)
                bar.set(done)
        else:
            done, stats["lr_ran"], stats["policy"] = _curiosity(cfg, world, method, steps,
                                                                seed, curve, bar)
    curve.at(done, force=True)
    return curve.points, stats


def _policy_point(steps: int, actions: np.ndarray, rewards: np.ndarray, n_actions: int,
                  update: dict[str, float]) -> dict[str, Any]:
    """What a curiosity policy did in one update's segments: each action's share, the mean
    intrinsic reward of each action (None where it was not taken: which actions the
    curiosity model pays for), and the policy's entropy after the update."""
    counts = np.bincount(actions, minlength=n_actions)
    return {"steps": steps,
            "actions": np.round(counts / max(1, len(actions)), 4).tolist(),
            "reward_by_action": [round(float(rewards[actions == a].mean()), 5) if counts[a]
                                 else None for a in range(n_actions)],
            "reward_mean": round(float(rewards.mean()), 5) if len(rewards) else None,
            "entropy": round(float(update["entropy"]), 4) if "entropy" in update else None}


def _curiosity(cfg: FullConfig, world: World, method: str, steps: int, seed: int, curve: Curve,
               bar: ProgressBar) -> tuple[int, float, list[dict[str, Any]]]:
    """PPO on RND or DP rewards over DGMem's encoder and policy network (goal input zero),
    one segment of ``learner.nsteps`` steps per robot per update, at the PPO baselines' rate
    (``experiment.ppo_lr``); the steps taken, the rate its optimizer ran at, and per update
    the share of each action its robots took, the policy's entropy and the mean intrinsic
    reward: a curiosity policy that stops covering new ground shows why there (a policy that
    learned to turn in place, say), where the coverage curve only shows that it stopped."""
    torch.manual_seed(seed)
    x, lc = cfg.experiment, ppo_learner_config(cfg, steps)
    enc = make_encoder(cfg.memory)
    n = len(world.robots)
    learner = Learner(lc, enc.dim, world.n_actions, lc.beta, seed)
    model: RND | ForwardDynamics = RND(enc.dim, lr=x.curiosity_lr, seed=seed,
                                       discount=lc.discount) if method == "rnd" \
        else ForwardDynamics(enc.dim, world.n_actions, lr=x.curiosity_lr, seed=seed,
                             discount=lc.discount)
    feats = enc.encode([r.observe().image for r in world.robots])
    zero = torch.zeros(1, enc.dim)
    hs = [learner.net.initial_state(1) for _ in range(n)]
    h0s = [h.clone() for h in hs]
    bufs: list[list[tuple]] = [[] for _ in range(n)]
    starts = [True] * n
    done = 0
    policy: list[dict[str, Any]] = []
    while done < steps:
        acts = []
        for i in range(n):
            a, logp, v, hs[i] = learner.net.act(torch.as_tensor(feats[i])[None], zero, hs[i],
                                                torch.tensor([starts[i]]))
            acts.append((int(a[0]), float(logp[0]), float(v[0])))
        images = []
        for i, r in enumerate(world.robots):
            images.append(r.act(acts[i][0]).observation.image)
            world.visit(i)
            done += 1
        nxt = enc.encode(images)
        for i in range(n):
            act, lp, val = acts[i]
            rew = model.reward(nxt[i]) if isinstance(model, RND) \
                else model.reward(feats[i], act, nxt[i])
            bufs[i].append((feats[i], act, lp, val, rew, starts[i], nxt[i]))
            starts[i] = False
        feats = nxt
        curve.at(done)
        bar.set(done)
        if len(bufs[0]) >= lc.nsteps or done >= steps:
            segs = []
            for i, b in enumerate(bufs):
                T = len(b)
                _, _, boot, _ = learner.net.act(torch.as_tensor(feats[i])[None], zero, hs[i])
                segs.append(Segment(
                    obs=np.stack([s[0] for s in b]), goal=np.zeros((T, enc.dim), np.float32),
                    actions=np.array([s[1] for s in b], np.int64),
                    logp=np.array([s[2] for s in b], np.float32),
                    values=np.array([s[3] for s in b], np.float32),
                    rewards=np.array([s[4] for s in b], np.float32),
                    starts=np.array([s[5] for s in b], bool), dones=np.zeros(T, bool),
                    truncs=np.zeros(T, bool), versions=np.full(T, learner.c.version, np.int64),
                    h0=h0s[i][0].numpy().copy(), bootstrap=float(boot[0]),
                    actor=f"{method}{i}"))
            up = learner.update(segs)
            policy.append(_policy_point(done, np.concatenate([s.actions for s in segs]),
                                        np.concatenate([s.rewards for s in segs]),
                                        world.n_actions, up))
            obs = np.concatenate([s.obs for s in segs])
            if isinstance(model, RND):
                model.fit(np.concatenate([np.stack([s[6] for s in b]) for b in bufs]),
                          x.curiosity_epochs)
            else:
                model.fit(obs, np.concatenate([s.actions for s in segs]),
                          np.concatenate([np.stack([s[6] for s in b]) for b in bufs]),
                          x.curiosity_epochs)
            bufs = [[] for _ in range(n)]
            h0s = [h.clone() for h in hs]
    return done, ran_lr(learner), policy
