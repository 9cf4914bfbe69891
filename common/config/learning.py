"""[learner], [coach] and [train]: the policy, PPO + imitation (paper §III-D, Implementation
Details), the coach's demonstrations, and the run (its learning-rate schedule:
:func:`dgmem.common.config.loading.learner_config`)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc


@dataclass(frozen=True)
class LearnerConfig:
    """The policy and its training (paper §III-D, Implementation Details); docs/learning.md."""

    device: str = doc("torch device for the learner: 'cpu' or 'cuda'")
    fc_sizes: list[int] = doc("fusion MLP widths after concatenating o and g features "
                              "(paper: 512, 256)")
    gru_size: int = doc("GRU units (paper: 256)")
    clip: float = doc("PPO clip ratio (paper: 0.1)")
    nsteps: int = doc("environment steps per actor per PPO update (paper: 256)")
    minibatches: int = doc("minibatches per PPO epoch (paper: 1)")
    epochs: int = doc("PPO epochs per update (paper: 4)")
    lr: float = doc("Adam learning rate at the start (paper: 1e-4)")
    lr_final: float = doc("learning rate reached by linear decay at the end (paper: 1e-5)")
    discount: float = doc("discount factor (paper: 0.99)")
    gae_lambda: float = doc("GAE lambda (not in the paper; the usual 0.95)")
    entropy_coef: float = doc("entropy bonus coefficient (not in the paper)")
    value_coef: float = doc("value loss coefficient (not in the paper)")
    max_grad_norm: float = doc("gradient-norm clip (not in the paper)")
    max_policy_lag: int = doc("drop rollout steps acted by a policy more than this many "
                              "versions old, per env of an actor: the bound is this x "
                              "sim.envs_per_actor (dgmem.common.config.policy_lag_bound)")
    il_every: int = doc("run one imitation phase after every this many PPO updates (PPG-style)")
    il_epochs: int = doc("passes over the imitation batches in one phase")
    il_batch_size: int = doc("edge trajectories per imitation batch")
    il_weighting: str = doc("how the imitation loss weighs its steps: 'step' (every step alike) "
                            "or 'row' (every demonstration alike, a hindsight step as much "
                            "as a whole edge walk)")
    il_max_pending: int = doc("imitation batches held for the next phase at most (received "
                              "between phases; the oldest beyond this are dropped)")
    explore_eps: float = doc("training actors draw this share of actions uniformly (the "
                             "log-probability recorded is the mixture's): exploration that "
                             "outlasts a policy made confident by imitation; 0: off")
    input_norm: bool = doc("standardise each o and g feature vector inside the policy (no "
                           "learned weights): unit-norm features then reach the first layer "
                           "at unit scale")
    beta: float = doc("imitation KL-regulariser weight (paper §III-D, Eq. 8)")
    total_steps: int = doc("environment steps over which lr decays to lr_final; 0: the run's "
                           "own length (train.steps; an open-ended run keeps lr constant)")
    segment_wait_s: float = doc("the learner updates with fewer segments than actors after "
                                "waiting this long, seconds (a vanished actor never stalls it)")

    def problems(self) -> list[str]:
        """[learner]: the policy and PPO + imitation (paper §III-D, Implementation Details)."""
        c = Checks("learner", self)
        if not re.fullmatch(r"cpu|cuda(:\d+)?", self.device):
            c.fail(f"learner.device must be 'cpu', 'cuda' or 'cuda:N', got {self.device!r}")
        if not self.fc_sizes or any(v < 1 for v in self.fc_sizes):
            c.fail(f"learner.fc_sizes must be a non-empty list of widths >= 1, got {self.fc_sizes}")
        c.at_least(1, "gru_size", "nsteps", "minibatches", "epochs", "il_every", "il_batch_size")
        c.at_least(0, "il_epochs", "max_policy_lag", "total_steps")
        if not 0.0 < self.clip < 1.0:
            c.fail(f"learner.clip must be in (0, 1), got {self.clip}")
        c.positive("lr", "lr_final", "max_grad_norm", "segment_wait_s")
        if self.lr_final > self.lr:
            c.fail(f"learner.lr_final ({self.lr_final}) must not exceed learner.lr ({self.lr}): "
                   f"the "
                   f"schedule decays")
        if not 0.0 < self.discount <= 1.0:
            c.fail(f"learner.discount must be in (0, 1], got {self.discount}")
        c.within(0.0, 1.0, "gae_lambda")
        c.at_least(0.0, "entropy_coef", "value_coef", "beta")
        c.at_least(1, "il_max_pending")
        c.within(0.0, 1.0, "explore_eps")
        if self.il_weighting not in ("step", "row"):
            c.fail(f"learner.il_weighting must be 'step' or 'row', got {self.il_weighting!r}")
        return c.errs


@dataclass(frozen=True)
class CoachConfig:
    """What the coach keeps for imitation beyond DGMem's edges (services/memory/coach.py)."""

    step_demos: int = doc("hindsight one-step demonstrations kept (a ring buffer; 0: none)")
    hindsight_k: int = doc("a hindsight demonstration aims at the view up to this many moves on")
    step_share: float = doc("share of each imitation batch drawn from the hindsight demonstrations")
    betweenness_sources: int = doc("sampled BFS sources of the edge betweenness that weights "
                                   "the edge demonstrations")
    betweenness_every: int = doc("imitation batches between betweenness recomputations, at least")
    loop_erase: bool = doc("erase loops from each directed demonstration before keeping it: a "
                           "step whose view was seen earlier in the walk (a blocked move, a "
                           "left-right reversal, a wander back) cuts the walk back to it")
    subgoal_timeout: int = doc("a training subgoal is kept until the actor localizes there, its "
                               "goal changes, or this many steps pass; 0: the next node of "
                               "the path, recomputed every step")
    demo_rank: str = doc("which walk a directed edge keeps: 'distance' (the one ending closest "
                         "to the node, then the shortest) or 'length' (the shortest, then the "
                         "closest)")
    demo_labels: str = doc("a demonstration step's label: 'taken' (the action taken there, the "
                           "paper's) or 'odometry' (the action a pose controller takes from "
                           "the step's own noisy pose toward the pose where the demonstration "
                           "ended; the robot's turn and move from [sim])")
    relabel_share: float = doc("share of each imitation batch drawn from the actors' own steps "
                               "relabelled on-policy (DAgger with the robot's own odometry as "
                               "the expert): at each step an actor took toward a subgoal, the "
                               "action a pose controller takes from its noisy pose toward the "
                               "subgoal node's stored pose; 0: none (the paper's)")
    relabel_steps: int = doc("relabelled steps kept (a ring buffer)")
    goal_hops: int = doc("the goal curriculum: each training goal is drawn by Eq. 2 among the "
                         "nodes within this many hops of the actor (the whole graph when none "
                         "is), the radius then widened or narrowed by how many goals are "
                         "reached; 0: the whole graph, the paper's")
    goal_hops_max: int = doc("the curriculum's widest radius, in hops")
    goal_window: int = doc("goal episodes (all actors together) between curriculum changes")
    goal_widen_at: float = doc("one hop wider when at least this share of a window's goals "
                               "was reached (above 1: never wider)")
    goal_narrow_at: float = doc("one hop narrower (never below 1) when at most this share "
                                "was reached")

    def problems(self) -> list[str]:
        """[coach]: the hindsight and weighted edge demonstrations."""
        c = Checks("coach", self)
        c.at_least(0, "step_demos")
        c.at_least(1, "hindsight_k", "betweenness_sources", "betweenness_every")
        c.within(0.0, 1.0, "step_share", "relabel_share")
        c.at_least(1, "relabel_steps", "goal_hops_max", "goal_window")
        c.at_least(0, "goal_hops", "goal_widen_at", "goal_narrow_at")
        if self.goal_hops > self.goal_hops_max:
            c.fail(f"coach.goal_hops ({self.goal_hops}) must be <= coach.goal_hops_max "
                   f"({self.goal_hops_max})")
        if self.goal_narrow_at >= self.goal_widen_at:
            c.fail(f"coach.goal_narrow_at ({self.goal_narrow_at}) must be below "
                   f"coach.goal_widen_at ({self.goal_widen_at})")
        if self.step_share + self.relabel_share > 1.0:
            c.fail(f"coach.step_share + coach.relabel_share must be <= 1 (shares of one batch), "
                   f"got {self.step_share} + {self.relabel_share}")
        c.at_least(0, "subgoal_timeout")
        if self.demo_rank not in ("distance", "length"):
            c.fail(f"coach.demo_rank must be 'distance' or 'length', got {self.demo_rank!r}")
        if self.demo_labels not in ("taken", "odometry"):
            c.fail(f"coach.demo_labels must be 'taken' or 'odometry', got {self.demo_labels!r}")
        return c.errs


@dataclass(frozen=True)
class TrainConfig:
    """The training run: actors, budget, goal episodes, checkpoints (docs/learning.md)."""

    actors: int = doc("number of actors (robots) feeding the one graph")
    steps: int = doc("total environment steps of the run, all actors together")
    goal_timeout: int = doc("steps an actor may spend on one goal before a new one is sampled")
    imitation_batches: int = doc("imitation batches per imitation phase")
    checkpoint_every: int = doc("learner updates between checkpoints")
    seed: int = doc("seed of goal sampling, actors and network initialisation")

    def problems(self) -> list[str]:
        """[train]: the run (0 steps: a stack that runs until stopped)."""
        c = Checks("train", self)
        c.at_least(1, "actors", "goal_timeout", "checkpoint_every")
        c.at_least(0, "steps", "imitation_batches", "seed")
        return c.errs
