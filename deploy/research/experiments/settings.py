"""[experiment]: the budgets and baseline values of ``dgmem experiment`` (the paper's tables),
a section only the top floor reads (:class:`dgmem.ops.config.FullConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc


@dataclass(frozen=True)
class ExperimentConfig:
    """The paper's experiments (deploy/research/experiments/, ``dgmem experiment``): budgets of
    every cell and the baselines' own training values; docs/experiments.md."""

    presets: list[str] = doc("houses of a table when --presets is not given")
    seeds: list[int] = doc("training seeds of a table when --seeds is not given")
    explore_steps: int = doc("environment steps of one exploration cell (all actors)")
    navigate_steps: int = doc("environment steps of DGMem's training and of the RL and DAgger "
                              "baselines in one navigation cell (all actors)")
    lifelong_after_steps: int = doc("lifelong: env steps of training in the changed house")
    lifelong_every: int = doc("lifelong: env steps between evaluations after the change")
    lifelong_episodes: int = doc("lifelong: episodes drawn per row (the still-joined ones scored)")
    lifelong_episode_seed: int = doc("lifelong: the episode seed of every row's pairs")
    lifelong_fail_limit: int = doc("lifelong: memory.edge_fail_limit of the 'trust' method")
    coverage_every: int = doc("environment steps between two samples of the coverage curve")
    eval_episodes: int = doc("episodes of the house's episode-set file each navigation cell "
                             "is scored on (its first so many)")
    noise_taus: list[float] = doc("pose-noise scales tau of the noise ablation")
    noise_models: list[str] = doc("sim.odom_model values of the noise ablation")
    curiosity_lr: float = doc("RND / DP: learning rate of the curiosity model")
    curiosity_epochs: int = doc("RND / DP: passes over each rollout when fitting the model")
    bc_demos: int = doc("bc: expert demonstrations per house (paper: 500)")
    bc_lr: float = doc("bc / dagger: Adam learning rate of behaviour cloning")
    bc_batch: int = doc("bc / dagger: trajectories per gradient step")
    bc_max_epochs: int = doc("bc: at most this many passes over the demonstrations")
    bc_patience: int = doc("bc: stop after this many epochs without a better held-out loss")
    bc_holdout: float = doc("bc: share of demonstrations held out to decide convergence")
    dagger_iterations: int = doc("dagger: data-collection rounds sharing navigate_steps")
    dagger_decay: float = doc("dagger: beta_i = dagger_decay ** i, the chance the expert acts "
                              "in round i (round 0: the expert alone)")
    dagger_epochs: int = doc("dagger: passes over the aggregated data after each round")
    ppo_lr: float = doc(
        "ppo_dense / ppo_sparse / ppo_point, and the PPO of the curiosity baselines rnd / dp: "
        "Adam learning rate, held constant; 0 = the learner's (learner.lr decaying to "
        "learner.lr_final, the paper's). A value other than the default makes other cells, "
        "named __lr<value> (__lr0: the learner's)")
    train_distance_bins: list[float] = doc(
        "geodesic ranges (metres, as eval.distance_bins) of the baselines' training start-goal "
        "pairs; [] = eval.distance_bins. Other ranges make other cells, named __pairs<bins> "
        "(the dense-PPO sanity check trains on [1, 2])")

    def problems(self) -> list[str]:
        """[experiment]: budgets and baseline values (deploy/research/experiments/)."""
        c = Checks("experiment", self)
        c.at_least(1, "explore_steps", "navigate_steps", "coverage_every", "eval_episodes",
                   "curiosity_epochs", "bc_demos", "bc_batch", "bc_max_epochs", "bc_patience",
                   "dagger_iterations", "dagger_epochs", "lifelong_every", "lifelong_episodes")
        c.at_least(0, "lifelong_after_steps", "lifelong_fail_limit", "lifelong_episode_seed")
        c.positive("curiosity_lr", "bc_lr")
        c.at_least(0.0, "ppo_lr")
        c.within(0.0, 0.9, "bc_holdout")
        c.within(0.0, 1.0, "dagger_decay")
        if not self.presets or not self.seeds:
            c.fail("experiment.presets and experiment.seeds must not be empty")
        if any(s < 0 for s in self.seeds):
            c.fail("experiment.seeds must be >= 0")
        if any(t < 0 for t in self.noise_taus):
            c.fail("experiment.noise_taus must be >= 0")
        for m in self.noise_models:
            if m not in ("drift", "reading"):
                c.fail(f"experiment.noise_models: unknown model {m!r} (known: drift, reading)")
        b = self.train_distance_bins
        if b and (len(b) < 2 or b[0] < 0 or any(hi <= lo for lo, hi in zip(b, b[1:]))):
            c.fail(f"experiment.train_distance_bins must be [] or >= 2 increasing distances >= 0 "
                   f"(metres), got {b}")
        return c.errs
