"""``dgmem bench cost``: where the time of one env step goes.

``dgmem train``'s own services (actors, memory, learner over the in-process bus, one
thread, ``torch.set_num_threads(1)`` as in an actor) run whole rounds of updates with timers
wrapped around the functions that do each part of the work; the bench prints milliseconds
per env step for each part:

- actor: the simulator (``robot.act``: physics and the camera render), the encoder (one
  batched ``encode`` of the K frames), the policy (the batched forward; ``decide`` less the
  encoder), JPEG encoding of the frames, the wire encoding of the ``obs``/``obs_batch``;
- memory: the wire decoding of it, DGMem's update (the ingest less the decoding:
  localization, admission, edges, reward, goals, rollout segments and imitation batches,
  their encoding and the graph store's writes);
- learner: the PPO update and the imitation phase;
- the wire decoding of everything else (segments, imitation batches, goals, weights);
- Zenoh put + receive of one step's message through a router on loopback, in this process
  (client put, subscriber receive; the same payload size), measured apart since the
  in-process bus does not use Zenoh;
- "other": the rest of each round (bus hand-over, the loops, metrics).

Wall time per part in one single-threaded process is its CPU time; the total is also
checked against ``time.process_time``.
"""

from __future__ import annotations

import functools
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from dgmem.common.config import Config, with_overrides

ORDER = ("sim", "encode", "policy", "jpeg", "wire encode obs", "wire decode obs",
         "zenoh put+receive", "dgmem update", "ppo update", "imitation phase",
         "wire decode other", "other")


class Timers:
    """Seconds per part, with nesting: time spent in an inner timed call is subtracted from
    the outer one (``exclusive``)."""

    def __init__(self) -> None:
        self.total: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[float]] = []

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        self._stack.append([0.0])
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            inner = self._stack.pop()[0]
            self.total[name] += dt - inner
            self.calls[name] += 1
            if self._stack:
                self._stack[-1][0] += dt

    def wrap(self, obj: Any, attr: str, name: str | Callable[..., str]) -> None:
        fn = getattr(obj, attr)

        @functools.wraps(fn)
        def timed(*a: Any, **kw: Any) -> Any:
            with self.part(name(*a, **kw) if callable(name) else name):
                return fn(*a, **kw)
        setattr(obj, attr, timed)

    def reset(self) -> None:
        self.total.clear()
        self.calls.clear()


@contextmanager
def _patched(timers: Timers, trainer: Any) -> Iterator[None]:
    """Timers around the trainer's parts; undone afterwards."""
    from dgmem.common import wire
    from dgmem.services.actor import service as actor_service
    from dgmem.services.learner.learner import Learner
    from dgmem.services.memory.service import MemoryService
    saved = [(wire, "encode", wire.encode), (wire, "decode_any", wire.decode_any),
             (wire, "decode", wire.decode), (actor_service, "encode_image",
                                             actor_service.encode_image),
             (Learner, "ppo_update", Learner.ppo_update), (Learner, "il_phase", Learner.il_phase),
             (MemoryService, "_ingest", MemoryService._ingest)]
    try:
        def enc_name(msg: Any) -> str:
            return "wire encode obs" if type(msg).__name__ in ("Obs", "ObsBatch") \
                else "dgmem update"
        timers.wrap(wire, "encode", enc_name)
        timers.wrap(wire, "decode_any", "wire decode obs")
        timers.wrap(wire, "decode", "wire decode other")
        timers.wrap(actor_service, "encode_image", "jpeg")
        timers.wrap(Learner, "ppo_update", "ppo update")
        timers.wrap(Learner, "il_phase", "imitation phase")
        timers.wrap(MemoryService, "_ingest", "dgmem update")
        timers.wrap(trainer.actors[0].core.encoder, "encode", "encode")   # one, shared
        for a in trainer.actors:
            timers.wrap(a.core, "decide", "policy")
            timers.wrap(a.core, "decide_batch", "policy")
            for r in a.robots:
                timers.wrap(r, "act", "sim")
        yield
    finally:
        for obj, attr, fn in saved:
            setattr(obj, attr, fn)


def zenoh_ms_per_message(cfg: Config, payload: bytes, n: int) -> float:
    """Milliseconds of this process's CPU per message for a reliable, blocking put of
    ``payload`` from one client session and its receipt from a FIFO by another, through a
    router on loopback (all in this process: the router's forwarding is counted too)."""
    import zenoh

    from dgmem.common.transport import (
        channel_subscriber,
        client_config,
        free_port,
        reliable_publisher,
        router_config,
    )
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(cfg.transport, endpoint)), \
            zenoh.open(client_config(cfg.transport, endpoint)) as rx, \
            zenoh.open(client_config(cfg.transport, endpoint)) as tx:
        sub = channel_subscriber(rx, "bench/cost/obs", max(16, n))
        pub = reliable_publisher(tx, "bench/cost/obs")
        time.sleep(0.5)
        for _ in range(20):                                  # warm the route
            pub.put(payload)
            sub.recv()
        c0 = time.process_time()
        for _ in range(n):
            pub.put(payload)
            sub.recv().payload.to_bytes()
        return 1000.0 * (time.process_time() - c0) / n


def measure(cfg: Config, scene: str, actors: int, envs: int, rounds: int) -> dict[str, Any]:
    """One row: ms per env step by part, for ``actors`` x ``envs`` envs, over ``rounds``
    rounds of updates (each N x K x ``learner.nsteps`` env steps) after one warm-up round."""
    import torch

    from dgmem.ops.train import Trainer, make_world
    from dgmem.services.actor.service import encode_image
    torch.set_num_threads(1)
    cfg = with_overrides(cfg, sim={"envs_per_actor": envs}, train={"actors": actors})
    per_round = actors * envs * cfg.learner.nsteps
    timers = Timers()
    world = make_world(cfg, scene, actors, cfg.train.seed)
    with tempfile.TemporaryDirectory(prefix="dgmem-bench-cost-") as d:
        tr = Trainer(cfg, Path(d), world, scene)
        try:
            with _patched(timers, tr):
                lr = tr.learner.learner

                def run_round() -> None:
                    target = lr.c.env_steps + per_round
                    while lr.c.env_steps < target:
                        with timers.part("other"):
                            tr.round()
                run_round()                                # warm-up: caches, first updates
                timers.reset()
                steps0, t0, c0 = lr.c.env_steps, time.perf_counter(), time.process_time()
                for _ in range(rounds):
                    run_round()
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                steps = lr.c.env_steps - steps0
            # one step's message as an actor sends it (its real JPEG), for the Zenoh part
            obs = tr.actors[0].observations[0]
            img = obs.image if obs is not None else np.zeros((64, 64, 3), np.uint8)
            jpeg = encode_image(img, cfg.transport.jpeg_quality)
            dim = tr.actors[0].core.encoder.dim
        finally:
            tr.close()
            for r in world.robots:
                r.close()
    from dgmem.tools.bench.transport import _obs_payload
    payload = _obs_payload(np.random.default_rng(0), 0, jpeg, dim, cfg.learner.gru_size, envs)
    z = zenoh_ms_per_message(cfg, payload, 2000) / envs
    ms = {k: 1000.0 * v / steps for k, v in timers.total.items()}
    ms["zenoh put+receive"] = z
    return {"actors": actors, "envs_per_actor": envs, "env_steps": steps,
            "wall_ms_per_step": round(1000.0 * wall / steps, 3),
            "cpu_ms_per_step": round(1000.0 * cpu / steps, 3),
            "payload_bytes": len(payload),
            "ms_per_step": {k: round(ms.get(k, 0.0), 4) for k in ORDER}}


def run(cfg: Config, scene: str, envs: Sequence[int], actors: int, rounds: int,
        progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    rows = []
    for i, k in enumerate(envs):
        rows.append(measure(cfg, scene, actors, k, rounds))
        if progress is not None:
            progress(i + 1, len(envs))
    return {"bench": "cost", "scene": scene, "rows": rows}
