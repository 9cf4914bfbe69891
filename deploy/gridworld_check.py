"""``dgmem gridworld``: the paper's didactic example (§IV, Fig. 4 and Table I).

1. Exploration from a fixed spawn with limited episode time: DGMem (novelty goals, DGMem
   rewards, PPO + imitation — the full ``dgmem train`` loop) against RND (Burda et al. 2018:
   PPO on random-network-distillation curiosity), the same step budget and episodes for both.
   Reported: coverage of the 256 states and the entropy of the state-visit distribution
   relative to uniform, with a heatmap PNG each.
2. Navigation: the hierarchical navigator (§III-E) with DGMem's graph and the trained policy,
   over start/goal pairs of reachable states. The GridWorld's views are exact, so a subgoal is
   reached, and the goal recognised, on an exact view match (cosine >= 0.999), and the best
   visual match localizes (``eval.sim_margin`` 0: the value's choice between look-alikes is for
   houses; here it sent 4-7 of the 256 goal views to nodes in other rooms: 3,000 pairs on three
   trained runs, success 1.000 / 0.976 / 0.984 -> 0.995 / 0.999 / 0.995, SPL 0.920 / 0.908 /
   0.940 -> 0.922 / 0.939 / 0.960 without it); success means ending on the goal state; SPL
   uses cells moved against the BFS shortest path.

The check trains with the ``dgmem train`` loop and its config, except the values in
``DIDACTIC_LEARNING`` (those still at their defaults; ``--set`` wins): the paper trains 1M
steps, this check a budget of 40,000, so imitation gets more of each update (docs/learning.md,
"GridWorld check", has the measurements behind each value).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch

from common.config import Config
from common.rollout import Segment
from services.actor.sim.gridworld import FourRooms
from services.learner.learner import Learner
from services.learner.metrics import EpisodeResult, summarize
from services.learner.rnd import RND


# Learning values for the didactic budget (docs/learning.md, "GridWorld check"). With the
# defaults (one imitation batch every second update, lr 1e-4) a 20,000-step run makes ~25
# imitation gradient steps and the local policy replays few of its own demonstrations;
# 8 batches x 4 epochs after every update at lr 3e-4 fit them (accuracy ~1.0) while PPO keeps
# exploring (coverage 0.95). 16 x 8 or lr 5e-4 collapsed the policy's entropy (0.003 / 0.2)
# and with it exploration (coverage 0.56 / 0.72).
DIDACTIC_LEARNING = {"train": {"imitation_batches": 8},
                     "learner": {"il_every": 1, "il_epochs": 4, "lr": 3e-4}}
# A subgoal is an edge of one to three cells: 8 steps without reaching it means lost (the
# house default, 40, would spend most of the 64-step episode on one failed subgoal).
SUBGOAL_BUDGET = 8


def didactic_config(cfg: Config) -> Config:
    """``cfg`` with ``DIDACTIC_LEARNING`` where ``cfg`` still has the default value."""
    from common.config import load_config, with_overrides
    base = load_config(None, [])
    sections: dict[str, dict[str, object]] = {}
    for sec, values in DIDACTIC_LEARNING.items():
        for key, value in values.items():
            if getattr(getattr(cfg, sec), key) == getattr(getattr(base, sec), key):
                sections.setdefault(sec, {})[key] = value
    return with_overrides(cfg, **sections) if sections else cfg


def visit_stats(counts: np.ndarray) -> dict[str, float]:
    p = counts / max(1, counts.sum())
    nz = p[p > 0]
    entropy = float(-(nz * np.log(nz)).sum())
    return {"coverage": float((counts > 0).mean()),
            "entropy_ratio": entropy / math.log(len(counts))}


def heatmap(counts: np.ndarray, size: int, title: str) -> np.ndarray:
    grid = counts.reshape(size, size).astype(np.float64)
    v = np.log1p(grid) / max(1e-9, np.log1p(grid).max())
    img = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    img = cv2.resize(img, (size * 24, size * 24), interpolation=cv2.INTER_NEAREST)
    h = size // 2 * 24
    cv2.line(img, (h, 0), (h, size * 24), (200, 200, 200), 1)
    cv2.line(img, (0, h), (size * 24, h), (200, 200, 200), 1)
    bar = np.full((28, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img], 0)


def rnd_explore(cfg: Config, encoder, seed: int) -> np.ndarray:
    """State-visit counts of PPO + RND curiosity under the didactic protocol."""
    g, lc = cfg.gridworld, cfg.learner
    torch.manual_seed(seed)
    learner = Learner(lc, encoder.dim, 4, cfg.memory.beta, seed)
    rnd = RND(encoder.dim, seed=seed)
    envs = [FourRooms(g.size, tuple(g.spawn), g.cell_size) for _ in range(cfg.train.actors)]
    feats = encoder.encode([envs[0].image_of(s) for s in range(envs[0].n_states)])
    counts = np.zeros(envs[0].n_states, np.int64)
    counts[envs[0].state] += len(envs)
    zero = torch.zeros(1, encoder.dim)
    hs = [learner.net.initial_state(1) for _ in envs]
    bufs: list[list[tuple]] = [[] for _ in envs]
    h0s = [h.clone() for h in hs]
    starts = [True] * len(envs)
    steps = rounds = 0
    while steps < g.budget:
        if rounds and rounds % g.episode_steps == 0:
            for i, e in enumerate(envs):
                e.place(e.spawn[0] * g.size + e.spawn[1])
                starts[i] = True
        rounds += 1
        for i, e in enumerate(envs):
            f = feats[e.state]
            a, logp, v, hs[i] = learner.net.act(torch.as_tensor(f)[None], zero, hs[i],
                                                torch.tensor([starts[i]]))
            e.act(int(a[0]))
            counts[e.state] += 1
            steps += 1
            r = rnd.reward(feats[e.state])
            bufs[i].append((f, int(a[0]), float(logp[0]), float(v[0]), r, starts[i]))
            starts[i] = False
        if len(bufs[0]) >= lc.nsteps:
            segs = []
            for i, b in enumerate(bufs):
                T = len(b)
                last_episode_step = rounds % g.episode_steps == 0
                segs.append(Segment(
                    obs=np.stack([x[0] for x in b]), goal=np.zeros((T, encoder.dim), np.float32),
                    actions=np.array([x[1] for x in b], np.int64),
                    logp=np.array([x[2] for x in b], np.float32),
                    values=np.array([x[3] for x in b], np.float32),
                    rewards=np.array([x[4] for x in b], np.float32),
                    starts=np.array([x[5] for x in b], bool), dones=np.zeros(T, bool),
                    truncs=np.array([x[5] for x in b[1:]] + [last_episode_step], bool),
                    versions=np.full(T, learner.c.version, np.int64),
                    h0=h0s[i][0].numpy().copy(), bootstrap=float(b[-1][3])))
            learner.update(segs)
            rnd.fit(np.concatenate([s.obs for s in segs]))
            bufs = [[] for _ in envs]
            h0s = [h.clone() for h in hs]
    return counts


def navigation_table(run_dir: Path, cfg: Config, pairs: int, seed: int) -> dict[str, float]:
    from deploy.evaluate import DGMemView, load_run
    from services.learner.navigator import Navigator
    rcfg, _, mem, policy = load_run(run_dir)
    try:
        g = rcfg.gridworld
        env = FourRooms(g.size, tuple(g.spawn), g.cell_size)
        feats = mem.encoder.encode([env.image_of(s) for s in range(env.n_states)])
        ec = dataclasses.replace(rcfg.eval, reach_cos=0.999, stop_cos=0.999, sim_margin=0.0,
                                 max_steps=4 * g.size,
                                 subgoal_budget=min(rcfg.eval.subgoal_budget, SUBGOAL_BUDGET))
        nav = Navigator(DGMemView(mem), policy, ec)
        memo: dict[int, int] = {}
        plain = nav.localize

        def localize(obs: np.ndarray) -> int:    # views are exact: cache per state
            key = hash(obs.tobytes())
            if key not in memo:
                memo[key] = plain(obs)
            return memo[key]

        nav.localize = localize  # type: ignore[method-assign]
        all_pairs = [(s, t) for s in range(env.n_states) for t in range(env.n_states) if s != t]
        rng = np.random.default_rng(seed)
        if 0 < pairs < len(all_pairs):
            idx = rng.choice(len(all_pairs), size=pairs, replace=False)
            chosen = [all_pairs[k] for k in idx]
        else:
            chosen = all_pairs
        dist = {s: env.distances_from(s) for s in {t for _, t in chosen}}
        results = []
        for s, t in chosen:
            env.place(s)
            nav.reset(feats[t])
            moved = steps = 0
            stopped = False
            while steps < ec.max_steps:
                a = nav.step(feats[env.state])
                if a is None:
                    stopped = True
                    break
                before = env.state
                env.act(a)
                moved += env.state != before
                steps += 1
            d = dist[t]
            results.append(EpisodeResult(float(d[s]), float(moved), float(d[env.state]), steps,
                                         stopped, success_distance=1.0))
        out = summarize(results)
        out["nodes"] = mem.graph.n
        out["pairs"] = len(chosen)
        return out
    finally:
        mem.close()


def run(cfg: Config, out: Path | None, pairs: int, seed: int, log=print) -> dict[str, object]:
    from deploy.train import train
    from services.memory.encoders import make_encoder
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="dgmem-gridworld-")
        out = Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    cfg = didactic_config(cfg)
    try:
        captured: dict[str, np.ndarray] = {}
        g = cfg.gridworld
        log(f"DGMem exploration: {g.budget} steps, episodes of {g.episode_steps} from {g.spawn}")
        summary = train(cfg, out / "dgmem_run", "gridworld", g.budget, log=lambda m: None,
                        episode_steps=g.episode_steps,
                        on_world=lambda w: captured.setdefault("counts", w.visits.copy()))
        counts_dgmem = captured["counts"]
        log("RND exploration: the same budget and episodes")
        enc = make_encoder(dataclasses.replace(cfg.memory, encoder=g.encoder))
        counts_rnd = rnd_explore(cfg, enc, seed)
        sd, sr = visit_stats(counts_dgmem), visit_stats(counts_rnd)
        for name, c, st in (("dgmem", counts_dgmem, sd), ("rnd", counts_rnd, sr)):
            img = heatmap(c, g.size, f"{name}: coverage {st['coverage']:.2f}, "
                                     f"entropy/uniform {st['entropy_ratio']:.2f}")
            cv2.imwrite(str(out / f"visits_{name}.png"), img)
        log("navigation over start/goal pairs")
        nav = navigation_table(out / "dgmem_run", cfg, pairs, seed)
        return {"nodes": nav["nodes"], "success": round(nav["success"], 4),
                "spl": round(nav["spl"], 4), "pairs": nav["pairs"],
                "coverage_dgmem": round(sd["coverage"], 4), "coverage_rnd": round(sr["coverage"], 4),
                "entropy_dgmem": round(sd["entropy_ratio"], 4),
                "entropy_rnd": round(sr["entropy_ratio"], 4),
                "budget": g.budget, "episode_steps": g.episode_steps,
                "train": summary, "out": None if tmp else str(out)}
    finally:
        if tmp is not None:
            tmp.cleanup()
