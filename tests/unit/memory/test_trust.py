"""Edge trust: failed attempts at an edge remove it; a walk of it clears its failures."""

from __future__ import annotations

import numpy as np

from dgmem.services.memory.trust import EdgeTrust

SRC, DST, OTHER = 0, 1, 2
POSES = {SRC: np.array([0.0, 0.0, 0.0, 0.0]), DST: np.array([1.0, 0.0, 0.0, 0.0]),
         OTHER: np.array([0.0, 1.0, 0.0, 0.0])}
FACING_J = np.array([0.0, 0.0, 0.0, 0.0])            # at i, yaw 0: j is straight ahead
FACING_AWAY = np.array([0.0, 0.0, 0.0, np.pi])


def _trust(limit: int = 3, steps: int = 30) -> EdgeTrust:
    t = EdgeTrust(limit, steps, 45.0)
    t.visits = {}      # type: ignore[attr-defined]   # each actor's Visit, as its slot keeps it
    return t


def _step(t: EdgeTrust, *, at=SRC, aimed=DST, now=SRC, walked=None, bump=False,  # noqa: ANN001
          pose=FACING_J, actor="a"):
    edges = {(SRC, DST), (SRC, OTHER)}
    visits = t.visits      # type: ignore[attr-defined]
    visits[actor], out = t.step(visits.get(actor), at, aimed, now, walked, bump, pose,
                                lambda a, b: (min(a, b), max(a, b)) in edges,
                                POSES.__getitem__)
    return out


def _visit_and_bump(t: EdgeTrust, bumps: int = 1) -> list:
    """Come to i (from k), then bump toward j ``bumps`` times."""
    _step(t, at=OTHER, aimed=SRC, now=SRC, walked=(OTHER, SRC))
    out = []
    for _ in range(bumps):
        out += _step(t, bump=True)
    return out


def test_a_bump_toward_the_destination_on_each_of_three_visits_removes_the_edge():
    t = _trust(limit=3)
    assert _visit_and_bump(t) == [] and _visit_and_bump(t) == []
    assert _visit_and_bump(t) == [(SRC, DST)]
    assert (t.failures, t.removed, t.fails) == (3, 1, {})


def test_pressing_against_it_counts_once_per_visit():
    t = _trust(limit=3)
    assert _visit_and_bump(t, bumps=10) == []
    assert t.fails == {(SRC, DST): 1}


def test_a_walk_of_the_edge_either_way_by_any_actor_clears_its_failures():
    t = _trust(limit=3)
    _visit_and_bump(t)
    _visit_and_bump(t)
    _step(t, actor="b", at=DST, aimed=SRC, now=SRC, walked=(DST, SRC))     # another robot walked it
    assert t.fails == {}
    assert _visit_and_bump(t) == [] and _visit_and_bump(t) == []
    assert _visit_and_bump(t) == [(SRC, DST)]


def test_a_bump_facing_away_is_no_evidence_and_a_timeout_is():
    t = _trust(limit=1, steps=5)
    _step(t, at=OTHER, aimed=SRC, now=SRC, walked=(OTHER, SRC))
    assert _step(t, bump=True, pose=FACING_AWAY) == []
    assert t.failures == 0
    got = [_step(t, pose=FACING_AWAY) for _ in range(4)]
    assert got[-1] == [(SRC, DST)] and not any(got[:-1])     # steps 2..5 of the attempt


def test_moving_on_ends_the_attempt_without_a_verdict_and_nothing_counts_when_off():
    t = _trust(limit=1, steps=3)
    _step(t, at=OTHER, aimed=SRC, now=SRC, walked=(OTHER, SRC))
    _step(t)
    _step(t)
    assert _step(t, now=OTHER, walked=(SRC, OTHER)) == []    # it went elsewhere: no verdict
    assert t.failures == 0
    off = _trust(limit=0)
    for _ in range(5):
        assert _visit_and_bump(off, bumps=3) == []
    assert off.failures == 0 and off.fails == {}


def test_no_subgoal_a_subgoal_that_is_no_neighbour_or_no_localization_is_no_attempt():
    t = _trust(limit=1)
    assert _step(t, aimed=-1, bump=True) == []
    assert _step(t, aimed=SRC, bump=True) == []                 # aimed where it stands
    assert _step(t, aimed=5, bump=True) == []                 # not an edge of i
    assert _step(t, at=None, now=None, bump=True) == []
    assert t.failures == 0


def test_the_coach_removes_an_edge_its_robot_keeps_bumping_toward_and_reports_it(cfg):
    """Views A, B, C at three poses, walked A B A C A: edges A-B and A-C. Then, twice, the
    robot stands at A aimed at B (the subgoal its record says it used), bumps facing B, and
    leaves for C and comes back: with edge_fail_limit = 2 the second bump removes A-B, even
    though it is a bridge, and the observation's result reports it with the pruned edges."""
    from dgmem.common.config import with_overrides
    from dgmem.services.memory.coach import Coach
    from tests.unit.memory.conftest import feature_mem, orthogonal_features, step_obs

    c = with_overrides(cfg, memory={"edge_fail_limit": 2})
    mem = feature_mem(c, edge_fail_limit=2)
    coach = Coach.from_config(mem, c)
    F = orthogonal_features(3, 16)
    where = {0: (0.0, 0.0, 0.0, 0.0), 1: (1.0, 0.0, 0.0, 0.0), 2: (0.0, 1.0, 0.0, 0.0)}
    seq = [0]
    outs = []

    def see(view: int, subgoal: int = -1, bump: bool = False, yaw: float = 0.0) -> None:
        x, y, z, _ = where[view]
        outs.append(coach.ingest(step_obs("a0", seq[0], (x, y, z, yaw), -1 if seq[0] == 0
                                          else 0, bump, 0, -1.0, 0.0, 0, 0, subgoal,
                                          seq[0] == 0, np.zeros(coach.hidden, np.float32),
                                          F[view])))
        seq[0] += 1

    for v in (0, 1, 0, 2, 0):
        see(v)
    a, b, cc = (outs[i].result.node for i in (0, 1, 3))
    assert mem.edge(a, b) is not None and mem.edge(a, cc) is not None
    for attempt in range(2):
        see(0, subgoal=b)                    # at A, acting toward B
        see(0, subgoal=b, bump=True)         # the move was blocked, facing B
        if attempt == 0:
            assert mem.edge(a, b) is not None and outs[-1].result.pruned == ()
            see(2)
            see(0)
    assert mem.edge(a, b) is None and mem.edge(a, cc) is not None
    assert (min(a, b), max(a, b)) in outs[-1].result.pruned
    assert mem.stats()["distrusted"] == 1 and coach.trust.removed == 1


def test_with_bump_any_a_bump_counts_against_every_edge_it_faced_planned_or_not():
    """No subgoal (exploring) and a bump facing j: only with edge_bump_any does it count; an
    edge the robot faced away from is not blamed."""
    def run(bump_any: bool) -> EdgeTrust:
        t = EdgeTrust(1, 30, 45.0, bump_any=bump_any)
        t.step(None, SRC, -1, SRC, None, True, FACING_J, lambda a, b: True,
               POSES.__getitem__, lambda i: [DST, OTHER])
        return t
    assert run(False).failures == 0
    on = run(True)
    assert on.failures == 1 and on.removed == 1 and on.fails == {}   # limit 1: removed
