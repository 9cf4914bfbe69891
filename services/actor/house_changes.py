"""The run's ``[[sim.changes]]`` applied to the simulated houses of a run.

"At step N" is the run's global env-step count: all actors together, counted from the start
of the run, a resumed run included (the steps its checkpoint holds). ``dgmem train`` counts
it exactly; an actor of ``dgmem up`` reads it from the newest weights it applied (the
learner writes its count into their metadata), so there a change lands within one learner
update of its step. Each robot of the run
(every env of every actor) has its own pybullet house and its own
:class:`~dgmem.services.actor.sim.changes.ChangeSchedule`: a change waits, for that robot
alone, while it stands where the change would put an object.

What was applied is kept in ``<run>/house_changes.json`` (written atomically after every
change), so a resumed run rebuilds each changed house before its first step and never
applies a change twice. The events also go into the run's summary (``house_changes``).

Only the simulator and this runner read the schedule: the memory and the learner never see
it, so what they learn of a change they learn from the robot's observations.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dgmem.common.config import SimChange
from dgmem.common.errors import InvalidInput
from dgmem.common.files import atomic_write
from dgmem.services.actor.sim.changes import ChangeSchedule, ChangeTarget

FILE = "house_changes.json"


PREFIX, SUFFIX = "house_changes_", ".json"


def actor_file(ident: str) -> str:
    """The state file of one actor (each drives its own houses, its own schedules)."""
    return f"{PREFIX}{ident}{SUFFIX}"


def house_change_events(run_dir: Path) -> list[dict[str, Any]]:
    """Every change applied in the run, from every actor's state file, by step: what the
    run's summary reports."""
    events = []
    for f in sorted(run_dir.glob(actor_file("*"))):
        try:
            state = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        for e in state.get("events", []) if isinstance(state, dict) else []:
            if isinstance(e, dict):
                events.append({"actor": f.name[len(PREFIX):-len(SUFFIX)], **e})
    return sorted(events, key=lambda e: (e.get("env_step", 0), e.get("actor", ""),
                                         e.get("robot", 0)))


class HouseChanges:
    """Every robot's schedule, their state on disk, and the events applied so far."""

    def __init__(self, changes: Sequence[SimChange], robots: Sequence[ChangeTarget],
                 run_dir: Path, log: Callable[[str], None] = print, file: str = FILE) -> None:
        """``file``: the state's name in ``run_dir`` (a stack's actor keeps its own,
        :func:`actor_file`)."""
        self.changes, self.robots, self.log = list(changes), list(robots), log
        self.path = run_dir / file
        state = self._load()
        applied: list[list[int]] = state.get("applied", [])
        self.events: list[dict[str, Any]] = list(state.get("events", []))
        self.schedules = [ChangeSchedule(self.changes, applied[k] if k < len(applied) else ())
                          for k in range(len(self.robots))]
        restored = [s.restore(r) for s, r in zip(self.schedules, self.robots)]
        if any(restored):
            self.log(f"house changes: rebuilt {sum(map(len, restored))} applied before the "
                     f"restart ({self.path.name})")

    def _load(self) -> dict[str, Any]:
        if not self.path.exists():
            return {}
        try:
            state = json.loads(self.path.read_text())
            ok = (isinstance(state, dict) and isinstance(state.get("applied", []), list)
                  and all(isinstance(a, list) and all(isinstance(i, int) for i in a)
                          for a in state.get("applied", []))
                  and isinstance(state.get("events", []), list))
        except (OSError, ValueError):
            ok = False
        if not ok:
            raise InvalidInput(f"{self.path}: not a house-changes state file")
        return state

    def step(self, env_step: int) -> list[dict[str, Any]]:
        """Apply what is due at ``env_step`` to every robot; the events applied now."""
        now = []
        for k, (s, r) in enumerate(zip(self.schedules, self.robots)):
            if not s.due(env_step):
                continue
            for i in s.step(r, env_step):
                c = self.changes[i]
                now.append({"index": i, "robot": k, "env_step": int(env_step),
                            "at_step": c.at_step, "kind": c.kind, "target": c.target})
        if now:
            self.events += now
            state = {"applied": [sorted(s.applied) for s in self.schedules],
                     "events": self.events}
            atomic_write(self.path, (json.dumps(state, indent=1) + "\n").encode())
            for e in now:
                self.log(f"house change at step {e['env_step']}: sim.changes[{e['index']}] "
                         f"{e['kind']} {e['target']} (robot {e['robot']})")
        return now
