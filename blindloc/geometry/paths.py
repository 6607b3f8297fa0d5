"""Motion geometry in C: ray shooting and the first leg of Euclidean shortest paths.

A shortest path between two points of a polygon with holes bends only at reflex vertices. The
visibility graph of C's reflex vertices and its all-pairs distances are computed once per map
(:func:`path_graph`); a query then needs only what each of its two points sees.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from blindloc.geometry.cspace import CSpace

#: C is grown by this much (metres) for segment tests: boundary points computed in floating
#: point sit a hair outside C, and a segment along a wall must still count as inside.
SLACK = 1e-7


@dataclass(frozen=True)
class PathGraph:
    """Reflex vertices of C and the shortest-path distances between them.

    Attributes
    ----------
    points : ndarray of shape (R, 2)
        Reflex vertices (interior angle > pi), metres.
    dist : ndarray of shape (R, R)
        Length of the shortest path in C between each pair (inf if none).
    """

    points: NDArray[np.float64]
    dist: NDArray[np.float64]


class Geometry:
    """C prepared for repeated segment and ray queries (not a value: holds shapely state)."""

    def __init__(self, cspace: CSpace, graph: PathGraph) -> None:
        self.cspace = cspace
        self.graph = graph
        self.inside = cspace.polygon().buffer(SLACK, join_style="mitre")
        shapely.prepare(self.inside)
        self.strict = cspace.polygon()
        shapely.prepare(self.strict)
        a, b, _ = cspace.edges()
        self.a, self.e = a, b - a

    def sees(self, q: NDArray[np.float64], points: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each segment from ``q`` to ``points`` lies in C."""
        if len(points) == 0:
            return np.zeros(0, dtype=bool)
        segs = shapely.linestrings(np.stack([np.broadcast_to(q, points.shape), points], axis=1))
        return np.asarray(shapely.covers(self.inside, segs), dtype=bool)

    def route(self, q1: NDArray[np.float64], q2: NDArray[np.float64]
              ) -> tuple[float, NDArray[np.float64] | None]:
        """Length of the shortest path in C from q1 to q2, and the end of its first leg.

        The end is q2 itself when q2 is in sight, else a reflex vertex; ``(inf, None)`` when
        there is no path, ``(0, None)`` when the points coincide.
        """
        d = q2 - q1
        if np.hypot(*d) < 1e-12:
            return 0.0, None
        if self.sees(q1, q2[None])[0]:
            return float(np.hypot(*d)), q2
        pts = self.graph.points
        from1 = self.sees(q1, pts)
        to2 = self.sees(q2, pts)
        gap1 = np.hypot(*(pts - q1).T)
        from1 &= gap1 > 1e-9
        if not from1.any() or not to2.any():
            return float("inf"), None
        tail = np.where(to2, np.hypot(*(pts - q2).T), np.inf)
        rest = np.min(self.graph.dist[np.ix_(from1, to2)] + tail[to2][None, :], axis=1)
        total = gap1[from1] + rest
        best = int(np.argmin(total))
        if not np.isfinite(total[best]):
            return float("inf"), None
        return float(total[best]), pts[np.flatnonzero(from1)[best]]

    def distances(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Shortest-path lengths in C between every pair of ``points``.

        Parameters
        ----------
        points : ndarray of shape (n, 2)
            Points of C (cell midpoints, say), metres.

        Returns
        -------
        ndarray of shape (n, n)
            Symmetric, zero on the diagonal, inf between points with no path.
        """
        n = len(points)
        pts = self.graph.points
        out = np.full((n, n), np.inf)
        to_graph = np.full((n, len(pts)), np.inf)
        for a in range(n):
            seen = self.sees(points[a], pts)
            to_graph[a, seen] = np.hypot(*(pts[seen] - points[a]).T)
            rest = points[a + 1:]
            seen = self.sees(points[a], rest)
            out[a, a + 1:][seen] = np.hypot(*(rest[seen] - points[a]).T)
        out = np.minimum(out, out.T)
        np.fill_diagonal(out, 0.0)
        if len(pts):
            for a0 in range(0, n, 32):
                # Paths that bend: first leg to a reflex vertex, graph, last leg from one.
                via = np.min(to_graph[a0:a0 + 32, :, None] + self.graph.dist[None], axis=1)
                bent = np.min(via[:, None, :] + to_graph[None, :, :], axis=2)
                np.minimum(out[a0:a0 + 32], bent, out=out[a0:a0 + 32])
            out = np.minimum(out, out.T)   # the two summation orders round differently
        return np.asarray(out, dtype=np.float64)

    def first_leg(self, q1: NDArray[np.float64], q2: NDArray[np.float64]) -> float | None:
        """Heading (radians) of the first leg of the shortest path in C from q1 to q2.

        Returns None when q1 and q2 coincide or no path exists.
        """
        _, a = self.route(q1, q2)
        if a is None:
            return None
        return float(np.arctan2(a[1] - q1[1], a[0] - q1[0]))

    def shoot(self, q: NDArray[np.float64], heading: float) -> NDArray[np.float64]:
        """First boundary point along ``heading`` from the boundary point ``q``.

        The point itself when the heading points into its own wall (out of C).
        """
        d = np.array([np.cos(heading), np.sin(heading)])
        if not self.strict.contains(shapely.Point(q + 1e-6 * d)):
            return q
        r = self.a - q
        denom = d[0] * self.e[:, 1] - d[1] * self.e[:, 0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            s = (r[:, 0] * self.e[:, 1] - r[:, 1] * self.e[:, 0]) / denom
            t = (r[:, 0] * d[1] - r[:, 1] * d[0]) / denom
        # An edge (numerically) parallel to the ray is skipped, not hit at rounding noise.
        parallel = np.abs(denom) <= 1e-12 * np.hypot(self.e[:, 0], self.e[:, 1])
        ok = ~parallel & (s > 1e-9) & (t >= -1e-12) & (t <= 1 + 1e-12)
        if not ok.any():
            return q
        return np.asarray(q + d * float(np.min(np.where(ok, s, np.inf))), dtype=np.float64)


def reflex_vertices(cspace: CSpace) -> NDArray[np.float64]:
    """Vertices of C where the boundary turns right (interior on the left): reflex corners."""
    out = []
    for ring in cspace.rings:
        prev, nxt = np.roll(ring, 1, axis=0), np.roll(ring, -1, axis=0)
        a, b = ring - prev, nxt - ring
        out.append(ring[a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0] < 0])
    return np.concatenate(out) if out else np.empty((0, 2))


def path_graph(cspace: CSpace) -> PathGraph:
    """Build the reflex-vertex visibility graph of C and its all-pairs distances.

    Parameters
    ----------
    cspace : CSpace
        The configuration space.

    Returns
    -------
    PathGraph
        The reflex vertices and the shortest-path distances between them.
    """
    pts = reflex_vertices(cspace)
    n = len(pts)
    if n == 0:
        return PathGraph(points=pts, dist=np.zeros((0, 0)))
    inside = cspace.polygon().buffer(SLACK, join_style="mitre")
    shapely.prepare(inside)
    i, j = np.triu_indices(n, k=1)
    segs = shapely.linestrings(np.stack([pts[i], pts[j]], axis=1))
    ok = np.asarray(shapely.covers(inside, segs), dtype=bool)
    i, j = i[ok], j[ok]
    w = np.hypot(*(pts[i] - pts[j]).T)
    graph = csr_matrix((np.concatenate([w, w]), (np.concatenate([i, j]),
                                                  np.concatenate([j, i]))), shape=(n, n))
    dist = shortest_path(graph, method="D", directed=False)
    pts.setflags(write=False)
    dist.setflags(write=False)
    return PathGraph(points=pts, dist=dist)
