"""Semantic scores C^o: is a view worth a node? (paper §III-B)

The paper sums YOLO-v5 detection confidences, C^o = sum_k c_k, and discards views with
C^o < d_c (1.5): a view of a blank wall does not help anyone localize. Two scorers share one
interface (a batch of RGB views in, one score per view out, compared with ``d_c``):

* :class:`DetectorScorer` - the paper's scorer: a local YOLO ONNX model run through OpenCV's
  ``dnn`` module, the score being the summed confidence of the detections kept after NMS.
* :class:`StructureScorer` - the offline default: the mean colour-gradient strength of the view
  (CIE Lab, after a 1-pixel blur at 64x64), in units of ``STRUCTURE_UNIT``. A wall at arm's
  length or a patch of floor is one surface of one paint, so its gradients are the texture's
  faint ones; a view with corners, doorways, floor, ceiling and furniture has strong ones. The
  unit puts the paper's d_c = 1.5 at 15 Lab units per pixel: on 464 close-wall (0.3 m) and
  170 open-room views rendered in all eight presets, 98.7 % of the walls score below 1.5 and
  every open view above (best threshold found: 1.62; docs/memory.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from dgmem.common.config import MemoryConfig
from dgmem.common.errors import ConfigError, WeightsNotFound

WORK = 64
STRUCTURE_UNIT = 10.0      # Lab units of mean gradient magnitude per score point


@runtime_checkable
class Scorer(Protocol):
    """Maps RGB views to semantic scores comparable with ``d_c``."""

    name: str

    def score(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(N,) float64 scores for N HxWx3 uint8 RGB views."""
        ...


class StructureScorer:
    """Offline C^o: colour-gradient strength of the view, scaled so d_c = 1.5 fits (see above)."""

    name = "structure"

    def _one(self, image: np.ndarray) -> float:
        im = cv2.resize(image, (WORK, WORK), interpolation=cv2.INTER_AREA)
        lab = cv2.GaussianBlur(cv2.cvtColor(im, cv2.COLOR_RGB2LAB).astype(np.float32), (0, 0), 1.0)
        gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
        mag = np.sqrt((gx * gx + gy * gy).sum(axis=-1))
        return float(mag.mean()) / STRUCTURE_UNIT

    def score(self, images: Sequence[np.ndarray]) -> np.ndarray:
        return np.array([self._one(im) for im in images], dtype=np.float64)


def yolo_score(output: np.ndarray, conf_threshold: float, nms_iou: float,
               layout: str = "auto") -> float:
    """Summed confidence of the detections a YOLO head keeps (paper §III-B: C^o = sum c_k).

    ``layout`` "v5": rows ``(1, N, 5 + K)`` = (cx, cy, w, h, objectness, K class scores), a
    detection's confidence being objectness x best class score; "v8": ``(1, 4 + K, N)``, no
    objectness. "auto" takes v8 when there are more columns than rows and at least 5 rows
    (real heads: v5 (25200, 85), v8 (84, 8400)). Detections below ``conf_threshold`` are
    dropped, the rest go through class-agnostic NMS at ``nms_iou``.
    """
    out = np.asarray(output, dtype=np.float32)
    if out.ndim == 3 and out.shape[0] == 1:
        out = out[0]
    if out.ndim != 2 or max(out.shape) < 5:
        raise ValueError(f"unexpected detector output shape {np.shape(output)}")
    if layout not in ("auto", "v5", "v8"):
        raise ValueError(f"layout must be 'auto', 'v5' or 'v8', got {layout!r}")
    v8 = layout == "v8" or (layout == "auto" and 5 <= out.shape[0] < out.shape[1])
    if v8:
        rows = out.T
        conf = rows[:, 4:].max(axis=1)
    else:
        rows = out
        conf = rows[:, 4] * (rows[:, 5:].max(axis=1) if rows.shape[1] > 5 else 1.0)
    keep = np.nonzero(conf >= conf_threshold)[0]
    if len(keep) == 0:
        return 0.0
    cx, cy, w, h = rows[keep, 0], rows[keep, 1], rows[keep, 2], rows[keep, 3]
    boxes = np.stack([cx - w / 2, cy - h / 2, w, h], axis=1).tolist()
    kept = cv2.dnn.NMSBoxes(boxes, conf[keep].tolist(), conf_threshold, nms_iou)
    idx = np.asarray(kept, dtype=np.int64).ravel()
    return float(conf[keep][idx].sum())


class DetectorScorer:
    """The paper's C^o from a local YOLO ONNX model through ``cv2.dnn``; nothing downloads."""

    name = "detector"

    def __init__(self, model_path: str | Path, input_size: int = 640, conf: float = 0.25,
                 nms_iou: float = 0.45) -> None:
        path = Path(model_path)
        if not path.is_file():
            raise WeightsNotFound(
                f"detector model not found at {str(path)!r}: export a YOLO-v5 model to ONNX "
                f"(e.g. `python export.py --weights yolov5s.pt --include onnx` in ultralytics/"
                f"yolov5) and pass --set memory.detector_model=PATH, or use memory.scorer="
                f"'structure'")
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise WeightsNotFound(f"cannot load detector model {str(path)!r}: "
                                  f"{str(exc).strip().splitlines()[-1]}") from None
        self.input_size, self.conf, self.nms_iou = input_size, conf, nms_iou

    def score(self, images: Sequence[np.ndarray]) -> np.ndarray:
        out = []
        for im in images:
            s = self.input_size
            blob = cv2.dnn.blobFromImage(im, 1.0 / 255.0, (s, s), swapRB=False, crop=False)
            self.net.setInput(blob)
            out.append(yolo_score(self.net.forward(), self.conf, self.nms_iou))
        return np.array(out, dtype=np.float64)


def make_scorer(cfg: MemoryConfig) -> Scorer:
    """The scorer ``cfg.scorer`` names."""
    if cfg.scorer == "structure":
        return StructureScorer()
    if cfg.scorer == "detector":
        return DetectorScorer(cfg.detector_model, cfg.detector_input, cfg.detector_conf,
                              cfg.detector_nms_iou)
    raise ConfigError(f"unknown memory.scorer {cfg.scorer!r} (known: structure, detector)")
