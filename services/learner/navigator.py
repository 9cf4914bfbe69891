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
   (``services.memory.exploration.planning_path``): DGMem records the walk between two nearby
   nodes through whichever nodes the robot localized at in between, and fewest-edges paths
   zigzag through them. Once the episode loops (rule 9) the navigator plans over the edges
   alone until the next episode: a shortcut the local policy cannot walk is the likeliest
   cause.

Observation localization is visual only: at evaluation time the robot starts anywhere, so its
odometry frame says nothing about the graph's frame (paper §III-A, testing stage).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from common.config import EvalConfig
from common.graphview import GraphView
from services.learner.policy import PolicyNet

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


class Navigator:
    """Drives a :class:`PolicyNet` through a :class:`GraphView` toward a goal feature."""

    def __init__(self, graph: GraphView, policy: PolicyNet, params: EvalConfig,
                 device: str = "cpu") -> None:
        """``params``: the ``[eval]`` config section, which holds every threshold of the rules in
        the module docstring."""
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

    def _cos(self, obs: np.ndarray, node: int) -> float:
        return float(self.feats[self._index[node]] @ obs)

    def step(self, obs_feature: np.ndarray) -> int | None:
        """The next action toward the goal, or None to stop."""
        s = self.state
        obs = np.asarray(obs_feature, np.float32)
        here = self._keep_local(obs, self.localize(obs))
        first = s.current < 0
        s.current = here
        if float(self.goal @ obs) >= self.p.stop_cos and (
                here == s.goal_node or s.last_leg
                or self._hop(here, s.goal_node) <= self.p.stop_hops):
            s.stopped = True
            return None
        at_subgoal = s.subgoal >= 0 and (
            here == s.subgoal or self._cos(obs, s.subgoal) >= self.p.reach_cos)
        if first:
            self._plan(here)
        elif at_subgoal:                                     # rule 4: on from the subgoal
            self._reached = [s.subgoal, *self._reached[:REACHED_KEPT - 1]]
            self._plan(s.subgoal)
        elif s.steps_on_subgoal >= self.p.subgoal_budget:
            s.replans += 1                                   # lost: re-plan from here
            self._reached = []
            self._plan(here)
            s.sampling = True                                # rule 9: and try other moves
        elif s.subgoal >= 0 and self._off_path(here):
            s.replans += 1
            self._reached = []
            self._plan(here)
        key = (here, s.subgoal)                              # rule 9: a loop means lost
        self._seen[key] = self._seen.get(key, 0) + 1
        if self._seen[key] > self.p.loop_visits:
            if self._radius > 0:                             # rule 10: plan on the edges
                self._radius, self._plans = 0.0, {}
                self._plan(here)
            s.sampling = True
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
        self._tried.add(a)
        self._last_obs = obs
        s.steps_on_subgoal += 1
        return a
