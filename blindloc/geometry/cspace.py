"""Configuration space C of a disk robot: W eroded by the robot radius, rings normalized.

Erosion is shapely's negative buffer. Its round joins are circular arcs around vertices of W;
we re-cut each arc into equal segments between epsilon/2 and epsilon long, so that a rounded
corner gives a few cells, not a fan of sub-millimetre slivers.

Outlines traced from pixels (ROS maps) still leave edges of a fraction of a millimetre, and
cells as short. So the two ends of every edge shorter than ``MERGE_FRACTION * epsilon``
(epsilon / 20: 2.5 mm at epsilon 0.05) become one vertex, shortest edge first, unless that
would make C invalid or change its topology (then the edge stays): C's boundary moves by less
than the tolerance, and no edge, hence no cell, is shorter than it.

When the erosion splits the free space into pieces the robot cannot travel between, one is
kept: the piece holding the ``region`` point, or else the largest; the others are listed in
:attr:`CSpace.dropped`. Without a region the choice must be clear: a second piece of at
least :data:`ABOUT_AS_LARGE` of the largest one's area is an error that names the pieces.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from blindloc.errors import MapError
from blindloc.geometry.maps import Map
from blindloc.geometry.pieces import Piece, choose_piece

#: Grid, metres, that C's vertices are snapped to (removes slits and pinches thinner than it).
SNAP = 1e-9
#: C's vertices closer than this fraction of epsilon along an edge are merged into one, so
#: that no edge, hence no cell, is shorter than epsilon / 20 (2.5 mm at epsilon 0.05).
MERGE_FRACTION = 1 / 20

@dataclass(frozen=True)
class CSpace:
    """The free configuration space C, a polygon with holes.

    Attributes
    ----------
    rings : tuple of ndarray of shape (n_r, 2)
        ``rings[0]`` is the outer ring (counter-clockwise), the rest are holes (clockwise), so
        the interior is on the left of every edge. No duplicate or collinear vertices.
    robot_radius : float
        Radius in metres the map was eroded by.
    epsilon : float
        Half the largest cell length, metres; arcs were cut into segments no longer than it.
    dropped : tuple of Piece
        The pieces of free space the robot could not reach from this one, largest first.
    """

    rings: tuple[NDArray[np.float64], ...]
    robot_radius: float
    epsilon: float
    dropped: tuple[Piece, ...] = ()

    def polygon(self) -> Polygon:
        """Return C as a shapely polygon."""
        return Polygon(self.rings[0], list(self.rings[1:]))

    def edges(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Return every edge of C.

        Returns
        -------
        start, end : ndarray of shape (E, 2)
            Edge endpoints, ring by ring, in ring order (interior on the left).
        ring : ndarray of shape (E,)
            Index of the ring each edge belongs to.
        """
        start = np.concatenate(self.rings)
        end = np.concatenate([np.roll(r, -1, axis=0) for r in self.rings])
        ring = np.concatenate([np.full(len(r), i, dtype=np.int64)
                               for i, r in enumerate(self.rings)])
        return start, end, ring

    @property
    def vertices(self) -> NDArray[np.float64]:
        """All vertices of C, ndarray of shape (V, 2)."""
        return np.concatenate(self.rings)


def configuration_space(world: Map, epsilon: float,
                        region: tuple[float, float] | None = None) -> CSpace:
    """Erode a map by its robot radius, keep one piece, and normalize the rings.

    Parameters
    ----------
    world : Map
        The workspace W.
    epsilon : float
        Cell half-length in metres; arcs become segments between epsilon/2 and epsilon long.
    region : tuple of float, optional
        A point (metres) in the piece of free space to keep when the erosion splits it;
        by default the largest piece, unless another is about as large.

    Returns
    -------
    CSpace
        C with the outer ring counter-clockwise and holes clockwise.

    Raises
    ------
    MapError
        When the erosion leaves no free space, when ``region`` is in no piece, or when it
        splits the free space into pieces of which more than one is large and no
        ``region`` chooses.
    """
    if not (epsilon > 0 and math.isfinite(epsilon)):
        raise MapError(world.source, f"epsilon must be a positive number of metres, got {epsilon}")
    w = world.polygon()
    r = world.robot_radius
    tol = 0.0
    if r == 0:
        free = w
    else:
        # Fine arcs first (chords << epsilon), re-cut below to the size we want.
        quad_segs = max(8, math.ceil(r * math.pi / 2 / (epsilon / 8)))
        free = w.buffer(-r, quad_segs=quad_segs, join_style="round")
        # A vertex where two fine arcs cross lies on a chord, inside its circle by at most
        # the chord's sagitta: that is how far from the circle a vertex may be and count.
        tol = 1.01 * r * (1 - math.cos(math.pi / 4 / quad_segs)) + 1e-9
        # Snap to a nanometre grid: a wall exactly 2r from an obstacle otherwise leaves, by
        # rounding, a slit 1e-16 m wide that rays cannot see and cells cannot leave.
        free = shapely.set_precision(free, SNAP)
    if free.is_empty or free.area <= 0:
        raise MapError(world.source, f"a robot of radius {r:g} m leaves no free space in this map")
    free, dropped = choose_piece(free, region, world.source, r)
    free = orient(free, sign=1.0)
    centres = np.concatenate([world.outer, *world.holes]) if r > 0 else np.empty((0, 2))
    for mitre in (True, False):
        rings = tuple(_clean(_recut_arcs(np.asarray(ring.coords)[:-1], centres, r, epsilon,
                                         tol + SNAP, mitre))
                      for ring in [free.exterior, *free.interiors])
        poly = Polygon(rings[0], list(rings[1:]))
        if poly.is_valid and all(len(x) >= 3 for x in rings):
            break
    else:
        raise MapError(world.source, "could not build a valid configuration space "
                                     f"(robot radius {r:g} m, epsilon {epsilon:g} m)")
    rings = _merge_short_edges(rings, MERGE_FRACTION * epsilon)
    for ring in rings:
        ring.setflags(write=False)
    return CSpace(rings=rings, robot_radius=r, epsilon=epsilon, dropped=dropped)


def _recut_arcs(ring: NDArray[np.float64], centres: NDArray[np.float64], r: float,
                epsilon: float, tol: float, mitre: bool) -> NDArray[np.float64]:
    """Re-cut each run of ring vertices that lies on the circle of radius r around a vertex of W.

    A run may share its end vertex with the next run (where two arcs, or an arc and an
    offset wall, cross): the crossing belongs to both, so no partial chord is left over.
    """
    n = len(ring)
    if len(centres) == 0 or n < 3:
        return ring
    tree = shapely.STRtree(shapely.points(centres))
    vi, ci = tree.query(shapely.points(ring), predicate="dwithin", distance=r + tol)
    d = np.hypot(*(ring[vi] - centres[ci]).T)
    on = np.abs(d - r) <= tol
    vi, ci = vi[on], ci[on]
    runs: list[tuple[int, int, int]] = []   # (first vertex, length in edges, centre)
    for c in np.unique(ci):
        idx = np.sort(vi[ci == c])
        breaks = np.flatnonzero(np.diff(idx) != 1)
        starts = np.concatenate([[0], breaks + 1])
        stops = np.concatenate([breaks, [len(idx) - 1]])
        groups = [(int(idx[a]), int(idx[b])) for a, b in zip(starts, stops, strict=True)]
        if len(groups) > 1 and groups[0][0] == 0 and groups[-1][1] == n - 1:
            groups = [(groups[-1][0], groups[0][1] + n)] + groups[1:-1]
        runs += [(a, b - a, int(c)) for a, b in groups if b > a and b - a < n]
    if not runs:
        return ring
    interior = np.zeros(n, dtype=bool)
    for a, length, _ in runs:
        interior[(a + np.arange(1, length)) % n] = True
    if interior.all():
        return ring
    start = int(np.flatnonzero(~interior)[0])
    by_start: dict[int, tuple[int, int]] = {}
    for a, length, c in runs:
        key = (a - start) % n
        if key not in by_start or by_start[key][0] < length:
            by_start[key] = (length, c)
    shared = {(a + length - start) % n for a, length, _ in runs} & set(by_start)
    ring = np.roll(ring, -start, axis=0)
    out: list[NDArray[np.float64]] = []
    j = 0
    while j < n:
        if j not in by_start:
            out.append(ring[j])
            j += 1
            continue
        length, c = by_start[j]
        end = j + length
        run = ring[np.arange(j, end + 1) % n]
        # A tiny arc between two tangent walls becomes their mitre; elsewhere its chord.
        tangent = mitre and j not in shared and end % n not in by_start
        out.extend(_arc(run, centres[c], r, epsilon, tangent)[:-1])
        j = end
    return np.array(out)


def _arc(run: NDArray[np.float64], centre: NDArray[np.float64], r: float, epsilon: float,
         mitre: bool) -> list[NDArray[np.float64]]:
    """Points replacing an arc run, its first and last point included."""
    angles = np.arctan2(run[:, 1] - centre[1], run[:, 0] - centre[0])
    sweep = float(np.angle(np.exp(1j * np.diff(angles))).sum())
    length = abs(sweep) * r
    a0 = float(angles[0])
    if length < epsilon / 2:
        if mitre and abs(sweep) < math.pi / 2:
            # The tangents at the arc's ends meet just outside it: one vertex, no sliver.
            mid = a0 + sweep / 2
            d = r / math.cos(sweep / 2)
            return [centre + d * np.array([math.cos(mid), math.sin(mid)]), run[-1]]
        return [run[0], run[-1]]
    count = math.ceil(length / epsilon)
    t = a0 + sweep * np.arange(count + 1) / count
    pts = centre + r * np.stack([np.cos(t), np.sin(t)], axis=1)
    pts[0], pts[-1] = run[0], run[-1]
    return list(pts)


def _clean(ring: NDArray[np.float64]) -> NDArray[np.float64]:
    """Drop duplicate, collinear and spike vertices until none is left."""
    pts = np.asarray(ring, dtype=np.float64)
    while len(pts) >= 3:
        prev = np.roll(pts, 1, axis=0)
        nxt = np.roll(pts, -1, axis=0)
        a, b = pts - prev, nxt - pts
        la, lb = np.hypot(*a.T), np.hypot(*b.T)
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        dup = la <= SNAP
        # Within a few snapping steps of the line through its neighbours (or folding back).
        chord = np.hypot(*(a + b).T)
        flat = (np.abs(cross) <= 4 * SNAP * np.maximum(chord, 1e-300)) | (
            np.abs(cross) <= 1e-12 * np.maximum(la * lb, 1e-300))
        bad = dup | flat
        if not bad.any():
            break
        # Remove one vertex of each bad run per pass, so neighbours are re-judged.
        first = np.flatnonzero(bad & ~np.roll(bad, 1))
        drop = first if len(first) else np.flatnonzero(bad)[:1]
        pts = np.delete(pts, drop, axis=0)
    return np.ascontiguousarray(pts)


def _merge_short_edges(rings: tuple[NDArray[np.float64], ...],
                       tol: float) -> tuple[NDArray[np.float64], ...]:
    """Merge the two ends of every edge shorter than ``tol``, keeping C valid and its topology.

    Shortest edge first, its ends become one point: whichever of its midpoint and its two
    ends moves the boundary least (sweeps the least area). A choice is refused when a new
    edge would cross or touch another edge or fold back onto its neighbour, when it would
    sweep over another vertex (a hole could jump out of C that way), or when it would leave
    a ring with no area; rings keep 3 vertices at least. An edge whose every choice is
    refused stays. Should the result not be a valid polygon after all, ``rings`` is returned.
    """
    sizes = [len(r) for r in rings]
    pts = np.concatenate(rings)
    n = len(pts)
    first = np.concatenate([[0], np.cumsum(sizes)])
    after = np.arange(1, n + 1)
    after[first[1:] - 1] = first[:-1]
    length = np.hypot(*(pts[after] - pts).T)
    if not (length < tol).any():
        return rings   # the usual case costs one pass over the edges
    # Each ring is a linked list; edge v runs from vertex v to nxt[v].
    nxt = after.tolist()
    prv = [0] * n
    for v, w in enumerate(nxt):
        prv[w] = v
    ring_of = np.repeat(np.arange(len(rings)), sizes).tolist()
    count = list(sizes)
    alive = np.ones(n, dtype=bool)
    # The tree holds the edges as they were when it was built; edges changed since then
    # (``moved``) are checked as well, and once there are many the tree is rebuilt.
    index = _EdgeIndex(pts, nxt, alive)
    heap = [(float(length[v]), v, nxt[v]) for v in np.flatnonzero(length < tol).tolist()]
    heapq.heapify(heap)
    while heap:
        d, i, j = heapq.heappop(heap)
        if not (alive[i] and alive[j] and nxt[i] == j) or count[ring_of[i]] <= 3 \
                or d != float(np.hypot(*(pts[j] - pts[i]))):
            continue   # gone, too small a ring, or a stale entry of an edge queued again
        quad = (prv[i], i, j, nxt[j])
        for q in _merge_choices(pts, quad):
            if _merge_fits(pts, nxt, prv, index, quad, q, count[ring_of[i]] - 1):
                break
        else:
            continue
        p, _, _, nn = quad
        pts[i] = q
        alive[j] = False
        nxt[i], prv[nn] = nn, i
        count[ring_of[i]] -= 1
        index.moved(p, i)
        for a, b in ((p, i), (i, nn)):
            e = float(np.hypot(*(pts[b] - pts[a])))
            if e < tol:
                heapq.heappush(heap, (e, a, b))
    out = []
    for r in range(len(rings)):
        v = int(first[r]) + int(np.argmax(alive[first[r]:first[r + 1]]))
        walk = [v]
        while nxt[walk[-1]] != v:
            walk.append(nxt[walk[-1]])
        out.append(_clean(pts[walk]))
    merged = tuple(out)
    if all(len(x) >= 3 and _area(x) * _area(y) > 0 for x, y in zip(merged, rings, strict=True)) \
            and Polygon(merged[0], list(merged[1:])).is_valid:
        return merged
    return rings


class _EdgeIndex:
    """An STRtree of ring edges that tolerates edits: changed edges are kept on the side."""

    def __init__(self, pts: NDArray[np.float64], nxt: list[int], alive: NDArray[np.bool_]):
        self.pts, self.nxt, self.alive = pts, nxt, alive
        self._build()

    def _build(self) -> None:
        self.ids = np.flatnonzero(self.alive)
        ends = np.asarray(self.nxt, dtype=np.int64)[self.ids]
        self.tree = shapely.STRtree(shapely.linestrings(
            np.stack([self.pts[self.ids], self.pts[ends]], axis=1)))
        self.changed: set[int] = set()

    def moved(self, *edges: int) -> None:
        """Note edges whose geometry changed."""
        self.changed.update(edges)
        # A rebuild costs about as much as scanning this many changed edges a few hundred times.
        if len(self.changed) > 64 + len(self.ids) // 32:
            self._build()

    def near(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.int64]:
        """Live edges whose bounding box may meet the box (lo, hi)."""
        found = self.ids[self.tree.query(shapely.box(*lo, *hi))]
        extra = np.fromiter(self.changed, dtype=np.int64, count=len(self.changed))
        a, b = self.pts[extra], self.pts[[self.nxt[v] for v in extra.tolist()]]
        meets = np.all((np.minimum(a, b) <= hi) & (np.maximum(a, b) >= lo), axis=1)
        both = np.union1d(found, extra[meets])
        return np.asarray(both[self.alive[both]], dtype=np.int64)


def _merge_choices(pts: NDArray[np.float64],
                   quad: tuple[int, int, int, int]) -> list[NDArray[np.float64]]:
    """Return the points that may replace edge (i, j) of the path p, i, j, nn, best first."""
    path = pts[list(quad)]
    choices = [(path[1] + path[2]) / 2, path[1].copy(), path[2].copy()]
    return sorted(choices, key=lambda q: float(np.abs(_cross(path[:-1] - q, path[1:] - q)).sum()))


def _merge_fits(pts: NDArray[np.float64], nxt: list[int], prv: list[int], index: _EdgeIndex,
                quad: tuple[int, int, int, int], q: NDArray[np.float64], left: int) -> bool:
    """Whether the path p, i, j, nn may become p, q, nn (``left`` vertices in the ring)."""
    p, i, j, nn = quad
    path = pts[list(quad)]
    u, w = path[0] - q, path[3] - q
    if min(np.hypot(*u), np.hypot(*w)) <= SNAP or _folds(u, w):
        return False
    if left == 3 and abs(float(_cross(u, w))) <= SNAP * max(np.hypot(*u), np.hypot(*w)):
        return False   # a triangle with (next to) no area
    near = index.near(np.min([*path, q], axis=0), np.max([*path, q], axis=0))
    near = near[(near != p) & (near != i) & (near != j)]
    pp, nnn = prv[p], nxt[nn]
    # A neighbouring edge meets a new one at their shared vertex only: no folding back.
    if _folds(pts[pp] - path[0], q - path[0]) or _folds(pts[nnn] - path[3], q - path[3]):
        return False
    ends = np.array([nxt[e] for e in near.tolist()], dtype=np.int64)
    # No vertex may lie in the area swept between the old path and the new (the fan from q):
    # a vertex there would change sides, and a hole wholly inside would leave C.
    verts = np.concatenate([near, ends])
    c = pts[verts[(verts != p) & (verts != i) & (verts != j) & (verts != nn)]]
    for s, t in zip(path[:-1], path[1:], strict=True):
        area = float(_cross(s - q, t - q))
        if area != 0:
            g = np.sign(area)
            inside = (g * _cross(s - q, c - q) >= 0) & (g * _cross(t - s, c - s) >= 0) \
                & (g * _cross(q - t, c - t) >= 0)
            if inside.any():
                return False
    # Then no edge can cross a new one without an end in that area; shapely's exact test
    # also catches what rounding let through above. A neighbour meets its new edge at their
    # shared vertex (checked above): it is left out.
    lines = shapely.linestrings(np.concatenate([
        [[path[0], q], [q, path[3]]], np.stack([pts[near], pts[ends]], axis=1)]))
    hit = shapely.intersects(lines[:2, None], lines[None, 2:])
    return not (np.any(hit[0] & (near != pp)) or np.any(hit[1] & (near != nn)))


def _cross(u: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return the cross products u x w, row by row."""
    return np.asarray(u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0])


def _folds(u: NDArray[np.float64], w: NDArray[np.float64]) -> bool:
    """Whether two edges leaving one vertex along u and w overlap (point the same way)."""
    return bool(np.dot(u, w) > 0 and abs(float(_cross(u, w)))
                <= 4 * SNAP * max(np.hypot(*u), np.hypot(*w)))


def _area(ring: NDArray[np.float64]) -> float:
    """Signed area of a ring (positive when counter-clockwise)."""
    return float(_cross(ring, np.roll(ring, -1, axis=0)).sum() / 2)
