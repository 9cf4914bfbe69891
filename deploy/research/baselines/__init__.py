"""Exploration baselines the experiments compare DGMem with, on the same learner."""
