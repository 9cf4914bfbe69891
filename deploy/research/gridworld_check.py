"""``dgmem gridworld``: the paper's didactic example (§IV, Fig. 4 and Table I).

1. Exploration from a fixed spawn with limited episode time: DGMem (novelty goals, DGMem
   rewards, PPO + imitation — the full ``dgmem train`` loop) against RND (Burda et al. 2018:
   PPO on random-network-distillation curiosity), the same step budget and episodes for both.
   Reported: coverage of the 256 states and the entropy of the state-visit distribution
   relative to uniform, with a heatmap PNG each.
2. Navigation: the hierarchical navigator (§III-E) with DGMem's graph and the trained policy,
   over start/goal pairs of reachable states; success means ending on the goal state, SPL uses
   cells moved against the BFS shortest path.

The check's own values — more imitation per update for its short budget, exact view matches
for navigation — are the profile ``deploy/research/config/gridworld.toml``, laid under the user's
``--config`` and ``--set`` by :func:`load_gridworld_config`; the file says why each is there
and docs/learning.md ("GridWorld check") has the measurements.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch

from dgmem.common.config import Config
from dgmem.common.messages import Segment
from dgmem.navigation.metrics import EpisodeResult, summarize
from dgmem.ops.config import load_full_config
from dgmem.ops.progressbar import ProgressBar
from dgmem.research.baselines.rnd import RND
from dgmem.services.actor.sim.gridworld import FourRooms
from dgmem.services.learner.learner import Learner

GRIDWORLD_PROFILE = Path(__file__).resolve().parent / "config" / "gridworld.toml"


def load_gridworld_config(path: str | Path | None = None,
                          overrides: Sequence[str] = ()) -> Config:
    """The check's config: the defaults, then ``GRIDWORLD_PROFILE``, then the user's file and
    ``--set`` overrides (which always win)."""
    return load_full_config(path, overrides, profiles=[GRIDWORLD_PROFILE])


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


def rnd_explore(cfg: Config, encoder, seed: int, progress: bool = False) -> np.ndarray:
    """State-visit counts of PPO + RND curiosity under the didactic protocol."""
    g, lc = cfg.gridworld, cfg.learner
    torch.manual_seed(seed)
    envs = [FourRooms(g.size, (g.spawn[0], g.spawn[1]), g.cell_size)
            for _ in range(cfg.train.actors)]
    learner = Learner(lc, encoder.dim, len(envs[0].action_names), cfg.learner.beta, seed)
    rnd = RND(encoder.dim, seed=seed)
    feats = encoder.encode([envs[0].image_of(s) for s in range(envs[0].n_states)])
    counts = np.zeros(envs[0].n_states, np.int64)
    counts[envs[0].state] += len(envs)
    zero = torch.zeros(1, encoder.dim)
    hs = [learner.net.initial_state(1) for _ in envs]
    bufs: list[list[tuple]] = [[] for _ in envs]
    h0s = [h.clone() for h in hs]
    starts = [True] * len(envs)
    steps = rounds = 0
    bar = ProgressBar(g.budget, "gridworld: RND", "step", enabled=progress)
    while steps < g.budget:
        bar.set(steps)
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
                    h0=h0s[i][0].numpy().copy(), bootstrap=float(b[-1][3]), actor=f"rnd{i}"))
            learner.update(segs)
            rnd.fit(np.concatenate([s.obs for s in segs]))
            bufs = [[] for _ in envs]
            h0s = [h.clone() for h in hs]
    bar.set(steps)
    bar.close()
    return counts


def navigation_table(run_dir: Path, cfg: Config, pairs: int, seed: int,
                     progress: bool = False) -> dict[str, float]:
    from dgmem.evaluation.evaluate import DGMemView, load_run
    from dgmem.navigation.navigator import Navigator
    rcfg, _, mem, policy = load_run(run_dir)
    try:
        g = rcfg.gridworld
        env = FourRooms(g.size, (g.spawn[0], g.spawn[1]), g.cell_size)
        feats = mem.encoder.encode([env.image_of(s) for s in range(env.n_states)])
        ec = rcfg.eval            # the run's, so the check's profile (exact view matches)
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
        results: list[EpisodeResult] = []
        bar = ProgressBar(len(chosen), "gridworld: navigation", "pair", enabled=progress)
        for s, t in chosen:
            bar.set(len(results))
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
        bar.set(len(results))
        bar.close()
        out = summarize(results)
        out["nodes"] = mem.graph.n
        out["pairs"] = len(chosen)
        return out
    finally:
        mem.close()


def run(cfg: Config, out: Path | None, pairs: int, seed: int, log=print,
        progress: bool = False) -> dict[str, object]:
    """The check under ``cfg`` as given: build it with :func:`load_gridworld_config` for the
    didactic profile. Heatmaps and the DGMem run land in ``out`` (a temporary directory when
    None); returns the figures ``dgmem gridworld`` prints."""
    from dgmem.models.encoders import make_encoder
    from dgmem.ops.train import train
    tmp = None
    if out is None:
        tmp = tempfile.TemporaryDirectory(prefix="dgmem-gridworld-")
        out = Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    try:
        captured: dict[str, np.ndarray] = {}
        g = cfg.gridworld
        log(f"DGMem exploration: {g.budget} steps, episodes of {g.episode_steps} from {g.spawn}")

        def keep_visits(world) -> None:
            captured.setdefault("counts", world.visits.copy())

        summary = train(cfg, out / "dgmem_run", "gridworld", g.budget, log=lambda m: None,
                        episode_steps=g.episode_steps, on_world=keep_visits,
                        progress=progress, progress_desc="gridworld: DGMem")
        counts_dgmem = captured["counts"]
        log("RND exploration: the same budget and episodes")
        enc = make_encoder(dataclasses.replace(cfg.memory, encoder=g.encoder))
        counts_rnd = rnd_explore(cfg, enc, seed, progress)
        sd, sr = visit_stats(counts_dgmem), visit_stats(counts_rnd)
        for name, c, st in (("dgmem", counts_dgmem, sd), ("rnd", counts_rnd, sr)):
            img = heatmap(c, g.size, f"{name}: coverage {st['coverage']:.2f}, "
                                     f"entropy/uniform {st['entropy_ratio']:.2f}")
            cv2.imwrite(str(out / f"visits_{name}.png"), img)
        log("navigation over start/goal pairs")
        nav = navigation_table(out / "dgmem_run", cfg, pairs, seed, progress)
        return {"nodes": nav["nodes"], "success": round(nav["success"], 4),
                "spl": round(nav["spl"], 4), "pairs": nav["pairs"],
                "coverage_dgmem": round(sd["coverage"], 4),
                "coverage_rnd": round(sr["coverage"], 4),
                "entropy_dgmem": round(sd["entropy_ratio"], 4),
                "entropy_rnd": round(sr["entropy_ratio"], 4),
                "budget": g.budget, "episode_steps": g.episode_steps,
                "train": summary, "out": None if tmp else str(out)}
    finally:
        if tmp is not None:
            tmp.cleanup()
