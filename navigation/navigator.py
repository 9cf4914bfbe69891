"""The hierarchical navigator (paper §III-E): plan on the graph, drive the local policy.

The graph is the planner and the trained goal-conditioned policy is only a *local* policy: it
has learned to walk one edge (and a few moves toward a nearby view), so the navigator keeps
handing it the next node of a plan. Each rule below exists because a simpler one failed on
the GridWorld check; docs/learning.md ("The hierarchical navigator", "GridWorld check") has the
measurements. Every threshold is an ``[eval]`` field.

1. Localize the goal image: among the ``top_k`` nodes most similar to it whose cosine
   similarity is within ``sim_margin`` of the best, the one from which the trained value
   V(node, goal) says the goal is most reachable (the paper's reachability measure). Visual
   similarity shortlists, the value decides between look-alikes; with one clear visual match
   (or an untrained value) the choice falls back to visual similarity.
2. Localize the current observation the same way (V(obs, node) over the top-k similar nodes).
3. Plan a node path; the next node on it is the subgoal; the local policy pi(a | o, subgoal)
   acts, its GRU state reset whenever the subgoal changes.
4. A subgoal is reached when the observation is localized at it or looks like it (cosine at
   least ``reach_cos``); then the path is re-planned from the subgoal itself, not from the
   node the robot localizes at: a neighbour beside the subgoal (a few centimetres away, or
   the same place facing elsewhere) often plans back through the subgoal, and re-planning
   from it handed the robot the subgoal it had just reached, for the rest of the episode. If
   a subgoal takes longer than ``subgoal_budget`` steps, or the robot localizes off the path,
   the navigator is lost and re-plans from where it is. Off the path means: the subgoal is
   neither among the next ``ON_PATH_HOPS`` nodes of the plan from where the robot localizes
   nor within ``ON_PATH_HOPS`` steps of it, and that plan does not lead back through a
   subgoal just reached (the robot is only behind). Nodes at one place facing different ways
   plan differently, so a plan-only test flipped the subgoal at every turn.
5. Stop when the view matches the goal image (cosine at least ``stop_cos``) and the robot is
   localized at the goal node, within ``stop_hops`` edges of it, or on the last leg (past the
   goal node, heading for the goal image itself): a goal view that is not a node of its own
   is localized at a neighbour, and walking on to the goal node and back only adds path.
6. Localization keeps to the graph's neighbourhood: when the best visual match lies more than
   ``local_hops`` edges from the node localized at the previous step, a candidate within
   ``local_hops`` of it that looks nearly as alike (cosine within ``local_margin``) is taken
   instead. A robot does not teleport; look-alike places elsewhere are the usual confusion.
   Without such a candidate the match stands: the robot is lost and re-plans from it.
7. A move that leaves the view unchanged (a wall) is not repeated: the next action is the
   policy's best among those not yet tried from that view.
8. Planning starts from the node the robot is localized at, whether or not it sees that node's
   own view: the subgoal is the next node on the path (the hindsight demonstrations teach the
   policy from every view of a walk, so walking back to the node's own view first only costs
   path length).
9. Lost -- the subgoal budget spent, or localized at the same node toward the same subgoal
   more than ``loop_visits`` times in the episode (a loop) -- the navigator samples actions
   from the policy instead of taking the most likely one, until the next subgoal: a greedy
   policy's mistake would otherwise repeat for the rest of the episode.
10. Plans take shortcuts (``shortcut_radius``, ``shortcut_cos``, ``shortcut_hops``): the plan is
   a fewest-steps path over the edges plus, from each node, the nodes within
   ``shortcut_hops`` edges that lie within ``shortcut_radius`` metres in pose and look alike,
   each step costing 1 + 0.2 per metre so that ties go to the shorter path
   (``dgmem.services.memory.exploration.planning_path``): DGMem records the walk between two nearby
   nodes through whichever nodes the robot localized at in between, and fewest-edges paths
   zigzag through them. Once the episode loops (rule 9) the navigator plans over the edges
   alone until the next episode: a shortcut the local policy cannot walk is the likeliest
   cause.

With ``eval.odometry`` (houses; not in the paper) the robot's own odometry joins the images.
The robot starts anywhere (paper §III-A, testing stage), so its odometry frame says nothing
about the graph's at first; but every view it matches to a node is evidence for the transform
between the two frames, and once enough matches agree (``dgmem.navigation.tracking``) the
navigator knows where the robot is in the graph's frame:

11. Tracked, localization is the best visual match among the nodes within ``track_radius`` of
   the tracked position (rules 1-2 and 6 stay for the untracked start). With ``look_around``
   the episode starts with a full turn in place: a dozen views from one spot for the frame fit,
   at no path length.
12. With ``controller = "pose"`` the legs are walked by steering: turn toward the subgoal
   node's stored pose, move ahead, and count the subgoal reached within ``reach_m`` of it. A
   collision turns the robot aside for one move (alternately left and right); after more
   than ``max_bumps`` on one subgoal the learned policy (sampling, rule 9) walks the rest of
   that leg: the straight line runs into furniture, and the policy sees it.
   Legs along an edge follow the edge's stored trajectory (it was walked, so it clears the
   furniture); a shortcut is steered straight. Steering re-plans off the path only when the
   subgoal lies more than ``2 * track_radius`` away: nodes at one place facing different ways
   plan differently, and re-planning whenever the localization flipped between them turned
   the robot back and forth for the rest of an episode. Until the frame is known the learned
   policy walks, as without odometry.
13. Tracked, the goal view stops the robot only within ``stop_m`` of the goal node's pose (a
   view from farther away that looks like the goal image stopped it short), and then it first
   moves ahead while the view grows more like the goal image (at most ``approach_steps``
   moves: the goal node, the view most like the image, is often a metre behind the goal
   pose, looking the same way); at the goal node the robot turns in place looking for the
   goal view; a full circle without it gives the goal node up for the next most similar node at
   least ``track_inlier_m`` from those tried, ``goal_tries`` times in all, then stops. Goal
   images are localized by images alone, and a look-alike goal node is the usual failure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from dgmem.common.config import EvalConfig
from dgmem.common.graphview import GraphView, PosedGraphView
from dgmem.common.robot import MOVE_AHEAD, TURN_LEFT, TURN_RIGHT
from dgmem.models.policy import PolicyNet
from dgmem.navigation.tracking import FrameTracker

ON_PATH_HOPS = 2     # rule 4: a subgoal this many steps ahead (or away) is still on the path
REACHED_KEPT = 3     # rule 4: the last subgoals reached, for "only behind"


@dataclass
class NavState:
    goal_node: int = -1
    current: int = -1
    subgoal: int = -1            # node id, or -1 when heading for the goal image itself
    steps_on_subgoal: int = 0
    replans: int = 0
    stopped: bool = False
    last_leg: bool = False       # past the goal node: heading for the goal image
    sampling: bool = False       # lost on this subgoal before: sample actions (rule 9)
    tracked: bool = False        # rule 11: the frame is known this step
    bumps: int = 0               # rule 12: collisions on this subgoal
    goal_tries: int = 1          # rule 13: goal nodes tried this episode


class Navigator:
    """Drives a :class:`PolicyNet` through a :class:`GraphView` toward a goal feature."""

    def __init__(self, graph: GraphView, policy: PolicyNet, params: EvalConfig,
                 device: str = "cpu", turn_deg: float = 30.0) -> None:
        """``params``: the ``[eval]`` config section, which holds every threshold of the rules in
        the module docstring. ``turn_deg``: the robot's turn action (rules 11-13 turn in
        place). ``params.odometry`` takes effect with a graph that gives node poses
        (:class:`dgmem.common.graphview.PosedGraphView`); without them the navigator uses images
        only, as it does when :meth:`step` is given no odometry."""
        self.graph = graph
        self.policy = policy.eval()
        self.p = params
        self.device = device
        self.ids, self.feats = graph.node_features()
        if len(self.ids) == 0:
            raise ValueError("the graph has no nodes to navigate by")
        self._index = {int(n): k for k, n in enumerate(self.ids)}
        self.state = NavState()
        self.goal = np.zeros(self.feats.shape[1], np.float32)
        self.h = policy.initial_state(1, device)
        self._start = True
        self._last_obs: np.ndarray | None = None
        self._tried: set[int] = set()
        self._rng = np.random.default_rng(0)
        self._episodes = 0
        self._seen: dict[tuple[int, int], int] = {}   # rule 9, per episode
        self._reached: list[int] = []                 # rule 4: the last subgoals reached
        self._radius = params.shortcut_radius         # rule 10, per episode
        self._plans: dict[tuple[int, int], list[int] | None] = {}
        self.turn = math.radians(turn_deg)
        self._circle = max(1, round(2 * math.pi / self.turn))   # turns in a full circle
        self.poses: np.ndarray | None = None
        self.frame_feats = np.zeros((0, self.feats.shape[1]), np.float32)
        self.frame_poses = np.zeros((0, 3))
        if params.odometry and isinstance(graph, PosedGraphView):   # else images only
            p = np.asarray(graph.node_poses(), np.float64)
            self.poses = p[:, [0, 1, 3]]                          # x, y, yaw
            ff, fp = graph.view_frames()
            self.frame_feats = np.asarray(ff, np.float32)
            self.frame_poses = np.asarray(fp, np.float64)[:, [0, 1, 3]]
        self.goal_pose: tuple[float, float, float] | None = None  # rule 13, graph frame
        self._goal_poses: list[tuple[float, float, float]] = []
        self.tracker = FrameTracker(params.track_inlier_m, math.radians(params.track_inlier_deg),
                                    params.track_min_inliers)
        self.where: tuple[float, float, float] | None = None     # rule 11: tracked pose
        self._look = 0               # rule 11: turns of the opening circle done
        self._spin = 0               # rule 13: turns looking for the goal view
        self._goals_tried: list[int] = []
        self._detour: list[int] = []  # rule 12: moves queued after a collision
        self._wps: list[tuple[float, float]] = []   # rule 12: the leg's trajectory
        self._approach: list[float] = []            # rule 13: goal cosines while approaching
        self._approach_cos = -1.0
        self._last_action = -1
        self._planned, self._last_key = False, (-1, -1)
        self._obs = np.zeros(self.feats.shape[1], np.float32)
        self._goal_frame = -1

    # -- localization -----------------------------------------------------------------
    def _values(self, obs: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """V(obs_i, goal_i) from a fresh GRU state, batched."""
        o = torch.as_tensor(obs, device=self.device).unsqueeze(1)
        g = torch.as_tensor(goals, device=self.device).unsqueeze(1)
        with torch.no_grad():
            _, v, _ = self.policy(o, g, self.policy.initial_state(len(obs), self.device))
        return v[:, 0].cpu().numpy()

    def _candidates(self, feature: np.ndarray) -> np.ndarray:
        sims = self.feats @ feature
        k = min(self.p.top_k, len(sims))
        top = np.argsort(-sims)[:k]
        return top[sims[top] >= sims[top[0]] - self.p.sim_margin]

    def localize_goal(self, goal: np.ndarray) -> int:
        cand = self._candidates(goal)
        v = self._values(self.feats[cand], np.repeat(goal[None], len(cand), 0))
        return int(self.ids[cand[int(np.argmax(v))]])

    def localize(self, obs: np.ndarray) -> int:
        cand = self._candidates(obs)
        v = self._values(np.repeat(obs[None], len(cand), 0), self.feats[cand])
        return int(self.ids[cand[int(np.argmax(v))]])

    def _path(self, a: int, b: int) -> list[int] | None:
        """The plan a -> b: with shortcuts until a loop in this episode (rule 10). Plans are
        kept for the episode (the robot asks for the same ones at every step)."""
        key = (a, b)
        if key not in self._plans:
            self._plans[key] = self.graph.path(a, b, self._radius, self.p.shortcut_cos,
                                               self.p.shortcut_hops)
        return self._plans[key]

    def _hop(self, a: int, b: int) -> int:
        if a == b:
            return 0
        path = self._path(a, b) if a < b else self._path(b, a)    # one cached plan per pair
        return len(path) - 1 if path else 1 << 30

    def _keep_local(self, obs: np.ndarray, here: int) -> int:
        """Rule 6: prefer a look-alike near the previous localization to a far best match."""
        prev = self.state.current
        hops = self.p.local_hops
        if prev < 0 or self._hop(prev, here) <= hops:
            return here
        sims = self.feats @ obs
        k = min(max(self.p.top_k, 2 * hops + 1), len(sims))
        top = np.argsort(-sims)[:k]
        near = [int(i) for i in top if sims[i] >= sims[top[0]] - self.p.local_margin
                and self._hop(prev, int(self.ids[i])) <= hops]
        return int(self.ids[near[0]]) if near else here

    # -- planning ---------------------------------------------------------------------
    def _plan(self, here: int) -> None:
        s = self.state
        path = self._path(here, s.goal_node) if here != s.goal_node else [here]
        nxt = path[1] if path and len(path) > 1 else -1
        s.last_leg = here == s.goal_node
        if nxt != s.subgoal:
            self._start = True           # new subgoal: fresh GRU state
            s.sampling = False
        s.subgoal = nxt
        s.steps_on_subgoal = 0
        s.bumps = 0
        self._wps = self._waypoints(here, nxt)

    def _waypoints(self, a: int, b: int) -> list[tuple[float, float]]:
        """Rule 12: the positions along edge a-b's stored trajectory, from the one nearest
        the robot on (none for a shortcut or without tracking: steer straight)."""
        if b < 0 or self.where is None or not isinstance(self.graph, PosedGraphView):
            return []
        xy = self.graph.edge_waypoints(a, b)
        if xy is None or len(xy) == 0:
            return []
        d = np.hypot(xy[:, 0] - self.where[0], xy[:, 1] - self.where[1])
        return [(float(x), float(y)) for x, y in xy[int(np.argmin(d)):]]

    def _off_path(self, here: int) -> bool:
        """Rule 4: localized at ``here``, is the robot off the way to its subgoal?"""
        s = self.state
        path = self._path(here, s.goal_node) or []
        if s.subgoal in path[:ON_PATH_HOPS + 1]:
            return False                                     # the subgoal is on here's plan
        if len(path) > 1 and path[1] in self._reached:
            return False                                     # only behind a subgoal reached
        return self._hop(here, s.subgoal) > ON_PATH_HOPS     # nor near it

    def reset(self, goal_feature: np.ndarray) -> None:
        self.goal = np.asarray(goal_feature, np.float32)
        self.state = NavState(goal_node=self.localize_goal(self.goal))
        self.h = self.policy.initial_state(1, self.device)
        self._start = True
        self._last_obs, self._tried = None, set()
        self._seen, self._reached = {}, []
        self._radius, self._plans = self.p.shortcut_radius, {}
        self._rng = np.random.default_rng(self._episodes)
        self._episodes += 1
        self.tracker.reset()
        self.where, self._look, self._spin = None, 0, 0
        self._goals_tried = [self.state.goal_node]
        self.goal_pose, self._goal_poses = None, []
        self._goal_frame = int(np.argmax(self.frame_feats @ self.goal)) \
            if len(self.frame_feats) else -1               # rule 13, once odometry comes
        self._detour, self._last_action = [], -1
        self._planned, self._last_key = False, (-1, -1)
        self._approach, self._approach_cos = [], -1.0

    # -- odometry (rules 11-13) -----------------------------------------------------------
    def _track(self, obs: np.ndarray, odom: tuple[float, float, float] | None) -> None:
        """Rule 11: add this view's best match to the frame fit; the tracked pose if known."""
        self.where = None
        if self.poses is None or odom is None:
            return
        sims = self.feats @ obs
        best = int(np.argmax(sims))
        if float(sims[best]) >= self.p.track_cos:
            x, y, yaw = (float(v) for v in self.poses[best])
            self.tracker.add(odom, (x, y, yaw))
        if self.tracker.aligned:
            self.where = self.tracker.to_graph(odom)

    def _localize_near(self, obs: np.ndarray, where: tuple[float, float, float]) -> int:
        """Rule 11: the best visual match within ``track_radius`` of the tracked position,
        else the nearest node."""
        assert self.poses is not None
        d = np.hypot(self.poses[:, 0] - where[0], self.poses[:, 1] - where[1])
        near = np.nonzero(d <= self.p.track_radius)[0]
        if len(near) == 0:
            return int(self.ids[int(np.argmin(d))])
        sims = self.feats[near] @ obs
        return int(self.ids[near[int(np.argmax(sims))]])

    def _goal_dist(self) -> float:
        """Tracked: metres to the goal pose (or the goal node's, without view frames)."""
        assert self.where is not None
        if self.goal_pose is None:
            return self._dist_to(self.state.goal_node)
        return math.hypot(self.goal_pose[0] - self.where[0], self.goal_pose[1] - self.where[1])

    def _dist_to(self, node: int) -> float:
        assert self.where is not None and self.poses is not None
        x, y, _ = self.poses[self._index[node]]
        return math.hypot(x - self.where[0], y - self.where[1])

    def _steer(self, node: int) -> int | None:
        """Rule 12: the move toward ``node``'s pose along the leg's waypoints, None once
        within ``reach_m`` of the node."""
        assert self.where is not None and self.poses is not None
        x, y, _ = self.poses[self._index[node]]
        if math.hypot(x - self.where[0], y - self.where[1]) <= self.p.reach_m:
            return None
        if node == self.state.subgoal:
            while self._wps and math.hypot(self._wps[0][0] - self.where[0],
                                           self._wps[0][1] - self.where[1]) <= self.p.reach_m:
                self._wps.pop(0)
            if self._wps:
                x, y = self._wps[0]
        return self._toward(x, y)

    def _toward(self, x: float, y: float) -> int:
        """Rule 12: turn toward (x, y) until within half a turn of it, then move ahead."""
        assert self.where is not None
        dx, dy = x - self.where[0], y - self.where[1]
        return self._turn_to(math.atan2(dy, dx)) or MOVE_AHEAD

    def _turn_to(self, yaw: float) -> int | None:
        """The turn toward heading ``yaw``; None within half a turn of it."""
        assert self.where is not None
        err = math.remainder(yaw - self.where[2], 2 * math.pi)
        if abs(err) <= self.turn / 2 + 1e-9:
            return None
        return TURN_LEFT if err > 0 else TURN_RIGHT

    def _set_goal_pose(self, frame: int) -> None:
        """Rule 13: the goal is at view frame ``frame``'s pose; its node is the nearest."""
        assert self.poses is not None
        x, y, yaw = (float(v) for v in self.frame_poses[frame])
        self.goal_pose = (x, y, yaw)
        self._goal_poses.append(self.goal_pose)
        d = np.hypot(self.poses[:, 0] - x, self.poses[:, 1] - y)
        self.state.goal_node = int(self.ids[int(np.argmin(d))])
        self._goals_tried.append(self.state.goal_node)
        self._plans, self._spin = {}, 0

    def _next_goal(self) -> bool:
        """Rule 13: give the goal up for the next most similar view (frame, or node without
        frames) at least ``track_inlier_m`` from those tried; False when none is left."""
        s = self.state
        if s.goal_tries >= self.p.goal_tries or self.poses is None:
            return False
        if self.goal_pose is not None:
            tried_xy = np.asarray([g[:2] for g in self._goal_poses])
            for k in np.argsort(-(self.frame_feats @ self.goal)):
                d = np.hypot(*(tried_xy - self.frame_poses[k, :2]).T)
                if d.min() >= self.p.track_inlier_m:
                    s.goal_tries += 1
                    self._set_goal_pose(int(k))
                    return True
            return False
        sims = self.feats @ self.goal
        tried = self.poses[[self._index[n] for n in self._goals_tried], :2]
        for k in np.argsort(-sims):
            d = np.hypot(*(tried - self.poses[k, :2]).T)
            if d.min() >= self.p.track_inlier_m:
                s.goal_node = int(self.ids[k])
                s.goal_tries += 1
                self._goals_tried.append(s.goal_node)
                self._plans, self._spin = {}, 0
                return True
        return False

    def _cos(self, obs: np.ndarray, node: int) -> float:
        return float(self.feats[self._index[node]] @ obs)

    def step(self, obs_feature: np.ndarray, odom: tuple[float, float, float] | None = None,
             collided: bool = False) -> int | None:
        """The next action toward the goal, or None to stop. ``odom``: the robot's odometry
        pose (x, y, yaw) in its own frame, ``collided``: its last move was blocked (both used
        with ``eval.odometry``, rules 11-13)."""
        s = self.state
        obs = np.asarray(obs_feature, np.float32)
        self._obs = obs
        if odom is not None and self._goal_frame >= 0:      # rule 13: the finest view
            self._set_goal_pose(self._goal_frame)
            self._goal_frame = -1
        self._track(obs, odom)
        s.tracked = self.where is not None
        if self.where is not None:
            here = self._localize_near(obs, self.where)
        else:
            here = self._keep_local(obs, self.localize(obs))
        s.current = here
        opening = (self.poses is not None and odom is not None and self.p.look_around
                   and self._look < self._circle)
        cos_goal = float(self.goal @ obs)
        if self._approach:                                   # rule 13: on while it improves
            if cos_goal > self._approach_cos and not collided \
                    and len(self._approach) < self.p.approach_steps:
                self._approach.append(cos_goal)
                self._approach_cos = cos_goal
                return self._done(MOVE_AHEAD, obs)
            s.stopped = True
            return None
        if cos_goal >= self.p.stop_cos and (
                self._goal_dist() <= self.p.stop_m if self.where is not None
                else not opening and (here == s.goal_node or s.last_leg
                                      or self._hop(here, s.goal_node) <= self.p.stop_hops)):
            if self.where is None or self.p.approach_steps == 0:
                s.stopped = True                             # rule 5
                return None
            self._approach, self._approach_cos = [cos_goal], cos_goal   # rule 13
            return self._done(MOVE_AHEAD, obs)
        if opening:
            self._look += 1                                  # rule 11: the opening circle
            return self._done(TURN_LEFT, obs)
        pose_mode = self.p.controller == "pose" and s.tracked
        first = not self._planned
        at_subgoal = s.subgoal >= 0 and (
            here == s.subgoal or self._cos(obs, s.subgoal) >= self.p.reach_cos
            or (pose_mode and self._dist_to(s.subgoal) <= self.p.reach_m))
        if first:
            self._plan(here)
            self._planned = True
        elif at_subgoal:                                     # rule 4: on from the subgoal
            self._reached = [s.subgoal, *self._reached[:REACHED_KEPT - 1]]
            self._plan(s.subgoal)
        elif s.steps_on_subgoal >= self.p.subgoal_budget:
            s.replans += 1                                   # lost: re-plan from here
            self._reached = []
            if pose_mode and self._radius > 0:               # rule 12: a leg not walkable
                self._radius, self._plans = 0.0, {}
            self._plan(here)
            s.sampling = True                                # rule 9: and try other moves
        elif s.subgoal >= 0 and (self._dist_to(s.subgoal) > 2 * self.p.track_radius
                                 if pose_mode else self._off_path(here)):
            s.replans += 1
            self._reached = []
            self._plan(here)
        key = (here, s.subgoal)                              # rule 9: a loop means lost
        if not pose_mode or key != self._last_key:           # steering: count arrivals only
            self._seen[key] = self._seen.get(key, 0) + 1
        self._last_key = key
        if self._seen[key] > self.p.loop_visits:
            if self._radius > 0:                             # rule 10: plan on the edges
                self._radius, self._plans = 0.0, {}
                self._plan(here)
            s.sampling = True
        if pose_mode:
            a = self._pose_action(collided)
            if a is not None or s.stopped:
                return a if a is None else self._done(a, obs)
            s.sampling = True                # rule 12: blocked too often on this leg
        return self._done(self._policy_action(obs), obs)

    def _done(self, a: int, obs: np.ndarray) -> int:
        self._tried.add(a)
        self._last_obs = obs
        self._last_action = a
        self.state.steps_on_subgoal += 1
        return a

    def _pose_action(self, collided: bool) -> int | None:
        """Rules 12-13: steer to the subgoal (or the goal node, then turn looking for the goal
        view); None: stop (``state.stopped``: every goal node tried) or leave the leg to the
        learned policy (blocked more than ``max_bumps`` times)."""
        s = self.state
        if collided and self._last_action == MOVE_AHEAD:
            s.bumps += 1                     # aside, alternately left and right, and on
            self._detour = [TURN_LEFT if s.bumps % 2 else TURN_RIGHT, MOVE_AHEAD]
        elif collided:
            self._detour = []
        if s.bumps > self.p.max_bumps:
            return None                      # the learned policy walks this leg
        if self._detour:
            return self._detour.pop(0)
        if s.subgoal >= 0:
            a = self._steer(s.subgoal)
            if a is not None:
                return a
            self._reached = [s.subgoal, *self._reached[:REACHED_KEPT - 1]]
            self._plan(s.subgoal)                            # arrived: on from it (rule 4)
            if s.subgoal >= 0:
                a = self._steer(s.subgoal)
                if a is not None:
                    return a
        if s.subgoal < 0 and self.goal_pose is not None:    # rule 13: to the goal's pose
            gx, gy, gyaw = self.goal_pose
            assert self.where is not None                    # steering implies tracked
            if math.hypot(gx - self.where[0], gy - self.where[1]) > self.p.reach_m:
                return self._toward(gx, gy)
            turn = self._turn_to(gyaw)
            if turn is not None:
                return turn
            if float(self._obs @ self.goal) < self.p.goal_cos and self._next_goal():
                self._plan(s.current)                        # not the goal's view: next one
                return self._pose_action(False)
            s.stopped = True
            return None
        if s.subgoal < 0:
            a = self._steer(s.goal_node)
            if a is not None:
                return a
            self._spin += 1                                  # rule 13: look for the goal view
            if self._spin <= self._circle:
                return TURN_LEFT
            if not self._next_goal():
                s.stopped = True
                return None
            self._plan(s.current)
            return self._pose_action(False)
        return TURN_LEFT

    def _policy_action(self, obs: np.ndarray) -> int:
        s = self.state
        target = self.goal if s.subgoal < 0 else self.feats[self._index[s.subgoal]]
        start = torch.tensor([self._start], device=self.device)
        self._start = False
        with torch.no_grad():
            logits, _, self.h = self.policy(
                torch.as_tensor(obs, device=self.device)[None, None],
                torch.as_tensor(target, device=self.device)[None, None], self.h,
                start.view(-1, 1))
        logits = logits[0, 0].cpu().numpy().copy()
        if self._last_obs is not None and float(self._last_obs @ obs) >= 0.9999:
            if len(self._tried) < len(logits):            # rule 7: the view did not change
                logits[list(self._tried)] = -np.inf
        else:
            self._tried = set()
        if s.sampling and np.isfinite(logits).sum() > 1:
            p = np.exp(logits - logits[np.isfinite(logits)].max())
            a = int(self._rng.choice(len(p), p=p / p.sum()))
        else:
            a = int(np.argmax(logits))
        return a
