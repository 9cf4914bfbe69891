"""Semantic scores: the offline scorer rejects feature-poor views; the detector path runs ONNX."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dgmem.common.config import load_config, with_overrides
from dgmem.common.errors import ConfigError, WeightsNotFound
from dgmem.services.actor.sim.layout import WALL_T
from dgmem.services.actor.sim.pb import p as pb
from dgmem.services.actor.sim.world import make_robot
from dgmem.services.memory.scorers import DetectorScorer, StructureScorer, yolo_score
from tests.unit.memory import onnx_tiny as ox


def _views(cfg, preset: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(walls seen from 0.3 m, away from doorways; rooms seen across from near a wall)."""
    robot = make_robot(with_overrides(cfg, sim={"preset": preset}).sim)
    try:
        doors = robot.scene.layout.doors
        close, open_ = [], []
        for room in robot.scene.layout.rooms:
            cx, cy = room.center
            for t in (0.25, 0.5, 0.75):
                ys, xs = room.y0 + t * (room.y1 - room.y0), room.x0 + t * (room.x1 - room.x0)
                for x, y, yaw, wx, wy in (
                        (room.x0 + WALL_T + 0.3, ys, math.pi, room.x0, ys),
                        (room.x1 - WALL_T - 0.3, ys, 0.0, room.x1, ys),
                        (xs, room.y0 + WALL_T + 0.3, -math.pi / 2, xs, room.y0),
                        (xs, room.y1 - WALL_T - 0.3, math.pi / 2, xs, room.y1)):
                    if any(math.hypot(d.x - wx, d.y - wy) < d.width / 2 + 0.6 for d in doors):
                        continue
                    if not robot.collides(x, y):      # leaves the body at the camera: unseen
                        close.append(robot.render_at(x, y, yaw))
            for x, y, yaw in ((room.x0 + WALL_T + 0.4, cy, 0.0),
                              (room.x1 - WALL_T - 0.4, cy, math.pi),
                              (cx, room.y0 + WALL_T + 0.4, math.pi / 2),
                              (cx, room.y1 - WALL_T - 0.4, -math.pi / 2)):
                if not robot.collides(x, y):
                    open_.append(robot.render_at(x, y, yaw))
        return close, open_
    finally:
        robot.close()


@pytest.fixture(scope="module")
def rendered():
    cfg = load_config()
    out = {p: _views(cfg, p) for p in ("apartment", "bungalow", "villa")}
    return out


@pytest.mark.parametrize("preset", ["apartment", "bungalow", "villa"])
def test_structure_scorer_rejects_close_walls_and_accepts_open_rooms(rendered, preset, mcfg):
    close, open_ = rendered[preset]
    assert len(close) >= 15 and len(open_) >= 8
    sc = StructureScorer()
    walls, rooms = sc.score(close), sc.score(open_)
    assert np.mean(walls < mcfg.d_c) >= 0.9, f"close walls passing d_c: {np.sort(walls)[-5:]}"
    assert np.all(rooms >= mcfg.d_c), f"open views failing d_c: {np.sort(rooms)[:5]}"
    assert np.median(rooms) > 2 * np.median(walls)


def _floor_closeups(cfg, preset: str) -> list[np.ndarray]:
    """The floor seen from 0.3 m straight above, at each room's centre (a view the horizontal
    robot camera cannot take, rendered with its camera intrinsics for the scorer's sake)."""
    robot = make_robot(with_overrides(cfg, sim={"preset": preset}).sim)
    try:
        cam, out = robot.camera, []
        for room in robot.scene.layout.rooms:
            x, y = room.center
            view = cam.client.computeViewMatrix([x, y, 0.3], [x + 0.01, y, 0.0], [1, 0, 0])
            _, _, rgba, _, _ = cam.client.getCameraImage(
                cam.width, cam.height, view, cam.projection, renderer=cam.renderer,
                flags=pb.ER_NO_SEGMENTATION_MASK, shadow=0)
            out.append(np.asarray(rgba, np.uint8).reshape(cam.height, cam.width, 4)[..., :3])
        return out
    finally:
        robot.close()


def test_structure_scorer_rejects_blank_views_and_floor_closeups(cfg, mcfg):
    sc = StructureScorer()
    assert sc.score([np.full((64, 64, 3), 200, np.uint8)])[0] < 0.05     # a white wall
    floors = [im for preset in ("apartment", "bungalow", "villa")
              for im in _floor_closeups(cfg, preset)]
    scores = sc.score(floors)
    assert len(floors) == 18 and np.mean(scores < mcfg.d_c) >= 0.8, np.sort(scores)


def test_yolo_postprocessing_sums_confidences_after_nms():
    # v5 rows: cx, cy, w, h, objectness, 3 class scores
    rows = np.array([
        [50, 50, 20, 20, 0.9, 0.1, 0.8, 0.1],     # object A: conf 0.72
        [52, 51, 20, 20, 0.8, 0.1, 0.7, 0.1],     # A again (IoU ~0.8): suppressed
        [150, 150, 30, 30, 0.95, 0.9, 0.0, 0.0],  # object B: 0.855
        [300, 300, 10, 10, 0.3, 0.5, 0.0, 0.0],   # 0.15 < 0.25: dropped
        [400, 300, 40, 40, 0.6, 0.0, 0.0, 0.5],   # object C: 0.30
    ], np.float32)[None]
    expected = 0.9 * 0.8 + 0.95 * 0.9 + 0.6 * 0.5
    assert yolo_score(rows, 0.25, 0.45, layout="v5") == pytest.approx(expected, abs=1e-5)
    assert yolo_score(rows, 0.25, 0.95, layout="v5") == pytest.approx(expected + 0.56, abs=1e-5)
    assert yolo_score(rows, 0.99, 0.45, layout="v5") == 0.0
    big = np.concatenate([rows[0]] + [np.zeros((20, 8), np.float32)])[None]   # N > 5 + K
    assert yolo_score(big, 0.25, 0.45) == pytest.approx(expected, abs=1e-5)   # auto: v5
    # a v8 head is (1, 4 + K, N) without objectness
    v8 = np.concatenate([rows[0, :, :4], rows[0, :, 4:5] * rows[0, :, 5:]], axis=1).T[None]
    assert yolo_score(v8, 0.25, 0.45, layout="v8") == pytest.approx(expected, abs=1e-5)
    with pytest.raises(ValueError, match="shape"):
        yolo_score(np.zeros((2, 3)), 0.25, 0.45)


def _tiny_detector(path, n_boxes=4, classes=3):
    """An ONNX 'detector' whose objectness is the image's mean brightness (0..1): a white view
    has n_boxes separate objects of confidence 0.9 each, a black view none."""
    w = np.zeros((1, 1, n_boxes, 5 + classes), np.float32)
    b = np.zeros_like(w)
    w[..., 4] = 1.0
    b[0, 0, :, :4] = [[100 + 150 * (k % 2), 100 + 150 * (k // 2), 60, 60] for k in range(n_boxes)]
    b[0, 0, :, 5 + 1] = 0.9
    model = ox.model(
        [ox.node("ReduceMean", ["images"], ["m"], [ox.attr_ints("axes", [1, 2, 3]),
                                                   ox.attr_int("keepdims", 1)]),
         ox.node("Mul", ["m", "W"], ["mw"]), ox.node("Add", ["mw", "B"], ["z"]),
         ox.node("Reshape", ["z", "shape"], ["output"])],
        [ox.tensor("W", w), ox.tensor("B", b),
         ox.tensor_i64("shape", np.array([1, n_boxes, 5 + classes]))],
        [ox.value_info("images", [1, 3, 640, 640])],
        [ox.value_info("output", [1, n_boxes, 5 + classes])])
    path.write_bytes(model)
    return path


def test_detector_scorer_runs_a_local_onnx_model_through_cv2_dnn(tmp_path, mcfg):
    sc = DetectorScorer(_tiny_detector(tmp_path / "det.onnx"), input_size=640)
    white = np.full((64, 64, 3), 255, np.uint8)
    grey = np.full((64, 64, 3), 128, np.uint8)
    black = np.zeros((64, 64, 3), np.uint8)
    s = sc.score([white, grey, black])
    assert s[0] == pytest.approx(4 * 0.9, abs=1e-4)            # four objects, summed
    assert s[1] == pytest.approx(4 * 0.9 * 128 / 255, abs=1e-3)
    assert s[2] == 0.0                                         # objectness 0 < 0.25
    assert s[0] >= mcfg.d_c > s[2]


def test_detector_scorer_missing_or_bad_model_is_a_clear_error(tmp_path):
    with pytest.raises(WeightsNotFound, match=r"nothing\.onnx.*memory\.detector_model"):
        DetectorScorer(tmp_path / "nothing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(WeightsNotFound, match="cannot load detector model"):
        DetectorScorer(bad)


def test_detector_scorer_needs_a_model_path_in_config():
    with pytest.raises(ConfigError, match="memory.detector_model"):
        load_config(overrides=["memory.scorer=detector"])
