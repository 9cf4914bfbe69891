"""The simulated world: procedural pybullet houses, the robot, the GridWorld, ground truth.

``groundtruth`` is for evaluation and baselines only: nothing in the learning system may
import it (a unit test enforces that).
"""
