"""Reliability against the real services over the in-process bus (issue 15, part 1): bounded
per-actor state, bounded queues that count what they drop, query work budgeted in time,
a forged metrics counter, a full disk and a stuck child.
"""

from __future__ import annotations

import numpy as np
import pytest

from common import keys, wire
from common.bus import LocalBus
from common.config import load_config, with_overrides
from common.messages import NoParams, Obs, StatsReply
from services.memory.service import MemoryService

NS = "default"


@pytest.fixture
def cfg():
    return with_overrides(load_config(), learner={"nsteps": 16, "fc_sizes": [16], "gru_size": 8},
                          train={"actors": 2, "imitation_batches": 2, "steps": 1000},
                          memory={"encoder": "tiny", "max_actors": 8})


@pytest.fixture
def memory(cfg, tmp_path):
    bus = LocalBus()
    mem = MemoryService(cfg, bus, tmp_path, n_actions=3, scene="studio")
    yield bus, mem
    mem.close()


def _unit(dim: int, seed: int) -> np.ndarray:
    f = np.random.default_rng(seed).standard_normal(dim).astype(np.float32)
    return f / np.linalg.norm(f)


def _obs(actor: str, seq: int, pose, feature: np.ndarray | None, **kw) -> Obs:
    o = dict(actor=actor, seq=seq, t=1.0, image=b"", width=8, height=8, pose=list(pose),
             prev_action=-1 if seq == 0 else 0, collided=False, action=0, logp=-1.0,
             value=0.0, version=0, episode=0, subgoal=-1, start=seq == 0,
             hidden=np.zeros(8, np.float32), feature=feature)
    o.update(kw)
    return Obs(**o)  # type: ignore[arg-type]


def _drain(mem: MemoryService) -> None:
    while mem.step():
        pass


def _stats(bus: LocalBus, mem: MemoryService) -> StatsReply:
    r = bus.get(keys.query(NS, "stats"), wire.encode(NoParams()))
    mem.step()
    return wire.decode(StatsReply, r.poll()[0])


def _per_actor(mem: MemoryService) -> dict[str, int]:
    return {"tracks": len(mem.coach.tracks), "actors": len(mem.mem.actors),
            "episodes": len(mem.mem.episodes), "goal_publishers": len(mem._goals)}


# -- per-actor state ------------------------------------------------------------------------------

def test_per_actor_state_goes_with_the_actors_liveliness_token(memory):
    bus, mem = memory
    dim = mem.mem.encoder.dim
    tokens = {}
    for i, a in enumerate(("a0", "a1", "a2")):
        tokens[a] = bus.token(keys.alive(NS, "actor", a))
        pub = bus.publisher(keys.obs(NS, a))
        for seq in range(3):
            pub.put(wire.encode(_obs(a, seq, [1.2 * seq, 3.0 * i, 0.0, 0.0],
                                     _unit(dim, 10 * i + seq))))
    _drain(mem)
    assert _per_actor(mem)["tracks"] == 3 and _per_actor(mem)["actors"] == 3
    nodes = mem.mem.graph.n
    tokens["a1"].undeclare()                 # a1 left (its process died or it was stopped)
    _drain(mem)
    assert "a1" not in mem.coach.tracks and "a1" not in mem.mem.actors
    assert "a1" not in mem.mem.episodes and "a1" not in mem._goals
    assert set(mem.coach.tracks) == {"a0", "a2"}
    assert mem.evicted["gone"] == 1 and mem.mem.graph.n == nodes   # the graph keeps its nodes
    assert _stats(bus, mem).evicted == {"gone": 1}


def test_per_actor_state_is_bounded_by_memory_max_actors(memory):
    """A flood of made-up actor ids evicts the least recently seen (memory.max_actors = 8 here):
    the state stays bounded, and an actor still sending is never the one evicted."""
    bus, mem = memory
    dim = mem.mem.encoder.dim
    real = bus.publisher(keys.obs(NS, "real"))
    real_seq = 0
    for i in range(200):
        a = f"made-up-{i}"
        bus.publisher(keys.obs(NS, a)).put(wire.encode(_obs(a, 0, [0.0] * 4, _unit(dim, i))))
        if i % 4 == 0:
            real.put(wire.encode(_obs("real", real_seq, [0.0] * 4, _unit(dim, 1000))))
            real_seq += 1
        _drain(mem)
        assert max(_per_actor(mem).values()) <= 8
    assert "real" in mem.coach.tracks and mem.coach.tracks["real"].last_seq == real_seq - 1
    assert mem.evicted["lru"] == 201 - 8
    assert _stats(bus, mem).evicted == {"lru": 201 - 8}
