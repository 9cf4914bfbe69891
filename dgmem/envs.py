"""Gymnasium environments of dgmem's simulated houses: ImageNav on ``dgmem eval``'s episodes,
and exploration.

Importing this module registers them (Gymnasium 1.x loads no plugins by entry point)::

    import gymnasium as gym
    import dgmem.envs                                   # registers dgmem/ImageNav-v0, ...
    env = gym.make("dgmem/ImageNav-v0", preset="studio")
    env = gym.make("dgmem.envs:dgmem/ImageNav-v0")      # the same, without the import

``dgmem/ImageNav-v0`` has the episode rules of ``dgmem eval`` (docs/learning.md): the
episodes are the house's episode-set file (``navigation/episodes/<preset>.json``, ``dgmem
episodes``; other houses draw theirs with ``dgmem.navigation.episodes.draw_episodes`` from
``episode_seed``), ``reset(options={"episode": i})`` starts episode i (without it, a random
episode from the env's seeded generator), arrival within ``eval.success_distance`` (1 m,
geodesic) terminates, ``eval.max_steps`` (500) steps truncate, and the last step's ``info``
holds ``success``, ``spl``, ``dts`` and ``path_length`` as ``dgmem.navigation.metrics``
scores them (``is_success`` too, the key Stable-Baselines3 reads). The reward is the dense
ImageNav reward of ``services/actor/sim/reward.py`` with ``[reward]``'s coefficients.

Observations are a dict: ``rgb`` (the camera, HxWx3 uint8), ``goal`` (the goal image, the
camera's view at the goal pose) and, with ``pose=True`` (the default), ``pose``: the robot's
own noisy estimate (x, y, yaw) relative to the episode's start (``sim.odom_noise_tau``), the
only pose DGMem sees. Actions are the robot's three: 0 move_ahead (0.25 m), 1 turn_left,
2 turn_right (30 degrees; ``dgmem.common.robot``). ``dgmem/Explore-v0`` has no goal: each newly
visited 0.25 m cell (``sim.coverage_cell``) earns ``reward.new_cell``, and ``info`` holds the
coverage of the house's reachable floor so far.

Ground truth (geodesic distances, coverage) stays inside the environment: this is the
label-using side of the comparison, as the baselines are.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dgmem.common.config import Config, load_config
from dgmem.common.robot import ACTION_NAMES
from dgmem.navigation.metrics import EpisodeResult
from dgmem.services.actor.sim.groundtruth import Coverage, GroundTruth
from dgmem.services.actor.sim.odometry import make_odometry
from dgmem.services.actor.sim.presets import scene_config
from dgmem.services.actor.sim.reward import DenseReward, NewCells
from dgmem.services.actor.sim.world import make_robot

IMAGENAV_ID = "dgmem/ImageNav-v0"
EXPLORE_ID = "dgmem/Explore-v0"
Episode = tuple[tuple[float, float, float], tuple[float, float, float], float]

__all__ = ["EXPLORE_ID", "IMAGENAV_ID", "ExploreEnv", "ImageNavEnv", "episodes_for"]


def _config(config: str | Path | Config | None, overrides: Sequence[str], preset: str,
            layout_seed: int | None) -> Config:
    cfg = config if isinstance(config, Config) else load_config(config, list(overrides))
    return scene_config(cfg, preset, layout_seed)


def episodes_for(cfg: Config, gt: GroundTruth, preset: str,
                 episodes_file: str | Path | None = None, episode_seed: int = 1,
                 n: int = 100, free: Callable[[float, float], bool] | None = None
                 ) -> tuple[list[Episode], str]:
    """(episodes, where they came from) of a house: ``episodes_file``, else the shipped
    ``navigation/episodes/<preset>.json`` when it was made for this layout, else ``n``
    episodes
    drawn from ``episode_seed`` as ``dgmem eval --seed`` draws them."""
    from dgmem.navigation.episodes import EPISODE_DIR, load_episode_set
    if episodes_file is not None:
        return load_episode_set(Path(episodes_file), gt)[1], str(episodes_file)
    shipped = EPISODE_DIR / f"{preset}.json"
    if shipped.is_file():
        from dgmem.common.errors import InvalidInput
        try:
            return load_episode_set(shipped, gt, preset)[1], str(shipped)
        except InvalidInput:          # another layout seed or robot: draw instead
            pass
    from dgmem.navigation.episodes import draw_episodes
    eps = draw_episodes(gt, n, list(cfg.eval.distance_bins), np.random.default_rng(episode_seed),
                    free)
    return eps, f"drawn, seed {episode_seed}"


class _HouseEnv(gym.Env):
    """One simulated robot in one house; the parts both environments share."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, preset: str = "studio", *, config: str | Path | Config | None = None,
                 overrides: Sequence[str] = (), layout_seed: int | None = None,
                 pose: bool = True, max_steps: int | None = None,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.cfg = _config(config, overrides, preset, layout_seed)
        self.preset = preset
        sim = self.cfg.sim
        self.max_steps = int(max_steps if max_steps is not None else self.cfg.eval.max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        self.robot = make_robot(sim, seed=0)
        self._closed = False
        self.gt = GroundTruth(self.robot.scene, sim.occupancy_res, sim.robot_radius,
                              sim.robot_height)
        self.with_pose = bool(pose)
        img = spaces.Box(0, 255, (sim.height, sim.width, 3), np.uint8)
        obs: dict[str, spaces.Space[Any]] = {"rgb": img}
        obs.update(self._extra_spaces(img))
        if self.with_pose:
            b = self.cfg.memory.world_bound_m         # beyond it, a pose is an odometry fault
            obs["pose"] = spaces.Box(np.array([-b, -b, -math.pi], np.float32),
                                     np.array([b, b, math.pi], np.float32), (3,), np.float32)
        self.observation_space: spaces.Dict = spaces.Dict(obs)
        self.action_space: spaces.Discrete = spaces.Discrete(len(ACTION_NAMES))
        self.steps = 0
        self.path_length = 0.0

    def _extra_spaces(self, img: spaces.Box) -> dict[str, spaces.Space[Any]]:
        return {}

    # -- shared mechanics -------------------------------------------------------------
    def _place(self, pose: Sequence[float]) -> None:
        """Put the robot at ``pose`` with a fresh odometry (its estimate starts at 0 here)."""
        self.robot.place(float(pose[0]), float(pose[1]), float(pose[2]))
        seed = int(self.np_random.integers(2 ** 63 - 1))
        self.robot.odometry = make_odometry(self.cfg.sim.odom_model, self.cfg.sim.odom_noise_tau,
                                            np.random.default_rng(seed))
        self.steps, self.path_length = 0, 0.0

    def _act(self, action: Any) -> bool:
        """Execute ``action``; whether it collided. Counts steps and path length."""
        if not self.action_space.contains(action):
            raise ValueError(f"invalid action {action!r}: expected 0..{len(ACTION_NAMES) - 1}")
        x0, y0 = self.robot.x, self.robot.y
        res = self.robot.act(int(action))
        self.steps += 1
        self.path_length += math.dist((x0, y0), (self.robot.x, self.robot.y))
        return bool(res.observation.collided)

    def _obs(self) -> dict[str, np.ndarray]:
        o = self.robot.observe()
        out = {"rgb": np.array(o.image, np.uint8, copy=True)}
        out.update(self._extra_obs())
        if self.with_pose:
            b = self.cfg.memory.world_bound_m
            out["pose"] = np.clip(np.array([o.pose.x, o.pose.y, o.pose.yaw], np.float32),
                                  [-b, -b, -math.pi], [b, b, math.pi]).astype(np.float32)
        return out

    def _extra_obs(self) -> dict[str, np.ndarray]:
        return {}

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return np.array(self.robot.observe().image, np.uint8, copy=True)
        return None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.robot.close()


class ImageNavEnv(_HouseEnv):
    """``dgmem/ImageNav-v0``: reach the place a goal image was taken (module docstring).

    ``episodes_file``: an episode-set file (``dgmem episodes``) instead of the house's own;
    ``episode_seed``/``episodes``: the seed and count of episodes drawn for a house without a
    matching set. ``self.episodes`` lists (start, goal, shortest) triples."""

    def __init__(self, preset: str = "studio", *, episodes_file: str | Path | None = None,
                 episode_seed: int = 1, episodes: int = 100, **kw: Any) -> None:
        super().__init__(preset, **kw)
        try:
            self.episodes, self.episode_source = episodes_for(
                self.cfg, self.gt, preset, episodes_file, episode_seed, episodes,
                lambda x, y: not self.robot.collides(x, y))
        except BaseException:
            self.close()
            raise
        from dgmem.navigation.episodes import _range_name
        bins = list(self.cfg.eval.distance_bins)
        self.ranges = [_range_name(bins, d) for _, _, d in self.episodes]
        self.reward_fn = DenseReward(self.cfg.reward, self.cfg.eval.success_distance)
        self.episode = -1
        sim = self.cfg.sim
        self.goal_image = np.zeros((sim.height, sim.width, 3), np.uint8)
        self.distance = math.inf

    def _extra_spaces(self, img: spaces.Box) -> dict[str, spaces.Space[Any]]:
        return {"goal": img}

    def _extra_obs(self) -> dict[str, np.ndarray]:
        return {"goal": self.goal_image.copy()}

    @property
    def goal(self) -> tuple[float, float, float]:
        return self.episodes[self.episode][1]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "episode" in options:
            k = options["episode"]
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)) \
                    or not 0 <= int(k) < len(self.episodes):
                raise ValueError(f"options['episode'] must be 0..{len(self.episodes) - 1}, "
                                 f"got {k!r}")
            self.episode = int(k)
        else:
            self.episode = int(self.np_random.integers(len(self.episodes)))
        start, goal, _ = self.episodes[self.episode]
        self._place(start)
        self.goal_image = np.array(self.robot.render_at(*goal), np.uint8, copy=True)
        self.distance = self.gt.geodesic((self.robot.x, self.robot.y), goal[:2])
        self.reward_fn.reset(self.distance)
        return self._obs(), self._info(False)

    def _info(self, collided: bool, terms: dict[str, float] | None = None) -> dict[str, Any]:
        _, _, shortest = self.episodes[self.episode]
        return {"episode_index": self.episode, "range": self.ranges[self.episode],
                "shortest": float(shortest), "geodesic": float(self.distance),
                "success": bool(self.reward_fn.arrived(self.distance)), "steps": self.steps,
                "collided": collided, "reward_terms": dict(terms or {})}

    def result(self, stopped: bool) -> EpisodeResult:
        """The episode so far as ``dgmem eval`` scores one (``stopped``: it ended itself)."""
        return EpisodeResult(float(self.episodes[self.episode][2]), self.path_length,
                             self.distance, self.steps, stopped,
                             self.cfg.eval.success_distance)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                         dict[str, Any]]:
        if self.episode < 0:
            raise RuntimeError("call reset() before step()")
        collided = self._act(action)
        self.distance = self.gt.geodesic((self.robot.x, self.robot.y), self.goal[:2])
        terms = self.reward_fn.step(self.distance)
        terminated = terms.arrived
        truncated = not terminated and self.steps >= self.max_steps
        info = self._info(collided, terms.as_dict())
        if terminated or truncated:
            r = self.result(stopped=terminated)
            info.update(success=r.success, is_success=r.success, spl=r.spl,
                        dts=r.final_distance, path_length=r.path_length)
        return self._obs(), float(terms.total), terminated, truncated, info


class ExploreEnv(_HouseEnv):
    """``dgmem/Explore-v0``: visit as much of the house as possible (module docstring).

    Each episode starts at a pose drawn from the reachable floor by the env's seeded
    generator, or at ``options={"start": (x, y, yaw)}``; coverage starts from zero."""

    def __init__(self, preset: str = "studio", **kw: Any) -> None:
        super().__init__(preset, **kw)
        self.coverage = Coverage(self.gt, self.cfg.sim.coverage_cell)
        self.reward_fn = NewCells(self.cfg.reward, self.coverage)
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "start" in options:
            start = tuple(float(v) for v in options["start"])
            if len(start) != 3 or not all(math.isfinite(v) for v in start):
                raise ValueError(f"options['start'] must be (x, y, yaw), got {start!r}")
            if not self.gt.is_reachable(start[0], start[1]):
                raise ValueError(f"options['start'] {start} is off the reachable floor")
        else:
            start = self.gt.sample_pose(self.np_random)
        self._place(start)
        self.reward_fn.reset()
        self.reward_fn.step(self.robot.x, self.robot.y)      # the start cell earns nothing
        self._started = True
        return self._obs(), self._info(False, 0)

    def _info(self, collided: bool, new: int) -> dict[str, Any]:
        return {"coverage": self.coverage.value, "new_cells": new,
                "visited_cells": self.reward_fn.visited, "steps": self.steps,
                "path_length": self.path_length, "collided": collided}

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                         dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        collided = self._act(action)
        reward, new = self.reward_fn.step(self.robot.x, self.robot.y)
        truncated = self.steps >= self.max_steps
        return self._obs(), float(reward), False, truncated, self._info(collided, new)


def register() -> None:
    """Register both environments (idempotent: a second import or a reload is a no-op)."""
    for env_id, entry in ((IMAGENAV_ID, "dgmem.envs:ImageNavEnv"),
                          (EXPLORE_ID, "dgmem.envs:ExploreEnv")):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, disable_env_checker=False)


register()
