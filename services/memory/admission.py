"""Node admission and localization distances (paper §III-B), as pure functions.

For an observation o with pose P and feature f, and a node j:

* C^e_j = ||P - P_j||, the Euclidean distance of positions (x, y, z; Eq. 1). Heading is left
  to the visual term: the yaw component of P is an angle, not a length, and two views from
  one spot that look alike *are* the same view.
* C^s_j = -cos(f, f_j), the negative cosine similarity of features, in [-1, 1].

**Admission rule (ours; the paper's text is ambiguous).** Eq. 1's C^e and the text's
"C^e + a*C^s < d_p" can be read as one linear test, but with the paper's a = 0.2 the visual
term moves the sum by at most 0.4 m, so *no* view at a visited spot could ever become a node
(turning around would add nothing) and two rooms 0.5 m apart through a wall would merge. The
paper's own motivation ("two adjacent bedrooms may be close in Euclidean distance, but they are
two distinguished instances") and its sentence "we append ... only if both ... scores exceed a
threshold" ask for a conjunction instead:

    o is *redundant* iff some node j has  C^e_j < d_e  AND  C^s_j < d_s
    (it is near a node in pose AND looks like it), and o becomes a node iff it is not redundant
    and its semantic score passes (C^o >= d_c).

So a node stands for a place-and-view; the graph keeps the invariant that no two nodes are
both within d_e of each other and more similar than -d_s (tested). a enters through
localization, which uses the paper's combined distance D_j = C^e_j + a*C^s_j: an actor moves
to argmin_j D_j when D_j < d_locate. Choosing d_locate >= d_e + a*d_s (0.83 m with the paper's
values, our default) makes the two rules agree: any observation declined as redundant has a
node with D_j < d_e + a*d_s <= d_locate, so it is always localized - nothing the graph declines
is left unrepresented.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dgmem.services.memory.graph import Graph


@dataclass(frozen=True)
class Neighbourhood:
    """The nodes within ``radius`` of an observation's position, with C^e and C^s to each."""

    ids: np.ndarray     # (k,) node ids
    e: np.ndarray       # (k,) C^e, metres
    s: np.ndarray       # (k,) C^s = -cos

    def combined(self, alpha: float) -> np.ndarray:
        """D_j = C^e_j + alpha * C^s_j (paper §III-B)."""
        return self.e + alpha * self.s


def neighbourhood(graph: Graph, feature: np.ndarray, pose: np.ndarray, radius: float
                  ) -> Neighbourhood:
    """C^e and C^s to every node within ``radius`` metres (found through the pose grid)."""
    ids = graph.grid.near(float(pose[0]), float(pose[1]))
    if len(ids) == 0:
        empty = np.zeros(0)
        return Neighbourhood(ids, empty, empty)
    e = np.linalg.norm(graph.poses[ids, :3] - pose[:3], axis=1)
    keep = e < radius
    ids, e = ids[keep], e[keep]
    s = -(graph.features[ids] @ feature).astype(np.float64)
    return Neighbourhood(ids, e, s)


def violates(e: np.ndarray | float, s: np.ndarray | float, d_e: float, d_s: float
             ) -> np.ndarray | bool:
    """True where a (C^e, C^s) pair makes an observation redundant: near AND alike."""
    return (np.asarray(e) < d_e) & (np.asarray(s) < d_s)


def is_redundant(nb: Neighbourhood, d_e: float, d_s: float) -> bool:
    """The admission rule above: does some node cover this place-and-view already?"""
    return bool(np.any(violates(nb.e, nb.s, d_e, d_s)))


def best_match(nb: Neighbourhood, alpha: float) -> tuple[int | None, float]:
    """(node, D) of the lowest combined distance, or (None, inf) with no node near."""
    if len(nb.ids) == 0:
        return None, float("inf")
    d = nb.combined(alpha)
    k = int(np.argmin(d))
    return int(nb.ids[k]), float(d[k])


def search_radius(d_e: float, d_locate: float, alpha: float) -> float:
    """No node farther than this in pose can matter: admission looks within d_e, and D < d_locate
    needs C^e < d_locate - alpha * C^s <= d_locate + alpha."""
    return max(d_e, d_locate + alpha)
