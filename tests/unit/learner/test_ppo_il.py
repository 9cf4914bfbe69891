"""PPO and imitation on a tiny goal-reaching task; the KL bound; resuming."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dgmem.common.messages import ImitationBatch, Segment
from dgmem.services.learner.checkpoint import restore_learner, save_checkpoint
from dgmem.services.learner.learner import Learner
from dgmem.services.learner.rollout import gae
from tests.unit.learner.toy import D, LineEnvs, N, collect, greedy_success, onehot


def _learner(cfg, **over) -> Learner:
    return Learner(dataclasses.replace(cfg.learner, **over), D, 3, cfg.learner.beta, seed=0)


def test_ppo_learns_the_tiny_goal_task(cfg):
    """Paper settings (clip 0.1, 4 epochs, 1 minibatch, Adam 1e-4 -> 1e-5), full-size net."""
    learner = _learner(cfg, total_steps=80 * 8 * 32)
    before = greedy_success(learner.net)
    envs = LineEnvs(8, seed=0)
    h = learner.net.initial_state(8)
    for _ in range(80):
        segs, h = collect(learner.net, envs, h, 32, learner.c.version)
        learner.update(segs)
    after = greedy_success(learner.net)
    assert before < 0.6, before
    assert after > 0.9, after
    assert learner.c.version == 80
    assert learner.lr_now() == pytest.approx(cfg.learner.lr_final)


def _expert_batch(seed: int = 0, rows: int = 64) -> ImitationBatch:
    """Scripted shortest paths on the line (right = 0, left = 1), padded to T = N."""
    rng = np.random.default_rng(seed)
    T = N
    obs = np.zeros((rows, T, D), np.float32)
    goal = np.zeros((rows, D), np.float32)
    actions = np.full((rows, T), 2, np.int64)
    mask = np.zeros((rows, T), bool)
    for b in range(rows):
        p = int(rng.integers(N))
        g = int(rng.integers(N - 1))
        g += g >= p
        goal[b] = onehot(g)
        t = 0
        while p != g:
            obs[b, t] = onehot(p)
            actions[b, t] = 0 if g > p else 1
            mask[b, t] = True
            p += 1 if g > p else -1
            t += 1
    return ImitationBatch(obs=obs, goal=goal, actions=actions, mask=mask)


def test_imitation_alone_clones_scripted_trajectories(cfg):
    learner = _learner(cfg, lr=1e-3, il_epochs=20)
    batch = _expert_batch()
    for _ in range(10):
        stats = learner.il_phase([batch])
    assert stats["il_accuracy"] > 0.95, stats
    assert greedy_success(learner.net) > 0.95


def _kl_after_phase(cfg, beta: float) -> float:
    learner = _learner(cfg, lr=1e-3, il_epochs=30)
    # a prior policy that prefers "stay", far from the expert
    prior = _expert_batch(seed=1)
    prior.actions[:] = 2
    prior.mask[:] = True
    learner.beta = 0.0
    learner.il_phase([prior])
    learner.beta = beta
    batch = _expert_batch()
    from dgmem.services.learner.imitation import batch_tensors, il_logits
    t = batch_tensors(batch)
    with torch.no_grad():
        old = torch.log_softmax(il_logits(learner.net, t), -1)
    learner.il_phase([batch])
    with torch.no_grad():
        new = torch.log_softmax(il_logits(learner.net, t), -1)
    m = t["mask"].float()
    return float(((old.exp() * (old - new)).sum(-1) * m).sum() / m.sum())


def test_the_kl_term_bounds_how_far_one_phase_moves_the_policy(cfg):
    free = _kl_after_phase(cfg, beta=0.0)
    held = _kl_after_phase(cfg, beta=10.0)
    assert held < 0.5 * free, (held, free)


def test_resume_from_checkpoint_gives_the_same_next_outputs(cfg, tmp_path):
    def train(learner, n, seed):
        envs = LineEnvs(4, seed=seed)
        h = learner.net.initial_state(4)
        for _ in range(n):
            segs, h = collect(learner.net, envs, h, 16, learner.c.version)
            learner.update(segs)

    probe_o = torch.as_tensor(np.stack([onehot(i) for i in range(N)]))[:, None]
    probe_g = torch.as_tensor(np.stack([onehot(N - 1 - i) for i in range(N)]))[:, None]

    def outputs(learner):
        with torch.no_grad():
            logits, v, _ = learner.net(probe_o, probe_g, learner.net.initial_state(N))
        return logits.numpy(), v.numpy()

    a = _learner(cfg)
    train(a, 3, seed=1)
    save_checkpoint(tmp_path / "ckpt.pt", a.state_dict())
    train(a, 2, seed=2)
    b = _learner(cfg)
    b.net.pi.weight.data += 1.0      # make sure state really comes from the checkpoint
    restore_learner(b, tmp_path / "ckpt.pt")
    assert b.c.version == 3
    train(b, 2, seed=2)
    la, va = outputs(a)
    lb, vb = outputs(b)
    np.testing.assert_array_equal(la, lb)
    np.testing.assert_array_equal(va, vb)
    assert a.c.version == b.c.version == 5


def _segment(T=6, version=0, H=256):
    return Segment(obs=np.zeros((T, D), np.float32), goal=np.zeros((T, D), np.float32),
                   actions=np.zeros(T, np.int64), logp=np.full(T, -1.1, np.float32),
                   values=np.zeros(T, np.float32), rewards=np.ones(T, np.float32),
                   starts=np.zeros(T, bool), dones=np.zeros(T, bool), truncs=np.zeros(T, bool),
                   versions=np.full(T, version, np.int64), h0=np.zeros(H, np.float32),
                   actor="a0")


def test_stale_steps_are_dropped_and_counted(cfg):
    learner = _learner(cfg)
    learner.c.version = 10
    fresh, stale = _segment(version=8), _segment(version=3)     # max_policy_lag = 4
    learner.update([fresh, stale])
    assert learner.c.dropped_stale == 6
    learner.update([_segment(version=1)])
    assert learner.c.dropped_stale == 12


def test_malformed_segments_are_rejected_and_counted(cfg):
    learner = _learner(cfg)
    bad = _segment()
    bad.obs = np.full((6, D), np.nan, np.float32)
    wrong = _segment()
    wrong.obs = np.zeros((6, D + 1), np.float32)
    learner.update([bad, wrong])
    assert learner.c.rejected_segments == 2
    assert learner.c.env_steps == 0


def test_gae_by_hand():
    seg = _segment(T=3)
    seg.values[:] = [0.5, 0.2, 0.1]
    seg.rewards[:] = [1.0, 0.0, 2.0]
    seg.dones[:] = [False, False, True]
    adv, ret = gae(seg, discount=0.9, lam=0.5)
    d2 = 2.0 - 0.1                      # terminal: no bootstrap
    d1 = 0.0 + 0.9 * 0.1 - 0.2
    d0 = 1.0 + 0.9 * 0.2 - 0.5
    a2, a1 = d2, d1 + 0.45 * d2
    a0 = d0 + 0.45 * a1
    np.testing.assert_allclose(adv, [a0, a1, a2], rtol=1e-6)
    np.testing.assert_allclose(ret, adv + seg.values, rtol=1e-6)
    # a time-out after step 1 truncates: step 1 bootstraps from its own value, no carry-over
    seg.truncs[1] = True
    adv, _ = gae(seg, discount=0.9, lam=0.5)
    assert adv[1] == pytest.approx(0.0 + 0.9 * 0.2 - 0.2)
    # a GRU reset alone (a new subgoal) does not cut the returns
    seg.truncs[1] = False
    seg.starts[2] = True
    adv2, _ = gae(seg, discount=0.9, lam=0.5)
    np.testing.assert_allclose(adv2, [a0, a1, a2], rtol=1e-6)


def test_the_lag_bound_scales_with_the_envs_per_actor(cfg):
    """K envs in lockstep turn one actor step into K updates: the bound is
    max_policy_lag x K versions, so a step 7 versions old survives at K = 2, not at K = 1."""
    from dgmem.common.config import learner_config, policy_lag_bound, with_overrides
    k1 = with_overrides(cfg, sim={"envs_per_actor": 1})
    k2 = with_overrides(cfg, sim={"envs_per_actor": 2})
    assert policy_lag_bound(k1) == cfg.learner.max_policy_lag == 4
    assert policy_lag_bound(k2) == learner_config(k2).max_policy_lag == 8
    for c, dropped in ((k1, 6), (k2, 0)):
        learner = Learner(learner_config(c), D, 3, c.learner.beta, seed=0)
        learner.c.version = 10
        learner.update([_segment(version=3)])
        assert learner.c.dropped_stale == dropped


def test_imitation_batches_between_phases_are_all_trained_on(cfg):
    """With a phase every 2nd update, the batch of the update without a phase waits for the
    next phase instead of being dropped, and the log counts what was trained."""
    learner = _learner(cfg, il_every=2)
    a, b = _expert_batch(seed=0, rows=8), _expert_batch(seed=1, rows=8)
    first = learner.update([_segment()], [a])
    assert first["il_batches_trained"] == 0 and len(learner.pending_il) == 1
    second = learner.update([_segment()], [b])
    assert second["il_batches_trained"] == 2 and learner.pending_il == []
    assert learner.c.il_phases == 1


def test_pending_imitation_is_bounded(cfg):
    learner = _learner(cfg, il_every=1000, il_max_pending=3)
    for i in range(5):
        learner.update([_segment()], [_expert_batch(seed=i, rows=4)])
    assert len(learner.pending_il) == 3


def test_update_stats_are_means_over_the_update_and_measure_goal_sensitivity(cfg):
    learner = _learner(cfg, epochs=3, minibatches=2, il_every=1)
    segs = [_segment(), _segment()]
    stats = learner.update(segs, [_expert_batch(rows=8)])
    for k in ("entropy", "approx_kl", "clipfrac", "policy_loss", "value_loss", "il_ce",
              "il_accuracy", "il_accuracy_heldout", "goal_sensitivity", "lr"):
        assert k in stats and np.isfinite(stats[k]), k
    # a fresh network barely listens to its goal; one taught to go left or right by goal does
    assert stats["goal_sensitivity"] < 0.05, stats
    taught = _learner(cfg, lr=1e-3, il_epochs=20)
    for _ in range(10):
        taught.il_phase([_expert_batch()])
    from dgmem.services.learner.ppo import goal_sensitivity, make_batch
    envs = LineEnvs(8, seed=3)
    got, _ = collect(taught.net, envs, taught.net.initial_state(8), 32, 0)
    batch = make_batch(got, 0, 4, 0.99, 0.95)
    assert goal_sensitivity(taught.net, batch) > 0.3


def test_row_weighting_gives_every_demonstration_one_share(cfg):
    from dgmem.services.learner.imitation import batch_tensors
    b = _expert_batch(rows=16)
    rows = batch_tensors(b, weighting="row")
    w, mask = rows["weight"], rows["mask"]          # rows in the tensors' (bucketed) order
    assert torch.allclose(w.sum(1), (mask.sum(1) > 0).to(torch.float32))
    steps = batch_tensors(b)
    assert torch.equal(steps["weight"], steps["mask"].to(torch.float32))
    assert torch.equal(steps["mask"], mask)


def test_input_norm_is_part_of_the_weights_and_the_checkpoint(cfg, tmp_path):
    from dgmem.models.weights import WeightsError, apply_weights, encode_weights
    plain, normed = _learner(cfg), _learner(cfg, input_norm=True)
    with pytest.raises(WeightsError, match="input_norm"):
        apply_weights(encode_weights(plain.net, 1), normed.net)
    apply_weights(encode_weights(normed.net, 1), _learner(cfg, input_norm=True).net)
    save_checkpoint(tmp_path / "c.pt", plain.state_dict())
    from dgmem.services.learner.checkpoint import CheckpointError
    with pytest.raises(CheckpointError, match="network"):
        restore_learner(normed, tmp_path / "c.pt")
    # a checkpoint from before the option existed resumes a network without it
    old = plain.state_dict()
    del old["shape"]["input_norm"]
    save_checkpoint(tmp_path / "old.pt", old)
    restore_learner(_learner(cfg), tmp_path / "old.pt")


def test_bucketed_imitation_gives_the_loss_of_one_padded_pass(cfg):
    """Rows run in buckets of similar length: the same logits, loss and gradients as the
    whole batch padded to its longest row."""
    from dgmem.services.learner.imitation import batch_tensors, il_logits, il_loss
    learner = _learner(cfg)
    b = _expert_batch(seed=3, rows=24)
    b.mask[::3, 1:] = False                                   # some one-step rows
    t = batch_tensors(b)
    assert len(t["buckets"]) > 1
    flat = {**t, "buckets": None}
    assert torch.allclose(il_logits(learner.net, t) * t["mask"][..., None],
                          il_logits(learner.net, flat) * t["mask"][..., None], atol=1e-5)
    old = il_logits(learner.net, flat).detach() + 0.1
    la, sa = il_loss(learner.net, t, old, 0.1)
    lb, sb = il_loss(learner.net, flat, old, 0.1)
    assert torch.allclose(la, lb, atol=1e-5) and sa["il_accuracy"] == sb["il_accuracy"]
