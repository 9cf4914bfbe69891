"""[stack]: the processes of a stack: dgmem up's supervisor, and the stop deadline every
process keeps."""

from __future__ import annotations

from dataclasses import dataclass

from dgmem.common.config.schema import Checks, doc


@dataclass(frozen=True)
class StackConfig:
    """``dgmem up``'s supervisor: stuck children and the counts it trusts (docs/deploy.md)."""

    heartbeat_deadline_s: float = doc("a child whose heartbeat (beaten every loop) is older than "
                                      "this is stuck: killed and restarted; 0 disables")
    max_actor_step_rate: float = doc("env steps per second one actor's metrics may add to the "
                                     "run's count (a larger jump is clamped: a forged env_steps "
                                     "cannot end a run)")
    max_metrics_senders: int = doc("distinct (role, id) metrics senders the supervisor tracks; "
                                   "further ones are ignored (counted)")
    stop_deadline_s: float = doc("after its first SIGINT/SIGTERM a child has this long to stop "
                                 "cleanly (commit, checkpoint); then it ends itself, and the "
                                 "supervisor kills it with SIGKILL (counted in the summary)")
    stop_kill_grace_s: float = doc("how much longer than stop_deadline_s the supervisor waits "
                                   "before SIGKILL, so a child's own deadline acts first")

    def problems(self) -> list[str]:
        """[stack]: dgmem up's supervisor."""
        c = Checks("stack", self)
        c.at_least(0.0, "heartbeat_deadline_s")
        if 0 < self.heartbeat_deadline_s < 2.0:
            c.fail(f"stack.heartbeat_deadline_s must be 0 (off) or >= 2 s (children beat about "
                   f"every 0.5 self), got {self.heartbeat_deadline_s}")
        c.positive("max_actor_step_rate")
        c.at_least(1, "max_metrics_senders")
        c.positive("stop_deadline_s")
        c.at_least(0.0, "stop_kill_grace_s")
        return c.errs
