"""[memory]: the Dynamic Graph Memory's parameters (paper §III-B to §III-D)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from dgmem.common.config.schema import doc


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

    def problems(self) -> list[str]:
        """[memory]: the graph (paper §III-B to §III-D)."""
        errs = []
        if self.scorer not in ("structure", "detector"):
            errs.append(f"memory.scorer must be 'structure' or 'detector', got {self.scorer!r}")
        if self.scorer == "detector" and not self.detector_model:
            errs.append("memory.scorer = 'detector' needs memory.detector_model = PATH (an ONNX "
                        "file)")
        if not 32 <= self.detector_input <= 2048:
            errs.append(f"memory.detector_input must be in [32, 2048], got {self.detector_input}")
        for name in ("detector_conf", "detector_nms_iou"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                errs.append(f"memory.{name} must be in [0, 1], got {getattr(self, name)}")
        if not -1.0 <= self.d_s <= 1.0:
            errs.append(f"memory.d_s must be in [-1, 1] (it bounds -cos), got {self.d_s}")
        for name in ("d_e", "commit_interval_s"):
            if getattr(self, name) <= 0:
                errs.append(f"memory.{name} must be > 0, got {getattr(self, name)}")
        if self.commit_interval_s > 1.0:
            errs.append(f"memory.commit_interval_s must be <= 1 s (durability bound), "
                        f"got {self.commit_interval_s}")
        for name in ("d_c", "sim_alpha", "alpha", "c", "r_success", "gamma", "prune_ratio"):
            if getattr(self, name) < 0:
                errs.append(f"memory.{name} must be >= 0, got {getattr(self, name)}")
        if self.prune_ratio >= 1.0:
            errs.append(f"memory.prune_ratio must be < 1, got {self.prune_ratio}")
        if self.d_locate <= -self.sim_alpha:
            errs.append(f"memory.d_locate must be > -sim_alpha ({-self.sim_alpha}) or nothing ever "
                        f"localizes, got {self.d_locate}")
        if self.max_traj_len < 1:
            errs.append(f"memory.max_traj_len must be >= 1, got {self.max_traj_len}")
        if self.edge_attempt_steps < 1:
            errs.append(f"memory.edge_attempt_steps must be >= 1, got {self.edge_attempt_steps}")
        if not 0 < self.edge_bump_cone_deg <= 180:
            errs.append(f"memory.edge_bump_cone_deg must be in (0, 180], got "
                        f"{self.edge_bump_cone_deg}")
        for name in ("prune_every", "ann_threshold", "edge_fail_limit"):
            if getattr(self, name) < 0:
                errs.append(f"memory.{name} must be >= 0, got {getattr(self, name)}")
        if not 1 <= self.jpeg_quality <= 100:
            errs.append(f"memory.jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        if self.max_seq_gap < 1:
            errs.append(f"memory.max_seq_gap must be >= 1, got {self.max_seq_gap}")
        for name in ("world_bound_m", "max_pose_step_m"):
            if not 0 < getattr(self, name) <= 1e9:
                errs.append(f"memory.{name} must be in (0, 1e9] metres, got "
                            f"{getattr(self, name)}")
        if not 1 <= self.max_image_pixels <= 1 << 28:
            errs.append(f"memory.max_image_pixels must be in [1, 2^28], got "
                        f"{self.max_image_pixels}")
        if not 1 <= self.max_actors <= 1_000_000:
            errs.append(f"memory.max_actors must be in [1, 1e6], got {self.max_actors}")
        for name in ("query_budget_s", "query_timeout_s"):
            if not 0 < getattr(self, name) <= 3600:
                errs.append(f"memory.{name} must be in (0, 3600] seconds, got "
                            f"{getattr(self, name)}")
        return errs
