"""``python -m dgmem.tools.live.snapshot --url ws://127.0.0.1:8765 --out view.png``: a picture of
what a live view serves, drawn from the messages a WebSocket client received (no Foxglove
app needed): the house map (``/dgmem/map/grid``), the graph scene (``/dgmem/graph/scene``:
nodes coloured by visits, edges), the actors where ``/tf`` puts them with their goal and
subgoal, each actor's last camera frame, and the last ``/dgmem/training`` values.

It is how the README's picture of the live view was made; it draws the same messages
Foxglove's 3-D, image and plot panels draw (the layout ``deploy/tools/live/foxglove_layout.json``),
not
Foxglove's own rendering.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import cv2
import numpy as np

from dgmem.tools.live.client import FoxgloveClient

FONT = cv2.FONT_HERSHEY_SIMPLEX


def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _tf(c: FoxgloveClient) -> dict[str, tuple[str, float, float, float]]:
    """child frame -> (parent, x, y, yaw), the newest of each."""
    out: dict[str, tuple[str, float, float, float]] = {}
    for m in c.last("/tf"):
        for t in m.transforms:
            out[t.child_frame_id] = (t.parent_frame_id, t.translation.x, t.translation.y,
                                     _yaw(t.rotation))
    return out


def _in_map(tf: dict[str, tuple[str, float, float, float]], frame: str, x: float, y: float,
            yaw: float = 0.0) -> tuple[float, float, float]:
    """A point of ``frame`` in the map frame, following /tf up to ``map``."""
    for _ in range(8):
        if frame == "map" or frame not in tf:
            break
        parent, tx, ty, tyaw = tf[frame]
        c, s = math.cos(tyaw), math.sin(tyaw)
        x, y, yaw = tx + c * x - s * y, ty + s * x + c * y, yaw + tyaw
        frame = parent
    return x, y, yaw


def render(c: FoxgloveClient, px_per_m: float = 60.0) -> np.ndarray:
    """The picture of what ``c`` received (RGB)."""
    tf = _tf(c)
    grid = c.last("/dgmem/map/grid")
    entities: dict[str, Any] = {}
    for u in c.last("/dgmem/graph/scene") + c.last("/dgmem/actors/scene"):
        for d in u.deletions:
            entities.pop(d.id, None)
        for e in u.entities:
            entities[e.id] = e
    if grid:
        g = grid[-1]
        cells = np.frombuffer(g.data, np.uint8).reshape(-1, g.column_count, 4)[:, :, :3]
        x0, y0, res = g.pose.position.x, g.pose.position.y, g.cell_size.x
        w_m, h_m = g.column_count * res, cells.shape[0] * res
        k = max(1, int(round(px_per_m * res)))
        img = np.ascontiguousarray(cv2.resize(cells, (cells.shape[1] * k, cells.shape[0] * k),
                                              interpolation=cv2.INTER_NEAREST)[::-1])
    else:
        pts = [_in_map(tf, e.frame_id, s.pose.position.x, s.pose.position.y)[:2]
               for e in entities.values() for s in e.spheres] or [(0.0, 0.0)]
        xs, ys = zip(*pts)
        x0, y0 = min(xs) - 1, min(ys) - 1
        w_m, h_m = max(xs) - x0 + 1, max(ys) - y0 + 1
        img = np.full((int(h_m * px_per_m), int(w_m * px_per_m), 3), 255, np.uint8)
    H, W = img.shape[:2]
    sx, sy = W / w_m, H / h_m

    def px(x: float, y: float) -> tuple[int, int]:
        return int((x - x0) * sx), int(H - (y - y0) * sy)

    for e in entities.values():
        for ln in e.lines:
            p = [px(*_in_map(tf, e.frame_id, q.x, q.y)[:2]) for q in ln.points]
            col = tuple(int(255 * v) for v in (ln.color.r, ln.color.g, ln.color.b))
            for a, b in zip(p[::2], p[1::2]):
                cv2.line(img, a, b, col, 2, cv2.LINE_AA)
    nodes = [e for i, e in entities.items() if i.startswith("node/")]
    marks = [e for i, e in entities.items() if i.startswith(("goal/", "subgoal/"))]
    for e in nodes + marks:
        for s in e.spheres:
            u, v = px(*_in_map(tf, e.frame_id, s.pose.position.x, s.pose.position.y)[:2])
            col = tuple(int(255 * x) for x in (s.color.r, s.color.g, s.color.b))
            r = max(3, int(s.size.x * sx / 2))
            if e in marks:
                cv2.circle(img, (u, v), r, col, 3, cv2.LINE_AA)
            else:
                cv2.circle(img, (u, v), r, col, -1, cv2.LINE_AA)
                cv2.circle(img, (u, v), r, (40, 40, 40), 1, cv2.LINE_AA)
    for base in [f for f in tf if f.startswith("base_")]:
        bx, by, byaw = _in_map(tf, base, 0.0, 0.0)
        a = px(bx, by)
        b = px(bx + 0.45 * math.cos(byaw), by + 0.45 * math.sin(byaw))
        cv2.arrowedLine(img, a, b, (20, 160, 40), 3, cv2.LINE_AA, tipLength=0.45)
        cv2.putText(img, base[5:], (a[0] + 8, a[1] - 8), FONT, 0.5, (20, 120, 30), 1,
                    cv2.LINE_AA)
    # the side panel: cameras and the training numbers
    cams = sorted(t for t in c.advertised() if t.endswith("/camera") and c.last(t))
    side_w, tile = 300, 136
    side = np.full((max(H, 60 + tile * ((len(cams) + 1) // 2) + 200), side_w, 3), 250,
                   np.uint8)
    cv2.putText(side, "cameras", (10, 22), FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    for i, t in enumerate(cams):
        jpg = c.last(t)[-1].data
        bgr = cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        view = cv2.resize(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), (tile, tile),
                          interpolation=cv2.INTER_NEAREST)
        row, column = divmod(i, 2)
        ty, tx = 32 + row * (tile + 22), 10 + column * (tile + 10)
        side[ty:ty + tile, tx:tx + tile] = view
        cv2.putText(side, t.split("/")[2], (tx, ty + tile + 15), FONT, 0.45, (60, 60, 60), 1,
                    cv2.LINE_AA)
    y = 32 + ((len(cams) + 1) // 2) * (tile + 22) + 20
    tr = c.last("/dgmem/training")
    cv2.putText(side, "/dgmem/training", (10, y), FONT, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    if tr:
        for k, key in enumerate(("nodes", "edges", "env_steps", "steps_per_s", "reward",
                                 "success", "version")):
            v = tr[-1].get(key, 0.0)
            cv2.putText(side, f"{key:12s} {v:.3g}" if abs(v) < 1000 else f"{key:12s} {v:.0f}",
                        (10, y + 24 + 20 * k), FONT, 0.48, (30, 30, 30), 1, cv2.LINE_AA)
    out = np.full((max(H, side.shape[0]) + 30, W + side_w, 3), 255, np.uint8)
    out[30:30 + H, :W] = img
    out[30:30 + side.shape[0], W:] = side[:out.shape[0] - 30]
    cv2.putText(out, f"dgmem live view: {len(nodes)} nodes, "
                     f"{sum(1 for i in entities if i.startswith('edge/'))} edges "
                     f"(drawn from the messages a WebSocket client received)",
                (10, 20), FONT, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dgmem.tools.live.snapshot",
                                description="draw what a dgmem live view serves")
    p.add_argument("--url", default="ws://127.0.0.1:8765")
    p.add_argument("--seconds", type=float, default=10.0, help="listen this long first")
    p.add_argument("--out", required=True, metavar="PNG")
    args = p.parse_args(argv)
    c = FoxgloveClient(args.url, keep=100000)
    try:
        c.wait_connected(10.0)
        time.sleep(args.seconds)
        img = render(c)
    finally:
        c.close()
    cv2.imwrite(args.out, cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
