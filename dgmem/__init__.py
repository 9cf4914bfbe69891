"""dgmem: Dynamic Graph Memory, a distributed actor-learner system for robots that learn to
navigate a home with no labels (docs/architecture.md describes the rooms of this package).

``import dgmem`` alone imports nothing heavy; ``import dgmem.envs`` registers the Gymnasium
environments ``dgmem/ImageNav-v0`` and ``dgmem/Explore-v0`` (README, "Gymnasium").
"""
