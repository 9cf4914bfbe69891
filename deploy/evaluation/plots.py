"""Top-down pictures of failed evaluation episodes: the true path over the map.

A failure cause is a one-word summary; the path says how it came about (a robot circling a
table, walking to the wrong room, stopping at a look-alike view). Each panel is the house's
map (``dgmem.tools.scene_show.map_image``) with the graph's nodes at their true positions, the
robot's true path from start (green) to its end (black), the goal (red) and the node the goal
was localized at (blue), captioned with the episode's number, cause and figures. In the
style of the run's plots (``dgmem.tools.palette``): sized to the house (``PANEL_LONG_SIDE`` pixels
along its longer side, within ``PANEL_PX_PER_M``), the same font and node colour.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from dgmem.tools.palette import FONT, INK, rgb255, visit_rgb

MAX_PANELS = 4
PANEL_LONG_SIDE = 900
PANEL_PX_PER_M = (40.0, 120.0)


def _panel(gt, nodes: np.ndarray, ep: dict) -> np.ndarray:
    from dgmem.tools.scene_show import map_image
    rows, cols = gt.classes.shape
    lo, hi = PANEL_PX_PER_M
    ppm = max(lo, min(hi, PANEL_LONG_SIDE / max(rows * gt.res, cols * gt.res)))
    img = np.ascontiguousarray(map_image(gt, px_per_m=ppm))
    scale = max(1, int(round(ppm * gt.res)))
    h = img.shape[0]
    node_color = rgb255(visit_rgb(0, 0))

    def px(x: float, y: float) -> tuple[int, int]:
        s = gt.spec
        return int((x - s.x0) / s.res * scale), h - int((y - s.y0) / s.res * scale)

    for x, y, _ in nodes:
        cv2.circle(img, px(x, y), max(2, int(0.05 * ppm)), node_color, -1, cv2.LINE_AA)
    path = np.array([px(x, y) for x, y in ep["path_xy"]], np.int32)
    if len(path) > 1:
        cv2.polylines(img, [path], False, INK, 2 if ppm >= 80 else 1, cv2.LINE_AA)
    sx, sy = ep["path_xy"][0]
    cv2.circle(img, px(sx, sy), 5, (30, 170, 30), -1, cv2.LINE_AA)
    ex, ey = ep["path_xy"][-1]
    cv2.circle(img, px(ex, ey), 4, (0, 0, 0), -1, cv2.LINE_AA)
    gx, gy = ep["goal"][:2]
    cv2.drawMarker(img, px(gx, gy), (220, 30, 30), cv2.MARKER_STAR, 12, 2)
    gn = ep.get("goal_node", -1)
    if 0 <= gn < len(nodes):
        cv2.circle(img, px(*nodes[gn][:2]), 6, (30, 60, 230), 2, cv2.LINE_AA)
    bar = np.full((44, img.shape[1], 3), 255, np.uint8)
    lines = [f"ep {ep['episode']}: {ep['cause']}",
             f"l {ep['shortest']:.1f} m, DTS {ep['dts']:.1f} m, {ep['steps']} steps, "
             f"loc {ep['localized_frac']:.2f}"]
    for k, text in enumerate(lines):
        cv2.putText(bar, text, (6, 17 + 19 * k), FONT, 0.5, INK, 1, cv2.LINE_AA)
    return np.vstack([bar, img])


def plot_failures(gt, nodes: np.ndarray, episodes: list[dict], out: Path,
                  max_panels: int = MAX_PANELS) -> Path | None:
    """One PNG, side by side, of the first ``max_panels`` failed episodes (those with a
    cause); None when none failed. ``episodes`` are evaluation details with ``path_xy``."""
    failed = [e for e in episodes if e.get("cause")][:max_panels]
    if not failed:
        return None
    panels = [_panel(gt, nodes, e) for e in failed]
    hmax = max(p.shape[0] for p in panels)
    panels = [np.vstack([p, np.full((hmax - p.shape[0], p.shape[1], 3), 255, np.uint8)])
              for p in panels]
    sep = np.full((hmax, 6, 3), 255, np.uint8)
    row = panels[0]
    for p in panels[1:]:
        row = np.hstack([row, sep, p])
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(row, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {out}")
    return out
