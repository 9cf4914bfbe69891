"""The coach: DGMem as the robot's teacher and explorer (paper §III-C, §III-D).

For every actor it turns the stream of observation records into

- graph iteration (``DGMem.observe``),
- goal episodes: a goal node sampled by novelty (Eq. 2) whenever the actor has none, arrived
  (r^s) or spent ``goal_timeout`` steps on it; the subgoal is the next node on the BFS path,
- rewards of each transition under its goal (Eq. 3-5),
- rollout segments of ``nsteps`` steps for PPO, and imitation batches from edge trajectories.

Directed demonstrations: DGMem keeps one best trajectory per (undirected) edge, whichever way
it was walked, so imitation alone would teach each edge in one direction only — and the
navigator needs both (GridWorld check: the trained policy followed 54 % of edge directions,
about all of the demonstrated ones and few of the others). The coach therefore also keeps,
per *directed* edge i -> j, the best walk it has seen from the best match of i (the same
restart rule as DGMem's own trajectory buffer) to the best match of j (``_track_demo``), and
imitation batches are
drawn from those while the edge still exists; with none yet (e.g. after a restart, they are
not persisted), from DGMem's edge trajectories.

It is pure (no transport): the memory service calls :meth:`ingest` for each message it drains
(:meth:`ingest_batch` for the K envs of an ``obs_batch``, each env its own actor here) and
publishes what comes back; ``dgmem train`` calls it in-process. One code path either way.

Timing: the record of step t carries the action chosen at o_t; its reward is known only when
o_{t+1} arrives (the transition's end), so each actor keeps one pending record.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from dataclasses import dataclass

import numpy as np

from dgmem.common.config import Config, default_config
from dgmem.common.errors import InvalidInput
from dgmem.common.messages import Goal, ImitationBatch, Obs, Segment
from dgmem.common.robot import MOVE_AHEAD, action_toward
from dgmem.services.memory import exploration
from dgmem.services.memory.actors import ActorSlot, CoachTrack, Pending
from dgmem.services.memory.dgmem import DGMem, ObserveResult
from dgmem.services.memory.errors import BadShape
from dgmem.services.memory.record import Observation, Reading
from dgmem.services.memory.trust import EdgeTrust

_PENDING = InvalidInput("not ingested yet")    # a batch entry's place until DGMem took it


@dataclass
class CoachOutput:
    result: ObserveResult
    reward: float
    goals: list[Goal]
    segments: list[Segment]


SAME_VIEW_COS = 0.999
"""Two features this alike are the same view: the robot stood on the same pose (renders are
deterministic), e.g. before and after a blocked move."""


def erase_loops(steps: list[tuple[np.ndarray, int]]) -> list[tuple[np.ndarray, int]]:
    """The walk with its loops cut out: (feature, action taken there) pairs, where a view
    seen earlier in the walk cuts it back to that point and takes the action chosen this
    time. A blocked move (the view unchanged), a turn undone by the opposite turn, or a wander
    back to a view already passed were not progress toward the walk's end; what remains is
    a walk of the same start and end whose every step changed the view to a new one."""
    out: list[tuple[np.ndarray, int]] = []
    for f, a in steps:
        for i in range(len(out)):
            if float(out[i][0] @ f) >= SAME_VIEW_COS:
                del out[i:]
                break
        out.append((f, a))
    return out


class Coach:
    """Goal episodes, rewards and training data for every actor of one DGMem."""

    def __init__(self, mem: DGMem, nsteps: int, goal_timeout: int, hidden: int,
                 seed: int = 0, *, step_demos: int | None = None,
                 hindsight_k: int | None = None, step_share: float | None = None,
                 betweenness_sources: int | None = None,
                 betweenness_every: int | None = None, loop_erase: bool | None = None,
                 demo_rank: str | None = None, subgoal_timeout: int | None = None,
                 demo_labels: str | None = None, relabel_share: float | None = None,
                 relabel_steps: int | None = None, goal_hops: int | None = None,
                 goal_hops_max: int | None = None, goal_window: int | None = None,
                 goal_widen_at: float | None = None, goal_narrow_at: float | None = None,
                 turn_deg: float = 30.0, move_step: float = 0.25) -> None:
        """``nsteps`` (learner.nsteps), ``goal_timeout`` (train.goal_timeout) and ``hidden``
        (learner.gru_size) shape the segments; the keyword parameters are the ``[coach]``
        section's fields, each taken from the default config when not given; ``turn_deg``
        and ``move_step`` (the robot's, ``[sim]``) are what odometry labels assume.
        :meth:`from_config` passes them all from one config."""
        co = default_config().coach
        self.loop_erase = bool(co.loop_erase if loop_erase is None else loop_erase)
        self.subgoal_timeout = int(co.subgoal_timeout if subgoal_timeout is None
                                   else subgoal_timeout)
        self.demo_rank = str(co.demo_rank if demo_rank is None else demo_rank)
        self.demo_labels = str(co.demo_labels if demo_labels is None else demo_labels)
        self.relabel_share = float(co.relabel_share if relabel_share is None else relabel_share)
        # the actors' own steps toward a subgoal, relabelled by a pose controller (f, a, goal f)
        self.relabeled: deque[tuple[np.ndarray, int, np.ndarray]] = deque(
            maxlen=int(co.relabel_steps if relabel_steps is None else relabel_steps))
        # the goal curriculum (0: Eq. 2 over the whole graph, the paper's)
        self.goal_hops = int(co.goal_hops if goal_hops is None else goal_hops)
        self.goal_hops_max = int(co.goal_hops_max if goal_hops_max is None else goal_hops_max)
        self.goal_widen_at = float(co.goal_widen_at if goal_widen_at is None else goal_widen_at)
        self.goal_narrow_at = float(co.goal_narrow_at if goal_narrow_at is None
                                    else goal_narrow_at)
        self._goal_window: deque[bool] = deque(
            maxlen=int(co.goal_window if goal_window is None else goal_window))
        self.turn_rad = math.radians(float(turn_deg))
        self.near_m = float(move_step) / 2       # nearer, a move ahead cannot get closer
        self.step_demos = int(co.step_demos if step_demos is None else step_demos)
        self.hindsight_k = int(co.hindsight_k if hindsight_k is None else hindsight_k)
        self.step_share = float(co.step_share if step_share is None else step_share)
        self.betweenness_sources = int(co.betweenness_sources if betweenness_sources is None
                                       else betweenness_sources)
        self.betweenness_every = int(co.betweenness_every if betweenness_every is None
                                     else betweenness_every)
        self.mem = mem
        self.nsteps = int(nsteps)
        self.goal_timeout = int(goal_timeout)
        self.hidden = int(hidden)
        self.dim = mem.encoder.dim
        self.rng = np.random.default_rng(seed)
        self.recent_success: list[bool] = []
        self.max_demo = int(mem.cfg.max_traj_len)
        # directed edge (i, j) -> (features [T, D], actions [T], rank) of the best walk seen
        self.demos: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, tuple]] = {}
        # one-step demonstrations (f_t, a_t, f_{t+1}) of moves that changed the view
        self.steps: deque[tuple[np.ndarray, int, np.ndarray]] = deque(maxlen=self.step_demos)
        # edge betweenness for the demonstrations' weights: ((graph version, n), values)
        self._bw: tuple[tuple[int, int], dict[tuple[int, int], float]] | None = None
        self._bw_calls = 0
        # observations an actor sent that never reached us (gaps in its seq: a partition, a
        # router restart, a full queue, a dropped bad message): their transitions are lost
        # with them, never rewarded or counted twice. The last seq of each actor outlives its
        # track (an actor cut off by a partition is forgotten when its token goes), bounded
        self.obs_gaps = 0
        self._last_seq: OrderedDict[str, int] = OrderedDict()
        m = mem.cfg
        self.trust = EdgeTrust(m.edge_fail_limit, m.edge_attempt_steps, m.edge_bump_cone_deg,
                               m.edge_bump_any)

    @classmethod
    def from_config(cls, mem: DGMem, cfg: Config, seed: int | None = None) -> Coach:
        """The coach of one run: segments of ``learner.nsteps`` steps with ``learner.gru_size``
        GRU states, goals given up after ``train.goal_timeout`` steps, ``[coach]``'s
        demonstrations; ``seed`` defaults to ``train.seed``."""
        co = cfg.coach
        return cls(mem, cfg.learner.nsteps, cfg.train.goal_timeout, cfg.learner.gru_size,
                   cfg.train.seed if seed is None else seed, step_demos=co.step_demos,
                   hindsight_k=co.hindsight_k, step_share=co.step_share,
                   betweenness_sources=co.betweenness_sources,
                   betweenness_every=co.betweenness_every, loop_erase=co.loop_erase,
                   demo_rank=co.demo_rank, subgoal_timeout=co.subgoal_timeout,
                   demo_labels=co.demo_labels, relabel_share=co.relabel_share,
                   relabel_steps=co.relabel_steps, goal_hops=co.goal_hops,
                   goal_hops_max=co.goal_hops_max, goal_window=co.goal_window,
                   goal_widen_at=co.goal_widen_at, goal_narrow_at=co.goal_narrow_at,
                   turn_deg=cfg.sim.turn_deg,
                   move_step=cfg.sim.move_step)

    # -- goals --------------------------------------------------------------------------
    def _feature(self, node: int) -> np.ndarray:
        """A node's feature; zeros for -1 or a node this memory does not know."""
        if node < 0 or node not in self.mem.graph:
            return np.zeros(self.dim, np.float32)
        return self.mem.node_feature(node).astype(np.float32)

    def _update(self, actor: str, tr: CoachTrack) -> Goal:
        return Goal(actor=actor, episode=tr.episode, goal=tr.goal, subgoal=tr.subgoal,
                    feature=self._feature(tr.subgoal))

    def _new_goal(self, actor: str, tr: CoachTrack, ended: bool) -> bool:
        """Sample a goal by novelty (§III-C, Eq. 2), within :attr:`goal_hops` of the actor
        when the curriculum is on (the whole graph when no node is that near or the actor is
        not localized); True when the episode changed."""
        goal = self.mem.sample_goal_near(self.rng, actor, self.goal_hops) \
            if self.goal_hops > 0 else None
        if goal is None:
            goal = self.mem.sample_goal(self.rng)
        if goal is None and not ended:
            return False                       # empty graph: keep exploring goal-less
        tr.episode += 1
        tr.steps_on_goal = 0
        tr.goal = -1 if goal is None else int(goal)
        if goal is not None:
            self.mem.set_goal(actor, goal)
            tr.goals += 1
        return True

    # -- ingest -------------------------------------------------------------------------
    @property
    def tracks(self) -> dict[str, CoachTrack]:
        """The coach's state of every actor that has one (a new dict; the slots keep them)."""
        return {a: s.track for a, s in self.mem.actors.slots() if s.track is not None}

    def track(self, actor: str) -> CoachTrack | None:
        """The coach's state of ``actor`` (kept in its slot of DGMem's actor table), or None."""
        slot = self.mem.actors.get(actor)
        return None if slot is None else slot.track

    def ingest(self, rec: Obs) -> CoachOutput:
        """Feed one step; returns what to send: goal updates and finished segments.
        :class:`InvalidInput` (nothing changed) for a record that does not fit this run."""
        out = self.ingest_batch([rec])[0]
        if isinstance(out, InvalidInput):
            raise out
        return out

    def ingest_batch(self, recs: list[Obs]) -> list[CoachOutput | InvalidInput]:
        """Feed the steps of several envs (one ``obs_batch``: distinct actor ids): each
        record's output, or the :class:`InvalidInput` that refused it (that record only;
        nothing of it changed). DGMem checks the batch's records at once
        (:meth:`DGMem.check_batch`: numpy over the batch, one encoder call); then each is
        observed and finished (its goal, reward, segment) before the next env's observation
        changes the graph, so the outcome is that of :meth:`ingest` over the records in
        order."""
        out: list[CoachOutput | InvalidInput] = []
        taken: list[tuple[int, Obs]] = []
        readings: list[Reading] = []
        for rec in recs:
            if rec.hidden is not None and rec.hidden.shape != (self.hidden,):
                out.append(BadShape(f"obs.hidden has shape {rec.hidden.shape}, this run's GRU "
                                    f"state is ({self.hidden},)"))
                continue
            taken.append((len(out), rec))
            out.append(_PENDING)
            # DGMem observes the actor's feature (its image then is the view a node keeps),
            # else the image
            obs = rec.feature if rec.feature is not None else rec.image
            sent = rec.image if rec.feature is not None else None
            readings.append(Reading(rec.actor, obs, rec.pose,
                                    None if rec.prev_action < 0 else rec.prev_action, None,
                                    rec.true_pose, sent, rec.seq))
        for (i, rec), ob in zip(taken, self.mem.check_batch(readings)):
            out[i] = ob if isinstance(ob, InvalidInput) else self._take(rec, ob)
        return out

    def _take(self, rec: Obs, ob: Observation) -> CoachOutput:
        """One checked observation: DGMem observes it, then what it means for its actor."""
        self._count_gap(rec.actor, rec.seq)
        res = self.mem.observe(ob)
        slot = self.mem.actors.slot(rec.actor)
        if slot.track is None:
            slot.track = CoachTrack(self.hindsight_k)
        return self._finish(rec, slot, res)

    def _finish(self, rec: Obs, slot: ActorSlot, res: ObserveResult) -> CoachOutput:
        """What one observation DGMem took means for its actor: the pending transition's
        reward (Eq. 3-5), a finished segment, a new goal or subgoal."""
        tr = slot.track
        assert tr is not None
        goals: list[Goal] = []
        segments: list[Segment] = []
        reward, ended = 0.0, False
        if self.trust.enabled:
            res = self._judge_edge(rec, slot, res)
        if tr.pending is not None and rec.seq == tr.last_seq + 1:
            # the transition pending -> this observation is complete: reward it (Eq. 3-5)
            done = trunc = False
            if tr.goal >= 0:
                r = self.mem.reward(rec.actor, res)
                reward, done = r.total, r.arrived
                tr.steps_on_goal += 1
                trunc = not done and tr.steps_on_goal >= self.goal_timeout
            elif res.new_node:
                reward = self.mem.cfg.c        # no goal yet: novelty alone (Eq. 4)
            tr.buf.append((tr.pending, reward, done, trunc))
            ended = done or trunc
            if ended:
                tr.successes += done
                self.recent_success = (self.recent_success + [done])[-50:]
                self._adapt_goal_hops(done)
            if len(tr.buf) >= self.nsteps:
                segments.append(self._segment(rec, tr, bootstrap=rec.value))
        elif tr.pending is not None:
            tr.buf.clear()                     # a gap in the stream: those transitions are lost
        self._track_demo(tr, rec, res)
        tr.last_seq = rec.seq
        changed = (tr.goal < 0 or ended) and self._new_goal(rec.actor, tr, ended)
        sub = -1
        tr.steps_on_subgoal += 1
        if tr.goal >= 0:
            if self._keep_subgoal(tr, res, changed):
                sub = tr.subgoal
            else:
                nxt = self.mem.next_subgoal(rec.actor, tr.goal)
                sub = tr.goal if nxt is None else int(nxt)
        if changed or sub != tr.subgoal:
            tr.subgoal = sub
            tr.steps_on_subgoal = 0
            goals.append(self._update(rec.actor, tr))
        tr.pending = Pending(rec, self._feature(rec.subgoal), res.feature)
        if self.relabel_share > 0:
            self._relabel(rec, res)
        return CoachOutput(res, reward, goals, segments)

    def _adapt_goal_hops(self, arrived: bool) -> None:
        """The goal curriculum (``coach.goal_hops`` > 0; not in the paper): after every
        ``coach.goal_window`` goal episodes (all actors together), one hop wider when at least
        ``goal_widen_at`` of them arrived (up to ``goal_hops_max``), one narrower at or below
        ``goal_narrow_at`` (never below 1). Why: goals drawn from the whole grown graph are
        almost never reached within the goal timeout, so PPO's progress and success terms
        stop firing (docs/learning.md); goals the policy can reach keep them firing, and the
        radius follows what it can do."""
        if self.goal_hops <= 0:
            return
        w = self._goal_window
        w.append(arrived)
        if len(w) < (w.maxlen or 1):
            return
        rate = sum(w) / len(w)
        w.clear()
        if rate >= self.goal_widen_at and self.goal_hops < self.goal_hops_max:
            self.goal_hops += 1
        elif rate <= self.goal_narrow_at and self.goal_hops > 1:
            self.goal_hops -= 1

    def _relabel(self, rec: Obs, res: ObserveResult) -> None:
        """``coach.relabel_share``: the step the actor is about to take from ``rec``, aimed at
        the subgoal it was conditioned on, labelled with the action a pose controller takes
        from the actor's own noisy pose toward that node's stored pose (:func:`action_toward`;
        DAgger with the robot's odometry as the expert, on the policy's own states). Not
        after a bump (an obstacle stands where the controller would move), nor at the
        subgoal itself. Only the robot's own readings and the graph are used: no labels."""
        if rec.subgoal < 0 or rec.collided or rec.subgoal not in self.mem.graph:
            return
        a = action_toward(np.asarray(rec.pose, np.float64), self.mem.node_pose(rec.subgoal),
                          self.turn_rad, self.near_m)
        if a is not None:
            self.relabeled.append((np.asarray(res.feature, np.float32), a,
                                   self._feature(rec.subgoal)))

    def _judge_edge(self, rec: Obs, slot: ActorSlot, res: ObserveResult) -> ObserveResult:
        """Edge trust (:mod:`dgmem.services.memory.trust`): the move that led to ``rec`` was
        acted localized at ``res.prev_node`` toward the subgoal the actor's previous record
        says it used; an edge it failed too often is removed, and reported with the pruned
        ones (the service publishes both as ``edge_removed``)."""
        tr = slot.track
        assert tr is not None
        prev = tr.pending.rec if tr.pending is not None else None
        aimed = prev.subgoal if prev is not None and rec.seq == tr.last_seq + 1 else -1
        g = self.mem.graph
        # only a move ahead that moved walks an edge: a localization that changed on a turn
        # or a blocked move jumped (beside a shut door, pose and view can match the node
        # behind it)
        walked = res.edge if rec.prev_action == MOVE_AHEAD and not rec.collided else None
        slot.visit, gone = self.trust.step(slot.visit, res.prev_node, int(aimed), res.node,
                                           walked, bool(rec.collided),
                                           np.asarray(rec.pose, np.float64),
                                           lambda a, b: g.edge(a, b) is not None,
                                           self.mem.node_pose, g.neighbours)
        gone = [k for k in gone if self.mem.remove_edge(*k)]
        return res._replace(pruned=res.pruned + tuple(gone)) if gone else res

    def _keep_subgoal(self, tr: CoachTrack, res: ObserveResult, changed: bool) -> bool:
        """With ``coach.subgoal_timeout`` > 0, an actor keeps its subgoal until it localizes
        there, the goal changes, or that many steps pass; otherwise (0) the subgoal is the
        next node of the path from wherever the actor localizes, recomputed every step, and
        every change resets the policy's GRU (about every 8 steps in the studio)."""
        return (self.subgoal_timeout > 0 and not changed and tr.subgoal >= 0
                and tr.subgoal in self.mem.graph and res.node != tr.subgoal
                and tr.steps_on_subgoal < self.subgoal_timeout)

    SEQ_MEMORY = 4096
    """Actors whose last seq is remembered for :attr:`obs_gaps` (the least recent go first)."""

    def _count_gap(self, actor: str, seq: int) -> None:
        prev = self._last_seq.pop(actor, -1)
        # a restarted actor (seq from 0 again) is no gap, nor a jump beyond memory.max_seq_gap
        # (a forged seq near 2^64 once overflowed the metrics counter and crashed the service)
        if 0 <= prev < seq - 1 and seq - prev - 1 <= self.mem.cfg.max_seq_gap:
            self.obs_gaps += seq - prev - 1
        self._last_seq[actor] = seq
        if len(self._last_seq) > self.SEQ_MEMORY:
            self._last_seq.popitem(last=False)

    def forget(self, actor: str) -> bool:
        """Drop ``actor``'s slot (pending transition, unfinished segment, goal episode,
        localization: :meth:`DGMem.forget_actor`); True when there was one. Its
        demonstrations already kept stay."""
        return self.mem.forget_actor(actor)

    def _track_demo(self, tr: CoachTrack, rec: Obs, res: ObserveResult) -> None:
        """Directed demonstrations i -> j: the walk from the best match of i (the same restart
        rule as DGMem's trajectory buffer) to the arrival at j, extended while the actor stays
        at j and matches it better, so that the walk ends at j's own view (where the next
        demonstration, j -> k, starts). Kept per directed edge: the walk ending closest to j
        (combined distance D), then the shortest."""
        contiguous = rec.seq == tr.last_seq + 1
        f_new = np.asarray(res.feature, np.float32)
        pose = np.asarray(rec.pose, np.float64)
        if not contiguous or rec.collided or not tr.demo:
            tr.recent.clear()
        elif float(tr.demo[-1][0] @ f_new) < 0.999:              # the move changed the view
            # hindsight demonstrations (GCSL, Ghosh et al. 2019): from each of the last
            # hindsight_k views, its action toward the view reached now. ``recent`` is kept a
            # simple path: a view seen again cuts the walk before it (those actions looped, so
            # they were not progress), so each step costs one cosine per kept view.
            tr.recent.append(tr.demo[-1])
            walk = list(tr.recent)
            for i in range(len(walk) - 1, -1, -1):
                if float(walk[i][0] @ f_new) >= 0.999:
                    tr.recent = deque(walk[i + 1:], maxlen=self.hindsight_k)
                    break
            for f0, a0, p0 in reversed(tr.recent):             # newest start first
                a = self._label(a0, p0, pose)
                if a is not None:
                    self.steps.append((f0, a, f_new))
        else:
            tr.recent.clear()
        if not contiguous:
            tr.demo, tr.demo_ok, tr.demo_best, tr.link = [], False, float("inf"), None
        f = np.asarray(res.feature, np.float32)
        if res.node is not None and res.node != res.prev_node:
            tr.link = None
            if (tr.demo_ok and res.prev_node is not None and contiguous
                    and 0 < len(tr.demo) <= self.max_demo):
                tr.link = (int(res.prev_node), int(res.node))
                tr.link_steps = list(tr.demo)
                self._keep_demo(tr.link, tr.link_steps, res.distance, pose)
            tr.demo, tr.demo_ok, tr.demo_best = [], True, res.distance
        elif res.node is not None and res.passed and res.distance <= tr.demo_best:
            if tr.link is not None and tr.demo:             # still arriving: extend i -> j
                tr.link_steps += tr.demo
                if len(tr.link_steps) <= self.max_demo:
                    self._keep_demo(tr.link, tr.link_steps, res.distance, pose)
                else:
                    tr.link = None
            tr.demo, tr.demo_ok, tr.demo_best = [], True, res.distance   # a better start
        tr.demo.append((f, int(rec.action), pose))
        if len(tr.demo) > self.max_demo:
            tr.demo_ok, tr.link = False, None   # too long to be a useful demonstration

    def _label(self, taken: int, pose: np.ndarray, target: np.ndarray) -> int | None:
        """A demonstration step's label: the action taken there (``coach.demo_labels =
        "taken"``, the paper's), or with "odometry" the action a pose controller takes from
        the step's pose toward ``target``, the pose where the demonstration ended, both
        this actor's own noisy readings in its own frame (:func:`action_toward`); None (the
        step is dropped) when the step already stood at the target."""
        if self.demo_labels != "odometry":
            return taken
        return action_toward(pose, target, self.turn_rad, self.near_m)

    def _keep_demo(self, key: tuple[int, int], steps: list[tuple[np.ndarray, int, np.ndarray]],
                   end_d: float, end_pose: np.ndarray) -> None:
        labelled = [(f, self._label(a, p, end_pose)) for f, a, p in steps]
        pairs = [(f, a) for f, a in labelled if a is not None]
        if not pairs:
            return
        if self.loop_erase:
            pairs = erase_loops(pairs)
        d = round(float(end_d), 4)
        rank = (len(pairs), d) if self.demo_rank == "length" else (d, len(pairs))
        old = self.demos.get(key)
        if old is None or rank < old[2]:
            self.demos[key] = (np.stack([x[0] for x in pairs]),
                               np.array([x[1] for x in pairs], np.int64), rank)

    def _segment(self, last: Obs, tr: CoachTrack, bootstrap: float) -> Segment:
        items, tr.buf = tr.buf[:self.nsteps], tr.buf[self.nsteps:]
        recs = [p.rec for p, *_ in items]
        # the actor's feature as sent; without one, the memory's own encoding of the image
        # (computed once, when DGMem observed it)
        feats = np.stack([p.rec.feature if p.rec.feature is not None else p.feature
                          for p, *_ in items]).astype(np.float32)
        return Segment(
            obs=feats, goal=np.stack([p.goal_feature for p, *_ in items]),
            actions=np.array([r.action for r in recs], np.int64),
            logp=np.array([r.logp for r in recs], np.float32),
            values=np.array([r.value for r in recs], np.float32),
            rewards=np.array([x[1] for x in items], np.float32),
            starts=np.array([r.start for r in recs], bool),
            dones=np.array([x[2] for x in items], bool),
            truncs=np.array([x[3] for x in items], bool),
            versions=np.array([r.version for r in recs], np.int64),
            h0=np.zeros(self.hidden, np.float32) if recs[0].hidden is None
            else np.asarray(recs[0].hidden, np.float32).reshape(self.hidden),
            bootstrap=float(bootstrap), actor=last.actor)

    def imitation(self, batch_size: int) -> ImitationBatch | None:
        """An imitation batch of directed edge demonstrations (§III-D; module docstring),
        drawn uniformly over the directed edges still in the graph, or None yet."""
        g = self.mem.graph
        keys = [k for k in self.demos if k[0] in g and k[1] in g and g.edge(*k) is not None]
        if not keys or batch_size < 1:
            b = self.mem.sample_imitation_batch(self.rng, batch_size)
            return None if b is None else b.to_rollout()
        n_steps = int(round(self.step_share * batch_size)) if self.steps else 0
        n_rel = int(round(self.relabel_share * batch_size)) if self.relabeled else 0
        n_rel = min(n_rel, batch_size - n_steps)
        chosen = [keys[int(i)] for i in self.rng.choice(len(keys),
                                                         size=batch_size - n_steps - n_rel,
                                                         p=self._demo_weights(keys))]
        rows = [self.demos[k][:2] + (self._feature(k[1]),) for k in chosen]
        for buf, n in ((self.steps, n_steps), (self.relabeled, n_rel)):
            for i in self.rng.integers(len(buf), size=n):
                f0, a0, f1 = buf[int(i)]
                rows.append((f0[None], np.array([a0], np.int64), f1))
        t_max = max(len(r[1]) for r in rows)
        obs = np.zeros((batch_size, t_max, self.dim), np.float32)
        actions = np.zeros((batch_size, t_max), np.int64)
        mask = np.zeros((batch_size, t_max), bool)
        goal = np.stack([r[2] for r in rows]).astype(np.float32)
        for i, (f, a, _) in enumerate(rows):
            obs[i, :len(a)], actions[i, :len(a)], mask[i, :len(a)] = f, a, True
        return ImitationBatch(obs=obs, goal=goal, actions=actions, mask=mask)

    def _demo_weights(self, keys: list[tuple[int, int]]) -> np.ndarray:
        """Sampling probabilities of the directed demonstrations: half uniform, half in
        proportion to the edge's betweenness (how many of the graph's shortest paths use it,
        from up to ``coach.betweenness_sources`` sampled sources, recomputed when the graph has
        changed, at most every ``coach.betweenness_every`` batches). The navigator drives shortest
        paths, and the edges most of them share -- doorways between rooms -- are walked
        rarely while exploring: uniformly they were 1 demonstration in ~400 and the policy
        failed most of them (GridWorld check, docs/learning.md)."""
        g = self.mem.graph
        self._bw_calls += 1
        if self._bw is None or (self._bw[0] != (g.version, g.n)
                                and self._bw_calls >= self.betweenness_every):
            k = min(g.n, self.betweenness_sources)
            src = self.rng.choice(g.n, size=k, replace=False)
            self._bw = ((g.version, g.n), exploration.edge_betweenness(g, src))
            self._bw_calls = 0
        bw = np.array([self._bw[1].get(k, 0.0) for k in keys], np.float64)
        p = np.full(len(keys), 0.5 / len(keys))
        if bw.sum() > 0:
            p += 0.5 * bw / bw.sum()
        else:
            p *= 2.0
        return p / p.sum()

    def success_rate(self) -> float:
        return float(np.mean(self.recent_success)) if self.recent_success else 0.0
