"""One typed configuration for the whole stack, read from TOML.

Values have one home: ``dgmem/common/default.toml`` (the paper's defaults), shipped beside this
module
because every layer reads it. The dataclasses below hold each field's type and a one-line doc;
they carry no default values, so a field can never disagree with the file. Loading starts from
the default file, overlays profiles (a command's own defaults, e.g. the GridWorld check's), then
a user file, then ``--set section.key=value`` overrides, so what the user writes always wins. It
collects *every* error (types, ranges, unknown keys) before raising (Sample Factory's
``verify_cfg`` habit). Keys that moved between releases are still read, with one warning line
each (``RENAMED``), so old config files and old run directories keep loading.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import re
import tomllib
import types
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union, get_type_hints

from dgmem.common.errors import ConfigError
from dgmem.common.house_changes import OPTIONAL_PARAMS, check_change

MAX_ENVS = 64
"""Largest ``sim.envs_per_actor`` (``dgmem.common.messages.MAX_ENVS``: an obs_batch's entries)."""

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent / "default.toml"

# Keys that moved: old dotted key -> its new home. A file using an old key loads as if it used
# the new one, with one warning line; giving both in one file is an error.
RENAMED: dict[str, str] = {
    "memory.beta": "learner.beta",      # β weighs the learner's imitation loss, not the graph
}

log = logging.getLogger(__name__)


def doc(text: str) -> Any:
    """A required field with a one-line docstring kept as metadata (shown by ``dgmem config``)."""
    return field(metadata={"doc": text})


@dataclass(frozen=True)
class SimChange:
    """One ``[[sim.changes]]`` table: a change of the simulated house at a step of the run
    (dgmem/common/house_changes.py lists the kinds; docs/simulator.md, "Changing the house").
    The kind-specific fields are optional: each kind needs its own and allows no others."""

    at_step: int = doc("the run's global env-step count (all actors together, the learner's "
                       "and memory's count) at which the change applies")
    kind: str = doc("close_door, open_door, move_furniture, add_furniture or block")
    target: str = doc("what changes: door:N, wall:A-B, furniture:N, model:NAME or room:N "
                      "(`dgmem scene targets PRESET` lists a house's)")
    x: float | None = doc("move_furniture, add_furniture, block: world x of the centre, metres")
    y: float | None = doc("move_furniture, add_furniture, block: world y of the centre, metres")
    yaw_deg: float | None = doc("move_furniture, add_furniture: heading in degrees")
    width: float | None = doc("open_door of a wall: the new doorway's width, metres")
    offset: float | None = doc("open_door of a wall: its centre's distance from the shared "
                               "wall's midpoint along the wall, metres (signed)")
    size: list[float] | None = doc("block: the box's [sx, sy, sz] in metres")


@dataclass(frozen=True)
class SimConfig:
    """The simulated house and robot (paper §III-A); docs/simulator.md."""

    preset: str = doc("house preset name, see `dgmem scene list`")
    seed: int = doc("layout seed; -1 uses the preset's own seed")
    scene_file: str = doc("path to a user URDF/OBJ scene; empty uses the preset")
    renderer: str = doc("'tiny' (CPU TinyRenderer) or 'egl' (hardware, falls back to tiny)")
    width: int = doc("camera image width in pixels")
    height: int = doc("camera image height in pixels")
    hfov_deg: float = doc("camera horizontal field of view in degrees")
    camera_height: float = doc("camera height above the floor in metres")
    move_step: float = doc("MoveAhead distance in metres (paper §III-A: 0.25)")
    turn_deg: float = doc("TurnLeft/TurnRight angle in degrees (paper §III-A: 30)")
    robot_radius: float = doc("robot collision radius in metres")
    robot_height: float = doc("robot collision height in metres")
    odom_noise_tau: float = doc("odometry noise scale tau; 0 is exact (paper ablates 0.1-0.3)")
    odom_model: str = doc("how tau enters the pose estimate: 'drift' (motion-proportional, "
                          "accumulating) or 'reading' (Gaussian error per reading, m and rad)")
    occupancy_res: float = doc("ground-truth occupancy grid cell size in metres")
    coverage_cell: float = doc("coverage metric cell size in metres")
    envs_per_actor: int = doc("simulated robots K one actor process steps (GridWorld: grids), "
                              "each its own env `<actor id>-<k>` in DGMem, encoded and acted "
                              "on in one batched call and sent as one obs_batch message; a "
                              "real robot actor is always 1. Default 4: the most trained env "
                              "steps/s of 2 actors on 2 cores (`dgmem bench stack`, README)")
    trap_area_m2: float = doc("a change is refused when it would leave the robot less "
                              "navigable floor than this to reach, square metres (a trap; "
                              "cutting the house in two is allowed): below every preset "
                              "room's (the smallest, in the cottage, 4.7)")
    changes: list[SimChange] = doc("[[sim.changes]]: the house's changes during the run, each "
                                   "applied once at its step; [] (the paper's static house)")


@dataclass(frozen=True)
class GridWorldConfig:
    """The didactic FourRooms GridWorld (paper §IV, Didactic Example)."""

    size: int = doc("grid side; size*size states (16 gives the paper's 256)")
    spawn: list[int] = doc("fixed spawn cell [row, col]")
    cell_size: float = doc("metres per cell in the pose estimate, so memory.d_e keeps its meaning")
    encoder: str = doc("visual encoder for the 7x7 GridWorld views (see memory.encoder)")
    episode_steps: int = doc("the didactic example's limited episode time, in steps")
    budget: int = doc("environment steps of the GridWorld check, the same for DGMem and RND")


@dataclass(frozen=True)
class MemoryConfig:
    """The Dynamic Graph Memory (paper §III-B to §III-D); see docs/memory.md."""

    encoder: str = doc("visual encoder: an offline name (see docs/memory.md) or 'resnet18'")
    encoder_weights: str = doc("resnet18 only: local torchvision state-dict file (.pth)")
    scorer: str = doc("semantic scorer: 'structure' (offline) or 'detector' (YOLO ONNX model)")
    detector_model: str = doc("scorer='detector': path to a YOLO-v5 style ONNX model")
    detector_input: int = doc("detector input side in pixels")
    detector_conf: float = doc("detections below this confidence are ignored")
    detector_nms_iou: float = doc("detector non-maximum-suppression IoU threshold")
    d_c: float = doc("semantic threshold: admit only views with C^o >= d_c (paper §III-B)")
    d_s: float = doc("visual threshold on C^s = -cos similarity (paper §III-B: -0.85)")
    d_e: float = doc("pose threshold on C^e, metres (paper §III-B, Eq. 1: 1.0)")
    sim_alpha: float = doc("weight of C^s in the combined distance C^e + a*C^s (paper §III-B)")
    d_locate: float = doc("localize to the best node only when C^e + a*C^s < d_locate")
    alpha: float = doc("topological distance reward coefficient (paper §III-D, Eq. 3)")
    c: float = doc("reward for each node passed the first time in a goal episode (Eq. 4)")
    r_success: float = doc("reward on arriving at the goal (r^s; not given by the paper)")
    gamma: float = doc("goal-sampling temperature: p_i ~ exp(-gamma c_i) (paper Eq. 2)")
    max_traj_len: int = doc("longest edge trajectory kept, in actions")
    prune_every: int = doc("observations between edge-pruning passes; 0 disables pruning")
    prune_ratio: float = doc("prune an edge whose count < ratio * its neighbourhood's max")
    edge_fail_limit: int = doc("failed traversals of an edge, with none walked since, that "
                               "remove it, even from the spanning forest (a door that closed); "
                               "0: never (frozen trust, the paper's static house)")
    edge_attempt_steps: int = doc("steps a robot localized at an edge's source and aimed at its "
                                  "destination may take before the attempt counts as failed")
    edge_bump_cone_deg: float = doc("a bump counts against the edge aimed at when the robot "
                                    "faced within this angle of its destination's pose")
    edge_bump_any: bool = doc("a bump also counts against every edge of the robot's node "
                              "whose destination it faced, not only the planned one")
    jpeg_quality: int = doc("JPEG quality of stored node images")
    commit_interval_s: float = doc("longest wait of a graph change before its commit, seconds")
    ann_threshold: int = doc("node count above which visual search uses an HNSW index")
    world_bound_m: float = doc("poses with |x|, |y| or |z| above this many metres are dropped "
                               "(counted), never admitted")
    max_pose_step_m: float = doc("an actor's pose moving more than this per step (metres) is an "
                                 "odometry jump: that observation is dropped (counted)")
    max_seq_gap: int = doc("a jump in an actor's seq beyond this many steps is a restart or "
                           "a forgery, not lost observations: not added to obs_gaps")
    max_image_pixels: int = doc("images whose header claims more pixels are dropped (counted) "
                                "before decoding")
    max_actors: int = doc("actors the memory service keeps state for (track, goal episode, goal "
                          "publisher; an actor with sim.envs_per_actor = K counts K); beyond, "
                          "the least recently seen is evicted (counted)")
    query_budget_s: float = doc("seconds of graph-query work one memory service step may spend "
                                "before it ingests again (the rest wait for the next step)")
    query_timeout_s: float = doc("a path search running longer than this many seconds is cut "
                                 "off with a 'busy, retry' error reply")

    @property
    def beta(self) -> float:
        """β moved to ``[learner]``; code still reading ``cfg.memory.beta`` gets the learner's
        value from the :class:`Config` that holds this section (with a DeprecationWarning)."""
        warnings.warn("cfg.memory.beta is deprecated: read cfg.learner.beta",
                      DeprecationWarning, stacklevel=2)
        try:
            return self.__dict__["_learner_beta"]
        except KeyError:
            raise AttributeError("memory.beta moved to learner.beta: read cfg.learner.beta") \
                from None


@dataclass(frozen=True)
class LearnerConfig:
    """The policy and its training (paper §III-D, Implementation Details); docs/learning.md."""

    device: str = doc("torch device for the learner: 'cpu' or 'cuda'")
    fc_sizes: list[int] = doc("fusion MLP widths after concatenating o and g features "
                              "(paper: 512, 256)")
    gru_size: int = doc("GRU units (paper: 256)")
    clip: float = doc("PPO clip ratio (paper: 0.1)")
    nsteps: int = doc("environment steps per actor per PPO update (paper: 256)")
    minibatches: int = doc("minibatches per PPO epoch (paper: 1)")
    epochs: int = doc("PPO epochs per update (paper: 4)")
    lr: float = doc("Adam learning rate at the start (paper: 1e-4)")
    lr_final: float = doc("learning rate reached by linear decay at the end (paper: 1e-5)")
    discount: float = doc("discount factor (paper: 0.99)")
    gae_lambda: float = doc("GAE lambda (not in the paper; the usual 0.95)")
    entropy_coef: float = doc("entropy bonus coefficient (not in the paper)")
    value_coef: float = doc("value loss coefficient (not in the paper)")
    max_grad_norm: float = doc("gradient-norm clip (not in the paper)")
    max_policy_lag: int = doc("drop rollout steps acted by a policy more than this many "
                              "versions old, per env of an actor: the bound is this x "
                              "sim.envs_per_actor (dgmem.common.config.policy_lag_bound)")
    il_every: int = doc("run one imitation phase after every this many PPO updates (PPG-style)")
    il_epochs: int = doc("passes over the imitation batches in one phase")
    il_batch_size: int = doc("edge trajectories per imitation batch")
    il_weighting: str = doc("how the imitation loss weighs its steps: 'step' (every step alike) "
                            "or 'row' (every demonstration alike, a hindsight step as much "
                            "as a whole edge walk)")
    il_max_pending: int = doc("imitation batches held for the next phase at most (received "
                              "between phases; the oldest beyond this are dropped)")
    explore_eps: float = doc("training actors draw this share of actions uniformly (the "
                             "log-probability recorded is the mixture's): exploration that "
                             "outlasts a policy made confident by imitation; 0: off")
    input_norm: bool = doc("standardise each o and g feature vector inside the policy (no "
                           "learned weights): unit-norm features then reach the first layer "
                           "at unit scale")
    beta: float = doc("imitation KL-regulariser weight (paper §III-D, Eq. 8)")
    total_steps: int = doc("environment steps over which lr decays to lr_final; 0: the run's "
                           "own length (train.steps; an open-ended run keeps lr constant)")
    segment_wait_s: float = doc("the learner updates with fewer segments than actors after "
                                "waiting this long, seconds (a vanished actor never stalls it)")


@dataclass(frozen=True)
class TrainConfig:
    """The training run: actors, budget, goal episodes, checkpoints (docs/learning.md)."""

    actors: int = doc("number of actors (robots) feeding the one graph")
    steps: int = doc("total environment steps of the run, all actors together")
    goal_timeout: int = doc("steps an actor may spend on one goal before a new one is sampled")
    imitation_batches: int = doc("imitation batches per imitation phase")
    checkpoint_every: int = doc("learner updates between checkpoints")
    seed: int = doc("seed of goal sampling, actors and network initialisation")


@dataclass(frozen=True)
class CoachConfig:
    """What the coach keeps for imitation beyond DGMem's edges (dgmem/services/memory/coach.py)."""

    step_demos: int = doc("hindsight one-step demonstrations kept (a ring buffer; 0: none)")
    hindsight_k: int = doc("a hindsight demonstration aims at the view up to this many moves on")
    step_share: float = doc("share of each imitation batch drawn from the hindsight demonstrations")
    betweenness_sources: int = doc("sampled BFS sources of the edge betweenness that weights "
                                   "the edge demonstrations")
    betweenness_every: int = doc("imitation batches between betweenness recomputations, at least")
    loop_erase: bool = doc("erase loops from each directed demonstration before keeping it: a "
                           "step whose view was seen earlier in the walk (a blocked move, a "
                           "left-right reversal, a wander back) cuts the walk back to it")
    subgoal_timeout: int = doc("a training subgoal is kept until the actor localizes there, its "
                               "goal changes, or this many steps pass; 0: the next node of "
                               "the path, recomputed every step")
    demo_rank: str = doc("which walk a directed edge keeps: 'distance' (the one ending closest "
                         "to the node, then the shortest) or 'length' (the shortest, then the "
                         "closest)")
    demo_labels: str = doc("a demonstration step's label: 'taken' (the action taken there, the "
                           "paper's) or 'odometry' (the action a pose controller takes from "
                           "the step's own noisy pose toward the pose where the demonstration "
                           "ended; the robot's turn and move from [sim])")


@dataclass(frozen=True)
class EvalConfig:
    """The navigator (paper §III-E) and the ImageNav episodes (paper §IV)."""

    top_k: int = doc("nodes shortlisted by visual similarity when localizing")
    sim_margin: float = doc("shortlist only nodes within this cosine of the best match")
    reach_cos: float = doc("a subgoal counts as reached at this cosine to its image")
    stop_cos: float = doc("stop at the goal node when the view matches the goal at this cosine")
    subgoal_budget: int = doc("steps allowed per subgoal before the navigator re-plans (lost)")
    shortcut_radius: float = doc("plans may skip the nodes between two nodes this close in pose, "
                                 "metres (0: BFS over the edges only)")
    shortcut_cos: float = doc("... when the two nodes' views agree at least at this cosine")
    shortcut_hops: int = doc("... and a walk of at most this many edges joins them")
    max_steps: int = doc("episode step limit (paper: 500)")
    success_distance: float = doc("success: geodesic distance to the goal below this, metres")
    distance_bins: list[float] = doc("geodesic start-goal ranges in metres, cycled by episode")
    episodes: int = doc("default number of evaluation episodes")
    local_hops: int = doc("localization keeps to nodes within this many edges of the last one ...")
    local_margin: float = doc("... when one there is within this cosine of the best match")
    stop_hops: int = doc("the goal view stops the robot within this many edges of the goal node")
    loop_visits: int = doc("localized more often than this at one node toward one subgoal in "
                           "an episode: a loop (sample actions, plan over the edges)")
    curve_episodes: int = doc("episodes per point of dgmem train --eval-every's curve")
    curve_seed: int = doc("... drawn from this seed when the house has no shipped episode set")
    odometry: bool = doc("track the robot in the graph's frame from its odometry and its "
                         "visual matches (dgmem/navigation/tracking.py); false: images only")
    controller: str = doc("who walks each leg of the plan: policy (the learned local policy) "
                          "or pose (steer to the subgoal node's pose; needs odometry)")
    track_cos: float = doc("a view counts as a match for the frame fit at this cosine to its "
                           "best node")
    track_inlier_m: float = doc("matches agree on the frame within this distance, metres ...")
    track_inlier_deg: float = doc("... and this heading, degrees")
    track_min_inliers: int = doc("matches that must agree before the frame counts as known")
    track_radius: float = doc("tracked, the robot localizes among nodes this close to its "
                              "tracked position, metres")
    reach_m: float = doc("controller pose: a subgoal is reached this close to its node's pose")
    stop_m: float = doc("tracked, the goal view stops the robot only this close to the goal "
                        "node's pose, metres")
    goal_cos: float = doc("tracked, standing at the goal's pose the view must match the goal "
                          "image at this cosine, else the next most similar view is tried")
    approach_steps: int = doc("tracked, after the goal view is seen, moves ahead while it grows "
                              "more alike, at most this many (0: stop at once)")
    look_around: bool = doc("tracked, the robot first turns a full circle (matches for the "
                            "frame fit; turning adds no path length)")
    goal_tries: int = doc("tracked, a goal node whose surroundings never show the goal view "
                          "is given up for the next most similar node this many times")
    max_bumps: int = doc("controller pose: collisions on one subgoal before it re-plans over "
                         "the edges alone")


@dataclass(frozen=True)
class RewardConfig:
    """The simulator's dense ImageNav reward (dgmem/services/actor/sim/reward.py): ground truth,
    for the Gymnasium environments and the label-using baselines only; DGMem's own
    label-free reward is memory.alpha, memory.c and memory.r_success."""

    progress: float = doc("reward per metre the geodesic distance to the goal shrinks "
                          "(negative when it grows)")
    success: float = doc("bonus on arrival within eval.success_distance of the goal")
    slack: float = doc("penalty every step (it asks for short paths)")
    new_cell: float = doc("Explore: reward per newly visited coverage cell "
                          "(sim.coverage_cell metres)")


@dataclass(frozen=True)
class ExperimentConfig:
    """The paper's experiments (dgmem/research/experiments/, ``dgmem experiment``): budgets of every
    cell and the baselines' own training values; docs/experiments.md."""

    presets: list[str] = doc("houses of a table when --presets is not given")
    seeds: list[int] = doc("training seeds of a table when --seeds is not given")
    explore_steps: int = doc("environment steps of one exploration cell (all actors)")
    navigate_steps: int = doc("environment steps of DGMem's training and of the RL and DAgger "
                              "baselines in one navigation cell (all actors)")
    lifelong_after_steps: int = doc("lifelong: env steps of training in the changed house")
    lifelong_every: int = doc("lifelong: env steps between evaluations after the change")
    lifelong_episodes: int = doc("lifelong: episodes drawn per row (the still-joined ones scored)")
    lifelong_episode_seed: int = doc("lifelong: the episode seed of every row's pairs")
    lifelong_fail_limit: int = doc("lifelong: memory.edge_fail_limit of the 'trust' method")
    coverage_every: int = doc("environment steps between two samples of the coverage curve")
    eval_episodes: int = doc("episodes of the house's episode-set file each navigation cell "
                             "is scored on (its first so many)")
    noise_taus: list[float] = doc("pose-noise scales tau of the noise ablation")
    noise_models: list[str] = doc("sim.odom_model values of the noise ablation")
    curiosity_lr: float = doc("RND / DP: learning rate of the curiosity model")
    curiosity_epochs: int = doc("RND / DP: passes over each rollout when fitting the model")
    bc_demos: int = doc("bc: expert demonstrations per house (paper: 500)")
    bc_lr: float = doc("bc / dagger: Adam learning rate of behaviour cloning")
    bc_batch: int = doc("bc / dagger: trajectories per gradient step")
    bc_max_epochs: int = doc("bc: at most this many passes over the demonstrations")
    bc_patience: int = doc("bc: stop after this many epochs without a better held-out loss")
    bc_holdout: float = doc("bc: share of demonstrations held out to decide convergence")
    dagger_iterations: int = doc("dagger: data-collection rounds sharing navigate_steps")
    dagger_decay: float = doc("dagger: beta_i = dagger_decay ** i, the chance the expert acts "
                              "in round i (round 0: the expert alone)")
    dagger_epochs: int = doc("dagger: passes over the aggregated data after each round")
    ppo_lr: float = doc(
        "ppo_dense / ppo_sparse / ppo_point, and the PPO of the curiosity baselines rnd / dp: "
        "Adam learning rate, held constant; 0 = the learner's (learner.lr decaying to "
        "learner.lr_final, the paper's). A value other than the default makes other cells, "
        "named __lr<value> (__lr0: the learner's)")
    train_distance_bins: list[float] = doc(
        "geodesic ranges (metres, as eval.distance_bins) of the baselines' training start-goal "
        "pairs; [] = eval.distance_bins. Other ranges make other cells, named __pairs<bins> "
        "(the dense-PPO sanity check trains on [1, 2])")


@dataclass(frozen=True)
class TlsConfig:
    """``[transport.tls]``: Zenoh over TLS with mutual authentication (dgmem/common/security.py,
    docs/deploy.md "Secure multi-host"); ``dgmem certs`` writes these files."""

    ca: str = doc("PEM certificate of the CA that signed every peer's certificate; '' = no "
                  "TLS (plain TCP, for loopback only)")
    cert: str = doc("this process's PEM certificate, whose common name is its identity (a "
                    "role or actor id); '{id}' in the path becomes that identity")
    key: str = doc("this process's PEM private key ('{id}' as in cert)")
    verify_name: bool = doc("clients check that the router's certificate names the host they "
                            "connect to (Zenoh verify_name_on_connect)")


@dataclass(frozen=True)
class AuthConfig:
    """``[transport.auth]``: Zenoh user/password authentication, on its own or beside TLS."""

    user: str = doc("user name this process logs in with ('{id}': its identity); '' = none")
    password_file: str = doc("file holding that user's password (kept out of the config and "
                             "run directory; '{id}' as in user)")
    dictionary_file: str = doc("router: file of user:password lines it accepts; '' = no "
                               "user/password check")


@dataclass(frozen=True)
class AclConfig:
    """``[transport.acl]``: the router's access control, each role only its job
    (dgmem/common/security.py)."""

    enabled: bool = doc("router: deny everything but each identity's rules (needs TLS or "
                        "auth to know who is who)")
    actors: list[str] = doc("router: actor ids allowed to act, each only as itself "
                            "(obs/<id>, metrics, goal/<id>, weights)")
    robots: list[str] = doc("router: identities of robot drivers and ROS bridges (robot "
                            "topics only)")
    robot_keys: list[str] = doc("router: key expressions the robots' topics live under, e.g. "
                                "'tb4/**' (actors and robot drivers may use them)")


@dataclass(frozen=True)
class TransportConfig:
    """Zenoh sessions of every process; docs/protocol.md and docs/deploy.md."""

    namespace: str = doc("key expressions live under dgmem/<namespace>/...")
    router: str = doc("endpoint the embedded router listens on (127.0.0.1 only by default)")
    connect: str = doc("join an existing router at this endpoint instead of starting one")
    multicast_scouting: bool = doc("Zenoh multicast scouting; off so nothing leaves the machine")
    max_message_bytes: int = doc("largest accepted message; bigger ones are dropped and counted")
    chunk_bytes: int = doc("weights travel in chunks of at most this size")
    weights_dtype: str = doc("dtype of broadcast weights: float16 (half the bytes; the actor "
                             "casts back to float32) or float32 (bit-exact)")
    weights_window: int = doc("an actor drops (and counts) a weights version announced more "
                              "than this many versions ahead of the one it runs")
    queue_size: int = doc("bounded receive queue per subscriber; the service loop drains it")
    queue_bytes: int = doc("the same queue's bound in payload bytes; messages beyond either "
                           "bound are dropped and counted (queue_full)")
    jpeg_quality: int = doc("JPEG quality of the camera image in each obs message (1-100)")
    tls: TlsConfig = doc("[transport.tls]: TLS with mutual authentication")
    auth: AuthConfig = doc("[transport.auth]: user/password authentication")
    acl: AclConfig = doc("[transport.acl]: the router's access control")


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


@dataclass(frozen=True)
class LiveConfig:
    """The live Foxglove view (``dgmem up --live``, ``dgmem view``; dgmem/tools/live/): what it
    serves and how much it may cost. A slow viewer is dropped from, never waited for."""

    host: str = doc("address the Foxglove WebSocket listens on: loopback only (it has no "
                    "authentication; use an SSH tunnel from another machine)")
    port: int = doc("its TCP port (Foxglove's usual 8765); 0 picks a free one")
    camera_hz: float = doc("camera frames, poses and transforms sent per actor per second at "
                           "most (the rest are skipped, counted); 0 sends every one")
    scene_hz: float = doc("graph scene updates (the entities changed since the last one) per "
                          "second at most")
    snapshot_s: float = doc("the graph refreshed from the memory service (its nodes and edges "
                            "queries) every this many seconds, and re-sent whole at most as "
                            "often (and whenever a viewer subscribes)")
    backlog: int = doc("messages queued per connected viewer; when full the oldest is dropped "
                       "(foxglove-sdk's outbox)")
    map: bool = doc("serve the house's top-down map (simulation ground truth, [sim] preset)")


@dataclass(frozen=True)
class RobotConfig:
    """The Zenoh robot adapter, its safety layer and the reference driver; docs/robots.md."""

    mode: str = doc("default robot wire: 'native' (MessagePack), 'ros2dds' or 'rmw_zenoh'")
    command: str = doc("default native command mode: 'discrete' or 'velocity' (ROS 2: velocity)")
    image_width: int = doc("width images are resized to; 0 uses [sim] width (one policy input)")
    image_height: int = doc("height images are resized to; 0 uses [sim] height")
    max_image_side: int = doc("images wider or taller than this are rejected")
    watchdog_s: float = doc("zero motion when camera or odometry is silent this long, seconds")
    startup_timeout_s: float = doc("longest wait for a robot's first image and odometry, seconds")
    max_cmd_rate_hz: float = doc("most motion commands per second (stops are never held back)")
    cmd_rate_hz: float = doc("ROS 2: a twist is re-sent at this rate while its command lasts")
    move_step: float = doc("discrete: distance MoveAhead is expected to travel, m (paper §III-A)")
    turn_deg: float = doc("discrete: angle a turn is expected to rotate, degrees (paper §III-A)")
    min_move_fraction: float = doc("a move advancing less than this fraction of it is blocked")
    min_turn_fraction: float = doc("a turn rotating less than this fraction of it is blocked")
    confirm_timeout_s: float = doc("no odometry motion this soon after a command: blocked")
    settle_s: float = doc("motion is over when odometry has not changed for this long, seconds")
    motion_eps_m: float = doc("odometry changes below this many metres count as standing still")
    motion_eps_rad: float = doc("odometry changes below this many radians count as standing still")
    move_ahead_twist: list[float] = doc("velocity mode: MoveAhead as [m/s, rad/s, duration s]")
    turn_left_twist: list[float] = doc("velocity mode: TurnLeft as [m/s, rad/s, duration s]")
    turn_right_twist: list[float] = doc("velocity mode: TurnRight as [m/s, rad/s, duration s]")
    max_speed: float = doc("physical bound, m/s: faster odometry is a jump; commands are clamped")
    max_turn_rate: float = doc("physical bound, rad/s: faster odometry is a jump; commands clamped")
    odom_slack_m: float = doc("odometry jump bound is max_speed * dt + this, metres")
    odom_slack_rad: float = doc("odometry jump bound is max_turn_rate * dt + this, radians")
    odom_reset_after: int = doc("this many consistent jumped odometry messages are a reset")
    max_cmd_duration_s: float = doc("longest motion one command may ask for; longer is clamped")
    clock_skew_bound_s: float = doc("clock offsets beyond this are flagged; stamp outliers dropped")
    seq_restart_gap: int = doc("a seq this far below the last is a restarted sender, not late")
    stamp_restart_gap_s: float = doc("ROS 2: a stamp this far behind the last is a restart")
    ros2_camera_topic: str = doc("ROS 2 camera topic (TurtleBot 4: /oakd/rgb/preview/image_raw)")
    ros2_camera_type: str = doc("ROS 2 camera message: 'CompressedImage' or 'Image' (sensor_msgs)")
    ros2_odom_topic: str = doc("ROS 2 odometry topic, nav_msgs/msg/Odometry")
    ros2_cmd_topic: str = doc("ROS 2 velocity command topic")
    ros2_cmd_type: str = doc("ROS 2 command message: 'Twist' or 'TwistStamped' (geometry_msgs)")
    ros2_domain_id: int = doc("rmw_zenoh: the ROS_DOMAIN_ID, first chunk of every key")
    rmw_zenoh_type_hash: str = doc("rmw_zenoh: 'rihs01' (Iron and later) or 'none' (Humble)")
    driver_rate_hz: float = doc("reference driver: physics and odometry rate")
    driver_camera_hz: float = doc("reference driver: camera rate")
    driver_action_s: float = doc("reference driver: time one discrete action takes, seconds")
    driver_cmd_timeout_s: float = doc("reference driver, ROS 2: a twist older than this stops it")
    driver_jpeg_quality: int = doc("reference driver: JPEG quality of published images")


@dataclass(frozen=True)
class Config:
    """The whole stack's configuration; one section per concern."""

    sim: SimConfig
    gridworld: GridWorldConfig
    memory: MemoryConfig
    learner: LearnerConfig
    coach: CoachConfig
    train: TrainConfig
    eval: EvalConfig
    reward: RewardConfig
    experiment: ExperimentConfig
    transport: TransportConfig
    robot: RobotConfig
    stack: StackConfig
    live: LiveConfig

    def __post_init__(self) -> None:
        # the section still answers cfg.memory.beta for callers not yet reading learner.beta
        object.__setattr__(self.memory, "_learner_beta", self.learner.beta)

    def to_dict(self) -> dict[str, Any]:
        """Plain data, as TOML holds it: a list item's unset optional field is left out
        (TOML has no null), so the dict saves and loads back to the same config."""
        return _drop_none(dataclasses.asdict(self))


def _drop_none(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _drop_none(x) for k, x in v.items() if x is not None}
    if isinstance(v, list):
        return [_drop_none(x) for x in v]
    return v


SECTIONS: dict[str, type] = {f.name: f.type for f in dataclasses.fields(Config)}  # type: ignore[misc]


def _section_types() -> dict[str, type]:
    hints = get_type_hints(Config)
    return {name: hints[name] for name in SECTIONS}


def _check_value(section: str, key: str, value: Any, typ: Any) -> tuple[Any, str | None]:
    """Coerce/validate one value against its declared type; return (value, error)."""
    where = f"{section}.{key}"
    origin = getattr(typ, "__origin__", None)
    inner_type = _optional_of(typ)
    if inner_type is not None:                   # ``X | None``: only list items omit it
        return (None, None) if value is None else _check_value(section, key, value, inner_type)
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, f"{where} must be a number, got {value!r}"
        return float(value), None
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            return value, f"{where} must be an integer, got {value!r}"
        return value, None
    if typ is bool:
        if not isinstance(value, bool):
            return value, f"{where} must be true or false, got {value!r}"
        return value, None
    if typ is str:
        if not isinstance(value, str):
            return value, f"{where} must be a string, got {value!r}"
        return value, None
    if origin is list:
        if not isinstance(value, list):
            return value, f"{where} must be a list, got {value!r}"
        (inner,) = typ.__args__
        out = []
        for v in value:
            cv, err = _check_value(section, key, v, inner)
            if err:
                return value, err
            out.append(cv)
        return out, None
    return value, None


def _optional_of(typ: Any) -> Any:
    """``X`` when ``typ`` is ``X | None``, else None."""
    if isinstance(typ, types.UnionType) or getattr(typ, "__origin__", None) is Union:
        args = [a for a in typ.__args__ if a is not type(None)]
        if len(args) == 1 and len(typ.__args__) == 2:
            return args[0]
    return None


def _table_list_of(typ: Any) -> Any:
    """The dataclass ``X`` when ``typ`` is ``list[X]`` (a TOML list of tables, ``[[a.b]]``),
    else None."""
    if getattr(typ, "__origin__", None) is list:
        (inner,) = typ.__args__
        if dataclasses.is_dataclass(inner):
            return inner
    return None


def _build_items(cls: type, raw: Any, where: str, errors: list[str]) -> list[Any] | None:
    """A list of tables (``[[sim.changes]]``), every item checked as strictly as a section:
    unknown keys, missing fields (a field typed ``X | None`` may be left out: None), types.
    Errors name the item, ``sim.changes[2].at_step``; None when any item is bad."""
    if not isinstance(raw, list):
        errors.append(f"{where} must be a list of tables ([[{where}]]), got {raw!r}")
        return None
    hints = get_type_hints(cls)
    out: list[Any] = []
    ok = True
    for k, item in enumerate(raw):
        at = f"{where}[{k}]"
        if not isinstance(item, dict):
            errors.append(f"{at} must be a table, got {item!r}")
            ok = False
            continue
        unknown = sorted(set(item) - set(hints))
        if unknown:
            errors.append(f"{at}: unknown key {', '.join(unknown)} (known: "
                          f"{', '.join(f.name for f in dataclasses.fields(cls))})")
            ok = False
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name not in item:
                if _optional_of(hints[f.name]) is None:
                    errors.append(f"{at} lacks {f.name}")
                    ok = False
                values[f.name] = None
                continue
            value, err = _check_value(at, f.name, item[f.name], hints[f.name])
            if err:
                errors.append(err)
                ok = False
            values[f.name] = value
        if ok:
            out.append(cls(**values))
    return out if ok else None


def _merge(base: dict[str, Any], over: dict[str, Any], source: str, errors: list[str]) -> None:
    """Overlay ``over`` (one file, profile or ``--set``) on ``base``; a renamed key lands on its
    new home with one warning line, and giving it under both names is an error."""
    moved: dict[str, Any] = {}
    for section, values in over.items():
        if not isinstance(values, dict):
            errors.append(f"{source}: [{section}] must be a table")
            continue
        unknown_section = False
        for key, value in values.items():
            dotted = f"{section}.{key}"
            if dotted in RENAMED:
                moved[dotted] = value
            elif section not in base:
                unknown_section = True
            elif key not in base[section]:
                errors.append(f"{source}: unknown key {dotted}")
            elif isinstance(base[section][key], dict):       # a sub-table: [transport.tls]
                _merge_table(base[section][key], value, dotted, source, errors)
            else:
                base[section][key] = value
        if unknown_section:
            errors.append(f"{source}: unknown section [{section}]")
    for old, value in moved.items():
        new = RENAMED[old]
        sec, key = new.split(".", 1)
        given = over.get(sec)
        if isinstance(given, dict) and key in given:
            errors.append(f"{source}: {old} and {new} both given; {old} is the old name of "
                          f"{new}, keep only {new}")
            continue
        log.warning("%s: config key %s is deprecated, read as %s (rename it)", source, old, new)
        base[sec][key] = value


def _merge_table(base: dict[str, Any], over: Any, where: str, source: str,
                 errors: list[str]) -> None:
    """Overlay a sub-table (``[transport.tls]``) key by key, so a file giving one of its keys
    keeps the others."""
    if not isinstance(over, dict):
        errors.append(f"{source}: {where} must be a table ([{where}]), got {over!r}")
        return
    for key, value in over.items():
        if key not in base:
            errors.append(f"{source}: unknown key {where}.{key}")
        elif isinstance(base[key], dict):
            _merge_table(base[key], value, f"{where}.{key}", source, errors)
        else:
            base[key] = value


def _nested(key: str, value: Any) -> dict[str, Any]:
    """``tls.ca``, v -> {'tls': {'ca': v}}: a ``--set`` of a sub-table's key."""
    head, _, rest = key.partition(".")
    return {head: _nested(rest, value) if rest else value}


def _sub_table(typ: Any) -> bool:
    return dataclasses.is_dataclass(typ)


def _build(cls: type, raw: Any, where: str, errors: list[str]) -> Any:
    """One section (or sub-table) of ``cls`` from ``raw``, every field type-checked; None
    (errors appended) when a field is missing or of the wrong type."""
    if not isinstance(raw, dict):
        errors.append(f"{where} must be a table, got {raw!r}")
        return None
    hints = get_type_hints(cls)
    values: dict[str, Any] = {}
    typed = True
    for f in dataclasses.fields(cls):
        if f.name not in raw:
            errors.append(f"config lacks {where}.{f.name}")
            typed = False
            continue
        if _sub_table(hints[f.name]):
            value = _build(hints[f.name], raw[f.name], f"{where}.{f.name}", errors)
            err = None if value is not None else "(reported)"
        elif _table_list_of(hints[f.name]) is not None:
            value = _build_items(_table_list_of(hints[f.name]), raw[f.name],
                                 f"{where}.{f.name}", errors)
            err = None if value is not None else "(reported)"
        else:
            value, err = _check_value(where, f.name, raw[f.name], hints[f.name])
            if err:
                errors.append(err)
        if err:
            typed = False
        values[f.name] = value
    return cls(**values) if typed else None


def _unknown_keys(cls: type, table: dict[str, Any], where: str) -> list[str]:
    """Keys of the default file that no field declares (recursively)."""
    hints = get_type_hints(cls)
    out = []
    for key, value in table.items():
        if key not in hints:
            out.append(f"default config has unknown key {where}.{key}")
        elif _sub_table(hints[key]) and isinstance(value, dict):
            out += _unknown_keys(hints[key], value, f"{where}.{key}")
    return out


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse ``section.key=value``; the value is read as TOML, else kept as a plain string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(f"--set expects section.key=value, got {text!r}")
    lhs, rhs = text.split("=", 1)
    section, key = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()
    return section, key, value


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None


def save_config(cfg: Config, path: str | Path) -> None:
    """Write the resolved config as TOML (saved with every run; loads back with load_config)."""
    import tomli_w
    Path(path).write_text(tomli_w.dumps(cfg.to_dict()))


def load_config(path: str | Path | None = None, overrides: Sequence[str] = (),
                profiles: Sequence[str | Path] = ()) -> Config:
    """The default config, then each of ``profiles`` (a command's own defaults), then ``path``
    (the user's file), then ``overrides`` (``--set``); every error found, in one ConfigError.

    Profiles lie under the user's values: a key the user gives wins even when it equals the
    default."""
    raw = _read_toml(DEFAULT_CONFIG_PATH)
    errors: list[str] = []
    types = _section_types()
    for name in types:
        if name not in raw:
            errors.append(f"default config lacks section [{name}]")
            raw[name] = {}
    for name, table in raw.items():
        if name in types:
            errors += _unknown_keys(types[name], table, name)
        else:
            errors += [f"default config has unknown key {name}.{key}" for key in table]
    for profile in profiles:
        _merge(raw, _read_toml(Path(profile)), str(profile), errors)
    if path is not None:
        _merge(raw, _read_toml(Path(path)), str(path), errors)
    for text in overrides:
        section, key, value = parse_override(text)
        _merge(raw, {section: _nested(key, value)}, f"--set {text}", errors)
    sections: dict[str, Any] = {}
    for name, cls in types.items():
        built = _build(cls, raw[name], name, errors)
        if built is not None:  # a section of the right types gets its range checks anyway
            sections[name] = built
            errors += VALIDATORS[name](built)
    if errors:
        raise ConfigError("; ".join(errors))
    return Config(**sections)


def load_changes(path: str | Path) -> list[SimChange]:
    """The ``[[sim.changes]]`` tables of a changes file (``--changes FILE``: the same tables a
    config file would hold, and nothing else), every item checked as :func:`load_config`
    checks them; one ConfigError with every problem otherwise."""
    raw = _read_toml(Path(path))
    errors: list[str] = []
    others = [f"{sec}.{key}" if isinstance(tab, dict) else sec
              for sec, tab in raw.items()
              for key in (tab if isinstance(tab, dict) else [""]) if f"{sec}.{key}" !=
              "sim.changes"]
    if others:
        errors.append(f"{path}: a changes file holds only [[sim.changes]] tables, got "
                      f"{', '.join(others)}")
    items = raw.get("sim", {}).get("changes", []) if isinstance(raw.get("sim"), dict) else []
    built = _build_items(SimChange, items, "sim.changes", errors)
    for k, ch in enumerate(built or []):
        errors += _validate_change(f"sim.changes[{k}]", ch)
    if errors:
        raise ConfigError("; ".join(f"{path}: {e}" if not e.startswith(str(path)) else e
                                    for e in errors))
    return list(built or [])


@functools.lru_cache(maxsize=1)
def default_config() -> Config:
    """The default file's config, loaded once (for code built without a config in hand)."""
    return load_config()


def resolve_total_steps(cfg: Config, run_steps: int | None = None) -> int:
    """The environment steps over which the learning rate decays from ``learner.lr`` to
    ``learner.lr_final`` (paper, Implementation Details: 1e-4 -> 1e-5, linearly).

    ``learner.total_steps`` > 0 is taken as given. 0 means the run's own length: ``run_steps``
    when the caller knows it (``dgmem train --steps N``, ``dgmem up --steps N``), else
    ``train.steps``. A run of unknown length (both 0: a stack that runs until stopped) returns 0,
    and 0 means no schedule: the learning rate stays at ``learner.lr``."""
    if cfg.learner.total_steps > 0:
        return cfg.learner.total_steps
    steps = cfg.train.steps if run_steps is None else int(run_steps)
    return max(0, steps)


def learner_config(cfg: Config, run_steps: int | None = None) -> LearnerConfig:
    """``cfg.learner`` with ``total_steps`` resolved for a run of ``run_steps`` (see
    :func:`resolve_total_steps`): what the Learner is built from."""
    return dataclasses.replace(cfg.learner, total_steps=resolve_total_steps(cfg, run_steps),
                               max_policy_lag=policy_lag_bound(cfg))


def policy_lag_bound(cfg: Config) -> int:
    """The versions a rollout step may lag the learner before it is dropped:
    ``learner.max_policy_lag`` x ``sim.envs_per_actor``. The K envs of an actor step in
    lockstep and finish their segments in the same step, which the learner turns into K
    updates back to back (an update takes ``train.actors`` segments, whatever K is), so a
    step of the same age in actor steps is K times as many versions old; the bound keeps the
    age it allows in actor steps, not in versions (at K = 8 a bound of 4 versions
    dropped 0.48 of the steps)."""
    return int(cfg.learner.max_policy_lag) * max(1, int(cfg.sim.envs_per_actor))


# -- range checks ----------------------------------------------------------------------------
class _Checks:
    """Collects the range errors of one section, each naming its dotted key and value."""

    def __init__(self, section: str, obj: Any) -> None:
        self.section, self.obj = section, obj
        self.errs: list[str] = []

    def fail(self, text: str) -> None:
        self.errs.append(text)

    def _each(self, names: tuple[str, ...], ok: Callable[[Any], bool], what: str) -> None:
        for name in names:
            v = getattr(self.obj, name)
            if not ok(v):
                self.errs.append(f"{self.section}.{name} must be {what}, got {v!r}")

    def positive(self, *names: str) -> None:
        self._each(names, lambda v: v > 0, "> 0")

    def at_least(self, low: float, *names: str) -> None:
        self._each(names, lambda v: v >= low, f">= {low}")

    def within(self, lo: float, hi: float, *names: str) -> None:
        self._each(names, lambda v: lo <= v <= hi, f"in [{lo}, {hi}]")

    def one_of(self, name: str, allowed: tuple[str, ...]) -> None:
        self._each((name,), lambda v: v in allowed,
                   "one of " + ", ".join(repr(a) for a in allowed))

    def nonempty(self, *names: str) -> None:
        self._each(names, lambda v: bool(str(v).strip()), "a non-empty string")


def _validate_sim(s: SimConfig) -> list[str]:
    """[sim]: the camera and the robot (paper §III-A)."""
    c = _Checks("sim", s)
    c.within(8, 2048, "width", "height")
    c.within(10.0, 170.0, "hfov_deg")
    c.one_of("renderer", ("tiny", "egl"))
    c.one_of("odom_model", ("drift", "reading"))
    c.nonempty("preset")
    c.at_least(-1, "seed")
    c.positive("move_step", "turn_deg", "robot_radius", "robot_height", "camera_height",
               "occupancy_res", "coverage_cell", "trap_area_m2")
    c.at_least(0.0, "odom_noise_tau")
    c.within(1, MAX_ENVS, "envs_per_actor")
    if s.turn_deg >= 360:
        c.fail(f"sim.turn_deg must be < 360, got {s.turn_deg}")
    for k, ch in enumerate(s.changes):
        c.errs += _validate_change(f"sim.changes[{k}]", ch)
    if s.changes and s.scene_file:
        c.fail("sim.changes need a preset house (their targets are its doors, walls, rooms "
               f"and furniture), not sim.scene_file = {s.scene_file!r}")
    return c.errs


def _validate_change(where: str, ch: SimChange) -> list[str]:
    """One ``[[sim.changes]]`` item: its kind, target form and parameters
    (dgmem/common/house_changes.py), and their ranges. Whether the target exists is the
    built house's to say (dgmem/services/actor/sim/changes.py)."""
    given = {name: getattr(ch, name) for name in OPTIONAL_PARAMS
             if getattr(ch, name) is not None}
    errs = check_change(where, ch.kind, ch.target, given)
    if ch.at_step < 0:
        errs.append(f"{where}.at_step must be >= 0, got {ch.at_step}")
    for name in ("x", "y", "yaw_deg", "offset"):
        v = given.get(name)
        if isinstance(v, float) and not math.isfinite(v):
            errs.append(f"{where}.{name} must be finite, got {v}")
    if ch.width is not None and not 0.0 < ch.width < 1e3:
        errs.append(f"{where}.width must be > 0 metres, got {ch.width}")
    if ch.size is not None and (len(ch.size) != 3 or
                                not all(0.0 < v < 1e3 for v in ch.size)):
        errs.append(f"{where}.size must be [sx, sy, sz], each > 0 metres, got {ch.size}")
    return errs


def _validate_gridworld(g: GridWorldConfig) -> list[str]:
    """[gridworld]: the FourRooms grid (paper §IV, Didactic Example)."""
    c = _Checks("gridworld", g)
    if g.size < 4 or g.size % 2:
        c.fail(f"gridworld.size must be an even number >= 4, got {g.size}")
    if len(g.spawn) != 2 or not all(0 <= v < g.size for v in g.spawn):
        c.fail(f"gridworld.spawn must be [row, col] inside the grid, got {g.spawn}")
    c.positive("cell_size")
    c.nonempty("encoder")
    c.at_least(1, "episode_steps", "budget")
    return c.errs


def _validate_memory(m: MemoryConfig) -> list[str]:
    """[memory]: the graph (paper §III-B to §III-D)."""
    errs = []
    if m.scorer not in ("structure", "detector"):
        errs.append(f"memory.scorer must be 'structure' or 'detector', got {m.scorer!r}")
    if m.scorer == "detector" and not m.detector_model:
        errs.append("memory.scorer = 'detector' needs memory.detector_model = PATH (an ONNX file)")
    if not 32 <= m.detector_input <= 2048:
        errs.append(f"memory.detector_input must be in [32, 2048], got {m.detector_input}")
    for name in ("detector_conf", "detector_nms_iou"):
        if not 0.0 <= getattr(m, name) <= 1.0:
            errs.append(f"memory.{name} must be in [0, 1], got {getattr(m, name)}")
    if not -1.0 <= m.d_s <= 1.0:
        errs.append(f"memory.d_s must be in [-1, 1] (it bounds -cos), got {m.d_s}")
    for name in ("d_e", "commit_interval_s"):
        if getattr(m, name) <= 0:
            errs.append(f"memory.{name} must be > 0, got {getattr(m, name)}")
    if m.commit_interval_s > 1.0:
        errs.append(f"memory.commit_interval_s must be <= 1 s (durability bound), "
                    f"got {m.commit_interval_s}")
    for name in ("d_c", "sim_alpha", "alpha", "c", "r_success", "gamma", "prune_ratio"):
        if getattr(m, name) < 0:
            errs.append(f"memory.{name} must be >= 0, got {getattr(m, name)}")
    if m.prune_ratio >= 1.0:
        errs.append(f"memory.prune_ratio must be < 1, got {m.prune_ratio}")
    if m.d_locate <= -m.sim_alpha:
        errs.append(f"memory.d_locate must be > -sim_alpha ({-m.sim_alpha}) or nothing ever "
                    f"localizes, got {m.d_locate}")
    if m.max_traj_len < 1:
        errs.append(f"memory.max_traj_len must be >= 1, got {m.max_traj_len}")
    if m.edge_attempt_steps < 1:
        errs.append(f"memory.edge_attempt_steps must be >= 1, got {m.edge_attempt_steps}")
    if not 0 < m.edge_bump_cone_deg <= 180:
        errs.append(f"memory.edge_bump_cone_deg must be in (0, 180], got {m.edge_bump_cone_deg}")
    for name in ("prune_every", "ann_threshold", "edge_fail_limit"):
        if getattr(m, name) < 0:
            errs.append(f"memory.{name} must be >= 0, got {getattr(m, name)}")
    if not 1 <= m.jpeg_quality <= 100:
        errs.append(f"memory.jpeg_quality must be in [1, 100], got {m.jpeg_quality}")
    if m.max_seq_gap < 1:
        errs.append(f"memory.max_seq_gap must be >= 1, got {m.max_seq_gap}")
    for name in ("world_bound_m", "max_pose_step_m"):
        if not 0 < getattr(m, name) <= 1e9:
            errs.append(f"memory.{name} must be in (0, 1e9] metres, got {getattr(m, name)}")
    if not 1 <= m.max_image_pixels <= 1 << 28:
        errs.append(f"memory.max_image_pixels must be in [1, 2^28], got {m.max_image_pixels}")
    if not 1 <= m.max_actors <= 1_000_000:
        errs.append(f"memory.max_actors must be in [1, 1e6], got {m.max_actors}")
    for name in ("query_budget_s", "query_timeout_s"):
        if not 0 < getattr(m, name) <= 3600:
            errs.append(f"memory.{name} must be in (0, 3600] seconds, got {getattr(m, name)}")
    return errs


def _validate_robot(r: RobotConfig) -> list[str]:
    """[robot]: the robot adapter, its safety layer and the reference driver; docs/robots.md."""
    errs = []
    choices = {"mode": ("native", "ros2dds", "rmw_zenoh"), "command": ("discrete", "velocity"),
               "ros2_camera_type": ("CompressedImage", "Image"),
               "ros2_cmd_type": ("Twist", "TwistStamped"),
               "rmw_zenoh_type_hash": ("rihs01", "none")}
    for name, allowed in choices.items():
        v = getattr(r, name)
        if v not in allowed:
            errs.append(f"robot.{name} must be one of {', '.join(allowed)}, got {v!r}")
    for name in ("image_width", "image_height"):
        v = getattr(r, name)
        if v != 0 and not 8 <= v <= 2048:
            errs.append(f"robot.{name} must be 0 (use [sim]) or in [8, 2048], got {v}")
    if r.max_image_side < 8:
        errs.append(f"robot.max_image_side must be >= 8, got {r.max_image_side}")
    for name in ("watchdog_s", "startup_timeout_s", "max_cmd_rate_hz", "cmd_rate_hz", "move_step",
                 "turn_deg", "confirm_timeout_s", "settle_s", "motion_eps_m", "motion_eps_rad",
                 "max_speed", "max_turn_rate", "max_cmd_duration_s", "clock_skew_bound_s",
                 "stamp_restart_gap_s", "driver_rate_hz", "driver_camera_hz", "driver_action_s",
                 "driver_cmd_timeout_s"):
        if not getattr(r, name) > 0:
            errs.append(f"robot.{name} must be > 0, got {getattr(r, name)}")
    for name in ("min_move_fraction", "min_turn_fraction"):
        if not 0.0 < getattr(r, name) <= 1.0:
            errs.append(f"robot.{name} must be in (0, 1], got {getattr(r, name)}")
    for name in ("odom_slack_m", "odom_slack_rad"):
        if getattr(r, name) < 0:
            errs.append(f"robot.{name} must be >= 0, got {getattr(r, name)}")
    if r.cmd_rate_hz > r.max_cmd_rate_hz:
        errs.append(f"robot.cmd_rate_hz ({r.cmd_rate_hz}) must not exceed robot.max_cmd_rate_hz "
                    f"({r.max_cmd_rate_hz})")
    # a ROS 2 base stops on a quiet cmd_vel (the reference driver after driver_cmd_timeout_s):
    # twists must come faster than that, or a long command stutters
    if r.cmd_rate_hz > 0 and 1.0 / r.cmd_rate_hz >= r.driver_cmd_timeout_s:
        errs.append(f"robot.cmd_rate_hz ({r.cmd_rate_hz}) must re-send a twist within "
                    f"robot.driver_cmd_timeout_s ({r.driver_cmd_timeout_s})")
    # the watchdog must outlast the settle wait, or it would trip on every action
    if r.watchdog_s <= r.settle_s:
        errs.append(f"robot.watchdog_s ({r.watchdog_s}) must exceed robot.settle_s ({r.settle_s})")
    for name in ("move_ahead_twist", "turn_left_twist", "turn_right_twist"):
        v = getattr(r, name)
        if len(v) != 3 or v[2] <= 0 or v[2] > r.max_cmd_duration_s:
            errs.append(f"robot.{name} must be [linear, angular, duration] with 0 < duration <= "
                        f"robot.max_cmd_duration_s, got {v}")
        elif abs(v[0]) > r.max_speed or abs(v[1]) > r.max_turn_rate:
            errs.append(f"robot.{name} exceeds robot.max_speed / robot.max_turn_rate, got {v}")
    if len(r.move_ahead_twist) == 3 and r.move_ahead_twist[0] <= 0:
        errs.append(f"robot.move_ahead_twist must drive forward (linear > 0), "
                    f"got {r.move_ahead_twist}")
    if len(r.turn_left_twist) == 3 and r.turn_left_twist[1] <= 0:
        errs.append(f"robot.turn_left_twist must turn counter-clockwise (angular > 0), "
                    f"got {r.turn_left_twist}")
    if len(r.turn_right_twist) == 3 and r.turn_right_twist[1] >= 0:
        errs.append(f"robot.turn_right_twist must turn clockwise (angular < 0), "
                    f"got {r.turn_right_twist}")
    for name in ("odom_reset_after", "seq_restart_gap"):
        if getattr(r, name) < 1:
            errs.append(f"robot.{name} must be >= 1, got {getattr(r, name)}")
    if r.ros2_domain_id < 0:
        errs.append(f"robot.ros2_domain_id must be >= 0, got {r.ros2_domain_id}")
    for name in ("ros2_camera_topic", "ros2_odom_topic", "ros2_cmd_topic"):
        v = getattr(r, name)
        if not v.strip("/") or any(c in v for c in "*$?#"):
            errs.append(f"robot.{name} must be a ROS topic name like /odom, got {v!r}")
    if not 1 <= r.driver_jpeg_quality <= 100:
        errs.append(f"robot.driver_jpeg_quality must be in [1, 100], got {r.driver_jpeg_quality}")
    return errs


def _validate_learner(lc: LearnerConfig) -> list[str]:
    """[learner]: the policy and PPO + imitation (paper §III-D, Implementation Details)."""
    c = _Checks("learner", lc)
    if not re.fullmatch(r"cpu|cuda(:\d+)?", lc.device):
        c.fail(f"learner.device must be 'cpu', 'cuda' or 'cuda:N', got {lc.device!r}")
    if not lc.fc_sizes or any(v < 1 for v in lc.fc_sizes):
        c.fail(f"learner.fc_sizes must be a non-empty list of widths >= 1, got {lc.fc_sizes}")
    c.at_least(1, "gru_size", "nsteps", "minibatches", "epochs", "il_every", "il_batch_size")
    c.at_least(0, "il_epochs", "max_policy_lag", "total_steps")
    if not 0.0 < lc.clip < 1.0:
        c.fail(f"learner.clip must be in (0, 1), got {lc.clip}")
    c.positive("lr", "lr_final", "max_grad_norm", "segment_wait_s")
    if lc.lr_final > lc.lr:
        c.fail(f"learner.lr_final ({lc.lr_final}) must not exceed learner.lr ({lc.lr}): the "
               f"schedule decays")
    if not 0.0 < lc.discount <= 1.0:
        c.fail(f"learner.discount must be in (0, 1], got {lc.discount}")
    c.within(0.0, 1.0, "gae_lambda")
    c.at_least(0.0, "entropy_coef", "value_coef", "beta")
    c.at_least(1, "il_max_pending")
    c.within(0.0, 1.0, "explore_eps")
    if lc.il_weighting not in ("step", "row"):
        c.fail(f"learner.il_weighting must be 'step' or 'row', got {lc.il_weighting!r}")
    return c.errs


def _validate_coach(co: CoachConfig) -> list[str]:
    """[coach]: the hindsight and weighted edge demonstrations."""
    c = _Checks("coach", co)
    c.at_least(0, "step_demos")
    c.at_least(1, "hindsight_k", "betweenness_sources", "betweenness_every")
    c.within(0.0, 1.0, "step_share")
    c.at_least(0, "subgoal_timeout")
    if co.demo_rank not in ("distance", "length"):
        c.fail(f"coach.demo_rank must be 'distance' or 'length', got {co.demo_rank!r}")
    if co.demo_labels not in ("taken", "odometry"):
        c.fail(f"coach.demo_labels must be 'taken' or 'odometry', got {co.demo_labels!r}")
    return c.errs


def _validate_train(t: TrainConfig) -> list[str]:
    """[train]: the run (0 steps: a stack that runs until stopped)."""
    c = _Checks("train", t)
    c.at_least(1, "actors", "goal_timeout", "checkpoint_every")
    c.at_least(0, "steps", "imitation_batches", "seed")
    return c.errs


def _validate_eval(e: EvalConfig) -> list[str]:
    """[eval]: the navigator (paper §III-E) and the ImageNav episodes (paper §IV)."""
    c = _Checks("eval", e)
    c.at_least(1, "top_k", "subgoal_budget", "max_steps", "episodes", "loop_visits",
               "track_min_inliers", "goal_tries", "max_bumps", "curve_episodes")
    c.at_least(0, "curve_seed")
    c.within(-1.0, 1.0, "track_cos", "goal_cos")
    c.positive("track_inlier_m", "track_inlier_deg", "track_radius", "reach_m", "stop_m")
    if e.controller not in ("policy", "pose"):
        c.fail(f"eval.controller must be one of policy, pose, got {e.controller!r}")
    if e.controller == "pose" and not e.odometry:
        c.fail("eval.controller = pose needs eval.odometry = true (it steers by the tracked pose)")
    c.at_least(0, "shortcut_hops", "local_hops", "stop_hops", "approach_steps")
    c.within(0.0, 2.0, "sim_margin", "local_margin")
    c.within(-1.0, 1.0, "reach_cos", "stop_cos", "shortcut_cos")
    c.at_least(0.0, "shortcut_radius")
    c.positive("success_distance")
    b = e.distance_bins
    if len(b) < 2 or b[0] < 0 or any(hi <= lo for lo, hi in zip(b, b[1:])):
        c.fail(f"eval.distance_bins must be >= 2 increasing distances >= 0 (metres), got {b}")
    return c.errs


def _validate_reward(r: RewardConfig) -> list[str]:
    """[reward]: the dense ImageNav reward's coefficients (a sparse reward: progress 0,
    slack 0)."""
    c = _Checks("reward", r)
    c.within(0.0, 1000.0, "progress", "success", "slack", "new_cell")
    return c.errs


# a Zenoh endpoint: protocol/address, e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream/x
_ENDPOINT = re.compile(r"[a-z][a-z0-9-]*/\S+")
_KEY_CHUNK = re.compile(r"[A-Za-z0-9_-]{1,64}")     # dgmem.common.keys.check_name's rule
_KEY_EXPR = re.compile(r"[^/*$?#\s]+(/([^/*$?#\s]+|\*|\*\*))*")    # chunks, * and **


def _validate_transport(tr: TransportConfig) -> list[str]:
    """[transport]: the Zenoh sessions."""
    c = _Checks("transport", tr)
    if not _KEY_CHUNK.fullmatch(tr.namespace):
        c.fail(f"transport.namespace must be 1-64 letters, digits, '-' or '_', "
               f"got {tr.namespace!r}")
    if not _ENDPOINT.fullmatch(tr.router):
        c.fail(f"transport.router must be a Zenoh endpoint like tcp/127.0.0.1:7447, "
               f"got {tr.router!r}")
    if tr.connect and not _ENDPOINT.fullmatch(tr.connect):
        c.fail(f"transport.connect must be empty or a Zenoh endpoint like tcp/10.0.0.2:7447, "
               f"got {tr.connect!r}")
    c.at_least(1024, "max_message_bytes")
    c.at_least(1, "chunk_bytes", "queue_size", "weights_window")
    if tr.queue_bytes < tr.max_message_bytes:
        c.fail(f"transport.queue_bytes ({tr.queue_bytes}) must be at least "
               f"transport.max_message_bytes ({tr.max_message_bytes}) or the largest message "
               f"never fits a queue")
    if tr.chunk_bytes >= tr.max_message_bytes:
        c.fail(f"transport.chunk_bytes ({tr.chunk_bytes}) must be below "
               f"transport.max_message_bytes ({tr.max_message_bytes}) or weight chunks are "
               f"dropped")
    c.one_of("weights_dtype", ("float16", "float32"))
    if not 1 <= tr.jpeg_quality <= 100:
        c.fail(f"transport.jpeg_quality must be in 1..100, got {tr.jpeg_quality}")
    t, a, acl = tr.tls, tr.auth, tr.acl
    if bool(t.ca) != bool(t.cert) or bool(t.ca) != bool(t.key):
        c.fail("transport.tls.ca, cert and key must be set together (mutual TLS) or all be "
               f"empty, got ca={t.ca!r} cert={t.cert!r} key={t.key!r}")
    if bool(a.user) != bool(a.password_file):
        c.fail("transport.auth.user and transport.auth.password_file must be set together, "
               f"got user={a.user!r} password_file={a.password_file!r}")
    if acl.enabled and not (t.ca or a.dictionary_file):
        c.fail("transport.acl.enabled needs identities: transport.tls (certificate names) or "
               "transport.auth.dictionary_file (user names)")
    for name in ("actors", "robots"):
        bad = [v for v in getattr(acl, name) if not _KEY_CHUNK.fullmatch(v)]
        if bad:
            c.fail(f"transport.acl.{name} must be ids of 1-64 letters, digits, '-' or '_', "
                   f"got {bad}")
    bad = [v for v in acl.robot_keys if not _KEY_EXPR.fullmatch(v) or v.startswith("dgmem/")]
    if bad:
        c.fail(f"transport.acl.robot_keys must be key expressions outside dgmem/ like "
               f"'tb4/**', got {bad}")
    return c.errs


def _validate_stack(s: StackConfig) -> list[str]:
    """[stack]: dgmem up's supervisor."""
    c = _Checks("stack", s)
    c.at_least(0.0, "heartbeat_deadline_s")
    if 0 < s.heartbeat_deadline_s < 2.0:
        c.fail(f"stack.heartbeat_deadline_s must be 0 (off) or >= 2 s (children beat about "
               f"every 0.5 s), got {s.heartbeat_deadline_s}")
    c.positive("max_actor_step_rate")
    c.at_least(1, "max_metrics_senders")
    c.positive("stop_deadline_s")
    c.at_least(0.0, "stop_kill_grace_s")
    return c.errs


def _validate_experiment(x: ExperimentConfig) -> list[str]:
    """[experiment]: budgets and baseline values (dgmem/research/experiments/)."""
    c = _Checks("experiment", x)
    c.at_least(1, "explore_steps", "navigate_steps", "coverage_every", "eval_episodes",
               "curiosity_epochs", "bc_demos", "bc_batch", "bc_max_epochs", "bc_patience",
               "dagger_iterations", "dagger_epochs", "lifelong_every", "lifelong_episodes")
    c.at_least(0, "lifelong_after_steps", "lifelong_fail_limit", "lifelong_episode_seed")
    c.positive("curiosity_lr", "bc_lr")
    c.at_least(0.0, "ppo_lr")
    c.within(0.0, 0.9, "bc_holdout")
    c.within(0.0, 1.0, "dagger_decay")
    if not x.presets or not x.seeds:
        c.fail("experiment.presets and experiment.seeds must not be empty")
    if any(s < 0 for s in x.seeds):
        c.fail("experiment.seeds must be >= 0")
    if any(t < 0 for t in x.noise_taus):
        c.fail("experiment.noise_taus must be >= 0")
    for m in x.noise_models:
        if m not in ("drift", "reading"):
            c.fail(f"experiment.noise_models: unknown model {m!r} (known: drift, reading)")
    b = x.train_distance_bins
    if b and (len(b) < 2 or b[0] < 0 or any(hi <= lo for lo, hi in zip(b, b[1:]))):
        c.fail(f"experiment.train_distance_bins must be [] or >= 2 increasing distances >= 0 "
               f"(metres), got {b}")
    return c.errs


def _validate_live(s: LiveConfig) -> list[str]:
    """[live]: the Foxglove view."""
    c = _Checks("live", s)
    if not 0 <= s.port <= 65535:
        c.fail(f"live.port must be in 0..65535, got {s.port}")
    if s.host not in ("127.0.0.1", "localhost", "::1") and not s.host.startswith("127."):
        c.fail(f"live.host must be a loopback address (the view has no authentication or "
               f"TLS; reach it from elsewhere through an SSH tunnel), got {s.host!r}")
    c.at_least(0.0, "camera_hz")
    c.positive("scene_hz", "snapshot_s")
    c.at_least(1, "backlog")
    return c.errs


VALIDATORS: dict[str, Callable[[Any], list[str]]] = {
    "sim": _validate_sim, "gridworld": _validate_gridworld, "memory": _validate_memory,
    "learner": _validate_learner, "coach": _validate_coach, "train": _validate_train,
    "eval": _validate_eval, "reward": _validate_reward, "experiment": _validate_experiment,
    "transport": _validate_transport,
    "robot": _validate_robot, "stack": _validate_stack,
    "live": _validate_live,
}


def validate(cfg: Config) -> list[str]:
    """Range checks that types alone cannot express, of every section; every problem found."""
    errs: list[str] = []
    for name in SECTIONS:
        errs += VALIDATORS[name](getattr(cfg, name))
    envs = cfg.train.actors * cfg.sim.envs_per_actor
    if envs > cfg.memory.max_actors:     # else the memory would evict live envs round robin
        errs.append(f"train.actors x sim.envs_per_actor = {envs} envs > memory.max_actors = "
                    f"{cfg.memory.max_actors}: raise memory.max_actors (the memory keeps "
                    f"state for each env)")
    return errs


def config_docs(cfg: Config) -> list[tuple[str, Any, str]]:
    """(dotted key, value, doc) for every field, for ``dgmem config``."""
    out: list[tuple[str, Any, str]] = []

    def walk(obj: Any, where: str) -> None:
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):        # a sub-table: its own keys
                walk(value, f"{where}.{f.name}")
            else:
                out.append((f"{where}.{f.name}", value, f.metadata.get("doc", "")))
    for sf in dataclasses.fields(cfg):
        walk(getattr(cfg, sf.name), sf.name)
    return out


def with_overrides(cfg: Config, **sections: dict[str, Any]) -> Config:
    """A copy of ``cfg`` with some fields replaced and range-checked, e.g.
    ``with_overrides(cfg, sim={'width': 96})``."""
    new = {}
    for sf in dataclasses.fields(cfg):
        sec = getattr(cfg, sf.name)
        new[sf.name] = dataclasses.replace(sec, **sections.get(sf.name, {}))
    out = Config(**new)
    errs = validate(out)
    if errs:
        raise ConfigError("; ".join(errs))
    return out


def without_house_changes(cfg: Config) -> Config:
    """``cfg`` with ``sim.changes`` emptied: what the memory and the learner run on. The change
    schedule is the simulator's alone; what they learn of a change they must learn from the
    robots' observations, so their processes drop it from the config they load and their
    services refuse a config that still has it (:func:`refuse_house_changes`)."""
    return with_overrides(cfg, sim={"changes": []}) if cfg.sim.changes else cfg


def refuse_house_changes(cfg: Config, who: str) -> None:
    """ValueError when ``cfg`` carries the house's change schedule: ``who`` must not see it."""
    if cfg.sim.changes:
        raise ValueError(f"the {who} must not know the house's change schedule "
                         f"(sim.changes): give it without_house_changes(cfg)")
