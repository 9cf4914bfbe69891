"""The Gymnasium environments (dgmem/envs.py) and the dense rewards beside the simulator."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dgmem.envs  # noqa: F401 - registers the environments
from dgmem.common.config import load_config
from dgmem.common.errors import ConfigError
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.navigation.episodes import EPISODE_DIR, load_episode_set
from dgmem.navigation.metrics import EpisodeResult
from dgmem.services.actor.sim.expert import Expert
from dgmem.services.actor.sim.groundtruth import Coverage, GroundTruth
from dgmem.services.actor.sim.reward import DenseReward, NewCells
from dgmem.services.actor.sim.world import make_robot


@pytest.fixture(scope="module")
def nav():
    env = gym.make("dgmem/ImageNav-v0", preset="studio")
    yield env
    env.close()


def _quiet_check(env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    return [str(w.message) for w in caught]


def test_both_environments_pass_gymnasiums_checker(nav):
    assert _quiet_check(nav) == []
    explore = gym.make("dgmem/Explore-v0", preset="studio")
    try:
        assert _quiet_check(explore) == []
    finally:
        explore.close()


def test_the_module_form_needs_no_import():
    code = ("import gymnasium as gym; e = gym.make('dgmem.envs:dgmem/ImageNav-v0', "
            "preset='studio', pose=False); o, i = e.reset(options={'episode': 2}); "
            "print(sorted(o), i['episode_index'], e.action_space); e.close()")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[0] == "['goal', 'rgb'] 2 Discrete(3)"


def test_observations_actions_and_the_shipped_episodes(nav):
    env = nav.unwrapped
    assert env.episode_source.endswith("studio.json") and len(env.episodes) == 100
    obs, info = nav.reset(options={"episode": 1})
    assert set(obs) == {"rgb", "goal", "pose"} and obs["rgb"].shape == (64, 64, 3)
    assert obs["rgb"].dtype == np.uint8 and obs["goal"].dtype == np.uint8
    assert np.allclose(obs["pose"], 0.0)             # the estimate starts at the episode start
    assert info["episode_index"] == 1 and info["range"] == "3-5m"
    assert info["shortest"] == pytest.approx(env.episodes[1][2])
    assert info["geodesic"] == pytest.approx(info["shortest"], abs=0.2)
    obs, *_ = nav.step(TURN_LEFT)
    assert obs["pose"][2] == pytest.approx(math.radians(30), abs=1e-5)
    with pytest.raises(ValueError, match="options\\['episode'\\] must be 0..99"):
        nav.reset(options={"episode": 100})


def _eval_side(sim, ec, episode, actions=None, tol=0.5):
    """What `dgmem eval` would score for a robot that executes these actions from the
    episode's start (deploy/evaluation/evaluate.py's accounting), with the expert choosing them when
    ``actions`` is None; stops at the first arrival, as the environment does."""
    start, goal, shortest = episode
    robot = make_robot(sim, seed=0)
    try:
        gt = GroundTruth(robot.scene, sim.occupancy_res, sim.robot_radius, sim.robot_height)
        expert = Expert.from_ground_truth(gt, sim.move_step, sim.turn_deg)
        robot.place(*start)
        done, path, steps, stopped = [], 0.0, 0, False
        while steps < ec.max_steps:
            pose = (robot.x, robot.y, robot.yaw)
            if actions is None:
                a = expert.next_action(pose, goal[:2], tol)
                if a is None:
                    break
            elif steps == len(actions):
                break
            else:
                a = actions[steps]
            robot.act(a)
            done.append(a)
            path += math.dist(pose[:2], (robot.x, robot.y))
            steps += 1
            if gt.geodesic((robot.x, robot.y), goal[:2]) < ec.success_distance:
                stopped = True
                break
        final = gt.geodesic((robot.x, robot.y), goal[:2])
        return done, EpisodeResult(shortest, path, final, steps, stopped, ec.success_distance)
    finally:
        robot.close()


def _env_side(env, i, actions):
    env.reset(options={"episode": i})
    total = 0.0
    for k, a in enumerate(actions):
        _, r, term, trunc, info = env.step(a)
        total += r
        if term or trunc:
            assert k == len(actions) - 1, "the episode ended before its actions did"
            return info, total
    raise AssertionError("the episode did not end with its actions")


@pytest.mark.parametrize("i", [0, 2, 4])
def test_replaying_an_episodes_actions_scores_as_evaluation_does(nav, i):
    env = nav.unwrapped
    cfg = env.cfg
    gt = env.gt
    episode = load_episode_set(EPISODE_DIR / "studio.json", gt, "studio")[1][i]
    actions, want = _eval_side(cfg.sim, cfg.eval, episode)
    assert want.success and want.spl > 0.3
    info, total = _env_side(nav, i, actions)
    assert info["success"] is want.success and info["is_success"] is want.success
    assert info["spl"] == pytest.approx(want.spl, abs=1e-9)
    assert info["dts"] == pytest.approx(want.final_distance, abs=1e-9)
    assert info["path_length"] == pytest.approx(want.path_length, abs=1e-9)
    # the dense reward: geodesic progress + the success bonus - slack per step
    r = cfg.reward
    expect = r.progress * (want.shortest - want.final_distance) + r.success \
        - r.slack * want.steps
    assert total == pytest.approx(expect, abs=0.25)   # start snapped to a cell: ~0.1 m


def test_a_failed_episode_truncates_and_scores_as_evaluation_does():
    env = gym.make("dgmem/ImageNav-v0", preset="studio", max_steps=40, pose=False)
    try:
        cfg = env.unwrapped.cfg
        rng = np.random.default_rng(3)
        actions = [int(a) for a in rng.choice([MOVE_AHEAD, TURN_LEFT, TURN_RIGHT], 40,
                                              p=[0.4, 0.3, 0.3])]
        episode = env.unwrapped.episodes[5]          # 5-8 m: 40 random actions never arrive
        from dataclasses import replace
        done, want = _eval_side(cfg.sim, replace(cfg.eval, max_steps=40), episode, actions)
        assert not want.success and len(done) == 40
        env.reset(options={"episode": 5})
        for a in actions[:-1]:
            *_, term, trunc, info = env.step(a)
            assert not (term or trunc)
        *_, term, trunc, info = env.step(actions[-1])
        assert trunc and not term and info["success"] is False and info["spl"] == 0.0
        assert info["dts"] == pytest.approx(want.final_distance, abs=1e-9)
        assert info["path_length"] == pytest.approx(want.path_length, abs=1e-9)
    finally:
        env.close()


def test_explore_rewards_new_cells_and_reports_coverage():
    env = gym.make("dgmem/Explore-v0", preset="studio", max_steps=12)
    try:
        obs, info = env.reset(seed=5)
        assert set(obs) == {"rgb", "pose"} and info["visited_cells"] == 1
        start = env.unwrapped.robot.x, env.unwrapped.robot.y, env.unwrapped.robot.yaw
        total, cells = 0.0, 0
        for k in range(12):
            _, r, term, trunc, info = env.step(MOVE_AHEAD if k % 4 else TURN_LEFT)
            total += r
            cells += info["new_cells"]
            assert not term and trunc == (k == 11)
        assert total == pytest.approx(cells * env.unwrapped.cfg.reward.new_cell)
        assert info["coverage"] == pytest.approx((1 + cells) / env.unwrapped.coverage.total)
        _, again = env.reset(options={"start": start})
        assert cells > 0 and again["visited_cells"] == 1 and again["new_cells"] == 0
        assert again["coverage"] < info["coverage"]
    finally:
        env.close()


def test_dense_reward_terms(cfg):
    r = DenseReward(cfg.reward, 1.0)
    r.reset(3.0)
    t = r.step(2.5)
    assert (t.progress, t.success, t.slack, t.arrived) == (0.5, 0.0, -0.01, False)
    t = r.step(math.inf)                    # a reading off the floor: no progress term
    assert t.progress == 0.0 and math.isfinite(t.total)
    t = r.step(0.9)
    assert t.arrived and t.progress == pytest.approx(1.6) and t.success == 2.5
    assert t.total == pytest.approx(1.6 + 2.5 - 0.01)


def test_new_cells_counts_each_cell_once(cfg):
    robot = make_robot(cfg.sim)
    try:
        s = cfg.sim
        gt = GroundTruth(robot.scene, s.occupancy_res, s.robot_radius, s.robot_height)
        nc = NewCells(cfg.reward, Coverage(gt, s.coverage_cell))
        x, y = robot.x, robot.y
        assert nc.step(x, y) == (1.0, 1) and nc.step(x, y) == (0.0, 0)
        nc.reset()
        assert nc.coverage.value == 0.0 and nc.step(x, y)[1] == 1
    finally:
        robot.close()


@pytest.mark.parametrize("override, needle", [
    ("reward.success=-1", "reward.success must be in [0.0, 1000.0]"),
    ("reward.slack=-0.1", "reward.slack must be in [0.0, 1000.0]"),
])
def test_reward_config_is_range_checked(override, needle):
    with pytest.raises(ConfigError) as exc:
        load_config(overrides=[override])
    assert needle in str(exc.value)
    sparse = load_config(overrides=["reward.progress=0", "reward.slack=0"]).reward
    assert (sparse.progress, sparse.slack, sparse.success) == (0.0, 0.0, 2.5)
