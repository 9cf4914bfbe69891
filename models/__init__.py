"""Models every service shares: the observation encoders (actor and memory embed the same
way), the goal-conditioned policy network (learner trains it, actor and navigator run it) and
its weight (de)serialisation. Nothing here imports a service."""
