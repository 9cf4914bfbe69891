"""K envs in one actor, the pure cores: the actor core's per-env state, env ids, and
DGMem / coach batched ingest against one observation at a time."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dgmem.common.config import load_config, with_overrides
from dgmem.common.errors import InvalidInput
from dgmem.common.messages import Goal, env_id, env_owner
from dgmem.models.policy import build_policy
from dgmem.services.actor.core import ActorCore
from dgmem.services.memory.coach import Coach
from dgmem.services.memory.dgmem import DGMem
from dgmem.services.memory.record import Reading
from tests.memory_obs import make_obs, unit


class _Enc:
    """A deterministic encoder over tiny images: the flattened, normalised pixels."""

    name, dim = "flat", 12

    def encode(self, images):  # noqa: ANN001, ANN201
        x = np.stack([np.asarray(im, np.float32).reshape(-1)[:self.dim] + 1.0 for im in images])
        return x / np.linalg.norm(x, axis=1, keepdims=True)


def _images(rng: np.random.Generator, k: int) -> list[np.ndarray]:
    return [rng.integers(0, 255, (2, 2, 3), dtype=np.uint8) for _ in range(k)]


def test_env_ids_belong_to_their_actor_only():
    assert env_id("a0", 3) == "a0-3" and env_owner("a0-3", "a0")
    assert env_owner("actor0-e2-1", "actor0-e2")
    for env in ("a0", "a1-3", "a0-03", "a0--1", "a0-x", "a0-64", "a0-", "a0-١"):
        assert not env_owner(env, "a0"), env


def test_k_envs_keep_their_own_gru_states_goals_and_resets():
    torch.manual_seed(0)
    enc = _Enc()
    policy = build_policy(enc.dim, 3, [16], 8)
    K = 3
    core = ActorCore(enc, policy, seed=0, envs=K)
    singles = [ActorCore(enc, policy, seed=0) for _ in range(K)]   # one env each, same net
    rng = np.random.default_rng(1)
    goal = Goal(actor="a0-1", episode=1, goal=4, subgoal=2, feature=np.ones(enc.dim))
    for t in range(6):
        imgs = _images(rng, K)
        if t == 3:                       # a new subgoal for env 1 only
            core.set_goal(goal, 1)
            singles[1].set_goal(goal)
        ds = core.decide_batch(imgs)
        ref = [s.decide(im) for s, im in zip(singles, imgs)]
        for k in range(K):
            # the state before the decision, and the reset flag, are env k's own
            assert ds[k].start == ref[k].start == (t == 0 or (t == 3 and k == 1))
            np.testing.assert_allclose(ds[k].hidden, ref[k].hidden, atol=1e-5)
            np.testing.assert_allclose(ds[k].feature, ref[k].feature, atol=1e-6)
            np.testing.assert_allclose(ds[k].value, ref[k].value, atol=1e-5)
        assert [d.episode for d in ds] == [0, 1 if t >= 3 else 0, 0]
        assert [d.subgoal for d in ds] == [-1, 2 if t >= 3 else -1, -1]
    assert not np.allclose(ds[0].hidden, ds[2].hidden)          # different views, states
    np.testing.assert_array_equal(core.goal_features[0], 0.0)   # env 0 kept no goal
    np.testing.assert_allclose(core.h.numpy(), torch.cat([s.h for s in singles]).numpy(),
                               atol=1e-5)


def test_a_subset_of_envs_decides_and_the_others_keep_their_state():
    enc = _Enc()
    core = ActorCore(enc, build_policy(enc.dim, 3, [16], 8), seed=0, envs=3)
    rng = np.random.default_rng(2)
    core.decide_batch(_images(rng, 3))
    h = core.h.clone()
    ds = core.decide_batch(_images(rng, 1), [2])           # the last step of a budget
    assert len(ds) == 1 and not ds[0].start
    np.testing.assert_array_equal(core.h[:2].numpy(), h[:2].numpy())
    assert not torch.equal(core.h[2], h[2]) and core.starts == [False] * 3
    with pytest.raises(ValueError):
        core.decide_batch(_images(rng, 2), [0])


def _stream(envs: int, steps: int, dim: int, seed: int = 0):
    """Observations of ``envs`` walkers that start at the same spawn (one pose frame), in the
    order an obs_batch carries them: step by step, env by env."""
    rng = np.random.default_rng(seed)
    xy = np.zeros((envs, 2))
    out = []
    for t in range(steps):
        batch = []
        for k in range(envs):
            xy[k] += rng.normal(0, 0.2, 2)
            f = unit(dim, int(rng.integers(1 << 30))) if rng.random() < 0.4 else \
                unit(dim, int(abs(xy[k] * 2).astype(int).sum()))      # a place's view
            batch.append(make_obs(env_id("a0", k), t, [xy[k, 0], xy[k, 1], 0.0, 0.0], f,
                                  hidden=np.zeros(8, np.float32)))
        out.append(batch)
    return out


def _observe_batch(mem: DGMem, items: list[tuple]) -> list:
    """Check a batch at once, then observe its records one by one (the coach's order)."""
    return [o if isinstance(o, InvalidInput) else mem.observe(o)
            for o in mem.check_batch([Reading(*it) for it in items])]


def _memory(dim: int) -> DGMem:
    # type: ignore[arg-type]
    return DGMem(load_config().memory, type("E", (), {"name": "x", "dim": dim})())


def test_dgmem_batched_ingest_builds_the_graph_one_by_one_would():
    dim = 16
    stream = _stream(4, 60, dim)
    one, batched = _memory(dim), _memory(dim)
    seq_res = [one.observe(one.check(o.actor, o.feature, o.pose, None if t == 0 else 0))
               for t, b in enumerate(stream) for o in b]
    bat_res = [r for t, b in enumerate(stream) for r in _observe_batch(
        batched, [(o.actor, o.feature, o.pose, None if t == 0 else 0) for o in b])]
    assert [(r.actor, r.node, r.prev_node, r.new_node, r.edge) for r in seq_res] == \
           [(r.actor, r.node, r.prev_node, r.new_node, r.edge) for r in bat_res]  # type: ignore[union-attr]
    assert one.graph.n == batched.graph.n > 10 and set(one.graph.edges) == set(batched.graph.edges)
    # every env has its own localization track
    assert {a: one.actor_node(a) for a in one.actors} == \
           {a: batched.actor_node(a) for a in batched.actors}
    assert len(batched.actors) == 4


def test_dgmem_batched_ingest_refuses_bad_entries_alone():
    dim = 8
    mem = _memory(dim)
    good = unit(dim, 1)
    out = _observe_batch(mem, [("a0-0", good, [0, 0, 0, 0]), ("a0-1", good[:-1], [0, 0, 0, 0]),
                               ("a0-2", good, [np.nan, 0, 0, 0]), ("a0-3", good, [5, 0, 0, 0])])
    assert [isinstance(r, InvalidInput) for r in out] == [False, True, True, False]
    assert mem.stats()["rejected"] == {"feature": 1, "pose": 1}
    assert set(mem.actors) == {"a0-0", "a0-3"}


def test_coach_batched_ingest_gives_each_env_its_goals_and_segments():
    dim = 16
    cfg = with_overrides(load_config(), learner={"nsteps": 16, "gru_size": 8})
    stream = _stream(3, 40, dim, seed=3)
    coaches = []
    for batched in (False, True):
        coach = Coach.from_config(_memory(dim), cfg)
        outs = []
        for b in stream:
            if batched:
                outs += coach.ingest_batch(b)
            else:
                outs += [coach.ingest(o) for o in b]
        coaches.append((coach, outs))
    (c1, o1), (c2, o2) = coaches
    goals = [[(g.actor, g.episode, g.goal, g.subgoal) for g in o.goals] for o in o1]
    assert goals == [[(g.actor, g.episode, g.goal, g.subgoal) for g in o.goals] for o in o2]
    assert [o.reward for o in o1] == [o.reward for o in o2]
    segs = [s for o in o2 for s in o.segments]
    assert sorted(s.actor for s in segs) == ["a0-0", "a0-0", "a0-1", "a0-1", "a0-2", "a0-2"]
    for a in ("a0-0", "a0-1", "a0-2"):
        assert c2.tracks[a].last_seq == 39                 # its own, unbroken stream
        assert all(g.actor == a for o in o2 for g in o.goals if g.actor == a)
    # a goal update always names the env whose observation caused it
    for b, chunk in zip(stream, [o2[i:i + 3] for i in range(0, len(o2), 3)]):
        for o, out in zip(b, chunk):
            assert all(g.actor == o.actor for g in out.goals)


def test_batched_checks_agree_with_the_one_by_one_checks():
    from dgmem.common.errors import InvalidInput
    from dgmem.services.memory.validate import as_feature, as_features, as_pose, as_poses
    rng = np.random.default_rng(4)
    rows = rng.standard_normal((5, 8)).astype(np.float32) * 3     # not unit: rescaled
    rows[2] = np.nan
    rows[3] = 0.0
    got, ok = as_features(rows, 8)
    assert ok.tolist() == [True, True, False, False, True]
    for i in np.flatnonzero(ok):
        np.testing.assert_allclose(got[i], as_feature(rows[i], 8), rtol=1e-6)
    for i in np.flatnonzero(~ok):
        with pytest.raises(InvalidInput):
            as_feature(rows[i], 8)
    poses = [[0.0, 1.0, 0.0, 0.5], [np.inf, 0, 0, 0], [2e3, 0, 0, 0], [0, 0, 0, 2e4]]
    arr, ok = as_poses(poses, 1000.0)
    assert ok.tolist() == [True, False, False, False]
    np.testing.assert_array_equal(arr[0], as_pose(poses[0], 1000.0))
    # rows that are not 4 numbers are left to as_pose, which knows (x, y, yaw) too
    assert not as_poses([[0.0, 1.0, 0.5], [0.0, 0.0, 0.0, 0.0]])[1].any()
    mem = _memory(8)
    f = unit(8, 0)
    out = _observe_batch(mem, [("a-0", f * 3, [0.0, 1.0, 0.5]), ("a-1", f, [0.0, 0.0, 0.0, 0.0])])
    assert not any(isinstance(r, InvalidInput) for r in out)
    np.testing.assert_array_equal(mem.node_pose(0), [0.0, 1.0, 0.0, 0.5])


def test_the_config_bounds_k_and_the_envs_the_memory_must_keep():
    from dgmem.common.errors import ConfigError
    cfg = load_config()
    assert cfg.sim.envs_per_actor == 4                      # dgmem bench stack
    from dgmem.research.experiments.runner import PROFILE
    from dgmem.research.gridworld_check import load_gridworld_config
    assert load_gridworld_config().sim.envs_per_actor == 1  # their figures were measured so
    assert load_config(profiles=[PROFILE]).sim.envs_per_actor == 1
    assert with_overrides(cfg, sim={"envs_per_actor": 64}, train={"actors": 4}).sim \
        .envs_per_actor == 64
    for sections in ({"sim": {"envs_per_actor": 0}}, {"sim": {"envs_per_actor": 65}},
                     {"sim": {"envs_per_actor": 64}, "train": {"actors": 5}}):
        with pytest.raises(ConfigError):
            with_overrides(cfg, **sections)
