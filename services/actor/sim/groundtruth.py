"""Ground truth of a scene, for evaluation and baselines only.

Never visible to the learning system (paper §III-A: the robot has only its camera and its
noisy odometry); a unit test fails if a memory or learner module imports this one.

Occupancy is derived from the geometry itself, so it works for user scenes too:

1. a downward ray per cell from above the scene finds the highest surface: none means *void*
   (outside the building), one at floor level means *floor*, one within the robot's height band
   means an *obstacle* (table top, bed, low box);
2. where that surface lies above the robot (a wall top, a tall shelf, an overhang), a collision
   probe of the cell's footprint and the robot's height band decides: touching means obstacle;
   not touching means an overhang, and a second ray from the band's top classifies what lies
   below it. (A ray that starts inside a solid does not see it, hence the probe.)

*Navigable* cells are floor cells at least the robot's radius from any non-floor cell; the
*reachable* area is the 8-connected component of navigable cells that holds the spawn (or,
with no spawn, the largest). Geodesic distances are shortest paths over reachable cells
(8-connected, no corner cutting) computed with scipy's Dijkstra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dgmem.services.actor.sim.pb import p
from dgmem.services.actor.sim.scene import Scene

VOID, FLOOR, OBSTACLE = 0, 1, 2
FLOOR_EPS = 0.02          # surfaces below this height count as floor
RAY_BATCH = 8192


@dataclass(frozen=True)
class GridSpec:
    """World <-> cell mapping of a grid: cell (i, j) is row i (y), column j (x)."""

    x0: float
    y0: float
    res: float
    rows: int
    cols: int

    def cell(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor((y - self.y0) / self.res)), int(math.floor((x - self.x0) / self.res))

    def center(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + (j + 0.5) * self.res, self.y0 + (i + 0.5) * self.res

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.rows and 0 <= j < self.cols


def _rays(client, frm: np.ndarray, to: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(hit body id or -1, hit z) for each ray, batched."""
    ids = np.full(len(frm), -1, dtype=np.int64)
    zs = np.zeros(len(frm))
    for k in range(0, len(frm), RAY_BATCH):
        res = client.rayTestBatch(frm[k:k + RAY_BATCH].tolist(), to[k:k + RAY_BATCH].tolist())
        for n, r in enumerate(res):
            ids[k + n] = r[0]
            zs[k + n] = r[3][2]
    return ids, zs


def occupancy_grid(scene: Scene, res: float, robot_height: float
                   ) -> tuple[GridSpec, np.ndarray, np.ndarray]:
    """(grid, classes VOID/FLOOR/OBSTACLE, body id per obstacle cell or -1)."""
    bx0, by0, bx1, by1 = scene.bounds
    m = res  # one cell of margin so the house is framed by void
    spec = GridSpec(bx0 - m, by0 - m, res, int(math.ceil((by1 - by0 + 2 * m) / res)),
                    int(math.ceil((bx1 - bx0 + 2 * m) / res)))
    jj, ii = np.meshgrid(np.arange(spec.cols), np.arange(spec.rows))
    xs = spec.x0 + (jj.ravel() + 0.5) * res
    ys = spec.y0 + (ii.ravel() + 0.5) * res
    client = scene.client
    # robots are not part of the map: park them below the floor while the rays run
    parked = [(b, client.getBasePositionAndOrientation(b)) for b in scene.agent_bodies]
    for b, _ in parked:
        client.resetBasePositionAndOrientation(b, [0, 0, -100], [0, 0, 0, 1])
    try:
        return _classify(scene, spec, xs, ys, res, robot_height)
    finally:
        for b, (pos, orn) in parked:
            client.resetBasePositionAndOrientation(b, pos, orn)


def _classify(scene: Scene, spec: GridSpec, xs: np.ndarray, ys: np.ndarray, res: float,
              robot_height: float) -> tuple[GridSpec, np.ndarray, np.ndarray]:
    n = len(xs)
    top = np.full(n, scene.height_limit)
    bottom = np.full(n, -0.2)
    client = scene.client
    ids, zs = _rays(client, np.stack([xs, ys, top], 1), np.stack([xs, ys, bottom], 1))
    cls = np.where(ids < 0, VOID, np.where(zs <= FLOOR_EPS, FLOOR, OBSTACLE)).astype(np.uint8)
    body = np.where(cls == OBSTACLE, ids, -1)
    high = np.nonzero((ids >= 0) & (zs > robot_height))[0]
    if len(high):
        half_h = (robot_height - FLOOR_EPS) / 2
        probe_col = client.createCollisionShape(p.GEOM_BOX, halfExtents=[res / 2, res / 2, half_h])
        probe = client.createMultiBody(0, probe_col, -1, [0, 0, -100])
        floors = set(scene.floor_bodies) | set(scene.agent_bodies)
        overhang = []
        lo_z = FLOOR_EPS + 0.001
        for k in high:
            x, y = xs[k], ys[k]
            client.resetBasePositionAndOrientation(probe, [x, y, FLOOR_EPS + half_h], [0, 0, 0, 1])
            hit = -1
            lo = [x - res / 2, y - res / 2, lo_z]
            hi = [x + res / 2, y + res / 2, robot_height]
            for b, _link in client.getOverlappingObjects(lo, hi) or ():
                if b == probe or b in floors:
                    continue
                if client.getClosestPoints(probe, b, 0.0):
                    hit = b
                    break
            if hit >= 0:
                cls[k], body[k] = OBSTACLE, hit
            else:
                overhang.append(k)
        client.removeBody(probe)
        if overhang:
            ov = np.array(overhang)
            ids2, zs2 = _rays(client, np.stack([xs[ov], ys[ov], np.full(len(ov), robot_height)], 1),
                              np.stack([xs[ov], ys[ov], np.full(len(ov), -0.2)], 1))
            cls[ov] = np.where(ids2 < 0, VOID, np.where(zs2 <= FLOOR_EPS, FLOOR, OBSTACLE))
            body[ov] = np.where(cls[ov] == OBSTACLE, ids2, -1)
    return spec, cls.reshape(spec.rows, spec.cols), body.reshape(spec.rows, spec.cols)


def navigable_mask(classes: np.ndarray, res: float, robot_radius: float) -> np.ndarray:
    """Floor cells whose centre is at least ``robot_radius`` (+ half a cell) from non-floor."""
    free = (classes == FLOOR).astype(np.uint8)
    padded = np.pad(free, 1)  # the grid's edge counts as non-floor
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1] * res
    return (free > 0) & (dist >= robot_radius + res / 2)


def _grid_graph(mask: np.ndarray, res: float) -> csr_matrix:
    """8-connected graph over ``mask`` cells; diagonals only where both side cells are free."""
    rows, cols = mask.shape
    idx = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    steps = [(0, 1, res), (1, 0, res), (1, 1, res * math.sqrt(2)), (1, -1, res * math.sqrt(2))]
    for di, dj, cost in steps:
        a = mask[max(0, -di):rows - max(0, di), max(0, -dj):cols - max(0, dj)]
        i0, j0 = max(0, -di), max(0, -dj)
        b = mask[i0 + di:i0 + di + a.shape[0], j0 + dj:j0 + dj + a.shape[1]]
        ok = a & b
        if di and dj:  # no corner cutting
            s1 = mask[i0 + di:i0 + di + a.shape[0], j0:j0 + a.shape[1]]
            s2 = mask[i0:i0 + a.shape[0], j0 + dj:j0 + dj + a.shape[1]]
            ok &= s1 & s2
        ia, ja = np.nonzero(ok)
        u = idx[ia + i0, ja + j0]
        v = idx[ia + i0 + di, ja + j0 + dj]
        src += [u, v]
        dst += [v, u]
        w += [np.full(len(u), cost)] * 2
    src_a = np.concatenate(src) if src else np.zeros(0, int)
    dst_a = np.concatenate(dst) if dst else np.zeros(0, int)
    w_a = np.concatenate(w) if w else np.zeros(0)
    return csr_matrix((w_a, (src_a, dst_a)), shape=(rows * cols, rows * cols))


class GroundTruth:
    """Occupancy, reachability, geodesic distance and pose sampling for one scene."""

    def __init__(self, scene: Scene | None, res: float, robot_radius: float,
                 robot_height: float, *, classes: np.ndarray | None = None,
                 spec: GridSpec | None = None, spawn_xy: tuple[float, float] | None = None
                 ) -> None:
        """Derive the ground truth of ``scene``, or wrap a hand-built ``classes`` grid."""
        if scene is not None:
            spec, classes, self.bodies = occupancy_grid(scene, res, robot_height)
            if spawn_xy is None and scene.spawn is not None:
                spawn_xy = scene.spawn[:2]
        else:
            assert classes is not None and spec is not None, "hand-built grids need spec"
            self.bodies = np.full(classes.shape, -1)
        self.spec: GridSpec = spec
        self.classes = classes
        self.res = res
        self.robot_radius = robot_radius
        self.navigable = navigable_mask(classes, res, robot_radius)
        n_lab, labels = cv2.connectedComponents(self.navigable.astype(np.uint8), connectivity=8)
        if n_lab <= 1:
            raise ValueError("scene has no navigable floor for this robot radius")
        if spawn_xy is not None:
            ci = self.nearest_navigable(*spawn_xy, mask=self.navigable)
            label = labels[ci]
        else:
            counts = np.bincount(labels.ravel())
            counts[0] = 0
            label = int(np.argmax(counts))
        self.reachable = labels == label
        self.n_components = n_lab - 1
        self._graph = _grid_graph(self.reachable, res)
        self._fields: dict[int, np.ndarray] = {}

    # -- cells --------------------------------------------------------------------------
    def nearest_navigable(self, x: float, y: float, mask: np.ndarray | None = None,
                          max_dist: float = 1.0) -> tuple[int, int]:
        """The cell of ``mask`` (default: reachable) nearest to (x, y), within ``max_dist``."""
        mask = self.reachable if mask is None else mask
        i, j = self.spec.cell(x, y)
        if self.spec.inside(i, j) and mask[i, j]:
            return i, j
        r = int(math.ceil(max_dist / self.res))
        i0, i1 = max(0, i - r), min(self.spec.rows, i + r + 1)
        j0, j1 = max(0, j - r), min(self.spec.cols, j + r + 1)
        sub = mask[i0:i1, j0:j1]
        ii, jj = np.nonzero(sub)
        if len(ii) == 0:
            raise ValueError(f"no navigable cell within {max_dist} m of ({x:.2f}, {y:.2f})")
        d = (ii + i0 - i) ** 2 + (jj + j0 - j) ** 2
        k = int(np.argmin(d))
        return int(ii[k] + i0), int(jj[k] + j0)

    def is_reachable(self, x: float, y: float) -> bool:
        i, j = self.spec.cell(x, y)
        return self.spec.inside(i, j) and bool(self.reachable[i, j])

    # -- geodesic -----------------------------------------------------------------------
    def distance_field(self, x: float, y: float) -> np.ndarray:
        """Geodesic distance (m) from every cell to (x, y); inf where unreachable. Cached."""
        i, j = self.nearest_navigable(x, y)
        key = i * self.spec.cols + j
        if key not in self._fields:
            if len(self._fields) > 256:
                self._fields.clear()
            d = dijkstra(self._graph, directed=False, indices=key)
            d = d.reshape(self.spec.rows, self.spec.cols)
            d[~self.reachable] = np.inf
            self._fields[key] = d
        return self._fields[key]

    @property
    def snap_radius(self) -> float:
        """How far a query point may lie from the reachable area and still be snapped onto it:
        a robot standing against furniture has its centre just outside the conservative
        navigable mask; anything farther is elsewhere (behind a wall, in another pocket)."""
        return self.robot_radius + 2 * self.res

    def geodesic(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        """Shortest navigable path length in metres between two world points; inf when
        either lies farther than :attr:`snap_radius` from the reachable area."""
        try:
            i, j = self.nearest_navigable(*a, max_dist=self.snap_radius)
            bi, bj = self.nearest_navigable(*b, max_dist=self.snap_radius)
        except ValueError:
            return math.inf
        field = self.distance_field(*self.spec.center(bi, bj))
        return float(field[i, j])

    # -- sampling -----------------------------------------------------------------------
    def sample_pose(self, rng: np.random.Generator) -> tuple[float, float, float]:
        """A uniformly random reachable (x, y) cell centre and a uniform yaw."""
        ii, jj = np.nonzero(self.reachable)
        k = int(rng.integers(len(ii)))
        x, y = self.spec.center(int(ii[k]), int(jj[k]))
        return x, y, float(rng.uniform(-math.pi, math.pi))

    def open_point(self) -> tuple[float, float]:
        """The reachable cell farthest from any obstacle (a safe default spawn)."""
        dist = cv2.distanceTransform(self.reachable.astype(np.uint8), cv2.DIST_L2, 5)
        i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
        return self.spec.center(int(i), int(j))


class Coverage:
    """Paper §IV's coverage metric: fraction of reachable cells visited so far.

    Cells are ``cell`` metres (0.25 by default); a coarse cell counts as reachable when any
    reachable fine cell lies in it.
    """

    def __init__(self, gt: GroundTruth, cell: float = 0.25) -> None:
        self.cell = cell
        s = gt.spec
        self.x0, self.y0 = s.x0, s.y0
        ii, jj = np.nonzero(gt.reachable)
        xs = s.x0 + (jj + 0.5) * s.res
        ys = s.y0 + (ii + 0.5) * s.res
        self.rows = int(math.ceil(s.rows * s.res / cell)) + 1
        self.cols = int(math.ceil(s.cols * s.res / cell)) + 1
        self.reachable = np.zeros((self.rows, self.cols), bool)
        ri, ci = ((ys - self.y0) // cell).astype(int), ((xs - self.x0) // cell).astype(int)
        self.reachable[ri, ci] = True
        self.visited = np.zeros_like(self.reachable)
        self.total = int(self.reachable.sum())

    def visit(self, x: float, y: float) -> None:
        i, j = int((y - self.y0) // self.cell), int((x - self.x0) // self.cell)
        if 0 <= i < self.rows and 0 <= j < self.cols and self.reachable[i, j]:
            self.visited[i, j] = True

    @property
    def value(self) -> float:
        return float(self.visited.sum()) / max(1, self.total)
