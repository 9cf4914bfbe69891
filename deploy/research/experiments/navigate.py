"""The label-using navigation baselines (paper §IV, Table II): bc, dagger, ppo_dense, ppo_sparse.

Each is an end-to-end goal-conditioned policy: DGMem's local policy network
(``models/policy.py``) over the same frozen encoder, fed the observation's feature and
the goal image's feature, with no graph and no navigator. They use ground truth by design --
an expert planner on the true map, geodesic distances -- which is why they live here and not in
the memory or learner cores (the layering tests keep those free of ground truth).

- ``bc``: behaviour cloning on ``experiment.bc_demos`` expert demonstrations (the paper's
  500), trained to convergence: early stopping on a held-out share of them.
- ``dagger`` (Ross et al. 2011): ``experiment.dagger_iterations`` rounds share the env-step
  budget; in round i the expert acts with probability beta_i = ``dagger_decay`` ** i (round 0:
  the expert alone, i.e. behaviour cloning), otherwise the policy samples its action, and the
  expert labels every visited state; after each round the policy is trained on all labels so
  far (``dagger_epochs`` passes).
- ``ppo_dense``: PPO with the simulator's dense reward (``services/actor/sim/reward.py``: the
  geodesic progress, a success bonus and a slack penalty; the Gymnasium environment's reward).
- ``ppo_sparse``: the same PPO with the success bonus alone.
- ``ppo_point``: not a baseline but the PPO baselines' sanity check: dense PPO told where
  the goal is (:func:`point_goal`, PointGoal's GPS + compass, in the goal feature's slot), so
  that PPO, the reward and the network are checked apart from recognising a goal image.
  Never in the main table, nor run unless named.
- ``random``: no training, a uniformly random action each step: the protocol's sanity
  reference. Under the oracle stop (below) a random walk already "arrives" wherever 500 steps
  pass within 1 m of the goal, so a baseline's success means something only above this row.

The expert is ``services/actor/sim/expert.py``, the ground-truth controller of ``dgmem eval
--oracle policy``. Training episodes are random start/goal pairs in the distance ranges of
``experiment.train_distance_bins`` (by default ``eval.distance_bins``), drawn from the cell's
seed (never the episode-set file's seed); an episode ends on arrival (geodesic <
``eval.success_distance``) or after ``eval.max_steps``.

Evaluation (:func:`evaluate_policy`): the house's episode-set file, the same success rule as
``dgmem eval`` (geodesic distance below ``eval.success_distance`` at the end). These policies
have no stop action, so an episode ends the moment the robot arrives: an oracle stop that DGMem
does not get (it must decide to stop itself) -- a choice in the baselines' favour. Actions are
sampled from the policy (a fixed generator per episode), as the navigator's local policy acts;
greedy end-to-end policies wedge against walls.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dgmem.common.config import LearnerConfig, learner_config, with_overrides
from dgmem.common.messages import Segment
from dgmem.models.encoders import make_encoder
from dgmem.models.policy import PolicyNet, policy_for
from dgmem.navigation.metrics import EpisodeResult, intervals, summarize
from dgmem.ops.config import FullConfig, default_full_config
from dgmem.ops.progressbar import ProgressBar
from dgmem.services.actor.sim.expert import Expert, Unreachable
from dgmem.services.actor.sim.groundtruth import GroundTruth
from dgmem.services.actor.sim.reward import DenseReward
from dgmem.services.actor.sim.world import make_robot
from dgmem.services.learner.checkpoint import atomic_write
from dgmem.services.learner.learner import Learner

NAV_BASELINES = ("bc", "dagger", "ppo_dense", "ppo_sparse", "random", "ppo_point")
PPO_METHODS = ("ppo_dense", "ppo_sparse", "ppo_point")
CURIOSITY_METHODS = ("rnd", "dp")
"""The exploration baselines whose policy PPO trains (on a curiosity reward)."""
RATE_METHODS = PPO_METHODS + CURIOSITY_METHODS
"""Every baseline whose PPO runs at ``experiment.ppo_lr``: a cell at another rate is another
cell (``__lr<x>``)."""
SANITY_ONLY = ("ppo_point",)
"""Methods that check a baseline's machinery, not ImageNav baselines: never in the main table
nor run by default (``ppo_point`` is told where the goal is)."""
Pose3 = tuple[float, float, float]


@functools.cache
def default_ppo_lr() -> float:
    """The shipped ``experiment.ppo_lr`` (common/default.toml), read once: a PPO cell's name
    and the report's main table mark only a rate other than this one."""
    return float(default_full_config().experiment.ppo_lr)


def ppo_learner_config(cfg: FullConfig, steps: int) -> LearnerConfig:
    """The learner's configuration for a baseline's PPO (:data:`RATE_METHODS`): the learner's
    own, at ``experiment.ppo_lr`` held constant when it is set (0: the learner's schedule,
    the paper's). DGMem's learner keeps the paper's rate; the baselines learned nothing at it
    here (docs/experiments.md, "The PPO baselines' learning rate")."""
    lc = learner_config(cfg, steps)
    if cfg.experiment.ppo_lr > 0:
        lc = dataclasses.replace(lc, lr=cfg.experiment.ppo_lr, lr_final=cfg.experiment.ppo_lr)
    return lc


@dataclass
class House:
    """One robot in one house with its ground truth, encoder and expert."""

    cfg: FullConfig
    robot: Any
    gt: GroundTruth
    enc: Any
    expert: Expert

    @classmethod
    def open(cls, cfg: FullConfig, seed: int) -> House:
        sim = cfg.sim
        robot = make_robot(sim, seed=seed)
        try:
            gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
            return cls(cfg, robot, gt, make_encoder(cfg.memory),
                       Expert.from_ground_truth(gt, sim.move_step, sim.turn_deg))
        except BaseException:
            robot.close()
            raise

    def close(self) -> None:
        self.robot.close()

    def distance(self, goal: Pose3) -> float:
        return self.gt.geodesic((self.robot.x, self.robot.y), goal[:2])

    def pose(self) -> Pose3:
        return (self.robot.x, self.robot.y, self.robot.yaw)

    def pairs(self, n: int, rng: np.random.Generator) -> list[tuple[Pose3, Pose3, float]]:
        from dgmem.navigation.episodes import draw_episodes
        bins = self.cfg.experiment.train_distance_bins or self.cfg.eval.distance_bins
        return draw_episodes(self.gt, n, list(bins), rng,
                         lambda x, y: not self.robot.collides(x, y))

    def start(self, s0: Pose3, goal: Pose3) -> tuple[np.ndarray, np.ndarray]:
        """Place the robot at ``s0``: (observation feature, goal feature)."""
        gimg = self.robot.render_at(*goal)
        obs = self.robot.place(*s0)
        f = self.enc.encode([obs.image, gimg])
        self.expert.reset()
        return f[0], f[1]

    def expert_action(self, goal: Pose3) -> int | None:
        """The expert's next action toward the goal position (None: there, or no plan)."""
        tol = 0.5 * self.cfg.eval.success_distance
        try:
            return self.expert.next_action(self.pose(), goal[:2], tol)
        except Unreachable:
            return None


def point_goal(pose: Pose3, goal: Pose3, dim: int) -> np.ndarray:
    """The goal as PointGoal gives it (GPS + compass; Savva et al. 2019), in the slot of the
    goal image's feature: [distance / 2 m, cos, sin of the bearing in the robot's frame], the
    rest zero. ``ppo_point``'s input: a task whose goal needs no recognising, so that PPO,
    the reward and the network are checked apart from image-goal conditioning."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    bearing = math.atan2(dy, dx) - pose[2]
    v = np.zeros(dim, np.float32)
    v[:3] = (math.hypot(dx, dy) / 2.0, math.cos(bearing), math.sin(bearing))
    return v


def _cell_seed(seed: int, role: int) -> np.random.Generator:
    """Training pairs never share the episode-set files' generator (seed 1 of ``draw_episodes``)."""
    return np.random.default_rng([seed, 7919, role])


# -- demonstrations and cloning -------------------------------------------------------------

@dataclass
class Trajectory:
    obs: np.ndarray        # [T, D]
    goal: np.ndarray       # [D]
    actions: np.ndarray    # [T] expert labels


def expert_demos(house: House, n: int, seed: int, log: Callable[[str], None] = print,
                 progress: bool = False) -> tuple[list[Trajectory], dict[str, float]]:
    """``n`` expert demonstrations between random pairs; (trajectories, stats). A pair the
    expert does not finish within ``eval.max_steps`` is replaced by a new one (counted)."""
    ec = house.cfg.eval
    rng = _cell_seed(seed, 1)
    out: list[Trajectory] = []
    failed = steps = 0
    bar = ProgressBar(n, "bc: expert demonstrations", "demo", enabled=progress)
    with bar:
        while len(out) < n:
            (s0, goal, _), = house.pairs(1, rng)
            f, g = house.start(s0, goal)
            obs, acts = [], []
            arrived = False
            for _ in range(ec.max_steps):
                if house.distance(goal) < ec.success_distance:
                    arrived = True
                    break
                a = house.expert_action(goal)
                if a is None:
                    break
                obs.append(f)
                acts.append(a)
                f = house.enc.encode([house.robot.act(a).observation.image])[0]
            steps += len(acts)
            if arrived and acts:
                out.append(Trajectory(np.stack(obs), g, np.array(acts, np.int64)))
                bar.set(len(out))
            elif not arrived:
                failed += 1
    return out, {"demos": len(out), "demo_steps": steps, "expert_failed": failed}


def _batches(trajs: list[Trajectory], size: int, rng: np.random.Generator | None
             ) -> list[dict[str, torch.Tensor]]:
    """Padded tensors of ``size`` trajectories each (shuffled when ``rng`` is given; sorted
    by length within a batch only to bound padding)."""
    order = np.arange(len(trajs)) if rng is None else rng.permutation(len(trajs))
    out = []
    for k in range(0, len(order), size):
        sel = [trajs[i] for i in order[k:k + size]]
        T = max(len(t.actions) for t in sel)
        D = sel[0].obs.shape[1]
        obs = np.zeros((len(sel), T, D), np.float32)
        acts = np.zeros((len(sel), T), np.int64)
        mask = np.zeros((len(sel), T), bool)
        for b, t in enumerate(sel):
            n = len(t.actions)
            obs[b, :n], acts[b, :n], mask[b, :n] = t.obs, t.actions, True
        goal = np.stack([t.goal for t in sel]).astype(np.float32)
        starts = np.zeros((len(sel), T), bool)
        starts[:, 0] = True
        out.append({"obs": torch.as_tensor(obs),
                    "goal": torch.as_tensor(goal)[:, None].expand(-1, T, -1).contiguous(),
                    "starts": torch.as_tensor(starts), "actions": torch.as_tensor(acts),
                    "mask": torch.as_tensor(mask)})
    return out


def clone_loss(net: PolicyNet, t: dict[str, torch.Tensor]) -> tuple[torch.Tensor, float]:
    """Mean cross-entropy to the expert's labels over real steps; (loss, accuracy)."""
    h0 = net.initial_state(t["obs"].shape[0])
    logits, _, _ = net(t["obs"], t["goal"], h0, t["starts"])
    logp = torch.log_softmax(logits, -1)
    m = t["mask"].to(logp.dtype)
    n = m.sum().clamp(min=1.0)
    ce = -(logp.gather(-1, t["actions"].unsqueeze(-1)).squeeze(-1) * m).sum() / n
    acc = float(((logits.argmax(-1) == t["actions"]).to(m.dtype) * m).sum() / n)
    return ce, acc


def fit_clone(net: PolicyNet, opt: torch.optim.Optimizer, trajs: list[Trajectory],
              epochs: int, batch: int, rng: np.random.Generator,
              holdout: list[Trajectory] | None = None, patience: int = 0
              ) -> dict[str, float]:
    """Cross-entropy passes over ``trajs``; with ``holdout``, early stopping: the weights of
    the best held-out loss are kept and training ends ``patience`` epochs after it."""
    best, best_state, since, ep = math.inf, None, 0, 0
    stats: dict[str, float] = {}
    val = _batches(holdout, batch, None) if holdout else []
    for ep in range(1, epochs + 1):
        net.train()
        losses = []
        for t in _batches(trajs, batch, rng):
            loss, _ = clone_loss(net, t)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            losses.append(float(loss.detach()))
        stats = {"epochs": ep, "train_ce": float(np.mean(losses))}
        if val:
            with torch.no_grad():
                vl = [clone_loss(net, t) for t in val]
            v = float(np.mean([float(x[0]) for x in vl]))
            stats.update(val_ce=v, val_accuracy=float(np.mean([x[1] for x in vl])))
            if v < best - 1e-4:
                best, since = v, 0
                best_state = {k: x.clone() for k, x in net.state_dict().items()}
            else:
                since += 1
                if patience and since >= patience:
                    break
    if best_state is not None:
        net.load_state_dict(best_state)
        stats["best_val_ce"] = best
    return stats


def _new_policy(cfg: FullConfig, dim: int, n_actions: int, seed: int) -> PolicyNet:
    torch.manual_seed(seed)
    lc = cfg.learner
    return policy_for(lc, dim, n_actions)


def train_bc(house: House, seed: int, log: Callable[[str], None] = print,
             progress: bool = False) -> tuple[PolicyNet, dict[str, object]]:
    x = house.cfg.experiment
    trajs, stats = expert_demos(house, x.bc_demos, seed, log, progress)
    n_val = max(1, int(round(x.bc_holdout * len(trajs)))) if x.bc_holdout > 0 else 0
    rng = np.random.default_rng([seed, 2])
    order = rng.permutation(len(trajs))
    hold = [trajs[i] for i in order[:n_val]]
    train_set = [trajs[i] for i in order[n_val:]] or hold
    net = _new_policy(house.cfg, house.enc.dim, len(house.robot.action_names), seed)
    opt = torch.optim.Adam(net.parameters(), lr=x.bc_lr)
    fit = fit_clone(net, opt, train_set, x.bc_max_epochs, x.bc_batch, rng, hold or None,
                    x.bc_patience)
    log(f"bc: {len(trajs)} demonstrations ({stats['demo_steps']} steps), "
        f"{fit['epochs']} epochs, held-out CE {fit.get('best_val_ce', math.nan):.3f}")
    return net, {**stats, **fit, "env_steps": int(stats["demo_steps"])}


def train_dagger(house: House, steps: int, seed: int, log: Callable[[str], None] = print,
                 progress: bool = False, trace: list[tuple] | None = None,
                 ckpt: Path | None = None) -> tuple[PolicyNet, dict[str, object]]:
    """DAgger with a beta-mixture: ``steps`` env steps in ``dagger_iterations`` rounds.
    ``trace`` (tests): gets (round, pose, expert label, policy's action, executed) per step.
    ``ckpt``: written after every round (the policy, its optimizer, every label so far and
    both generators' states) and resumed from, so a killed cell loses at most the round it
    was in, and its resumed run is the run it would have been (every episode starts afresh
    from a sampled pair, so a round boundary holds no robot state)."""
    cfg, x, ec = house.cfg, house.cfg.experiment, house.cfg.eval
    n_actions = len(house.robot.action_names)
    net = _new_policy(cfg, house.enc.dim, n_actions, seed)
    opt = torch.optim.Adam(net.parameters(), lr=x.bc_lr)
    rng = _cell_seed(seed, 3)
    act_gen = torch.Generator().manual_seed(seed)
    data: list[Trajectory] = []
    done = first = 0
    per_round = max(1, steps // x.dagger_iterations)
    stats: dict[str, object] = {}
    plan = {"steps": steps, "iterations": x.dagger_iterations, "decay": x.dagger_decay,
            "epochs": x.dagger_epochs, "lr": x.bc_lr, "batch": x.bc_batch}
    if ckpt is not None and ckpt.is_file():
        state = torch.load(ckpt, weights_only=True)
        if state.get("plan") != plan:
            log(f"{ckpt}: a DAgger run of another plan ({state.get('plan')}); starting again")
        else:
            net.load_state_dict(state["model"])
            opt.load_state_dict(state["optimizer"])
            rng.bit_generator.state = state["rng"]
            act_gen.set_state(state["act_gen"])
            data = _unpack_trajectories(state["data"])
            done, first, stats = int(state["done"]), int(state["rounds"]), dict(state["stats"])
            log(f"resumed {ckpt} after {first} rounds at {done} steps")
    bar = ProgressBar(steps, "dagger", "step", enabled=progress)
    with bar:
        bar.set(done)
        for i in range(first, x.dagger_iterations):
            beta = x.dagger_decay ** i
            end = steps if i == x.dagger_iterations - 1 else min(steps, done + per_round)
            labelled = 0
            net.eval()
            while done < end:
                (s0, goal, _), = house.pairs(1, rng)
                f, g = house.start(s0, goal)
                h = net.initial_state(1)
                obs, labels = [], []
                for t in range(ec.max_steps):
                    if done >= end or house.distance(goal) < ec.success_distance:
                        break
                    label = house.expert_action(goal)
                    a_net, _, _, h = net.act(torch.as_tensor(f)[None], torch.as_tensor(g)[None],
                                             h, torch.tensor([t == 0]), generator=act_gen)
                    if label is not None:
                        obs.append(f)
                        labels.append(label)
                    a = label if label is not None and rng.random() < beta else int(a_net[0])
                    if trace is not None:
                        trace.append((i, house.pose(), label, int(a_net[0]), a))
                    f = house.enc.encode([house.robot.act(a).observation.image])[0]
                    done += 1
                    bar.set(done)
                if labels:
                    data.append(Trajectory(np.stack(obs), g, np.array(labels, np.int64)))
                    labelled += len(labels)
            fit = fit_clone(net, opt, data, x.dagger_epochs, x.bc_batch, rng)
            stats = {"rounds": i + 1, "labels": sum(len(t.actions) for t in data), **fit}
            if ckpt is not None:
                _save(ckpt, {"plan": plan, "model": net.state_dict(),
                             "optimizer": opt.state_dict(), "rng": rng.bit_generator.state,
                             "act_gen": act_gen.get_state(), "data": _pack_trajectories(data),
                             "done": done, "rounds": i + 1, "stats": stats})
            log(f"dagger round {i}: beta {beta:.3f}, {labelled} labels, {done} steps, "
                f"CE {fit['train_ce']:.3f}")
    return net, {**stats, "env_steps": done}


def _pack_trajectories(trajs: list[Trajectory]) -> dict[str, torch.Tensor]:
    """Trajectories as four tensors (a checkpoint that ``torch.load(weights_only=True)``
    reads back)."""
    if not trajs:
        return {}
    return {"obs": torch.from_numpy(np.concatenate([t.obs for t in trajs])),
            "lengths": torch.tensor([len(t.actions) for t in trajs], dtype=torch.int64),
            "goals": torch.from_numpy(np.stack([t.goal for t in trajs])),
            "actions": torch.from_numpy(np.concatenate([t.actions for t in trajs]))}


def _unpack_trajectories(packed: dict[str, torch.Tensor]) -> list[Trajectory]:
    if not packed:
        return []
    obs, actions = packed["obs"].numpy(), packed["actions"].numpy()
    ends = np.cumsum(packed["lengths"].numpy())
    return [Trajectory(obs[e - n:e], g, actions[e - n:e])
            for n, e, g in zip(packed["lengths"].numpy(), ends, packed["goals"].numpy())]


def train_ppo(house: House, robots: list[Any], steps: int, seed: int, sparse: bool,
              ckpt: Path | None = None, log: Callable[[str], None] = print,
              progress: bool = False, point: bool = False
              ) -> tuple[PolicyNet, dict[str, object]]:
    """PPO on the dense (or, ``sparse``, success-only) ImageNav reward; ``robots`` (one per
    actor, ``house.robot`` among them) share the budget. Resumes from ``ckpt``. ``point``:
    the goal input is :func:`point_goal` at every step instead of the goal image's feature
    (``ppo_point``, dense reward)."""
    name = "ppo_point" if point else "ppo_sparse" if sparse else "ppo_dense"
    cfg, ec = house.cfg, house.cfg.eval
    rc = cfg.reward if not sparse else with_overrides(cfg, reward={"progress": 0.0,
                                                                   "slack": 0.0}).reward
    lc = ppo_learner_config(cfg, steps)
    n_actions = len(house.robot.action_names)
    learner = Learner(lc, house.enc.dim, n_actions, lc.beta, seed)
    episode = 0
    if ckpt is not None and ckpt.is_file():
        state = torch.load(ckpt, weights_only=True)
        if float(state.get("lr", -1.0)) != lc.lr:
            # a run at another learning rate (or before the rate was recorded): resuming it
            # would score that run under this cell's rate
            log(f"{ckpt}: trained at learning rate {state.get('lr', 'unrecorded')}, not "
                f"{lc.lr:g}; starting again")
        else:
            learner.load_state_dict(state["learner"])
            episode = int(state["episode"])
            log(f"resumed {ckpt} at {learner.c.env_steps} steps")
    n = len(robots)
    rewards = [DenseReward(rc, ec.success_distance) for _ in range(n)]
    goals: list[Pose3] = [(0.0, 0.0, 0.0)] * n
    gfeat: list[np.ndarray] = [np.zeros(house.enc.dim, np.float32)] * n
    feats: list[np.ndarray] = [np.zeros(house.enc.dim, np.float32)] * n
    t_ep = [0] * n
    successes: list[bool] = []
    lengths: list[int] = []          # steps per finished episode: learning shows as fewer
    shortest: list[float] = []       # each episode's geodesic start-goal distance in moves

    def new_episode(i: int) -> None:
        nonlocal episode
        rng = _cell_seed(seed, 1000 + episode)
        episode += 1
        (s0, goal, d), = house.pairs(1, rng)
        r = robots[i]
        gimg = r.render_at(*goal)
        obs = r.place(*s0)
        f = house.enc.encode([obs.image, gimg])
        feats[i], gfeat[i], goals[i] = f[0], f[1], goal
        if point:
            gfeat[i] = point_goal(s0, goal, house.enc.dim)
        rewards[i].reset(d)
        t_ep[i] = 0
        shortest.append(d / cfg.sim.move_step)

    for i in range(n):
        new_episode(i)
    hs = [learner.net.initial_state(1) for _ in range(n)]
    starts = [True] * n
    act_gen = torch.Generator().manual_seed(seed + learner.c.updates)
    bar = ProgressBar(steps, name, "step",
                      initial=learner.c.env_steps, enabled=progress)
    with bar:
        while learner.c.env_steps < steps:
            h0s = [h.clone() for h in hs]
            bufs: list[list[tuple]] = [[] for _ in range(n)]
            for _ in range(lc.nsteps):
                for i, r in enumerate(robots):
                    a, logp, v, hs[i] = learner.net.act(
                        torch.as_tensor(feats[i])[None], torch.as_tensor(gfeat[i])[None],
                        hs[i], torch.tensor([starts[i]]), generator=act_gen)
                    obs = r.act(int(a[0])).observation
                    t_ep[i] += 1
                    d = house.gt.geodesic((r.x, r.y), goals[i][:2])
                    terms = rewards[i].step(d)
                    trunc = not terms.arrived and t_ep[i] >= ec.max_steps
                    bufs[i].append((feats[i], gfeat[i], int(a[0]), float(logp[0]),
                                    float(v[0]), terms.total, starts[i], terms.arrived, trunc))
                    starts[i] = False
                    if terms.arrived or trunc:
                        successes.append(terms.arrived)
                        lengths.append(t_ep[i])
                        new_episode(i)
                        starts[i] = True
                    else:
                        feats[i] = house.enc.encode([obs.image])[0]
                        if point:
                            gfeat[i] = point_goal((r.x, r.y, r.yaw), goals[i], house.enc.dim)
            segs = []
            for i, b in enumerate(bufs):
                T = len(b)
                _, _, boot, _ = learner.net.act(torch.as_tensor(feats[i])[None],
                                                torch.as_tensor(gfeat[i])[None], hs[i],
                                                torch.tensor([starts[i]]))
                segs.append(Segment(
                    obs=np.stack([s[0] for s in b]), goal=np.stack([s[1] for s in b]),
                    actions=np.array([s[2] for s in b], np.int64),
                    logp=np.array([s[3] for s in b], np.float32),
                    values=np.array([s[4] for s in b], np.float32),
                    rewards=np.array([s[5] for s in b], np.float32),
                    starts=np.array([s[6] for s in b], bool),
                    dones=np.array([s[7] for s in b], bool),
                    truncs=np.array([s[8] for s in b], bool),
                    versions=np.full(T, learner.c.version, np.int64),
                    h0=h0s[i][0].numpy().copy(), bootstrap=float(boot[0]), actor=f"ppo{i}"))
            learner.update(segs)
            bar.set(learner.c.env_steps)
            if ckpt is not None and learner.c.updates % max(1, cfg.train.checkpoint_every) == 0:
                _save(ckpt, {"learner": learner.state_dict(), "episode": episode,
                             "lr": lc.lr})
            if learner.c.updates % 20 == 0:
                recent = successes[-100:]
                log(f"{name}: {learner.c.env_steps} steps, "
                    f"training success {np.mean(recent) if recent else 0.0:.2f} "
                    f"({len(successes)} episodes)")
    if ckpt is not None:
        _save(ckpt, {"learner": learner.state_dict(), "episode": episode, "lr": lc.lr})
    recent, first = successes[-100:], successes[:100]
    return learner.net, {"env_steps": learner.c.env_steps, "updates": learner.c.updates,
                         "lr": lc.lr, "lr_final": lc.lr_final, "lr_ran": ran_lr(learner),
                         "train_episodes": len(successes),
                         "train_success_first100": float(np.mean(first)) if first else 0.0,
                         "train_success_last100": float(np.mean(recent)) if recent else 0.0,
                         "train_steps_first100": _mean(lengths[:100]),
                         "train_steps_last100": _mean(lengths[-100:]),
                         "train_shortest_moves_mean": _mean(shortest)}


def ran_lr(learner: Learner) -> float:
    """The rate the policy's optimizer took its last step at: what the run did, read from the
    optimizer itself, so a row cannot claim a rate its training did not use."""
    return float(learner.opt.param_groups[0]["lr"])


def _mean(xs: list[int] | list[float]) -> float:
    return round(float(np.mean(xs)), 1) if xs else 0.0


def _save(path: Path, state: dict[str, Any]) -> None:
    import io
    buf = io.BytesIO()
    torch.save(state, buf)
    atomic_write(path, buf.getvalue())


# -- evaluation -----------------------------------------------------------------------------

class RandomPolicy:
    """The ``random`` reference: :meth:`PolicyNet.act`'s interface, a uniform action."""

    def __init__(self, n_actions: int, gru_size: int = 1) -> None:
        self.n_actions, self.gru_size = int(n_actions), int(gru_size)

    def eval(self) -> RandomPolicy:
        return self

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        return torch.zeros(batch, self.gru_size)

    def act(self, obs: torch.Tensor, goal: torch.Tensor, h: torch.Tensor,
            start: torch.Tensor | None = None, greedy: bool = False,
            generator: torch.Generator | None = None
            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        a = torch.randint(self.n_actions, (obs.shape[0],), generator=generator)
        lp = torch.full((obs.shape[0],), -math.log(self.n_actions))
        return a, lp, torch.zeros(obs.shape[0]), h


def evaluate_policy(house: House, net: PolicyNet | RandomPolicy,
                    episodes: list[tuple[Pose3, Pose3, float]], seed: int = 0,
                    progress: bool = False, desc: str = "eval", point: bool = False
                    ) -> dict[str, object]:
    """The end-to-end policy on ``episodes`` (start, goal, geodesic): the success rule of
    ``dgmem eval``; the episode ends on arrival (oracle stop) or after ``eval.max_steps``.
    ``point``: the goal input is :func:`point_goal` at every step (``ppo_point``)."""
    ec = house.cfg.eval
    net.eval()
    results, per = [], []
    bar = ProgressBar(len(episodes), desc, "episode", enabled=progress)
    with bar:
        for k, (s0, goal, d) in enumerate(episodes):
            gen = torch.Generator().manual_seed(seed * 100_003 + k)
            f, g = house.start(s0, goal)
            h = net.initial_state(1)
            path, steps = 0.0, 0
            dist = house.distance(goal)
            while steps < ec.max_steps and not dist < ec.success_distance:
                if point:
                    g = point_goal(house.pose(), goal, house.enc.dim)
                a, _, _, h = net.act(torch.as_tensor(f)[None], torch.as_tensor(g)[None], h,
                                     torch.tensor([steps == 0]), generator=gen)
                p0 = (house.robot.x, house.robot.y)
                f = house.enc.encode([house.robot.act(int(a[0])).observation.image])[0]
                path += math.dist(p0, (house.robot.x, house.robot.y))
                steps += 1
                dist = house.distance(goal)
            r = EpisodeResult(d, path, dist, steps, dist < ec.success_distance,
                              ec.success_distance)
            results.append(r)
            per.append({"episode": k, "success": r.success, "spl": round(r.spl, 3),
                        "dts": round(dist, 3), "steps": steps})
            bar.set(k + 1)
    out: dict[str, object] = dict(summarize(results))
    out.update(intervals(results))
    out["per_episode"] = per
    return out


def run_baseline(cfg: FullConfig, method: str, steps: int, seed: int, cell_dir: Path,
                 episodes: list[tuple[Pose3, Pose3, float]], log: Callable[[str], None] = print,
                 progress: bool = False) -> dict[str, object]:
    """Train ``method`` in ``cfg.sim``'s house and score it on ``episodes``."""
    if method not in NAV_BASELINES:
        raise ValueError(f"unknown navigation baseline {method!r}")
    t0 = time.time()
    torch.set_num_threads(1)
    cell_dir.mkdir(parents=True, exist_ok=True)
    house = House.open(cfg, seed)
    extra: list[Any] = []
    try:
        net: PolicyNet | RandomPolicy
        stats: dict[str, object]
        if method == "random":
            net, stats = RandomPolicy(len(house.robot.action_names)), {"env_steps": 0}
        elif method == "bc":
            net, stats = train_bc(house, seed, log, progress)
        elif method == "dagger":
            net, stats = train_dagger(house, steps, seed, log, progress,
                                      ckpt=cell_dir / "checkpoint.pt")
        else:
            for i in range(1, cfg.train.actors):
                extra.append(make_robot(cfg.sim, seed=seed + i))
            net, stats = train_ppo(house, [house.robot, *extra], steps, seed,
                                   method == "ppo_sparse", cell_dir / "checkpoint.pt", log,
                                   progress, point=method == "ppo_point")
        train_s = time.time() - t0
        if isinstance(net, PolicyNet):
            _save(cell_dir / "policy.pt", {"model": net.state_dict()})
        r = evaluate_policy(house, net, episodes, seed, progress, f"eval {method}",
                            point=method == "ppo_point")
    finally:
        for e in extra:
            e.close()
        house.close()
    return {**r, "train": stats, "train_s": round(train_s, 1),
            "wall_s": round(time.time() - t0, 1)}
