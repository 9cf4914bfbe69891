"""[eval] and [reward]: the navigator and the ImageNav episodes (paper §III-E, §IV), and the
dense ImageNav reward of the Gymnasium env and the PPO baselines."""

from __future__ import annotations

from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc


@dataclass(frozen=True)
class EvalConfig:
    """The navigator (paper §III-E) and the ImageNav episodes (paper §IV)."""

    top_k: int = doc("nodes shortlisted by visual similarity when localizing")
    sim_margin: float = doc("shortlist only nodes within this cosine of the best match")
    reach_cos: float = doc("a subgoal counts as reached at this cosine to its image")
    stop_cos: float = doc("stop at the goal node when the view matches the goal at this cosine")
    subgoal_budget: int = doc("steps allowed per subgoal before the navigator re-plans (lost)")
    shortcut_radius: float = doc("plans may skip the nodes between two nodes this close in pose, "
                                 "metres (0: BFS over the edges only)")
    shortcut_cos: float = doc("... when the two nodes' views agree at least at this cosine")
    shortcut_hops: int = doc("... and a walk of at most this many edges joins them")
    max_steps: int = doc("episode step limit (paper: 500)")
    success_distance: float = doc("success: geodesic distance to the goal below this, metres")
    distance_bins: list[float] = doc("geodesic start-goal ranges in metres, cycled by episode")
    episodes: int = doc("default number of evaluation episodes")
    local_hops: int = doc("localization keeps to nodes within this many edges of the last one ...")
    local_margin: float = doc("... when one there is within this cosine of the best match")
    stop_hops: int = doc("the goal view stops the robot within this many edges of the goal node")
    loop_visits: int = doc("localized more often than this at one node toward one subgoal in "
                           "an episode: a loop (sample actions, plan over the edges)")
    curve_episodes: int = doc("episodes per point of dgmem train --eval-every's curve")
    curve_seed: int = doc("... drawn from this seed when the house has no shipped episode set")
    odometry: bool = doc("track the robot in the graph's frame from its odometry and its "
                         "visual matches (navigation/tracking.py); false: images only")
    controller: str = doc("who walks each leg of the plan: policy (the learned local policy) "
                          "or pose (steer to the subgoal node's pose; needs odometry)")
    track_cos: float = doc("a view counts as a match for the frame fit at this cosine to its "
                           "best node")
    track_inlier_m: float = doc("matches agree on the frame within this distance, metres ...")
    track_inlier_deg: float = doc("... and this heading, degrees")
    track_min_inliers: int = doc("matches that must agree before the frame counts as known")
    track_radius: float = doc("tracked, the robot localizes among nodes this close to its "
                              "tracked position, metres")
    reach_m: float = doc("controller pose: a subgoal is reached this close to its node's pose")
    stop_m: float = doc("tracked, the goal view stops the robot only this close to the goal "
                        "node's pose, metres")
    goal_cos: float = doc("tracked, standing at the goal's pose the view must match the goal "
                          "image at this cosine, else the next most similar view is tried")
    approach_steps: int = doc("tracked, after the goal view is seen, moves ahead while it grows "
                              "more alike, at most this many (0: stop at once)")
    look_around: bool = doc("tracked, the robot first turns a full circle (matches for the "
                            "frame fit; turning adds no path length)")
    goal_tries: int = doc("tracked, a goal node whose surroundings never show the goal view "
                          "is given up for the next most similar node this many times")
    max_bumps: int = doc("controller pose: collisions on one subgoal before it re-plans over "
                         "the edges alone")

    def problems(self) -> list[str]:
        """[eval]: the navigator (paper §III-E) and the ImageNav episodes (paper §IV)."""
        c = Checks("eval", self)
        c.at_least(1, "top_k", "subgoal_budget", "max_steps", "episodes", "loop_visits",
                   "track_min_inliers", "goal_tries", "max_bumps", "curve_episodes")
        c.at_least(0, "curve_seed")
        c.within(-1.0, 1.0, "track_cos", "goal_cos")
        c.positive("track_inlier_m", "track_inlier_deg", "track_radius", "reach_m", "stop_m")
        if self.controller not in ("policy", "pose"):
            c.fail(f"eval.controller must be one of policy, pose, got {self.controller!r}")
        if self.controller == "pose" and not self.odometry:
            c.fail("eval.controller = pose needs eval.odometry = true (it steers by the tracked "
                   "pose)")
        c.at_least(0, "shortcut_hops", "local_hops", "stop_hops", "approach_steps")
        c.within(0.0, 2.0, "sim_margin", "local_margin")
        c.within(-1.0, 1.0, "reach_cos", "stop_cos", "shortcut_cos")
        c.at_least(0.0, "shortcut_radius")
        c.positive("success_distance")
        b = self.distance_bins
        if len(b) < 2 or b[0] < 0 or any(hi <= lo for lo, hi in zip(b, b[1:])):
            c.fail(f"eval.distance_bins must be >= 2 increasing distances >= 0 (metres), got {b}")
        return c.errs


@dataclass(frozen=True)
class RewardConfig:
    """The simulator's dense ImageNav reward (services/actor/sim/reward.py): ground truth,
    for the Gymnasium environments and the label-using baselines only; DGMem's own
    label-free reward is memory.alpha, memory.c and memory.r_success."""

    progress: float = doc("reward per metre the geodesic distance to the goal shrinks "
                          "(negative when it grows)")
    success: float = doc("bonus on arrival within eval.success_distance of the goal")
    slack: float = doc("penalty every step (it asks for short paths)")
    new_cell: float = doc("Explore: reward per newly visited coverage cell "
                          "(sim.coverage_cell metres)")

    def problems(self) -> list[str]:
        """[reward]: the dense ImageNav reward's coefficients (a sparse reward: progress 0,
        slack 0)."""
        c = Checks("reward", self)
        c.within(0.0, 1000.0, "progress", "success", "slack", "new_cell")
        return c.errs
