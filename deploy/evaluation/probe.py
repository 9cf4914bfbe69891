"""The leg-following probe (``dgmem eval --probe edges``): can the learned policy walk the
graph's own edges?

The navigator's plan is a chain of edges, and the local policy walks each one from the node
it is at toward the next node's view (paper §III-E). The probe isolates that skill from
localization and planning: for sampled stored edges, in both directions, the robot starts on
the source node's true pose, the policy (greedy, its GRU reset) is aimed at the destination
node's feature, and the trial succeeds when the robot comes within ``eval.reach_m`` of the
destination's true position *facing its view* (heading within half a turn, ``sim.turn_deg``
/ 2) within the edge's stored trajectory length + ``SLACK`` steps (the same budget both
ways). A node is a view, not a place: many edges join two headings at one spot (a turn), and
by position alone the robot would arrive on them whatever it did. The position-only rate is
reported beside it (``position``). So are the two kinds of edge apart: ``turns``, whose
destination stands within ``eval.reach_m`` of the source (a change of heading only, which a
policy that spins in place solves within the slack whatever its goal), and ``moves``, the
edges where the robot has to go somewhere. Houses take the node truth the simulator recorded
at admission; the GridWorld's pose estimates are exact, so its cells are the truth.

Evaluation only: it reads ground truth, and nothing in memory or learner imports it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from dgmem.common.errors import InvalidInput
from dgmem.common.robot import wrap_angle
from dgmem.navigation.metrics import wilson_interval

PROBES = ("edges",)
SLACK = 10
"""Steps beyond the stored trajectory's length that a trial may take."""
LENGTH_BINS = ((1, 2), (3, 4), (5, 8), (9, 10**9))
"""Trajectory-length ranges (steps) the arrival rate is broken down by."""


def check_probe(name: str) -> str:
    if name not in PROBES:
        raise InvalidInput(f"unknown probe {name!r}: expected {', '.join(PROBES)}")
    return name


def directed_edges(mem, edges: int, rng: np.random.Generator) -> list[tuple[int, int, int]]:
    """(source, destination, stored trajectory length) for up to ``edges`` undirected edges
    with a trajectory, drawn without replacement, each in both directions."""
    und = sorted((e.a, e.b, len(e.traj.actions)) for e in mem.graph.edges.values()
                 if e.traj is not None and len(e.traj.actions) > 0)
    if not und:
        raise InvalidInput("the graph has no edge with a stored trajectory to probe")
    if 0 < edges < len(und):
        pick = sorted(rng.choice(len(und), size=edges, replace=False).tolist())
        und = [und[i] for i in pick]
    return [t for a, b, n in und for t in ((a, b, n), (b, a, n))]


def summarize_trials(trials: list[dict[str, object]]) -> dict[str, object]:
    """Arrival rate overall and by trajectory length, with 95 % Wilson intervals; the
    position-only rate under ``position``."""
    def rate(sel: list[dict[str, object]]) -> dict[str, object]:
        k = sum(bool(t["arrived"]) for t in sel)
        kp = sum(bool(t["at_position"]) for t in sel)
        lo, hi = wilson_interval(k, len(sel))
        plo, phi = wilson_interval(kp, len(sel))
        n = max(1, len(sel))
        return {"trials": len(sel), "arrived": k,
                "arrival_rate": round(k / n, 4), "arrival_ci95": [round(lo, 4), round(hi, 4)],
                "position": {"arrived": kp, "arrival_rate": round(kp / n, 4),
                             "arrival_ci95": [round(plo, 4), round(phi, 4)]}}
    by_len: dict[str, object] = {}
    for lo, hi in LENGTH_BINS:
        sel = [t for t in trials if lo <= int(t["length"]) <= hi]  # type: ignore[call-overload]
        if sel:
            by_len[f"{lo}-{hi}" if hi < 10**9 else f"{lo}+"] = rate(sel)
    return {**rate(trials), "by_length": by_len,
            "moves": rate([t for t in trials if not t["turn"]]),
            "turns": rate([t for t in trials if t["turn"]])}


def _greedy(policy, obs_f: np.ndarray, goal_f: np.ndarray, h: torch.Tensor,
            start: bool) -> tuple[int, torch.Tensor]:
    a, _, _, h2 = policy.act(torch.as_tensor(obs_f[None]), torch.as_tensor(goal_f[None]), h,
                             torch.tensor([start]), greedy=True)
    return int(a[0]), h2


def probe_edges(run_dir: Path, edges: int = 100, seed: int = 0,
                overrides: list[str] | tuple[str, ...] = (),
                progress: Callable[[int, int], None] | None = None) -> dict[str, object]:
    """Run the probe on a trained run (house or GridWorld); see the module docstring."""
    from dgmem.evaluation.evaluate import load_run
    if edges < 0:
        raise InvalidInput(f"--probe-edges must be >= 0, got {edges}")
    cfg, scene, mem, policy = load_run(run_dir, overrides)
    try:
        rng = np.random.default_rng(seed)
        legs = directed_edges(mem, edges, rng)
        feats = mem.graph.features
        world: _HouseProbe | _GridProbe = (_GridProbe(cfg, mem) if scene == "gridworld"
                                           else _HouseProbe(cfg, mem, scene, seed))
        reach = world.reach(cfg)
        yaw_tol = math.radians(cfg.sim.turn_deg) / 2 + 1e-6
        trials: list[dict[str, object]] = []
        try:
            for k, (src, dst, n) in enumerate(legs):
                obs_f = world.start(src)
                turn = world.distance(dst) <= reach
                h = policy.initial_state(1)
                arrived = at_position = False
                steps = 0
                for steps in range(1, n + SLACK + 1):
                    a, h = _greedy(policy, obs_f, feats[dst], h, steps == 1)
                    obs_f = world.act(a)
                    if world.distance(dst) <= reach:
                        at_position = True
                        if world.heading_error(dst) <= yaw_tol:
                            arrived = True
                            break
                trials.append({"src": src, "dst": dst, "length": n, "turn": turn,
                               "arrived": arrived,
                               "at_position": at_position, "steps": steps,
                               "final_m": round(world.distance(dst), 3)})
                if progress is not None:
                    progress(k + 1, len(legs))
        finally:
            world.close()
    finally:
        mem.close()
    return {"probe": "edges", "scene": scene, "seed": seed, "nodes": mem.graph.n,
            "undirected_edges": len(legs) // 2, "directed_trials": len(legs),
            "reach_m": round(reach, 3), "slack_steps": SLACK, **summarize_trials(trials),
            "per_trial": trials}


class _HouseProbe:
    """A pybullet house: the robot placed on node truth, distances in metres."""

    def __init__(self, cfg, mem, scene: str, seed: int) -> None:  # noqa: ANN001
        from dgmem.common.config import with_overrides
        from dgmem.services.actor.sim.world import make_robot
        truth = mem.nodes_truth()
        if not truth:
            raise InvalidInput("the run's graph has no node truth (the simulator's pose of each "
                               "node): the probe needs it; graphs built before it was "
                               "recorded cannot be probed")
        self.truth = truth
        sim = with_overrides(cfg, sim={"preset": scene} if not scene.endswith(
            (".urdf", ".obj", ".sdf")) else {"scene_file": scene}).sim
        self.robot = make_robot(sim, seed=seed)
        self.enc = mem.encoder

    def _pose(self, node: int) -> tuple[float, float, float]:
        t = self.truth.get(node)
        if t is None:
            raise InvalidInput(f"node {node} has no recorded true pose")
        return (float(t[0]), float(t[1]), float(t[3]))

    def start(self, node: int) -> np.ndarray:
        obs = self.robot.place(*self._pose(node))
        return self.enc.encode([obs.image])[0]

    def act(self, a: int) -> np.ndarray:
        return self.enc.encode([self.robot.act(a).observation.image])[0]

    def distance(self, node: int) -> float:
        x, y, _ = self._pose(node)
        return math.hypot(self.robot.x - x, self.robot.y - y)

    def heading_error(self, node: int) -> float:
        return abs(wrap_angle(self.robot.yaw - self._pose(node)[2]))

    def reach(self, cfg) -> float:  # noqa: ANN001
        return float(cfg.eval.reach_m)

    def close(self) -> None:
        self.robot.close()


class _GridProbe:
    """The GridWorld: a node's cell from its (exact) pose estimate, distances in metres."""

    def __init__(self, cfg, mem) -> None:  # noqa: ANN001
        from dgmem.services.actor.sim.gridworld import FourRooms
        g = cfg.gridworld
        self.env = FourRooms(g.size, (g.spawn[0], g.spawn[1]), g.cell_size)
        self.cell = float(g.cell_size)
        self.poses = np.asarray(mem.graph.poses[:mem.graph.n], np.float64)
        self.enc = mem.encoder
        self.spawn = (g.spawn[0], g.spawn[1])

    def _state(self, node: int) -> int:
        x, y = self.poses[node, 0], self.poses[node, 1]
        col = self.spawn[1] + int(round(x / self.cell))
        row = self.spawn[0] + int(round(y / self.cell))
        return row * self.env.size + col

    def start(self, node: int) -> np.ndarray:
        return self.enc.encode([self.env.place(self._state(node)).image])[0]

    def act(self, a: int) -> np.ndarray:
        return self.enc.encode([self.env.act(a).observation.image])[0]

    def distance(self, node: int) -> float:
        r, c = divmod(self._state(node), self.env.size)
        return self.cell * math.hypot(self.env.row - r, self.env.col - c)

    def heading_error(self, node: int) -> float:
        return 0.0                      # the GridWorld's agent has no heading

    def reach(self, cfg) -> float:  # noqa: ANN001
        return 0.5 * self.cell          # on the destination's cell

    def close(self) -> None:
        pass
