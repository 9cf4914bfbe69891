"""The supervisor's pure parts: restart policy, restart bookkeeping, options, the children it
would start, the status line and the summary's steady rate (no processes started)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from dgmem.common.config import Config
from dgmem.common.errors import ConfigError
from dgmem.ops.supervisor import ROLES, RestartPolicy, UpOptions, parse_roles
from dgmem.ops.supervisor.children import Child, build_children, by_kind
from dgmem.ops.supervisor.progress import Progress
from dgmem.ops.supervisor.restart import Restarter
from dgmem.ops.supervisor.shutdown import STOP_ORDER
from dgmem.ops.supervisor.status import StatusLine
from dgmem.ops.supervisor.summary import steady_steps_per_s


def test_backoff_doubles_up_to_the_cap_then_gives_up():
    p = RestartPolicy()
    failures: list[float] = []
    delays = []
    for t in range(6):
        failures = p.record(failures, float(t))
        delays.append(p.delay(failures))
    assert delays == [1.0, 2.0, 4.0, 8.0, 16.0, None]     # the 6th exit in 2 minutes: give up
    capped = RestartPolicy(max_failures=10)
    assert capped.delay([0.0] * 7) == 30.0


def test_old_failures_leave_the_window():
    p = RestartPolicy()
    failures = p.record([0.0, 1.0, 2.0, 3.0, 4.0], 200.0)
    assert failures == [200.0] and p.delay(failures) == 1.0
    assert p.record([0.0, 100.0], 120.0) == [100.0, 120.0]    # exactly 120 s old: gone


class _Proc:
    def __init__(self, returncode: int | None) -> None:
        self.returncode = returncode

    def poll(self) -> int | None:
        return self.returncode


class _Child(Child):
    """A child whose start only counts (and comes back running)."""

    def __init__(self, name: str) -> None:
        super().__init__(name, "actor", ["true"], Path(f"/logs/{name}.log"))
        self.starts = 0

    def start(self) -> None:
        self.starts += 1
        self.proc = _Proc(None)  # type: ignore[assignment]

    def crash(self, code: int = 1) -> None:
        self.proc = _Proc(code)  # type: ignore[assignment]


def test_restarter_schedules_then_restarts_when_due():
    r = Restarter()
    never = _Child("actor9")                    # not started yet: left alone
    k = _Child("actor0")
    k.start()
    k.crash(3)
    assert r.tend([never, k], 10.0) is None
    assert k.next_start == 11.0 and k.starts == 1 and never.starts == 0
    assert r.tend([k], 10.5) is None and k.starts == 1     # not due yet
    assert r.tend([k], 11.0) is None
    assert (k.starts, k.restarts, r.restarts, k.next_start) == (2, 1, 1, 0.0)
    k.crash()
    r.tend([k], 12.0)
    assert k.next_start == 14.0                             # second exit: 2 s


def test_restarter_gives_up_naming_the_child_and_its_log():
    r = Restarter(RestartPolicy(max_failures=2))
    k = _Child("learner")
    k.start()
    msg = None
    for t in range(10):
        k.crash(7)
        msg = r.tend([k], float(t)) or r.tend([k], t + 0.99)
        if msg:
            break
    assert msg == "learner failed 3 times in two minutes (last exit code 7); giving up: " \
                  "see /logs/learner.log"
    assert r.restarts == 2


def test_roles_and_options_are_checked():
    assert parse_roles(None) == parse_roles("") == set(ROLES)
    assert parse_roles("memory,learner") == {"memory", "learner"}
    with pytest.raises(ConfigError, match=r"unknown role\(s\) \['wizards'\]"):
        parse_roles("memory,wizards")
    with pytest.raises(ConfigError, match="actors must be >= 0"):
        UpOptions(run_dir=Path("x"), actors=-1, steps=0)
    with pytest.raises(ConfigError, match="unknown role"):
        UpOptions(run_dir=Path("x"), actors=1, steps=0, roles=frozenset({"db"}))


def test_children_start_in_order(cfg: Config, tmp_path: Path):
    opts = UpOptions(run_dir=tmp_path, actors=2, steps=0, record=True, robots=("bot/a",))
    kids = build_children(cfg, opts, "tcp/127.0.0.1:7999", set(ROLES))
    assert [k.name for k in kids] == ["router", "recorder", "memory", "learner", "actor0",
                                      "actor1", "robot0"]
    assert kids[4].argv[-4:] == ["--id", "actor0", "--seed", str(cfg.train.seed)]
    # -P: a checkout's working directory never shadows the installed package
    assert all(k.argv[1:3] == ["-P", "-m"] for k in kids)
    assert kids[6].argv[-4:] == ["--robot", "zenoh", "--robot-key", "bot/a"]
    assert all(k.log_path == tmp_path / "logs" / f"{k.name}.log" for k in kids)
    groups = by_kind(kids)
    assert [k.name for k in groups["actor"]] == ["actor0", "actor1", "robot0"]
    assert STOP_ORDER == ("actor", "memory", "learner", "recorder", "live")
    # --live: the view starts after the recorder, before the memory (it hears every change)
    live = build_children(cfg, UpOptions(run_dir=tmp_path, actors=1, steps=0, live=8799),
                          "tcp/127.0.0.1:7999", set(ROLES))
    assert [k.name for k in live] == ["router", "live", "memory", "learner", "actor0"]
    assert live[1].argv[3:8] == ["dgmem.tools.live", "--connect", "tcp/127.0.0.1:7999", "--port",
                                 "8799"]
    assert live[1].argv[-2:] == ["--actors", "actor0"]     # declared before a viewer connects
    bots = build_children(cfg, UpOptions(run_dir=tmp_path, actors=2, steps=0, live=8799,
                                         robots=["bot/a"]), "tcp/127.0.0.1:7999", set(ROLES))
    assert bots[1].argv[-5:] == ["live.map=false", "--actors", "actor0,actor1",
                                 "--robots", "robot0"]
    # joining another host's stack: no router, actor ids carry the host name
    joined = build_children(cfg, UpOptions(run_dir=tmp_path, actors=1, steps=0),
                            "tcp/10.0.0.1:7447", {"actors"})
    assert len(joined) == 1 and joined[0].name != "actor0" and joined[0].name.endswith("-0")


def test_status_line_on_a_log_and_its_history_sample():
    out = io.StringIO()
    p = Progress()
    p.add("actor", "a0", {"env_steps": 100, "coverage": 0.25})
    p.add("memory", "main", {"nodes": 12, "edges": 30, "success_rate": 0.5})
    p.add("learner", "main", {"version": 3, "entropy": 1.0986, "il_accuracy": 0.4})
    line = StatusLine(t0=0.0, out=out, tty=False)
    line.update(p, 10.0, restarts=1)
    line.update(p, 12.0, restarts=1)                     # within 5 s: not shown again
    assert out.getvalue() == ("steps 100 (10/s)  nodes 12  edges 30  coverage 0.250  policy v3  "
                              "entropy 1.10  IL acc 0.40  success 0.50  restarts 1\n")
    assert p.history == [{"t": 10.0, "steps": 100, "coverage": 0.25, "reward": 0.0,
                          "nodes": 12}]


def test_counters_survive_a_restart_and_the_steady_rate_skips_start_up():
    p = Progress()
    p.add("actor", "a0", {"env_steps": 50})
    p.add("actor", "a0", {"env_steps": 10})             # restarted: counts from zero again
    assert p.env_steps() == 60
    hist = [{"t": 1.0, "steps": 0}, {"t": 2.0, "steps": 10}, {"t": 12.0, "steps": 110}]
    assert steady_steps_per_s(hist) == 10.0
    assert steady_steps_per_s(hist[:2]) is None


def test_sim_actors_share_the_step_budget_and_finish_without_a_restart(cfg: Config,
                                                                     tmp_path: Path):
    """``dgmem up --steps 7`` with three simulated actors: quotas 3, 2, 2 (exactly 7 steps);
    an actor that ran its quota and exited 0 is done, one that crashed is restarted."""
    kids = build_children(cfg, UpOptions(run_dir=tmp_path, actors=3, steps=7), "tcp/x:1",
                          {"actors"})
    assert [k.quota for k in kids] == [3, 2, 2]
    assert [k.argv[-2:] for k in kids] == [["--steps", "3"], ["--steps", "2"], ["--steps", "2"]]
    with_robot = build_children(cfg, UpOptions(run_dir=tmp_path, actors=1, steps=7,
                                               robots=("bot/a",)), "tcp/x:1", {"actors"})
    assert all(k.quota == 0 for k in with_robot)          # a robot's pace is its own
    r = Restarter()
    finished, crashed = _Child("actor0"), _Child("actor1")
    for k in (finished, crashed):
        k.quota = 2
        k.start()
    finished.crash(0)
    crashed.crash(1)
    assert r.tend([finished, crashed], 10.0) is None
    assert finished.done and finished.next_start == 0.0
    assert not crashed.done and crashed.next_start == 11.0
    r.tend([finished, crashed], 11.0)
    assert (finished.starts, crashed.starts) == (1, 2)


def test_status_line_of_a_run_with_a_budget_shows_the_time_left():
    out = io.StringIO()
    p = Progress()
    p.add("actor", "a0", {"env_steps": 1000})
    line = StatusLine(t0=0.0, out=out, tty=False, total=7000)
    line.update(p, 10.0, restarts=0)                    # 100 steps/s, 6000 to go: 60 s
    assert out.getvalue().startswith("steps 1000/7000 (100/s, 1 min 0 s left)  nodes 0")
