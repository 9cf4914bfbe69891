"""Every message dgmem sends between processes, declared once (docs/protocol.md is generated
from these declarations by ``dgmem protocol``).

Each class is the record the cores use *and* the wire schema: the actor builds an :class:`Obs`,
``dgmem.common.wire`` encodes it, the memory service decodes an :class:`Obs` and the coach consumes
it; the same for goals, rollout segments, imitation batches, weights, graph changes, metrics,
and the graph queries with their replies. Field bounds and documentation live in the
annotations (``msgspec.Meta``), arrays carry an :class:`Array` spec (dtype and rank); the codec
checks all of them while it parses and ``__post_init__`` checks what msgspec cannot
(array dtypes, ranks, finite values, cross-field shapes), both when a message is built and when
it is received, so a bad record is refused at the sender as well.

Messages are MessagePack maps with ``"type"`` (the tag below) and ``"v"`` (schema version).
Arrays travel as ``{"dtype", "shape", "data"}`` with raw little-endian bytes; nothing is ever
unpickled. Query parameters and replies are untagged maps on ``query/<name>`` keys.
"""

import contextvars
import math
import types
import typing
import warnings
from typing import Annotated, Any, ClassVar

import msgspec
import numpy as np

from dgmem.common.config import (
    MAX_ENVS,  # an obs_batch's entries at most: sim.envs_per_actor's bound
)
from dgmem.common.keys import CHUNK_PATTERN

VERSION = 1
MAX_DIM = 1 << 20
MAX_PAGE = 10_000                  # nodes or edges in one reply (docs/protocol.md, pagination)
MAX_QUERY_BYTES = 1 << 20          # largest query parameters (a localize image)
FMAX = 1.7976931348623157e308      # a float bound rejects NaN and +-inf as well

_ZEROS: dict[int, np.ndarray] = {}


class Array:
    """Annotation metadata of an array field: its dtype and rank (checked on build and receipt)."""

    def __init__(self, dtype: str, rank: int) -> None:
        self.dtype = np.dtype(dtype)
        self.rank = rank

    def __repr__(self) -> str:
        return f"array {self.dtype.name}, rank {self.rank}"


def _finite(a: np.ndarray) -> bool:
    """True when float32 ``a`` holds no NaN or inf: its dot product with zeros is NaN iff some
    value is (0 * inf is NaN), else exactly 0 -- no temporary array (2.5x
    ``isfinite().all()``)."""
    n = a.size
    z = _ZEROS.get(n)
    if z is None:
        if len(_ZEROS) >= 64:
            _ZEROS.clear()
        z = _ZEROS[n] = np.zeros(n, np.float32)
    return math.isfinite((a if a.ndim == 1 else a.reshape(-1)).dot(z)) if n else True


# a NaN in the dot above is the refusal it tests for, not a fault to warn about
warnings.filterwarnings("ignore", "invalid value encountered in dot", RuntimeWarning,
                        module=__name__)


# Each field is ``Annotated[<type>, <metadata>]``: the helpers below build the metadata
# (msgspec.Meta: bounds and the description docs/protocol.md shows), so the field's type is
# the one mypy and msgspec both read.

def F(doc: str, lo: float = -FMAX, hi: float = FMAX) -> msgspec.Meta:
    """A finite float with a description (NaN and inf fail the bounds)."""
    return msgspec.Meta(ge=max(lo, -FMAX), le=min(hi, FMAX), description=doc)


MAX_EXACT_INT = 2 ** 53
"""The largest integer every JSON reader keeps exactly (JavaScript numbers are doubles)."""


def I(doc: str, lo: int | None = None, hi: int | None = None) -> msgspec.Meta:  # noqa: E743
    """A bounded int with a description."""
    meta: dict[str, Any] = {"description": doc}
    if lo is not None:
        meta["ge"] = lo
    if hi is not None:
        meta["le"] = hi
    return msgspec.Meta(**meta)


def S(doc: str, max_len: int) -> msgspec.Meta:
    return msgspec.Meta(max_length=max_len, description=doc)


def B(doc: str, max_len: int) -> msgspec.Meta:
    return msgspec.Meta(max_length=max_len, description=doc)


def Bool(doc: str) -> msgspec.Meta:
    return msgspec.Meta(description=doc)


Doc = Bool
"""A description alone (an array field's, beside its :class:`Array`)."""

_FINITE = Annotated[float, msgspec.Meta(ge=-FMAX, le=FMAX)]


def Floats(doc: str, n: int) -> msgspec.Meta:
    """Exactly ``n`` finite floats (of a ``list[_FINITE]``)."""
    return msgspec.Meta(min_length=n, max_length=n, description=doc)


def ActorId(doc: str = "actor id (one key chunk: letters, digits, '-', '_')") -> msgspec.Meta:
    return msgspec.Meta(max_length=64, pattern=CHUNK_PATTERN, description=doc)


#: set while ``dgmem.common.wire`` decodes: arrays then came off the wire, and one of another dtype
#: than declared is refused rather than converted (a sender's arrays are converted)
RECEIVING: contextvars.ContextVar[bool] = contextvars.ContextVar("receiving", default=False)


class Invalid(ValueError):
    """Raised by ``__post_init__``: ``reason`` is the short label the receiver counts."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


class _Checked(msgspec.Struct, kw_only=True):
    """Shared array checks: coerce on build, verify dtype/rank/finite values on receipt."""

    _arrays: ClassVar[tuple[tuple[str, Array], ...]] = ()

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        specs = []
        for name, hint in typing.get_type_hints(cls, include_extras=True).items():
            for m in getattr(hint, "__metadata__", ()):
                if isinstance(m, Array):
                    specs.append((name, m))
        cls._arrays = tuple(specs)

    def __post_init__(self) -> None:
        for name, spec in self._arrays:
            a = getattr(self, name)
            if a is None:
                continue
            if a.__class__ is not np.ndarray or a.dtype != spec.dtype:
                if RECEIVING.get():
                    # received: refuse, never convert
                    raise Invalid("bad_array", f"{type(self).__name__}.{name} must have dtype "
                                               f"{spec.dtype}, got {a.dtype}")
                try:
                    a = np.asarray(a, dtype=spec.dtype)
                except (TypeError, ValueError) as exc:
                    raise Invalid("bad_array", f"{type(self).__name__}.{name}: {exc}") from None
                setattr(self, name, a)
            if a.ndim != spec.rank:
                raise Invalid("bad_array", f"{type(self).__name__}.{name} must have rank "
                                           f"{spec.rank}, got shape {a.shape}")
            if spec.dtype.kind == "f" and not _finite(a):
                raise Invalid("bad_number", f"{type(self).__name__}.{name} holds NaN or inf")
        self.check()

    def check(self) -> None:
        """Cross-field checks of one message type (shapes that must agree)."""


class Message(_Checked, kw_only=True, tag_field="type"):
    """A tagged wire message; ``where`` says who sends it on which key."""

    v: int = VERSION
    where: ClassVar[str] = ""


# -- actor <-> memory -------------------------------------------------------------------------

class Obs(Message, tag="obs"):
    """One actor step: what the robot saw and what the policy decided there."""

    where: ClassVar[str] = ("actor -> memory, `dgmem/<ns>/obs/<actor>`, one per step of an actor "
                            "with one env, reliable (K > 1 envs: `obs_batch`)")

    actor: Annotated[
        str, ActorId("actor id (one key chunk: letters, digits, '-', '_'); in an `obs_batch`, "
                     "the env id `<actor>-<k>`")]
    seq: Annotated[
        int, I("step number of this actor (env), from 0, +1 per step; at most 2^53 so that JSON "
               "readers (JavaScript's doubles) keep it exact", lo=0, hi=MAX_EXACT_INT)]
    t: Annotated[float, F("time of the observation, seconds since the epoch")]
    image: Annotated[bytes, B("the camera image, JPEG (or PNG)", 8 << 20)]
    width: Annotated[int, I("image width in pixels", lo=1, hi=8192)]
    height: Annotated[int, I("image height in pixels", lo=1, hi=8192)]
    pose: Annotated[
        list[_FINITE], Floats("pose estimate [x, y, z, yaw] in m and rad, relative to the "
                              "actor's start (paper §III-A)", 4)]
    prev_action: Annotated[
        int, I("action executed just before this observation; -1 for the first", lo=-1, hi=15)]
    collided: Annotated[bool, Bool("that action was blocked and the robot did not move")]
    action: Annotated[
        int, I("action the policy chose at this observation (executed next)", lo=0, hi=15)]
    logp: Annotated[
        float, F("behaviour log-probability of `action` (no sampled action is less likely than "
                 "e^-50; the learner's ratio exp(logp' - logp) stays finite)", lo=-50.0, hi=0.0)]
    value: Annotated[float, F("behaviour value V(o, subgoal)", lo=-1e6, hi=1e6)]
    version: Annotated[int, I("policy version that chose `action`", lo=0)]
    episode: Annotated[
        int, I("goal episode the actor acted in (from the last goal message; 0 before any)",
               lo=0)]
    subgoal: Annotated[int, I("node id the policy was conditioned on; -1 none", lo=-1)]
    start: Annotated[bool, Bool("the policy's GRU state was reset before choosing `action`")]
    hidden: Annotated[
        np.ndarray | None, Array("float32", 1),
        Doc("GRU state before choosing `action` [H] (zeros when absent)")] = None
    feature: Annotated[
        np.ndarray | None, Array("float32", 1),
        Doc("frozen-encoder feature of the image [D], when the actor computed it")] = None
    true_pose: Annotated[Annotated[list[_FINITE], msgspec.Meta(min_length=4, max_length=4)]
                         | None, msgspec.Meta(
        description="simulation only: the true pose [x, y, z, yaw], kept as evaluation "
                    "metadata of a newly admitted node and never used for learning")] = None


def env_id(actor: str, k: int) -> str:
    """The DGMem identity of env ``k`` of actor process ``actor`` with several envs:
    ``<actor>-<k>`` (an actor with one env is its own env; docs/protocol.md, ``obs_batch``)."""
    return f"{actor}-{k}"


def env_ids(actor: str, envs: int) -> list[str]:
    """The env ids of actor process ``actor`` stepping ``envs`` envs: itself alone for one,
    else :func:`env_id` of each."""
    return [actor] if envs == 1 else [env_id(actor, k) for k in range(envs)]


def env_owner(env: str, actor: str) -> bool:
    """Does env id ``env`` belong to actor process ``actor`` (``<actor>-<k>``, k a decimal
    index below :data:`MAX_ENVS` without leading zeros)? The memory service refuses a batch
    holding any other id: an actor may speak only for its own envs."""
    head, sep, k = env.rpartition("-")
    return (bool(sep) and head == actor and k.isdigit() and k.isascii()
            and (k == "0" or not k.startswith("0")) and int(k) < MAX_ENVS)


class ObsBatch(Message, tag="obs_batch"):
    """One step of an actor process that steps several simulated robots (``sim.envs_per_actor``
    = K > 1): the K observations of that step in one message. Each ``obs`` keeps its env's
    own identity ``<actor>-<k>`` (its own localization track, goal episodes and rollout
    segments in DGMem, its own ``seq``), and is validated exactly as an ``obs`` message is;
    the receiver refuses the whole batch when any entry is malformed, an env id is not one of
    ``actor``'s, or an env appears twice."""

    where: ClassVar[str] = ("actor -> memory, `dgmem/<ns>/obs/<actor>` (the process's key), "
                            "one per step of an actor with K > 1 envs, reliable")

    actor: Annotated[str, ActorId("the actor process's id (its key chunk)")]
    obs: Annotated[list[Obs], msgspec.Meta(
        min_length=1, max_length=MAX_ENVS,
        description=f"the step's observations, one per env (at most {MAX_ENVS}), each an "
                    "`obs` record (with its `type` and `v`) whose `actor` is `<actor>-<k>`")]

    def check(self) -> None:
        seen = set()
        for o in self.obs:
            if o.v != VERSION:
                raise Invalid("bad_version", f"obs_batch entry of schema version {o.v!r}")
            if not env_owner(o.actor, self.actor):
                raise Invalid("bad_field", f"env id {o.actor!r} is not one of actor "
                                           f"{self.actor!r}'s (`{self.actor}-<k>`)")
            if o.actor in seen:
                raise Invalid("bad_field", f"env {o.actor!r} appears twice in one batch")
            seen.add(o.actor)


class Goal(Message, tag="goal"):
    """What the memory tells an actor: the goal episode and the subgoal to head for."""

    where: ClassVar[str] = ("memory -> actor, `dgmem/<ns>/goal/<actor>` (the actor process's key, "
                            "for each of its envs), reliable")

    actor: Annotated[
        str, ActorId("the env the goal is for: the actor's id, or `<actor>-<k>` for env k of "
                     "an actor with several")]
    episode: Annotated[int, I("goal episode number for this actor, +1 per new goal", lo=0)]
    goal: Annotated[int, I("goal node id; -1 while the graph is empty", lo=-1)]
    subgoal: Annotated[int, I("next node on the BFS path to the goal; -1 none", lo=-1)]
    feature: Annotated[
        np.ndarray, Doc("feature of the subgoal node [D] (zeros when none)"), Array("float32", 1)]


# -- memory -> learner ------------------------------------------------------------------------

class Segment(Message, tag="rollout"):
    """``T`` consecutive steps of one actor with the DGMem rewards (paper Eq. 5).

    ``starts[t]``: the GRU state is reset before step t (a new goal or subgoal). ``dones[t]``:
    the goal episode ended after step t by arriving (terminal). ``truncs[t]``: it ended without
    arriving (a time-out); returns stop there, bootstrapped. ``versions[t]``: the policy version
    that chose ``actions[t]``; ``logp``/``values`` are that behaviour policy's, recorded when
    acting. ``bootstrap``: the behaviour value of the observation after the last step.
    """

    where: ClassVar[str] = ("memory -> learner, `dgmem/<ns>/rollout`, reliable: one segment of "
                            "one actor")

    actor: Annotated[str, ActorId()]
    obs: Annotated[np.ndarray, Doc("observation features [T, D]"), Array("float32", 2)]
    goal: Annotated[np.ndarray, Doc("subgoal features [T, D]"), Array("float32", 2)]
    actions: Annotated[np.ndarray, Doc("actions [T]"), Array("int64", 1)]
    logp: Annotated[np.ndarray, Doc("behaviour log-probabilities [T]"), Array("float32", 1)]
    values: Annotated[np.ndarray, Doc("behaviour values [T]"), Array("float32", 1)]
    rewards: Annotated[
        np.ndarray, Doc("DGMem rewards r^d + r^n + r^s [T] (paper Eq. 5)"), Array("float32", 1)]
    starts: Annotated[np.ndarray, Doc("GRU reset before step t [T]"), Array("bool", 1)]
    dones: Annotated[np.ndarray, Doc("goal reached after step t [T]"), Array("bool", 1)]
    truncs: Annotated[
        np.ndarray, Doc("goal abandoned (time-out) after step t [T]"), Array("bool", 1)]
    versions: Annotated[np.ndarray, Doc("policy version per step [T]"), Array("int64", 1)]
    h0: Annotated[np.ndarray, Doc("GRU state before step 0 [H]"), Array("float32", 1)]
    bootstrap: Annotated[float, F("behaviour value after the last step")] = 0.0

    def check(self) -> None:
        T = self.obs.shape[0]
        if T == 0:
            raise Invalid("bad_shape", "rollout is empty")
        for k in ("actions", "logp", "values", "rewards", "starts", "dones", "truncs",
                  "versions"):
            if getattr(self, k).shape != (T,):
                raise Invalid("bad_shape", f"rollout.{k} must have shape ({T},)")
        if self.goal.shape != self.obs.shape:
            raise Invalid("bad_shape", "rollout.goal must match rollout.obs")

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def validate(self, feature_dim: int, hidden: int, n_actions: int) -> None:
        """Raise ValueError naming the first field that is malformed (the checks of receipt,
        again: a record built in-process may have been changed since) or does not fit this
        learner."""
        self.__post_init__()
        T = len(self)
        if self.obs.shape != (T, feature_dim):
            raise ValueError(f"segment.obs has shape {self.obs.shape}, expected "
                             f"{(T, feature_dim)}")
        if self.h0.shape != (hidden,):
            raise ValueError(f"segment.h0 has shape {self.h0.shape}, expected ({hidden},)")
        if self.actions.min() < 0 or self.actions.max() >= n_actions:
            raise ValueError(f"segment.actions outside 0..{n_actions - 1}")


class ImitationBatch(Message, tag="imitation"):
    """Edge trajectories from DGMem (paper §III-D): per row, the features seen along a stored
    best trajectory i -> j, the goal (node j's feature) and the actions taken."""

    where: ClassVar[str] = "memory -> learner, `dgmem/<ns>/imitation`, reliable (paper §III-D)"

    obs: Annotated[
        np.ndarray, Doc("features along each edge's best trajectory [B, T, D]"),
        Array("float32", 3)]
    goal: Annotated[np.ndarray, Doc("the edge's target node feature [B, D]"), Array("float32", 2)]
    actions: Annotated[np.ndarray, Doc("stored actions [B, T]"), Array("int64", 2)]
    mask: Annotated[np.ndarray, Doc("real (not padding) steps [B, T]"), Array("bool", 2)]

    def check(self) -> None:
        B, T, D = self.obs.shape
        if (self.goal.shape != (B, D) or self.actions.shape != (B, T)
                or self.mask.shape != (B, T)):
            raise Invalid("bad_shape", "imitation arrays disagree on B, T or D")


# -- learner -> actors ------------------------------------------------------------------------

class WeightsAnnounce(Message, tag="weights"):
    """A new policy version exists; actors fetch it chunk by chunk."""

    where: ClassVar[str] = ("learner -> actors, `dgmem/<ns>/weights/announce`: a new version "
                            "exists")

    version: Annotated[int, I("policy version", lo=0)]
    size: Annotated[int, I("bytes of the safetensors blob", lo=1)]
    chunks: Annotated[int, I("number of chunks", lo=1)]
    sha256: Annotated[str, S("hex digest of the blob", 64)]


class WeightsChunk(Message, tag="weights_chunk"):
    """A slice of one version's safetensors blob."""

    where: ClassVar[str] = ("learner -> actors, `dgmem/<ns>/weights/chunk` (published once) and "
                            "replies of the queryable `dgmem/<ns>/weights/fetch`")

    version: Annotated[int, I("policy version", lo=0)]
    index: Annotated[int, I("chunk index, from 0", lo=0)]
    chunks: Annotated[int, I("number of chunks", lo=1)]
    data: Annotated[bytes, B("a slice of the safetensors blob", 16 << 20)]

    def check(self) -> None:
        if self.index >= self.chunks:
            raise Invalid("bad_field", "weights_chunk.index must be < chunks")


# -- observers --------------------------------------------------------------------------------

class GraphChange(Message, tag="graph"):
    """One change of the graph, for recorders and viewers."""

    where: ClassVar[str] = ("memory -> anyone, `dgmem/<ns>/graph/changes`, reliable: one graph "
                            "change")

    event: Annotated[str, S("`node` (admitted), `edge` (created or counted) or `edge_removed`", 16)]
    t: Annotated[float, F("time, seconds since the epoch")]
    node: Annotated[int, I("the node (event `node`); -1 otherwise", lo=-1)]
    pose: Annotated[
        list[_FINITE], Floats("the node's pose estimate [x, y, z, yaw] (zeros for edges)", 4)]
    a: Annotated[int, I("edge end (events `edge`, `edge_removed`); -1 otherwise", lo=-1)]
    b: Annotated[int, I("other edge end; -1 otherwise", lo=-1)]
    count: Annotated[int, I("the edge's visit count after the change (0 otherwise)", lo=0)]
    nodes: Annotated[int, I("nodes in the graph after the change", lo=0)]
    edges: Annotated[int, I("edges in the graph after the change", lo=0)]


class HouseChange(Message, tag="house"):
    """A change of a simulated house an actor applied (``[[sim.changes]]``), for recorders
    and viewers; no learning process reads it."""

    where: ClassVar[str] = ("actor -> anyone, `dgmem/<ns>/house/<actor>`, reliable: one change "
                            "applied to one env's house")

    actor: Annotated[str, ActorId("the actor process that applied it")]
    robot: Annotated[int, I("the env (robot) index within the actor", lo=0, hi=255)]
    t: Annotated[float, F("time, seconds since the epoch")]
    env_step: Annotated[int, I("the run's env-step count as the actor knew it then", lo=0,
                               hi=MAX_EXACT_INT)]
    index: Annotated[int, I("the change's index in sim.changes", lo=0, hi=4095)]
    at_step: Annotated[int, I("the step it was declared for", lo=0, hi=MAX_EXACT_INT)]
    kind: Annotated[str, S("close_door, open_door, move_furniture, add_furniture or block", 32)]
    target: Annotated[str, S("door:N, wall:A-B, furniture:N, model:NAME or room:N", 64)]


class Metrics(Message, tag="metrics"):
    """A process's numbers, once a second."""

    where: ClassVar[str] = "any -> anyone, `dgmem/<ns>/metrics/<role>/<id>`, best effort"

    role: Annotated[str, S("actor, memory, learner or supervisor", 32)]
    id: Annotated[str, S("process id within the role", 64)]
    t: Annotated[float, F("time, seconds since the epoch")]
    values: Annotated[dict[Annotated[str, msgspec.Meta(max_length=64)], _FINITE],
                      msgspec.Meta(max_length=256, description="name -> number")]


#: every tagged message by its wire tag, in the order docs/protocol.md lists them
MESSAGES: dict[str, type[Message]] = {
    c.__struct_config__.tag: c  # type: ignore[misc]
    for c in (Obs, ObsBatch, Goal, Segment, ImitationBatch, WeightsAnnounce, WeightsChunk,
              GraphChange, HouseChange, Metrics)
}


# -- graph queries: parameters (asker -> memory) and replies (memory -> asker) -----------------

class Reply(_Checked, kw_only=True):
    """Every reply says whether the query was answered."""

    ok: bool = True


class QueryError(Reply, kw_only=True):
    """The memory service could not answer (an unknown node, bad parameters)."""

    ok: bool = False
    error: Annotated[str, S("one line saying why", 400)]


class NoParams(_Checked, kw_only=True, forbid_unknown_fields=True):
    """A query without parameters (an empty payload or an empty map)."""


class StatsReply(Reply, kw_only=True):
    nodes: Annotated[int, I("nodes in the graph", lo=0)]
    edges: Annotated[int, I("edges in the graph", lo=0)]
    edges_with_trajectory: Annotated[int, I("edges holding a stored best trajectory", lo=0)]
    actors: Annotated[int, I("actors the memory has tracked", lo=0)]
    observations: Annotated[int, I("observations ingested", lo=0)]
    admitted: Annotated[int, I("nodes admitted", lo=0)]
    semantic_rejects: Annotated[int, I("views refused by the semantic score (C^o < d_c)", lo=0)]
    pruned: Annotated[int, I("edges pruned", lo=0)]
    rejected: Annotated[dict[str, int], msgspec.Meta(
        description="observations DGMem refused, by kind (pose, pose_step, image, feature, "
                    "action)")]
    visual_index: Annotated[
        str, S("`exact` or `hnsw` (usearch, above memory.ann_threshold nodes)", 16)]
    dropped: Annotated[dict[str, int], msgspec.Meta(
        description="messages the memory service dropped, by reason (the wire's, e.g. "
                    "`malformed`, `bad_field`, and its own: `bad_pose`, `bad_shape`, "
                    "`bad_image`, `image_too_large`, `size_mismatch`, and `queue_full`: "
                    "dropped by a full receive queue)")] = {}
    store: Annotated[dict[str, int], msgspec.Meta(
        description="the graph database's writer: `commits`, `commit_failures` (a full disk, "
                    "an I/O error: the batch is kept and retried), `pending_nodes`, "
                    "`pending_edges`, `pending_visits` (empty for a memory-only graph)")] = {}
    query_errors: Annotated[dict[str, int], msgspec.Meta(
        description="queries answered with an error, by reason (the wire's for bad "
                    "parameters, `busy` for a search over its time budget, the memory's "
                    "own, e.g. `UnknownNode`)")] = {}
    evicted: Annotated[dict[str, int], msgspec.Meta(
        description="actors whose state the memory dropped, by reason (`gone`: its "
                    "liveliness token went; `lru`: more than memory.max_actors)")] = {}


class NodeInfo(msgspec.Struct, kw_only=True):
    id: Annotated[int, I("node id", lo=0)]
    pose: Annotated[list[_FINITE], Floats("pose estimate [x, y, z, yaw]", 4)]
    visits: Annotated[int, I("localizations at this node", lo=0)]


class PageQuery(_Checked, kw_only=True, forbid_unknown_fields=True):
    """One page of a long list (nodes by id, edges in the graph's order)."""

    offset: Annotated[int, I("first item of the page (0: from the start)", lo=0)] = 0
    limit: Annotated[int, I("items in the page at most", lo=1, hi=MAX_PAGE)] = MAX_PAGE


def _Next(what: str) -> msgspec.Meta:
    return msgspec.Meta(description=f"`offset` of the next page, or null after the last {what}")


class NodesReply(Reply, kw_only=True):
    nodes: Annotated[list[NodeInfo], msgspec.Meta(
        max_length=MAX_PAGE, description="the page's nodes by id: `id`, `pose`, `visits`")]
    total: Annotated[int, I("nodes in the graph", lo=0)] = 0
    next: Annotated[int | None, _Next("node")] = None


class EdgeInfo(msgspec.Struct, kw_only=True):
    a: Annotated[int, I("one end", lo=0)]
    b: Annotated[int, I("other end", lo=0)]
    count: Annotated[int, I("traversals counted", lo=0)]
    trajectory: Annotated[int, I("length of the stored best trajectory in actions (0: none)", lo=0)]


class EdgesReply(Reply, kw_only=True):
    edges: Annotated[list[EdgeInfo], msgspec.Meta(
        max_length=MAX_PAGE, description="the page's edges: `a`, `b`, `count`, `trajectory`")]
    total: Annotated[int, I("edges in the graph", lo=0)] = 0
    next: Annotated[int | None, _Next("edge")] = None


class NodeQuery(_Checked, kw_only=True, forbid_unknown_fields=True):
    id: Annotated[int, I("node id", lo=0)]


class NodeReply(Reply, kw_only=True):
    id: Annotated[int, I("node id", lo=0)]
    pose: Annotated[list[_FINITE], Floats("pose estimate [x, y, z, yaw]", 4)]
    visits: Annotated[int, I("localizations at this node", lo=0)]
    jpeg: Annotated[bytes, B("the node's view, JPEG (empty when the store has none)", 8 << 20)]


class PathQuery(_Checked, kw_only=True, forbid_unknown_fields=True):
    a: Annotated[int, I("start node", lo=0)]
    b: Annotated[int, I("goal node", lo=0)]
    radius: Annotated[
        float, F("shortcut radius in m (0: plain BFS over edges)", lo=0.0, hi=100.0)] = 0.0
    min_cos: Annotated[float, F("shortcut view agreement (cosine)", lo=-1.0, hi=1.0)] = 1.0
    hops: Annotated[int, I("shortcuts join nodes at most this many edges apart", lo=1, hi=64)] = 2


class PathReply(Reply, kw_only=True):
    path: Annotated[list[int] | None, msgspec.Meta(
        description="node ids from a to b, or null when b cannot be reached")]


class LocalizeQuery(_Checked, kw_only=True, forbid_unknown_fields=True):
    image: Annotated[bytes, B("a camera image, JPEG or PNG (its header's pixels at most "
                              "memory.max_image_pixels)", MAX_QUERY_BYTES - 64)]


class LocalizeReply(Reply, kw_only=True):
    node: Annotated[int | None, msgspec.Meta(description="best-matching node, or null")]
    cos: Annotated[float | None, msgspec.Meta(description="its cosine similarity, or null")]


#: every graph query: name -> (parameters, reply, what it answers); keys `dgmem/<ns>/query/<name>`
QUERIES: dict[str, tuple[type[_Checked], type[Reply], str]] = {
    "stats": (NoParams, StatsReply, "graph and ingest counters"),
    "nodes": (PageQuery, NodesReply, "the nodes with their pose estimates and visits, a page "
                                     "at a time"),
    "edges": (PageQuery, EdgesReply, "the edges with their counts and trajectory lengths, a "
                                     "page at a time"),
    "node": (NodeQuery, NodeReply, "one node, with its stored view"),
    "path": (PathQuery, PathReply, "the navigator's plan from a to b (shortcuts optional)"),
    "localize": (LocalizeQuery, LocalizeReply, "the node an image matches"),
}


# -- introspection: docs/protocol.md, the recorder's JSON schemas --------------------------------

class FieldInfo(msgspec.Struct, frozen=True):
    """One field as the docs and the recorder describe it. ``kind``: int, float, bool, str,
    bytes, floats (a list of numbers), map (name -> number), list (of records) or array."""

    name: str
    kind: str
    doc: str
    optional: bool
    dtype: str = ""
    rank: int = 0


def _kind(t: Any) -> str:
    if t in (int, float, bool, str, bytes):
        return t.__name__
    origin = typing.get_origin(t)
    args = [a for a in typing.get_args(t) if a is not type(None)]
    if origin is Annotated:
        return _kind(args[0])
    if origin in (typing.Union, types.UnionType):
        return _kind(args[0])
    if origin is list:
        inner = _kind(args[0]) if args else ""
        return "floats" if inner == "float" else "list"
    if origin is dict:
        return "map"
    return "record"


def describe(cls: type) -> list[FieldInfo]:
    """The documented fields of a message, query or reply (the envelope ``v``/``ok`` left out)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in msgspec.structs.fields(cls):
        if f.name in ("v", "ok"):
            continue
        h = hints[f.name]
        meta = getattr(h, "__metadata__", ())
        doc = next((m.description for m in meta if isinstance(m, msgspec.Meta)
                    and m.description), "")
        arr = next((m for m in meta if isinstance(m, Array)), None)
        optional = f.default is not msgspec.NODEFAULT or "None" in repr(h)
        if arr is not None:
            out.append(FieldInfo(f.name, "array", doc, optional, arr.dtype.name, arr.rank))
        else:
            out.append(FieldInfo(f.name, _kind(h), doc, optional))
    return out
