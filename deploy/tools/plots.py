"""PNG plots of a stack run: the graph over the scene's map, coverage and reward curves.

One style for all of them (``dgmem.tools.palette``: the live view's node and edge colours, one
font, a title bar). The graph plot is sized to the house, not to a fixed pixel count: a
metre gets :func:`graph_scale` pixels (more in a small flat, at least 60 in the manor), so
node ids stay readable and edges apart; each node is drawn with its id, coloured by visits.
"""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path

import cv2
import numpy as np

from dgmem.tools.palette import CURVE, FONT, INK, MUTED, edge_rgb, rgb255, visit_rgb

TITLE_H = 30
GRAPH_LONG_SIDE = 1800
"""Pixels the graph plot's longer side aims for (within :data:`GRAPH_PX_PER_M`)."""
GRAPH_PX_PER_M = (60.0, 160.0)


def _title(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` under a white title bar holding ``text``."""
    bar = np.full((TITLE_H, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, text, (10, 20), FONT, 0.55, INK, 1, cv2.LINE_AA)
    return np.concatenate([bar, img], axis=0)


def _curve(xs: list[float], ys: list[float], title: str, ylabel: str) -> np.ndarray:
    """A curve of ``ys`` against env steps (RGB), with its range on the axes."""
    W, H, m = 800, 400, 56
    img = np.full((H, W, 3), 255, np.uint8)
    x_right, y_top, y_bottom = W - 20, 14, H - m
    cv2.rectangle(img, (m, y_top), (x_right, y_bottom), INK, 1)
    cv2.putText(img, "env steps", (W // 2 - 36, H - 14), FONT, 0.45, INK, 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (m + 8, y_top + 20), FONT, 0.45, MUTED, 1, cv2.LINE_AA)
    if len(xs) >= 2:
        x0, x1 = min(xs), max(xs) or 1.0
        y0, y1 = min(ys), max(ys)
        if math.isclose(y0, y1):
            y0, y1 = y0 - 0.5, y1 + 0.5
        for k in range(1, 4):                      # light grid at quarters
            yy = int(y_bottom - k / 4 * (y_bottom - y_top))
            cv2.line(img, (m + 1, yy), (x_right - 1, yy), (230, 230, 230), 1)
        pts = [(int(m + (x - x0) / max(1e-9, x1 - x0) * (x_right - m)),
                int(y_bottom - (y - y0) / (y1 - y0) * (y_bottom - y_top))) for x, y in zip(xs, ys)]
        cv2.polylines(img, [np.array(pts, np.int32)], False, CURVE, 2, cv2.LINE_AA)
        for v, y in ((y0, y_bottom), (y1, y_top)):
            cv2.putText(img, f"{v:.3g}", (4, y + 4), FONT, 0.4, INK, 1, cv2.LINE_AA)
        cv2.putText(img, f"{x0:.0f}", (m - 4, y_bottom + 16), FONT, 0.4, INK, 1, cv2.LINE_AA)
        cv2.putText(img, f"{x1:.0f}", (x_right - 50, y_bottom + 16), FONT, 0.4, INK, 1,
                    cv2.LINE_AA)
    return _title(img, title)


def graph_scale(width_m: float, height_m: float) -> float:
    """Pixels per metre of a graph plot of a house ``width_m`` x ``height_m``: its longer
    side near :data:`GRAPH_LONG_SIDE` pixels, within :data:`GRAPH_PX_PER_M` (the studio gets
    160 px/m, the manor's 22 m about 80: room for a 3-digit id between nodes half a metre
    apart)."""
    lo, hi = GRAPH_PX_PER_M
    return max(lo, min(hi, GRAPH_LONG_SIDE / max(1e-6, width_m, height_m)))


def draw_graph(img: np.ndarray, pos: dict[int, tuple[int, int]], visits: dict[int, int],
               edges: list[tuple[int, int, int]], px_per_m: float) -> int:
    """Edges (darker with more traversals), nodes (coloured by visits) and their ids, in
    place, at the pixel positions ``pos``. An id goes beside its node where it overlaps no
    other id (four places tried); one that fits nowhere is left out rather than drawn over
    another: returns how many were."""
    most = max(visits.values(), default=0)
    width = 1 if px_per_m < 100 else 2
    for a, b, count in edges:
        if a in pos and b in pos:
            cv2.line(img, pos[a], pos[b], rgb255(edge_rgb(count)), width, cv2.LINE_AA)
    r = max(3, int(round(0.06 * px_per_m)))
    font = min(0.55, max(0.36, px_per_m / 220))
    for i, p in pos.items():
        cv2.circle(img, p, r, rgb255(visit_rgb(visits.get(i, 0), most)), -1, cv2.LINE_AA)
        cv2.circle(img, p, r, INK, 1, cv2.LINE_AA)
    taken = _Boxes()
    left_out = 0
    for i, (u, v) in sorted(pos.items()):  # ids last, with a white halo: over edges too
        (w, h), _ = cv2.getTextSize(str(i), FONT, font, 1)
        for ax, ay in ((u + r + 1, v - r - 1), (u + r + 1, v + r + h + 1),
                       (u - r - w - 1, v - r - 1), (u - r - w - 1, v + r + h + 1)):
            box = (ax - 1, ay - h - 1, ax + w + 1, ay + 2)
            if not taken.hits(box):
                taken.add(box)
                cv2.putText(img, str(i), (ax, ay), FONT, font, (255, 255, 255), 3, cv2.LINE_AA)
                cv2.putText(img, str(i), (ax, ay), FONT, font, INK, 1, cv2.LINE_AA)
                break
        else:
            left_out += 1
    return left_out


class _Boxes:
    """Label rectangles drawn so far, in a 32-pixel hash grid (overlap tests stay local)."""

    CELL = 32

    def __init__(self) -> None:
        self.grid: dict[tuple[int, int], list[tuple[int, int, int, int]]] = {}

    def _cells(self, b: tuple[int, int, int, int]) -> list[tuple[int, int]]:
        c = self.CELL
        return [(x, y) for x in range(b[0] // c, b[2] // c + 1)
                for y in range(b[1] // c, b[3] // c + 1)]

    def hits(self, b: tuple[int, int, int, int]) -> bool:
        return any(o[0] < b[2] and b[0] < o[2] and o[1] < b[3] and b[1] < o[3]
                   for cell in self._cells(b) for o in self.grid.get(cell, ()))

    def add(self, b: tuple[int, int, int, int]) -> None:
        for cell in self._cells(b):
            self.grid.setdefault(cell, []).append(b)


def _scale_bar(img: np.ndarray, px_per_m: float) -> None:
    h = img.shape[0]
    x0, y = 12, h - 14
    cv2.line(img, (x0, y), (x0 + int(px_per_m), y), INK, 3)
    cv2.putText(img, "1 m", (x0 + int(px_per_m) + 6, y + 5), FONT, 0.45, INK, 1, cv2.LINE_AA)


def graph_over_map(run_dir: Path) -> np.ndarray | None:
    """The DGMem graph (nodes at their pose estimates, with ids, coloured by visits; edges)
    over the top-down map, sized to the house (:func:`graph_scale`).

    Poses are relative to the actors' common start (every simulated actor starts at the
    preset's spawn), so they are drawn through the spawn's transform.
    """
    from dgmem.ops.config import load_full_config
    from dgmem.services.actor.sim.groundtruth import GroundTruth
    from dgmem.services.actor.sim.scene import open_scene
    from dgmem.tools.scene_show import map_image
    cfg = load_full_config(run_dir / "config.toml").sim
    scene = open_scene(cfg.preset, cfg.seed, cfg.scene_file, cfg.renderer)
    try:
        if scene.spawn is None:
            return None
        gt = GroundTruth(scene, cfg.occupancy_res, cfg.robot_radius, cfg.robot_height)
        rows, cols = gt.classes.shape
        ppm = graph_scale(cols * gt.res, rows * gt.res)
        img = map_image(gt, spawn=scene.spawn, px_per_m=ppm)
        sx, sy, syaw = scene.spawn
    finally:
        scene.close()
    title = f"{cfg.preset or Path(cfg.scene_file).name}: graph over the map"
    con = sqlite3.connect(run_dir / "graph.db")
    try:
        nodes = con.execute("SELECT id, x, y, visits FROM nodes ORDER BY id").fetchall()
        edges = con.execute("SELECT a, b, count FROM edges").fetchall()
    except sqlite3.Error:
        return _title(img, title)
    finally:
        con.close()
    scale = max(1, int(round(ppm * gt.res))) / gt.res       # the map's real pixels a metre
    h = img.shape[0]
    c, s = math.cos(syaw), math.sin(syaw)

    def px(x: float, y: float) -> tuple[int, int]:
        wx, wy = sx + c * x - s * y, sy + s * x + c * y
        return int((wx - gt.spec.x0) * scale), int(h - (wy - gt.spec.y0) * scale)

    pos = {i: px(x, y) for i, x, y, _ in nodes}
    hidden = draw_graph(img, pos, {i: v for i, _, _, v in nodes}, [tuple(e) for e in edges],
                        scale)
    _scale_bar(img, scale)
    most = max((v for *_, v in nodes), default=0)
    crowded = f"; {hidden} ids of crowded nodes left out" if hidden else ""
    return _title(img, f"{title}: {len(nodes)} nodes, {len(edges)} edges; node colour: "
                       f"visits (pale blue 0 .. red {most}){crowded}")


def write_plots(run_dir: Path, history: list[dict[str, float]]) -> list[Path]:
    out = run_dir / "plots"
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    xs = [h["steps"] for h in history]
    for key, title in (("coverage", "coverage (best actor, live)"),
                       ("reward", "mean DGMem reward per step"), ("nodes", "graph nodes")):
        p = out / f"{key}.png"
        img = _curve(xs, [h[key] for h in history], title, key)
        cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        paths.append(p)
    if (run_dir / "graph.db").exists():
        g = graph_over_map(run_dir)
        if g is not None:
            p = out / "graph.png"
            cv2.imwrite(str(p), cv2.cvtColor(g, cv2.COLOR_RGB2BGR))
            paths.append(p)
    return paths


def render_graph(nodes: list[dict], edges: list[dict], out: Path, size: int = 1000) -> None:
    """Draw nodes (at their pose estimates, with ids) and edges, without a map (``dgmem
    graph render``): the same style as the run's graph plot."""
    img = np.full((size, size, 3), 255, np.uint8)
    m = 40
    ppm = 60.0
    if nodes:
        xy = np.array([[n["pose"][0], n["pose"][1]] for n in nodes], float)
        lo, hi = xy.min(0), xy.max(0)
        span = max(1e-6, float((hi - lo).max()))
        ppm = (size - 2 * m) / span
        pts = {n["id"]: (int(m + (x - lo[0]) * ppm), int(size - m - (y - lo[1]) * ppm))
               for n, (x, y) in zip(nodes, xy)}
        draw_graph(img, pts, {n["id"]: n.get("visits", 0) for n in nodes},
                   [(e["a"], e["b"], e.get("count", 1)) for e in edges], min(ppm, 160.0))
        _scale_bar(img, ppm)
    img = _title(img, f"graph: {len(nodes)} nodes, {len(edges)} edges (pose estimates; node "
                      f"colour: visits)")
    cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
