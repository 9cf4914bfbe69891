"""Everything the memory keeps per actor, in one table with one eviction (paper §III-B-§III-D).

Several actors (or the K envs of one actor process, each its own actor here) feed one graph.
Of each one the memory keeps

- its localization and trajectory buffer (:class:`Trail`, §III-B): where it is localized
  (localization "keeps fixed as v_{t-1}" when nothing is close enough) and the buffer that
  becomes tau_ij when its localization moves from i to j. The buffer starts at the
  observation that best matched the current node (lowest combined distance D, so the stored
  trajectory begins as close to node i as the actor came) and runs to the observation that
  localized at j;
- the last pose it sent, to refuse an odometry jump (validation);
- its goal episode's reward bookkeeping (:class:`~dgmem.services.memory.rewards.GoalEpisode`,
  §III-D);
- the coach's state of it (:class:`CoachTrack`: goal, subgoal, the pending transition, the
  unfinished rollout segment, demonstrations in progress);
- edge trust's attempt in progress (:class:`~dgmem.services.memory.trust.Visit`);
- which actor process it belongs to (the memory service's route for its goals).

All of it lives in one :class:`ActorSlot` of one :class:`ActorTable`, so forgetting an actor
(its liveliness token went, or the table is full and it is the least recently seen) is one
``del`` and can miss nothing. The graph keeps what an actor admitted.
"""

from __future__ import annotations

from collections import OrderedDict, deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from dgmem.common.messages import Obs
from dgmem.services.memory.graph import Trajectory
from dgmem.services.memory.rewards import GoalEpisode
from dgmem.services.memory.trust import Visit


@dataclass
class Trail:
    """Localization and trajectory buffer of one actor (§III-B)."""

    max_len: int
    node: int | None = None
    best_d: float = float("inf")        # D of the buffer's first observation to ``node``
    steps: int = 0
    _f: list[np.ndarray] = field(default_factory=list)
    _a: list[int] = field(default_factory=list)
    _p: list[np.ndarray] = field(default_factory=list)
    _overflow: bool = False

    def push(self, feature: np.ndarray, action: int, pose: np.ndarray) -> None:
        """Append an observation and the action (-1: unknown) that led to it."""
        self.steps += 1
        self._f.append(feature)
        self._a.append(action)
        self._p.append(pose)
        if len(self._a) > self.max_len + 1:   # too long to be a useful demonstration
            self._overflow = True
        if self._overflow:                    # keep only the newest, a possible next start
            del self._f[:-1], self._a[:-1], self._p[:-1]

    def restart_here(self, d: float) -> None:
        """The newest observation is now the trajectory's start (best match of ``node``)."""
        self.best_d = d
        self._overflow = False
        del self._f[:-1], self._a[:-1], self._p[:-1]

    def enter(self, node: int, d: float) -> None:
        """Localization moved to ``node`` at the newest observation."""
        self.node = node
        self.restart_here(d)

    def trajectory(self, src: int, dst: int) -> Trajectory | None:
        """The buffered segment as tau_{src,dst}, or None if it is too long or lacks actions."""
        if self._overflow or len(self._f) < 2:
            return None
        actions = self._a[1:]
        if min(actions) < 0:        # some step came without its action: not replayable
            return None
        return Trajectory(src, dst, np.stack(self._f).astype(np.float32),
                          np.array(actions, dtype=np.int8),
                          np.stack(self._p).astype(np.float32))


@dataclass
class Pending:
    """An actor's newest record, whose transition ends (and is rewarded) at its next one."""

    rec: Obs
    goal_feature: np.ndarray
    feature: np.ndarray          # the observation's feature as DGMem took it


Step = tuple[np.ndarray, int, np.ndarray]
"""(feature, action taken there, pose) of one step of a walk."""


@dataclass
class CoachTrack:
    """The coach's state of one actor: its goal episode, its unfinished rollout segment and
    the demonstrations it is walking (:mod:`dgmem.services.memory.coach`)."""

    hindsight_k: int
    episode: int = 0
    goal: int = -1
    subgoal: int = -1
    steps_on_goal: int = 0
    steps_on_subgoal: int = 0
    last_seq: int = -1
    pending: Pending | None = None
    buf: list[tuple[Pending, float, bool, bool]] = field(default_factory=list)
    successes: int = 0
    goals: int = 0
    demo: list[Step] = field(default_factory=list)
    demo_best: float = float("inf")
    demo_ok: bool = False           # the buffer starts at a localization, unbroken
    link: tuple[int, int] | None = None         # the directed edge just arrived by
    link_steps: list[Step] = field(default_factory=list)
    recent: deque[Step] = field(init=False)     # the hindsight window (coach.hindsight_k)

    def __post_init__(self) -> None:
        self.recent = deque(maxlen=self.hindsight_k)


@dataclass
class ActorSlot:
    """Everything kept of one actor (module docstring)."""

    trail: Trail
    owner: str                                      # its actor process (the goal route)
    seen: tuple[int, np.ndarray] | None = None      # (seq, pose) of the last pose received
    episode: GoalEpisode | None = None
    track: CoachTrack | None = None
    visit: Visit | None = None


class ActorTable:
    """The actors' slots, least recently seen first, at most ``capacity`` of them
    (``memory.max_actors``): a flood of made-up ids costs the actors it displaces one
    transition and their goal episode, never the graph, and never grows the state."""

    def __init__(self, max_traj_len: int, capacity: int) -> None:
        self.max_traj_len = int(max_traj_len)
        self.capacity = int(capacity)
        self._slots: OrderedDict[str, ActorSlot] = OrderedDict()
        self._evicted: list[tuple[str, str]] = []

    def get(self, actor: str) -> ActorSlot | None:
        """``actor``'s slot, or None; changes nothing (not even the order)."""
        return self._slots.get(actor)

    def slot(self, actor: str, owner: str | None = None) -> ActorSlot:
        """``actor``'s slot, made when new (``owner``: its actor process, default itself),
        now the most recently seen; past ``capacity`` the least recently seen goes
        (:meth:`take_evicted` says which)."""
        s = self._slots.get(actor)
        if s is None:
            s = self._slots[actor] = ActorSlot(Trail(self.max_traj_len), owner or actor)
        else:
            self._slots.move_to_end(actor)
            if owner is not None:
                s.owner = owner
        while len(self._slots) > self.capacity:
            gone, old = self._slots.popitem(last=False)
            self._evicted.append((gone, old.owner))
        return s

    def take_evicted(self) -> list[tuple[str, str]]:
        """(actor, owner) of every slot evicted for room since the last call."""
        out, self._evicted = self._evicted, []
        return out

    def forget(self, actor: str) -> ActorSlot | None:
        """Drop ``actor``'s slot; the slot, or None when there was none."""
        return self._slots.pop(actor, None)

    def owned_by(self, owner: str) -> list[str]:
        """The actors (envs) of actor process ``owner``."""
        return [a for a, s in self._slots.items() if s.owner == owner]

    def owners(self) -> dict[str, str]:
        """Every actor's actor process."""
        return {a: s.owner for a, s in self._slots.items()}

    def episodes(self) -> dict[str, GoalEpisode]:
        """Every actor's goal episode (those with one)."""
        return {a: s.episode for a, s in self._slots.items() if s.episode is not None}

    def owner(self, actor: str) -> str | None:
        s = self._slots.get(actor)
        return None if s is None else s.owner

    def __len__(self) -> int:
        return len(self._slots)

    def __contains__(self, actor: object) -> bool:
        return actor in self._slots

    def __iter__(self) -> Iterator[str]:
        return iter(self._slots)

    def slots(self) -> Iterator[tuple[str, ActorSlot]]:
        return iter(self._slots.items())
