"""``dgmem bench transport``: the wire's cost on top of bare Zenoh, and weight broadcast.

1. Observation throughput: an actor-shaped publisher process (``obs`` messages with a 64x64
   JPEG, feature and GRU state, each encoded by ``dgmem.common.wire``, reliable + BLOCK) into a
   bounded FIFO subscriber in another process, drained and validated the way the memory
   service's ingest loop does, against a bare zenoh-python put/subscribe of the same bytes
   through the same router, in the same run (rounds alternate; medians reported).
2. Weight broadcast: the learner announces a version and publishes its chunks once; each
   actor process reassembles them (the actor service's own code), checks and applies them to
   its PolicyNet, then acknowledges. Latency = announce -> last acknowledgement, for 1, 4
   and 8 actor processes.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import cv2
import numpy as np
import zenoh

from dgmem.common import keys, wire
from dgmem.common.config import Config
from dgmem.common.messages import Obs, ObsBatch
from dgmem.common.transport import (
    channel_subscriber,
    client_config,
    free_port,
    router_config,
)

NS = "bench"


_ARRAYS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _obs_payload(rng: np.random.Generator, seq: int, jpeg: bytes, dim: int, hidden: int,
                 envs: int = 1) -> bytes:
    """One actor-shaped step: an ``obs`` message, or with ``envs`` = K > 1 the ``obs_batch``
    of K envs ``a0-<k>`` an actor with ``sim.envs_per_actor = K`` sends. The feature and GRU
    state are the actor's own arrays (computing them is the actor's work, not the
    transport's, so they are made once)."""
    if (dim, hidden) not in _ARRAYS:
        _ARRAYS[(dim, hidden)] = (rng.standard_normal(dim).astype(np.float32),
                                  np.zeros(hidden, np.float32))
    feature, h = _ARRAYS[(dim, hidden)]

    def one(actor: str) -> Obs:
        return Obs(actor=actor, seq=seq, t=time.time(), image=jpeg, width=64, height=64,
                   pose=[0.1, 0.2, 0.0, 0.3], prev_action=0, collided=False, action=1,
                   logp=-1.0, value=0.5, version=1, episode=1, subgoal=3, start=False,
                   hidden=h, feature=feature)
    if envs == 1:
        return wire.encode(one("a0"))
    return wire.encode(ObsBatch(actor="a0", obs=[one(f"a0-{k}") for k in range(envs)]))


PUBLISHER = r'''
import sys, time, numpy as np, zenoh
from dgmem.common import keys
from dgmem.ops.config import load_full_config
from dgmem.common.transport import client_config, reliable_publisher
from dgmem.tools.bench.transport import _obs_payload
endpoint, n, mode, jpeg_path, dim, hidden, envs = sys.argv[1:8]
n, dim, hidden, envs = int(n), int(dim), int(hidden), int(envs)
jpeg = open(jpeg_path, "rb").read()
cfg = load_full_config()
rng = np.random.default_rng(0)
with zenoh.open(client_config(cfg.transport, endpoint)) as s:
    key = keys.obs("bench", "a0")
    if mode == "wire":          # the actor service's own publisher
        pub = reliable_publisher(s, key)
    else:                       # bare zenoh-python, same reliability and congestion control
        pub = s.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                  reliability=zenoh.Reliability.RELIABLE)
        payload = _obs_payload(rng, 0, jpeg, dim, hidden, envs)
    print("ready", flush=True)
    sys.stdin.readline()
    for i in range(n):
        pub.put(_obs_payload(rng, i, jpeg, dim, hidden, envs) if mode == "wire" else payload)
    sys.stdin.readline()        # stay connected until everything is counted
'''


def _throughput(cfg: Config, endpoint: str, n: int, encode: bool, jpeg_path: str, dim: int,
                hidden: int, envs: int = 1) -> float:
    """Messages/s from a publisher process into a bounded FIFO drained here: with ``encode``
    each step's message (``envs`` observations) is encoded by ``dgmem.common.wire`` on the
    publisher and validated by ``wire.decode_any`` here, as the actor and the memory
    service's ingest loop do; without, the same bytes are put and received bare. Separate
    processes, as actor and memory are."""
    from dgmem.services.memory.service import OBS_MESSAGES  # what the ingest loop decodes
    tcfg = cfg.transport
    proc = subprocess.Popen([sys.executable, "-P", "-c", PUBLISHER, endpoint, str(n),
                             "wire" if encode else "raw", jpeg_path, str(dim), str(hidden),
                             str(envs)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        with zenoh.open(client_config(tcfg, endpoint)) as sub_s:
            sub = channel_subscriber(sub_s, keys.obs_all(NS), tcfg.queue_size)
            assert proc.stdout is not None and proc.stdin is not None
            if proc.stdout.readline().strip() != "ready":
                raise RuntimeError("bench publisher did not start")
            time.sleep(0.5)                       # the publisher's route to us is declared
            t0 = time.perf_counter()
            proc.stdin.write("go\n")
            proc.stdin.flush()
            got = 0
            limit = max_bytes = tcfg.max_message_bytes
            while got < n:
                s = sub.recv()
                if encode:
                    wire.decode_any(OBS_MESSAGES, s.payload.to_bytes(), max_bytes)
                else:
                    b = s.payload.to_bytes()
                    if len(b) > limit:            # the one check a bare receiver would make
                        raise RuntimeError("oversized")
                got += 1
            dt = time.perf_counter() - t0
            proc.stdin.write("done\n")
            proc.stdin.flush()
    finally:
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return n / dt


ACTOR = r'''
import sys, time, torch
from dgmem.common import keys
from dgmem.ops.config import load_full_config
from dgmem.common.transport import ZenohBus
from dgmem.services.actor.core import ActorCore
from dgmem.services.actor.service import WeightsSync
from dgmem.models.policy import PolicyNet
endpoint, ident, dim = sys.argv[1], sys.argv[2], int(sys.argv[3])
cfg = load_full_config()
torch.set_num_threads(1)          # as the actor service does: 8 processes share the cores
class Enc:
    name, dim = "bench", dim
core = ActorCore(Enc(), PolicyNet(dim, 3, cfg.learner.fc_sizes, cfg.learner.gru_size))
with ZenohBus.open(cfg.transport, endpoint) as bus:
    sync = WeightsSync(bus, "bench")         # the actor service's own weight handling
    ack = bus.publisher(keys.metrics("bench", "ack", ident))
    print("ready", flush=True)
    while True:
        # an actor drains its queues once per env step; here there are no steps, so poll
        # gently (the other processes share the cores)
        if sync.drain(core):
            ack.put(str(core.version).encode())
        else:
            time.sleep(0.0005)
'''


def _broadcast(cfg: Config, endpoint: str, n_actors: int, dim: int, rounds: int) -> float:
    from dgmem.common import keys
    from dgmem.common.transport import ZenohBus
    from dgmem.models.policy import PolicyNet
    from dgmem.services.learner.service import Broadcast
    tcfg = cfg.transport
    net = PolicyNet(dim, 3, cfg.learner.fc_sizes, cfg.learner.gru_size)
    procs = [subprocess.Popen([sys.executable, "-P", "-c", ACTOR, endpoint, f"b{i}", str(dim)],
                              stdout=subprocess.PIPE, text=True) for i in range(n_actors)]
    lat = []
    try:
        for p in procs:
            assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        with ZenohBus.open(tcfg, endpoint) as bus:
            acks = bus.subscribe(keys.metrics_all("bench"), 256)
            fetch = bus.queryable(keys.weights_fetch("bench"), 64)
            announce = bus.publisher(keys.weights_announce("bench"))
            chunk_pub = bus.publisher(keys.weights_chunks("bench"))
            time.sleep(0.5)
            for version in range(1, rounds + 1):
                b = Broadcast(net, version, tcfg)   # the learner service's own broadcast
                t0 = time.perf_counter()
                b.publish(announce, chunk_pub)
                done = 0
                while done < n_actors:
                    q = fetch.try_recv()
                    while q is not None:
                        b.reply(q)
                        q = fetch.try_recv()
                    a = acks.try_recv()
                    while a is not None:
                        if int(a.payload) == version:
                            done += 1
                        a = acks.try_recv()
                    if time.perf_counter() - t0 > 30:
                        raise RuntimeError("weight broadcast timed out")
                    time.sleep(0.0005)
                lat.append((time.perf_counter() - t0) * 1000)
    finally:
        for p in procs:
            p.kill()
            p.wait(5)
    return float(np.median(lat))


def run(cfg: Config, n: int, rounds: int,
        progress: Callable[[int, int], None] | None = None,
        envs: Sequence[int] = (1, 8)) -> dict[str, object]:
    """``n`` messages per round for each batch size K in ``envs`` (K observations per
    message, ``n / K`` messages); ``progress(done, total)``: called between measurements
    (rounds, then broadcasts)."""
    total = rounds * len(envs) + 3

    def done(k: int) -> None:
        if progress is not None:
            progress(k, total)

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    img = np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8)
    img = cv2.GaussianBlur(img, (5, 5), 2)
    jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    from dgmem.models.encoders import make_encoder
    dim = make_encoder(cfg.memory).dim
    hidden = cfg.learner.gru_size
    payload = _obs_payload(np.random.default_rng(0), 0, jpeg, dim, hidden)
    with tempfile.TemporaryDirectory() as tmp, zenoh.open(router_config(cfg.transport, endpoint)):
        jpeg_path = str(Path(tmp) / "view.jpg")
        Path(jpeg_path).write_bytes(jpeg)
        time.sleep(0.3)
        rows = []
        for j, k in enumerate(envs):
            msgs = max(1, n // k)
            size = len(_obs_payload(np.random.default_rng(0), 0, jpeg, dim, hidden, k))
            wire_rates, raw_rates = [], []
            for r in range(rounds):          # alternate so machine noise hits both
                raw_rates.append(_throughput(cfg, endpoint, msgs, False, jpeg_path, dim,
                                             hidden, k))
                wire_rates.append(_throughput(cfg, endpoint, msgs, True, jpeg_path, dim,
                                              hidden, k))
                done(j * rounds + r + 1)
            wire_rate = float(np.median(wire_rates))
            raw_rate = float(np.median(raw_rates))
            mb = size / 1e6
            rows.append({"envs_per_message": k, "payload_bytes": size, "messages": msgs,
                         "obs_per_s": round(wire_rate * k, 1),
                         "raw_obs_per_s": round(raw_rate * k, 1),
                         "mb_per_s": round(wire_rate * mb, 2),
                         "raw_mb_per_s": round(raw_rate * mb, 2),
                         "ratio": round(wire_rate / raw_rate, 3), "lost": 0})
        broadcast = {}
        for j, k in enumerate((1, 4, 8)):
            broadcast[str(k)] = round(_broadcast(cfg, endpoint, k, dim, rounds), 1)
            done(rounds * len(envs) + j + 1)
    first = rows[0]
    return {"bench": "transport", "payload_bytes": len(payload),
            "msgs_per_s": round(first["obs_per_s"] / first["envs_per_message"], 1),
            "raw_msgs_per_s": round(first["raw_obs_per_s"] / first["envs_per_message"], 1),
            "mb_per_s": first["mb_per_s"], "raw_mb_per_s": first["raw_mb_per_s"],
            "ratio": first["ratio"], "rows": rows, "broadcast_ms": broadcast}
