"""The learner: the goal-conditioned policy, PPO + imitation, weights, the navigator.

Pure torch/numpy over typed inputs; no transport (the learner service only moves data).
"""
