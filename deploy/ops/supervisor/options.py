"""What ``dgmem up`` is asked to run: :class:`UpOptions` (typed; the CLI builds it from its
flags) and the roles a host may start."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from dgmem.common.errors import ConfigError

ROLES = ("router", "memory", "learner", "actors")
"""What one ``dgmem up`` can start (``--only`` picks some; the rest runs on another host)."""


def check_roles(roles: Iterable[str]) -> frozenset[str]:
    """``roles`` as a set; a one-line :class:`ConfigError` naming any unknown one."""
    out = frozenset(roles)
    bad = out - set(ROLES)
    if bad:
        raise ConfigError(f"--only: unknown role(s) {sorted(bad)} (known: {', '.join(ROLES)})")
    return out


def parse_roles(only: str | None) -> frozenset[str]:
    """``--only ROLES``: a comma list of :data:`ROLES`; empty or None means all of them."""
    return check_roles(only.split(",") if only else ROLES)


@dataclass(frozen=True)
class UpOptions:
    """One ``dgmem up``. Config values (router endpoint, namespace, seeds, ``train.actors``
    as the learner's total) come from the :class:`~dgmem.common.config.Config` passed beside it."""

    run_dir: Path
    """Where the stack's config, logs, graph, checkpoint, summary and plots go."""
    actors: int
    """Simulated actors to start on this host."""
    steps: int
    """Stop after this many env steps over all actors; 0: until Ctrl-C or SIGTERM."""
    record: bool = False
    """Also run the recorder (``run_dir/recording.mcap``), with the memory service."""
    live: int | None = None
    """Also serve the live Foxglove view on this port (0: a free one); None: no view."""
    connect: str | None = None
    """Join the router at this endpoint instead of starting one."""
    roles: frozenset[str] = field(default_factory=lambda: frozenset(ROLES))
    """Which of :data:`ROLES` to start."""
    robots: tuple[str, ...] = ()
    """One actor per spec, each driving a real robot (docs/robots.md)."""
    insecure: bool = False
    """Let the router listen beyond loopback without TLS (refused otherwise)."""
    actor_prefix: str | None = None
    """Actor ids are PREFIX0, PREFIX1, ... (default: ``actor`` for a whole stack, else the
    host name, so actors joining from several hosts do not collide)."""

    def __post_init__(self) -> None:
        check_roles(self.roles)
        if self.actors < 0:
            raise ConfigError(f"actors must be >= 0, got {self.actors}")
        if self.live is not None and not 0 <= self.live <= 65535:
            raise ConfigError(f"--live PORT must be in 0..65535, got {self.live}")
        if self.steps < 0:
            raise ConfigError(f"steps must be >= 0 (0: until stopped), got {self.steps}")
