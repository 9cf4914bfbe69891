"""The actor: steps a robot (simulated or real) with the current policy."""
