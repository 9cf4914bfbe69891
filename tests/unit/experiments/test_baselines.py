"""The experiment baselines' cores on tiny budgets: straight's rule, the curiosity models,
the expert demonstrations, DAgger's relabelling, the per-reading pose noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from dgmem.common.config import with_overrides
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.ops.config import load_full_config
from dgmem.research.baselines.curiosity import ForwardDynamics, ReturnScale
from dgmem.research.experiments.explore import Curve, Straight, _policy_point
from dgmem.services.actor.sim.odometry import Odometry, PoseReadings, make_odometry


def test_straight_moves_ahead_until_a_collision_then_turns_one_way_a_random_count():
    rule = Straight(12, np.random.default_rng(0))
    assert [rule.act(False) for _ in range(5)] == [MOVE_AHEAD] * 5
    counts, dirs = set(), set()
    for _ in range(300):
        turns = [rule.act(True)]
        while (a := rule.act(False)) != MOVE_AHEAD:
            turns.append(a)
        assert len(set(turns)) == 1 and turns[0] in (TURN_LEFT, TURN_RIGHT)
        assert 1 <= len(turns) <= 11          # never a full circle: it would face the wall
        counts.add(len(turns))
        dirs.add(turns[0])
    assert counts == set(range(1, 12)) and dirs == {TURN_LEFT, TURN_RIGHT}


def test_straight_ignores_a_collision_while_it_is_still_turning():
    rule = Straight(12, np.random.default_rng(3))
    first = rule.act(True)
    pending = len(rule.pending)
    if pending:
        assert rule.act(True) == first and len(rule.pending) == pending - 1


def test_coverage_curve_samples_every_interval_and_the_last_step():
    v = [0.0]
    c = Curve(100, lambda: v[0])
    for step in range(1, 351):
        v[0] = step / 1000
        c.at(step)
    c.at(350, force=True)
    assert [p[0] for p in c.points] == [0, 100, 200, 300, 350]
    assert c.points[-1][1] == pytest.approx(0.35)


def test_forward_dynamics_error_falls_on_what_it_has_seen_and_stays_on_the_novel():
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(64, 16)).astype(np.float32)
    actions = rng.integers(0, 3, 64)
    nxt = np.roll(feats, 1, axis=1) + 0.5 * actions[:, None]      # a fixed dynamics
    dp = ForwardDynamics(16, 3, lr=3e-3, seed=0)
    before = dp.error(feats, actions, nxt).mean()
    for _ in range(60):
        dp.fit(feats, actions, nxt)
    seen = dp.error(feats, actions, nxt).mean()
    novel = rng.normal(size=(64, 16)).astype(np.float32)
    assert seen < 0.2 * before
    assert dp.error(novel, actions, novel * 3).mean() > 5 * seen


def test_return_scale_divides_by_the_running_std_of_returns():
    s = ReturnScale(0.0)                      # discount 0: the return is the reward itself
    out = [s.scale(r) for r in [1.0, 3.0, 1.0, 3.0] * 50]
    assert out[-1] == pytest.approx(3.0 / np.std([1.0, 3.0] * 100, ddof=1), rel=0.02)


def _walk(odo, n: int) -> list[float]:
    """Errors of ``odo`` against exact integration over a fixed square-ish walk."""
    exact = Odometry(0.0, np.random.default_rng(0))
    errs = []
    for k in range(n):
        fwd, turn = (0.25, 0.0) if k % 5 else (0.0, math.radians(30))
        odo.update(fwd, turn)
        exact.update(fwd, turn)
        errs.append(math.hypot(odo.x - exact.x, odo.y - exact.y))
    return errs


def test_per_reading_noise_does_not_accumulate_and_drift_does():
    reading = _walk(PoseReadings(0.2, np.random.default_rng(1)), 2000)
    drift = _walk(Odometry(0.2, np.random.default_rng(1)), 2000)
    early, late = np.mean(reading[:500]), np.mean(reading[-500:])
    assert late == pytest.approx(early, rel=0.2)                  # the same error scale
    assert early == pytest.approx(0.2 * math.sqrt(math.pi / 2), rel=0.15)   # Rayleigh mean
    assert np.mean(drift[-500:]) > 3 * np.mean(drift[:100])       # drift grows with the path


def test_zero_tau_is_exact_under_both_models_and_the_config_picks_one():
    for model in ("reading", "drift"):
        assert max(_walk(make_odometry(model, 0.0, np.random.default_rng(0)), 200)) < 1e-9
    with pytest.raises(ValueError, match="unknown odometry model"):
        make_odometry("gps", 0.1, np.random.default_rng(0))
    cfg = load_full_config(overrides=["sim.odom_model=reading", "sim.odom_noise_tau=0.1"])
    assert (cfg.sim.odom_model, cfg.sim.odom_noise_tau) == ("reading", 0.1)


@pytest.fixture(scope="module")
def studio():
    from dgmem.research.experiments.navigate import House
    cfg = with_overrides(load_full_config(), sim={"preset": "studio"},
                         experiment={"dagger_iterations": 2, "dagger_decay": 0.0,
                                     "dagger_epochs": 1},
                         eval={"max_steps": 30})
    h = House.open(cfg, 0)
    yield h
    h.close()


def test_expert_demonstrations_all_arrive_with_valid_labels(studio):
    from dgmem.research.experiments.navigate import expert_demos
    trajs, stats = expert_demos(studio, 4, seed=0, log=lambda m: None)
    assert stats["demos"] == 4 and stats["expert_failed"] == 0
    for t in trajs:
        assert t.obs.shape == (len(t.actions), studio.enc.dim)
        assert set(t.actions.tolist()) <= {MOVE_AHEAD, TURN_LEFT, TURN_RIGHT}
    assert stats["demo_steps"] == sum(len(t.actions) for t in trajs)


def test_dagger_round_zero_is_the_expert_and_later_rounds_label_the_policys_states(studio):
    from dgmem.research.experiments.navigate import train_dagger
    trace: list[tuple] = []
    _, stats = train_dagger(studio, 60, seed=0, log=lambda m: None, trace=trace)
    assert stats["env_steps"] == 60 and len(trace) == 60
    r0 = [t for t in trace if t[0] == 0]
    r1 = [t for t in trace if t[0] == 1]
    assert r0 and r1
    assert all(t[4] == t[2] for t in r0 if t[2] is not None)      # beta_0 = 1: expert acts
    assert all(t[4] == t[3] for t in r1)                          # beta_1 = 0: policy acts
    # in the policy's round the labels are still the expert's: an untrained policy's actions
    # disagree with them, and every state it visited with a plan got a label
    labelled = [t for t in r1 if t[2] is not None]
    assert labelled and any(t[2] != t[4] for t in labelled)
    assert stats["labels"] == sum(t[2] is not None for t in trace)


def test_the_policy_is_dgmem_s_network_conditioned_on_the_goal_feature(studio):
    from dgmem.models.policy import PolicyNet
    from dgmem.research.experiments.navigate import _new_policy
    net = _new_policy(studio.cfg, studio.enc.dim, 3, 0)
    assert isinstance(net, PolicyNet) and net.feature_dim == studio.enc.dim
    obs = torch.zeros(1, studio.enc.dim)
    g1, g2 = torch.zeros(1, studio.enc.dim), torch.ones(1, studio.enc.dim)
    with torch.no_grad():
        l1 = net(obs[:, None], g1[:, None], net.initial_state(1))[0]
        l2 = net(obs[:, None], g2[:, None], net.initial_state(1))[0]
    assert not torch.allclose(l1, l2)


def test_the_random_reference_acts_uniformly_with_the_policys_interface():
    from dgmem.research.experiments.navigate import RandomPolicy
    pol = RandomPolicy(3)
    gen = torch.Generator().manual_seed(0)
    h = pol.initial_state(1)
    acts = [int(pol.act(torch.zeros(1, 4), torch.zeros(1, 4), h, generator=gen)[0][0])
            for _ in range(3000)]
    counts = np.bincount(acts, minlength=3) / 3000
    assert np.allclose(counts, 1 / 3, atol=0.03)


def test_training_pairs_come_from_the_baselines_own_ranges_when_set(studio):
    """experiment.train_distance_bins (the dense-PPO sanity check's near goals) replaces
    eval.distance_bins for the training pairs only."""
    rng = np.random.default_rng(3)
    default = [d for _, _, d in studio.pairs(6, rng)]
    assert max(default) >= 3.0                      # the eval bins cycle up to 8 m
    import dataclasses
    near = with_overrides(studio.cfg, experiment={"train_distance_bins": [1.0, 2.0]})
    ds = [d for _, _, d in dataclasses.replace(studio, cfg=near).pairs(6, rng)]
    assert all(1.0 <= d < 2.0 for d in ds), ds


def test_a_cell_with_its_own_training_pairs_is_another_cell_and_dgmem_refuses_them():
    from dgmem.common.errors import InvalidInput
    from dgmem.research.experiments.runner import cells
    plain, = cells("navigate", ["ppo_dense"], ["studio"], [0], 2000)
    near, = cells("navigate", ["ppo_dense"], ["studio"], [0], 2000, pairs=[1.0, 2.0])
    assert plain.name == "ppo_dense__studio__s0__2000"
    assert near.name == "ppo_dense__studio__s0__2000__pairs1-2"
    # a PPO rate other than the default is another cell; nothing else is renamed by it
    slow, bc = cells("navigate", ["ppo_dense", "bc"], ["studio"], [0], 2000, ppo_lr=0.0)
    assert slow.name == "ppo_dense__studio__s0__2000__lr0" and bc.name == "bc__studio__s0__2000"
    # the curiosity baselines' PPO runs at the same rate, so their cells are named by it too
    rnd, straight = cells("explore", ["rnd", "straight"], ["studio"], [0], 2000, ppo_lr=0.0)
    assert rnd.name == "rnd__studio__s0__2000__lr0"
    assert straight.name == "straight__studio__s0__2000"
    with pytest.raises(InvalidInput, match="baselines"):
        cells("navigate", ["dgmem", "ppo_dense"], ["studio"], [0], 2000, pairs=[1.0, 2.0])
    with pytest.raises(InvalidInput):
        cells("explore", ["random"], ["studio"], [0], 2000, pairs=[1.0, 2.0])


def test_the_config_refuses_training_ranges_that_do_not_increase():
    from dgmem.common.errors import ConfigError
    with pytest.raises(ConfigError, match="train_distance_bins"):
        load_full_config(overrides=["experiment.train_distance_bins=[2.0, 1.0]"])
    assert load_full_config(overrides=["experiment.train_distance_bins=[1.0, 2.0]"]) \
        .experiment.train_distance_bins == [1.0, 2.0]


def test_pairs_never_put_the_robot_where_its_body_touches_an_obstacle(studio):
    """The ground truth's reachable raster and the robot's collision check can disagree at
    an obstacle's edge (a villa cell did): a pose the robot refuses is drawn again."""
    from dgmem.navigation.episodes import draw_episodes
    xs = [studio.gt.sample_pose(np.random.default_rng(k))[0] for k in range(50)]
    mid = float(np.median(xs))
    refused: list[tuple[float, float]] = []

    def free(x: float, y: float) -> bool:          # refuse every pose west of the middle
        ok = x > mid
        if not ok:
            refused.append((x, y))
        return ok
    eps = draw_episodes(studio.gt, 6, [1.0, 3.0, 5.0], np.random.default_rng(0), free)
    assert len(eps) == 6 and refused
    assert all(s[0] > mid and g[0] > mid for s, g, _ in eps)
    plain = draw_episodes(studio.gt, 6, [1.0, 3.0, 5.0], np.random.default_rng(0))
    same = draw_episodes(studio.gt, 6, [1.0, 3.0, 5.0], np.random.default_rng(0),
                     lambda x, y: True)
    assert plain == same                           # nothing refused: the same draws
    for s, g, _ in studio.pairs(4, np.random.default_rng(1)):
        assert not studio.robot.collides(*s[:2]) and not studio.robot.collides(*g[:2])


def test_point_goal_is_distance_and_bearing_in_the_robot_frame():
    from dgmem.research.experiments.navigate import point_goal
    ahead = point_goal((1.0, 1.0, 0.0), (3.0, 1.0, 0.0), 8)
    assert ahead.shape == (8,) and ahead.dtype == np.float32
    assert np.allclose(ahead[:3], [1.0, 1.0, 0.0], atol=1e-6) and not ahead[3:].any()
    # facing +y, a goal 1 m along +x is on the robot's right: bearing -90 degrees
    right = point_goal((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0), 8)
    assert np.allclose(right[:3], [0.5, 0.0, -1.0], atol=1e-6)


def test_ppo_point_is_told_the_goal_from_its_pose_at_every_step(studio):
    from dgmem.research.experiments.navigate import RandomPolicy, evaluate_policy, point_goal

    class Recording(RandomPolicy):
        def act(self, obs, goal, h, start=None, greedy=False, generator=None):
            seen.append((goal[0].numpy().copy(), studio.pose()))
            return super().act(obs, goal, h, start, greedy, generator)

    seen: list = []
    (s0, goal, d), = studio.pairs(1, np.random.default_rng(3))
    evaluate_policy(studio, Recording(3), [(s0, goal, d)], point=True)
    assert len(seen) > 3
    for g, pose in seen:
        assert np.allclose(g, point_goal(pose, goal, studio.enc.dim), atol=1e-6)
    assert len({tuple(np.round(g[:3], 4)) for g, _ in seen}) > 1   # it moves with the robot


def test_ppo_point_is_a_sanity_check_never_run_by_default():
    from dgmem.research.experiments.runner import NAV_DEFAULT, NAV_METHODS
    assert "ppo_point" in NAV_METHODS and "ppo_point" not in NAV_DEFAULT
    assert {"dgmem", "bc", "dagger", "ppo_dense", "ppo_sparse", "random"} == set(NAV_DEFAULT)


def test_the_ppo_baselines_learn_at_their_own_constant_rate_or_the_learners(studio):
    from dgmem.research.experiments.navigate import train_ppo
    from dgmem.research.experiments.runner import ppo_lr_of
    assert ppo_lr_of(studio.cfg) is None                       # the default: plain names
    orig = studio.cfg
    own = with_overrides(orig, experiment={"ppo_lr": 0.005})
    assert ppo_lr_of(own) == 0.005
    studio.cfg = own
    try:
        net, stats = train_ppo(studio, [studio.robot], 1, seed=0, sparse=False,
                               log=lambda m: None)
        assert stats["lr"] == stats["lr_final"] == stats["lr_ran"] == 0.005
        studio.cfg = with_overrides(own, experiment={"ppo_lr": 0.0})
        net, stats = train_ppo(studio, [studio.robot], 1, seed=0, sparse=False,
                               log=lambda m: None)
        assert (stats["lr"], stats["lr_final"]) == (own.learner.lr, own.learner.lr_final)
        assert stats["lr_ran"] == pytest.approx(own.learner.lr_final)   # its schedule ran out
    finally:
        studio.cfg = orig


def test_a_ppo_checkpoint_resumes_only_at_its_own_learning_rate(studio, tmp_path):
    from dgmem.research.experiments.navigate import train_ppo
    orig, ckpt = studio.cfg, tmp_path / "checkpoint.pt"
    logs: list[str] = []
    try:
        studio.cfg = with_overrides(orig, experiment={"ppo_lr": 0.005})
        _, first = train_ppo(studio, [studio.robot], 1, 0, False, ckpt, logs.append)
        one = first["env_steps"]
        _, same = train_ppo(studio, [studio.robot], 2 * one, 0, False, ckpt, logs.append)
        assert any(m.startswith("resumed") for m in logs) and same["updates"] == 2
        studio.cfg = with_overrides(orig, experiment={"ppo_lr": 0.002})
        _, other = train_ppo(studio, [studio.robot], 2 * one, 0, False, ckpt, logs.append)
        assert any("starting again" in m for m in logs)
        assert other["updates"] == 2 and other["lr"] == 0.002   # from zero, not from 2
    finally:
        studio.cfg = orig


def test_the_baselines_ppo_runs_at_experiment_ppo_lr_held_constant_and_0_is_the_learners():
    from dgmem.common.config import learner_config
    from dgmem.ops.config import default_full_config
    from dgmem.research.experiments.navigate import ppo_learner_config
    cfg = default_full_config()
    lc = ppo_learner_config(cfg, 5000)
    assert lc.lr == lc.lr_final == cfg.experiment.ppo_lr
    paper = ppo_learner_config(with_overrides(cfg, experiment={"ppo_lr": 0.0}), 5000)
    assert paper == learner_config(cfg, 5000) and paper.lr != paper.lr_final


def test_a_curiosity_policy_point_says_what_each_action_was_paid():
    """The row's ``policy`` entries: each action's share and mean intrinsic reward (None for
    an action not taken), the mean reward and the entropy after the update."""
    p = _policy_point(300, np.array([MOVE_AHEAD, MOVE_AHEAD, TURN_RIGHT]),
                      np.array([1.0, 3.0, 5.0], np.float32), 3, {"entropy": 0.5})
    assert p["steps"] == 300 and p["entropy"] == 0.5
    assert p["actions"] == pytest.approx([2 / 3, 0.0, 1 / 3], abs=1e-4)
    assert p["reward_by_action"][TURN_LEFT] is None
    assert p["reward_by_action"][MOVE_AHEAD] == 2.0 and p["reward_by_action"][TURN_RIGHT] == 5.0
    assert p["reward_mean"] == 3.0
    assert _policy_point(0, np.array([], np.int64), np.array([], np.float32), 3, {})[
        "entropy"] is None   # an update that dropped every segment still gives a point


class _Killed(Exception):
    pass


def test_a_dagger_run_killed_after_a_round_resumes_to_the_run_it_would_have_been(studio,
                                                                                tmp_path):
    """The checkpoint after each round holds the policy, its optimizer, the labels and both
    generators: resumed, the run ends on the weights and stats of an uninterrupted one."""
    from dgmem.research.experiments.navigate import train_dagger
    whole, w_stats = train_dagger(studio, 60, seed=0, log=lambda m: None,
                                  ckpt=tmp_path / "whole.pt")

    def kill_after_round_0(msg: str) -> None:
        if msg.startswith("dagger round 0"):
            raise _Killed(msg)

    ckpt = tmp_path / "killed.pt"
    with pytest.raises(_Killed):
        train_dagger(studio, 60, seed=0, log=kill_after_round_0, ckpt=ckpt)
    said: list[str] = []
    resumed, r_stats = train_dagger(studio, 60, seed=0, log=said.append, ckpt=ckpt)
    assert any(m.startswith("resumed") and "after 1 rounds" in m for m in said)
    assert not any(m.startswith("dagger round 0") for m in said)   # round 0 was not redone
    assert r_stats == w_stats and r_stats["rounds"] == 2
    for (k, a), (_, b) in zip(whole.state_dict().items(), resumed.state_dict().items()):
        assert torch.equal(a, b), k
    # a checkpoint of another plan (here another budget) is not resumed
    said.clear()
    train_dagger(studio, 40, seed=0, log=said.append, ckpt=ckpt)
    assert any("another plan" in m for m in said) and not any("resumed" in m for m in said)
