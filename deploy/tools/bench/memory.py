"""``dgmem bench memory``: observations ingested per second at 1k, 10k and 100k nodes.

An observation's ingestion is everything :meth:`DGMem.observe` does with a ready feature:
input checks, localization, the admission check and the edge update (encoding is the
encoder's cost and is measured by ``dgmem bench encoder``). Graphs are bulk-loaded with
synthetic nodes - random unit features, positions spread at ``density`` nodes per m^2 (the
scripted walks of the tests give 5-8 per m^2) - and ``actors`` random walkers then stream
observations: each step moves 0.25 m or turns, and sees the nearest node's feature plus
noise (cosine ~0.9, so it localizes) or, with probability ``novel``, a new view (admitted).

The baseline, in the same run, is a bare numpy brute-force nearest neighbour over the same
feature matrix (``argmax(F @ q)``), the cost any visual-only localization would pay. The same
stream is also ingested ``actors`` observations at a time, one of each walker, through
:meth:`DGMem.check_batch` (an actor process's K envs in one ``obs_batch``:
``obs_per_s_batched``). Graphs of
at most 10k nodes are also ingested into an SQLite store (``obs_per_s_sqlite``).

With ``ann=True`` (``--ann``), sizes above ``memory.ann_threshold`` also time pose-less visual
localization through the HNSW index: build time, queries/s and recall@1 against brute force.
Random features are HNSW's hardest case (no low-dimensional structure); real place features
vary smoothly with pose and are easier.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from dgmem.common.config import Config
from dgmem.models.encoders import make_encoder
from dgmem.models.encoders.base import l2_normalise
from dgmem.services.memory import DGMem, SqliteStore
from dgmem.services.memory.record import Reading


def synthetic_graph(n: int, dim: int, density: float, rng: np.random.Generator
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    side = math.sqrt(n / density)
    xy = rng.uniform(0, side, size=(n, 2))
    poses = np.column_stack([xy, np.zeros(n), rng.uniform(-math.pi, math.pi, n)])
    feats = l2_normalise(rng.standard_normal((n, dim)).astype(np.float32))
    return feats, poses, side


def observation_stream(feats: np.ndarray, poses: np.ndarray, side: float, n_obs: int,
                       actors: int, novel: float, rng: np.random.Generator
                       ) -> list[tuple[str, np.ndarray, np.ndarray, int]]:
    """(actor, feature, pose, action) for ``n_obs`` steps of ``actors`` random walkers."""
    tree = cKDTree(poses[:, :2])
    state = [np.array([*rng.uniform(0, side, 2), 0.0, rng.uniform(-math.pi, math.pi)])
             for _ in range(actors)]
    dim = int(feats.shape[1])
    out = []
    for t in range(n_obs):
        k = t % actors
        p = state[k].copy()
        a = int(rng.choice(3, p=[0.6, 0.2, 0.2]))
        if a == 0:
            nx, ny = p[0] + 0.25 * math.cos(p[3]), p[1] + 0.25 * math.sin(p[3])
            if 0 <= nx <= side and 0 <= ny <= side:
                p[0], p[1] = nx, ny
            else:
                p[3] += math.pi
        else:
            p[3] += math.radians(30 if a == 1 else -30)
        state[k] = p
        if rng.random() < novel:
            f = rng.standard_normal(dim).astype(np.float32)
        else:
            _, j = tree.query(p[:2])
            f = feats[j] + 0.016 * rng.standard_normal(dim).astype(np.float32)
        out.append((f"actor-{k}", f / np.linalg.norm(f), p, a))
    return out


class FeatureOnly:
    """Stands in for an encoder: the bench feeds features, so only name and dim are used."""

    def __init__(self, name: str, dim: int) -> None:
        self.name, self.dim = name, dim

    def encode(self, images: object) -> np.ndarray:  # pragma: no cover - never called
        raise AssertionError("the memory bench feeds features, not images")


def _ingest(cfg: Config, enc: FeatureOnly, feats: np.ndarray, poses: np.ndarray,
            stream: list, store: object = None) -> tuple[DGMem, float, float]:
    mem = DGMem(cfg.memory, enc, store=store)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    mem.bulk_load(feats, poses)
    mem.flush()
    load_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for actor, f, p, a in stream:
        mem.observe(mem.check(actor, f, p, a))
    return mem, load_s, time.perf_counter() - t0


def _ingest_batched(cfg: Config, enc: FeatureOnly, feats: np.ndarray, poses: np.ndarray,
                    stream: list, batch: int) -> float:
    """The same stream as :func:`_ingest`, ``batch`` consecutive observations (one of each
    walker: the envs of one ``obs_batch``) at a time through :meth:`DGMem.check_batch`, then
    observed one by one; returns the ingest time."""
    mem = DGMem(cfg.memory, enc)
    mem.bulk_load(feats, poses)
    t0 = time.perf_counter()
    for i in range(0, len(stream), batch):
        for ob in mem.check_batch([Reading(a, f, p, act)
                                   for a, f, p, act in stream[i:i + batch]]):
            mem.observe(ob)          # type: ignore[arg-type]   # the bench's rows all pass
    return time.perf_counter() - t0


def bench_ann(mem: DGMem, feats: np.ndarray, rng: np.random.Generator, n_queries: int = 200
              ) -> dict[str, object]:
    """Pose-less visual localization through the HNSW index against exact brute force, on views
    of random nodes (cosine ~0.92 to their node, so every query has a true match)."""
    F = mem.graph.features[:mem.graph.n]
    sel = rng.choice(len(feats), n_queries, replace=False)
    q = feats[sel] + 0.016 * rng.standard_normal((n_queries, F.shape[1])).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    exact = np.array([int(np.argmax(F @ x)) for x in q])
    t0 = time.perf_counter()
    mem.visual.search(q[0], 1)                         # builds the HNSW index
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = np.array([int(mem.visual.search(x, 1)[0][0]) for x in q])
    ann_s = time.perf_counter() - t0
    return {"build_s": round(build_s, 2), "queries_per_s": round(n_queries / ann_s, 1),
            "recall_at_1_vs_bruteforce": round(float(np.mean(got == exact)), 3),
            "queries": n_queries}


def bench_size(cfg: Config, n: int, n_obs: int, actors: int, density: float, novel: float,
               seed: int, dim: int, encoder_name: str, sqlite_up_to: int = 10_000,
               ann: bool = False) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    feats, poses, side = synthetic_graph(n, dim, density, rng)
    stream = observation_stream(feats, poses, side, n_obs, actors, novel, rng)
    enc = FeatureOnly(encoder_name, dim)
    sqlite_rate = None
    if n <= sqlite_up_to:   # the same stream into a durable graph (commits every 0.5 s)
        with tempfile.TemporaryDirectory() as tmp:
            store = SqliteStore(Path(tmp) / "graph.db", enc.name, dim,
                                cfg.memory.commit_interval_s)
            m2, _, dt = _ingest(cfg, enc, feats, poses, stream, store)
            m2.close()
            sqlite_rate = round(n_obs / dt, 1)
    mem, load_s, ingest_s = _ingest(cfg, enc, feats, poses, stream)
    batched_s = _ingest_batched(cfg, enc, feats, poses, stream, actors)
    F = mem.graph.features[:mem.graph.n]
    n_bf = min(n_obs, max(50, int(2e8 / (F.shape[0] * dim))))   # keep the baseline short
    queries = [f for _, f, _, _ in stream[:n_bf]]
    t0 = time.perf_counter()
    for q in queries:
        int(np.argmax(F @ q))
    bf_s = time.perf_counter() - t0
    st = mem.stats()
    out: dict[str, object] = {
        "nodes": n, "obs_per_s": round(n_obs / ingest_s, 1), "obs_per_s_sqlite": sqlite_rate,
        "obs_per_s_batched": round(n_obs / batched_s, 1), "batch": actors,
        "bruteforce_nn_per_s": round(n_bf / bf_s, 1),
        "speedup_vs_bruteforce": round((n_obs / ingest_s) / (n_bf / bf_s), 2),
        "us_per_obs": round(1e6 * ingest_s / n_obs, 1), "bulk_load_s": round(load_s, 2),
        "admitted": st["admitted"], "edges": st["edges"],
        "localized": sum(mem.actor_node(f"actor-{k}") is not None for k in range(actors))}
    if ann and mem.graph.n > cfg.memory.ann_threshold:
        out["ann"] = bench_ann(mem, feats, rng)
    return out


def run(cfg: Config, sizes: list[int], n_obs: int, actors: int = 4, density: float = 6.0,
        novel: float = 0.05, seed: int = 0, ann: bool = False,
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """``progress(done, total)``: called after each graph size, never inside a timed loop."""
    enc = make_encoder(cfg.memory) if cfg.memory.encoder != "resnet18" else None
    dim = enc.dim if enc is not None else 512
    name = enc.name if enc is not None else "resnet18"
    by_size = {}
    for k, n in enumerate(sizes):
        by_size[str(n)] = bench_size(cfg, n, n_obs, actors, density, novel, seed, dim, name,
                                     ann=ann)
        if progress is not None:
            progress(k + 1, len(sizes))
    return {"bench": "memory", "encoder": name, "dim": dim, "observations": n_obs,
            "actors": actors, "density_per_m2": density, "novel_fraction": novel,
            "obs_per_s": {k: v["obs_per_s"] for k, v in by_size.items()},
            "bruteforce_nn_per_s": {k: v["bruteforce_nn_per_s"] for k, v in by_size.items()},
            "by_size": by_size}
