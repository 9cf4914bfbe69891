"""``dgmem bench learner``: PPO + imitation samples/s against bare forward + backward.

One learner update = ``epochs`` PPO epochs over B segments of ``nsteps`` steps, plus (the
cadence forced to every update) one imitation phase of ``il_epochs`` passes over one batch of
edge trajectories. The baseline runs the same network's forward + backward (a plain sum loss,
no optimiser bookkeeping) over exactly the same tensors the same number of times. The ratio
says how much the loss bookkeeping (GAE, masks, clipping, KL to the old policy, Adam, grad
clipping) costs on top of the network itself. Rounds alternate to share machine noise.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np
import torch

from dgmem.common.config import Config
from dgmem.common.messages import ImitationBatch, Segment
from dgmem.common.robot import ACTION_NAMES
from dgmem.services.learner.imitation import batch_tensors
from dgmem.services.learner.learner import Learner


def _segments(rng: np.random.Generator, B: int, T: int, D: int, H: int) -> list[Segment]:
    segs = []
    for b in range(B):
        starts = rng.random(T) < 0.02
        starts[0] = True
        segs.append(Segment(
            obs=rng.standard_normal((T, D)).astype(np.float32),
            goal=rng.standard_normal((T, D)).astype(np.float32),
            actions=rng.integers(3, size=T), logp=np.full(T, -1.0986, np.float32),
            values=rng.standard_normal(T).astype(np.float32),
            rewards=rng.standard_normal(T).astype(np.float32), starts=starts,
            dones=rng.random(T) < 0.01, truncs=np.zeros(T, bool), versions=np.zeros(T, np.int64),
            h0=np.zeros(H, np.float32), actor=f"bench{b}"))
    return segs


def _il_batch(rng: np.random.Generator, B: int, T: int, D: int) -> ImitationBatch:
    return ImitationBatch(obs=rng.standard_normal((B, T, D)).astype(np.float32),
                          goal=rng.standard_normal((B, D)).astype(np.float32),
                          actions=rng.integers(3, size=(B, T)), mask=np.ones((B, T), bool))


def run(cfg: Config, feature_dim: int, actors: int, rounds: int, threads: int,
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """``progress(done, total)``: called after each round, outside its timed parts."""
    torch.set_num_threads(threads)
    lc = dataclasses.replace(cfg.learner, il_every=1)
    learner = Learner(lc, feature_dim, len(ACTION_NAMES), cfg.learner.beta, seed=0)
    net = learner.net
    rng = np.random.default_rng(0)
    T, H = lc.nsteps, lc.gru_size
    segs = _segments(rng, actors, T, feature_dim, H)
    il = _il_batch(rng, lc.il_batch_size, 16, feature_dim)
    # what the baseline feeds: the same tensors as the PPO batch and the IL batch
    obs = torch.as_tensor(np.stack([s.obs for s in segs]))
    goal = torch.as_tensor(np.stack([s.goal for s in segs]))
    starts = torch.as_tensor(np.stack([s.starts for s in segs]))
    h0 = torch.zeros(actors, H)
    ilt = batch_tensors(il)
    il_h0 = torch.zeros(il.obs.shape[0], H)
    samples = lc.epochs * actors * T + lc.il_epochs * int(il.mask.sum())
    def fresh() -> None:  # acted by the current policy, so no step is dropped as stale
        for s in segs:
            s.versions[:] = learner.c.version

    fresh()
    learner.update(segs, [il])                 # warm-up
    full = bare = 0.0
    for _r in range(rounds):
        fresh()
        t0 = time.perf_counter()
        learner.update(segs, [il])
        full += time.perf_counter() - t0
        t0 = time.perf_counter()
        for _e in range(lc.epochs):
            logits, v, _ = net(obs, goal, h0, starts)
            (logits.sum() + v.sum()).backward()
        for _e in range(lc.il_epochs):
            logits, v, _ = net(ilt["obs"], ilt["goal"], il_h0, ilt["starts"])
            (logits.sum() + v.sum()).backward()
        net.zero_grad(set_to_none=True)
        bare += time.perf_counter() - t0
        if progress is not None:
            progress(_r + 1, rounds)
    assert learner.c.dropped_stale == 0, "the bench must train on every step"
    sps = samples * rounds / full
    raw = samples * rounds / bare
    return {"bench": "learner", "feature_dim": feature_dim, "actors": actors, "nsteps": T,
            "threads": threads, "samples_per_update": samples, "samples_per_s": round(sps, 1),
            "raw_samples_per_s": round(raw, 1), "ratio": round(sps / raw, 3)}
