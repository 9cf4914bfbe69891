"""Shutdown: the ordered stop (actors first, so no step is lost; then the memory service,
which commits the graph; the learner, which checkpoints; the recorder; the live view), each
child given its stop deadline (``stack.stop_deadline_s``, plus ``stack.stop_kill_grace_s`` so
that the child's own deadline acts first) after SIGTERM before it is killed with SIGKILL; then
the cleanup that always runs, whatever happened, so no child outlives the supervisor (the
router is stopped there, after everything that talks through it)."""

from __future__ import annotations

from collections.abc import Iterable

from dgmem.ops.supervisor.children import Child

STOP_ORDER = ("actor", "memory", "learner", "recorder", "live")


def stop_in_order(groups: dict[str, list[Child]], wait: float) -> None:
    """Stop the children of :data:`STOP_ORDER`, one role after the other."""
    for role in STOP_ORDER:
        for k in groups.get(role, []):
            k.stop(wait)


def stop_all(kids: Iterable[Child], wait: float) -> None:
    """Stop every child still running (in start order: the router first)."""
    for k in kids:
        k.stop(wait)
