"""Experiments behind the paper's tables and our own: ``dgmem experiment``, the GridWorld
check, the baselines (RND, curiosity), ablation and queue scripts, and their profiles."""
