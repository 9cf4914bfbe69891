"""Oracles and failure causes for ``dgmem eval``: where house navigation loses.

A navigation episode can fail because the robot does not know where it is (localization),
because it does not know where the goal is in the graph (goal localization), because the graph
has no path (planning), or because the local policy cannot walk the legs of the plan. The
oracles replace one piece at a time by ground truth, so that the loss each piece costs can be
read off the same episodes:

- ``localize``: the robot's node and the goal's node are the graph nodes nearest to the true
  poses by geodesic distance on the occupancy grid (ties, e.g. nodes admitted while turning
  in place, go to the node facing most nearly the same way), instead of visual matches. A
  robot standing on its current subgoal's pose (within the expert's arrival tolerance) is
  localized at the subgoal even when another node lies nearer: the navigator re-plans from
  the node it localizes at once it sees the subgoal's view, and a neighbour whose plan leads
  back to the same subgoal would hold it there for the rest of the episode (measured: 6 of
  30 studio episodes held ~240 steps that way before this rule);
- ``policy``: the ground-truth expert (``services/actor/sim/expert.py``) walks the robot to
  each subgoal node's true position and turns it to the node's view heading, instead of the
  learned policy. The navigator still chooses the subgoals, decides arrival and stops.

Both together measure what the graph itself allows. Node positions come from the graph's
node truth (the simulator's pose recorded at admission); a graph without it (built before it
existed) falls back to the stored pose estimates composed with the actors' common start pose,
which is exact only at odometry noise 0.

Evaluation only: this module reads ground truth, and nothing in memory or learner imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dgmem.common.config import EvalConfig
from dgmem.common.errors import InvalidInput
from dgmem.common.graphview import GraphView
from dgmem.common.robot import TURN_LEFT, TURN_RIGHT, wrap_angle
from dgmem.models.policy import PolicyNet
from dgmem.navigation.navigator import Navigator

ORACLES = frozenset({"localize", "policy"})

LOC_TOL_M = 1.0        # a localization is right within this geodesic of the nearest node's
WRONG_GOAL_M = 1.0     # the goal node is wrong when this much farther than the nearest node
PLAN_FAIL_FRAC = 0.5   # "plan failed" when the graph had no path at this share of the steps
STUCK_WINDOW = 100     # "stuck or looping": no new closest approach in this many last steps
EXPERT_TOL_M = 0.15    # the expert stops this close to a subgoal node's true position

CAUSES = ("wrong goal node", "never localized", "plan failed", "stopped off goal",
          "policy stuck or looping", "subgoals looping", "timeout")


def parse_oracles(names: str | None) -> frozenset[str]:
    """``"localize,policy"`` -> frozenset; :class:`InvalidInput` naming an unknown oracle (the
    CLI's one-line error, exit code 2)."""
    out = frozenset(n.strip() for n in (names or "").split(",") if n.strip())
    bad = out - ORACLES
    if bad:
        raise InvalidInput(f"unknown oracle {', '.join(sorted(bad))}: expected "
                         f"{', '.join(sorted(ORACLES))}")
    return out


def node_positions(truth: dict[int, tuple[float, float, float, float]], estimates: np.ndarray,
                   start: tuple[float, float, float] | None) -> tuple[np.ndarray, str, int]:
    """(N x 3 world x, y, yaw per node, source, nodes with recorded truth).

    A node without recorded truth takes its pose estimate through the start pose the
    estimates are relative to (every simulated actor starts at the scene's spawn); source is
    ``"node_truth"``, ``"estimate"`` or ``"mixed"``."""
    n = len(estimates)
    out = np.empty((n, 3))
    sx, sy, syaw = start if start is not None else (0.0, 0.0, 0.0)
    c, s = math.cos(syaw), math.sin(syaw)
    for i in range(n):
        t = truth.get(i)
        if t is not None:
            out[i] = (t[0], t[1], t[3])
        else:
            ex, ey, eyaw = estimates[i, 0], estimates[i, 1], estimates[i, 3]
            out[i] = (sx + c * ex - s * ey, sy + s * ex + c * ey, wrap_angle(syaw + eyaw))
    k = sum(1 for i in range(n) if i in truth)
    source = "node_truth" if k == n else "estimate" if k == 0 else "mixed"
    return out, source, k


class NodeTruth:
    """Geodesic distances from any point to every graph node, on the ground truth's grid.

    One distance field per node, computed once (a Dijkstra each) and stacked, so a query is a
    lookup: the navigator asks at every step. Nodes farther than the ground truth's snap
    radius from the reachable area are unreachable (inf)."""

    def __init__(self, gt, positions: np.ndarray) -> None:
        self.gt = gt
        self.pos = np.asarray(positions, np.float64)
        n = len(self.pos)
        rows, cols = gt.spec.rows, gt.spec.cols
        self.fields = np.full((n, rows, cols), np.inf, np.float32)
        self.offset = np.zeros(n)
        for k, (x, y, _) in enumerate(self.pos):
            try:
                i, j = gt.nearest_navigable(x, y, max_dist=gt.snap_radius)
            except ValueError:
                continue
            cx, cy = gt.spec.center(i, j)
            self.offset[k] = math.hypot(x - cx, y - cy)
            self.fields[k] = gt.distance_field(cx, cy)

    def distances(self, x: float, y: float) -> np.ndarray:
        """Geodesic metres from (x, y) to every node (inf: unreachable, or (x, y) off the map)."""
        try:
            i, j = self.gt.nearest_navigable(x, y, max_dist=self.gt.snap_radius)
        except ValueError:
            return np.full(len(self.pos), np.inf)
        return self.fields[:, i, j].astype(np.float64) + self.offset

    def nearest(self, x: float, y: float, yaw: float | None = None) -> int | None:
        """The node nearest to (x, y) by geodesic distance (to the millimetre), then by
        heading; None when no node is reachable from there."""
        d = np.round(self.distances(x, y), 3)
        if not np.isfinite(d).any():
            return None
        tied = np.nonzero(d == d.min())[0]
        if yaw is None or len(tied) == 1:
            return int(tied[0])
        turn = np.abs([wrap_angle(float(self.pos[k, 2]) - yaw) for k in tied])
        return int(tied[int(np.argmin(turn))])


class OracleNavigator(Navigator):
    """The navigator with ground-truth localization (oracle ``localize``).

    The evaluation loop sets :attr:`pose` (the robot's true pose) before every step and
    :attr:`true_goal` before :meth:`reset`. Only the two localizations change: planning,
    subgoal arrival, re-planning and the stop rule are the navigator's own. Rule 6 (keep near
    the previous node) is skipped, as ground truth needs no guard against look-alikes."""

    def __init__(self, graph: GraphView, policy: PolicyNet, params: EvalConfig,
                 truth: NodeTruth, arrive_m: float = EXPERT_TOL_M,
                 arrive_rad: float = math.radians(15.0), turn_deg: float = 30.0,
                 origin: tuple[float, float, float] | None = None) -> None:
        """``arrive_m``, ``arrive_rad``: how near a subgoal's pose counts as standing on it
        (the expert's arrival: its tolerance, and half a turn). ``origin``: the world pose the
        graph's pose frame starts at (the actors' spawn); with it and odometry the tracked
        pose (rule 11) is the truth too, exact at odometry noise 0."""
        super().__init__(graph, policy, params, turn_deg=turn_deg)
        self.origin = origin
        self.truth = truth
        self.arrive_m, self.arrive_rad = arrive_m, arrive_rad
        self.pose: tuple[float, float, float] | None = None
        self.true_goal: tuple[float, float, float] | None = None    # world frame

    def _on_subgoal(self) -> bool:
        sub = self.state.subgoal
        if sub < 0 or self.pose is None:
            return False
        x, y, yaw = self.truth.pos[sub]
        return math.hypot(self.pose[0] - x, self.pose[1] - y) <= self.arrive_m + 1e-9 and \
            abs(wrap_angle(self.pose[2] - yaw)) <= self.arrive_rad + 1e-9

    def localize_goal(self, goal: np.ndarray) -> int:
        n = None if self.true_goal is None else self.truth.nearest(*self.true_goal)
        return super().localize_goal(goal) if n is None else n

    def localize(self, obs: np.ndarray) -> int:
        if self._on_subgoal():
            return self.state.subgoal
        n = None if self.pose is None else self.truth.nearest(*self.pose)
        return super().localize(obs) if n is None else n

    def _set_goal_pose(self, frame: int) -> None:
        """With odometry (rule 13) the goal's pose is the true goal node's, not that of the
        view the goal image looks most like."""
        n = None if self.true_goal is None else self.truth.nearest(*self.true_goal)
        if n is None or self.poses is None:
            super()._set_goal_pose(frame)
            return
        self.state.goal_node = n
        self._goals_tried = [n]
        x, y, yaw = (float(v) for v in self.poses[self._index[n]])
        self.goal_pose = (x, y, yaw)
        self._goal_poses = [self.goal_pose]
        self._plans, self._spin = {}, 0

    def _keep_local(self, obs: np.ndarray, here: int) -> int:
        return here

    def _track(self, obs: np.ndarray, odom: tuple[float, float, float] | None) -> None:
        if self.origin is None or self.pose is None or self.poses is None or odom is None:
            super()._track(obs, odom)
            return
        from dgmem.services.actor.sim.odometry import to_start_frame
        p = to_start_frame(self.origin, *self.pose)
        self.where = (p.x, p.y, p.yaw)

    def _localize_near(self, obs: np.ndarray, where: tuple[float, float, float]) -> int:
        return self.localize(obs)          # the truth, tracked or not


@dataclass
class ExpertDriver:
    """Oracle ``policy``: the expert's action toward the navigator's current subgoal.

    The target is the subgoal node's true position and view heading, or the goal pose itself
    on the last leg (a perfect local policy reaches the image it is given). Once there, while
    the navigator has not yet taken the subgoal as reached, the robot holds its place by
    turning back and forth (counted as ``hold_steps``); a subgoal the expert cannot reach
    leaves the step to the learned policy (``unreachable_steps``)."""

    expert: object
    positions: np.ndarray
    goal_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hold_steps: int = 0
    unreachable_steps: int = 0
    _hold: int = field(default=TURN_LEFT, repr=False)

    def reset(self, goal_pose: tuple[float, float, float]) -> None:
        self.goal_pose = goal_pose
        self.hold_steps = self.unreachable_steps = 0
        self.expert.reset()   # type: ignore[attr-defined]

    def action(self, pose: tuple[float, float, float], subgoal: int, learned: int) -> int:
        from dgmem.services.actor.sim.expert import Unreachable
        if subgoal >= 0:
            x, y, yaw = self.positions[subgoal]
        else:
            x, y, yaw = self.goal_pose
        try:
            a = self.expert.next_action(pose, (x, y), EXPERT_TOL_M, yaw)  # type: ignore[attr-defined]
        except Unreachable:
            self.unreachable_steps += 1
            return learned
        if a is None:
            self.hold_steps += 1
            self._hold = TURN_RIGHT if self._hold == TURN_LEFT else TURN_LEFT
            return self._hold
        return a


# -- failure causes ------------------------------------------------------------------------
@dataclass
class EpisodeTrace:
    """What one episode did, step by step, in ground-truth terms (for its failure cause)."""

    success: bool
    stopped: bool
    goal_node_error: float                  # m: chosen goal node vs the nearest node to the goal
    loc_ok: list[bool] = field(default_factory=list)      # localized within LOC_TOL_M
    no_plan: list[bool] = field(default_factory=list)     # the graph had no path this step
    dist_to_goal: list[float] = field(default_factory=list)   # geodesic after each step
    expert: bool = False                    # the expert walked (oracle ``policy``)


def failure_cause(t: EpisodeTrace, window: int = STUCK_WINDOW) -> str | None:
    """The first thing that went wrong, in the order a navigator depends on them; None for
    a success.

    1. wrong goal node: the goal image was localized more than WRONG_GOAL_M (geodesic)
       farther from the goal than the nearest node: nothing after it can succeed;
    2. never localized: no step localized the robot within LOC_TOL_M of its nearest node;
    3. plan failed: the graph had no path at PLAN_FAIL_FRAC of the steps or more;
    4. stopped off goal: the navigator stopped, but not within the success distance;
    5. policy stuck or looping: the step limit came with no new closest approach to the goal
       in the last ``window`` steps (walls, dithering, circles); when the expert walked, it
       reached every subgoal it was given, so the same pattern is "subgoals looping": the
       navigator's subgoals cycle (e.g. between two nodes at one place);
    6. timeout: the step limit came while the robot was still getting closer.
    """
    if t.success:
        return None
    if t.goal_node_error > WRONG_GOAL_M:
        return "wrong goal node"
    if t.loc_ok and not any(t.loc_ok):
        return "never localized"
    if t.no_plan and sum(t.no_plan) >= PLAN_FAIL_FRAC * len(t.no_plan):
        return "plan failed"
    if t.stopped:
        return "stopped off goal"
    d = [x for x in t.dist_to_goal if math.isfinite(x)]
    if len(d) > window and min(d[-window:]) >= min(d[:-window]) - 1e-6:
        return "subgoals looping" if t.expert else "policy stuck or looping"
    return "timeout"
