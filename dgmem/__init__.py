"""dgmem's import package for other tools: ``import dgmem.envs`` registers the Gymnasium
environments ``dgmem/ImageNav-v0`` and ``dgmem/Explore-v0`` (README, "Gymnasium").

The system itself lives in ``common``, ``services`` and ``deploy`` (docs/architecture.md);
this package only faces outward, so ``import dgmem`` alone imports nothing heavy.
"""
