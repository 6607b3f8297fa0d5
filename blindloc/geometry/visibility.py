"""Angular visibility profiles: for each cell, which cell a straight drive reaches at each heading.

For the midpoint m_i of cell i the inward half-plane of headings (width pi) is cut at sorted
breakpoints; inside each interval the first cell a ray meets is constant. The profile is the
whole of Algorithm 1's geometry, computed once per map; a stage of the belief update then only
integrates the heading density over the intervals (see :mod:`blindloc.belief.cell`).

Construction, per source midpoint: the edges it may see come first, from a triangular
expansion
(:mod:`~blindloc.geometry.expansion`: a superset, by a margin, of those some ray meets first).
The directions to their vertices cut the half-plane into wedges inside which the first edge
hit is constant, so one ray per wedge finds it; the cell endpoints on that edge that fall
inside the wedge are then its only other breakpoints. An edge no ray meets first changes
nothing but adds wedges, so the work follows what the source sees, not the size of the map.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.expansion import Triangulation, seen_edges, triangulate

#: Intervals narrower than this (radians) are dropped: they carry no measurable mass.
MIN_WIDTH = 1e-12
HALF_PI = np.pi / 2


@dataclass(frozen=True)
class Profiles:
    """Visibility profiles of every cell, in flat CSR-like arrays.

    The intervals of source cell ``i`` are ``offsets[i]:offsets[i + 1]``, sorted, disjoint,
    inside ``[phi_i - pi/2, phi_i + pi/2]`` where ``phi_i`` is the cell's inward normal angle.

    Attributes
    ----------
    offsets : ndarray of shape (m + 1,)
        Start of each source's intervals.
    lo, hi : ndarray of shape (T,)
        Interval bounds: absolute headings in radians (counter-clockwise from +x), not wrapped,
        so that ``lo < hi`` and both lie within pi/2 of the source's normal angle.
    target : ndarray of shape (T,)
        The cell a drive with heading in ``(lo, hi)`` stops on.
    normal_angle : ndarray of shape (m,)
        Inward normal angle ``phi_i`` of each source cell, radians in (-pi, pi].
    """

    offsets: NDArray[np.int64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    target: NDArray[np.int32]
    normal_angle: NDArray[np.float64]

    def __len__(self) -> int:
        """Return the number of source cells m."""
        return len(self.normal_angle)

    @property
    def source(self) -> NDArray[np.int64]:
        """Source cell of each interval, shape (T,)."""
        return np.repeat(np.arange(len(self), dtype=np.int64), np.diff(self.offsets))

    def intervals(self, i: int) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                         NDArray[np.int32]]:
        """Return ``(lo, hi, target)`` of source cell ``i``."""
        s = slice(int(self.offsets[i]), int(self.offsets[i + 1]))
        return self.lo[s], self.hi[s], self.target[s]

    def check(self, cells: int) -> str | None:
        """Return what is inconsistent in these arrays for ``cells`` cells, or None if sound."""
        o = self.offsets
        if o.ndim != 1 or len(o) != cells + 1 or len(self.normal_angle) != cells:
            return "wrong number of source cells"
        if o[0] != 0 or o[-1] != len(self.lo) or np.any(np.diff(o) < 0):
            return "offsets are not a partition of the intervals"
        if not (len(self.lo) == len(self.hi) == len(self.target)):
            return "interval arrays differ in length"
        if len(self.lo) == 0:
            return None
        if not (np.all(np.isfinite(self.lo)) and np.all(np.isfinite(self.hi))):
            return "non-finite interval bounds"
        if np.any(self.hi <= self.lo):
            return "an interval is empty or reversed"
        if np.any(self.target < 0) or np.any(self.target >= cells):
            return "a target cell is out of range"
        phi = self.normal_angle[self.source]
        if np.any(self.lo < phi - HALF_PI - 1e-9) or np.any(self.hi > phi + HALF_PI + 1e-9):
            return "an interval leaves its cell's inward half-plane"
        same = np.repeat(np.arange(cells), np.diff(o))
        inner = same[1:] == same[:-1]
        if np.any(self.lo[1:][inner] < self.hi[:-1][inner] - 1e-12):
            return "intervals overlap or are unsorted"
        # In a closed room every inward heading reaches some cell: only slivers are missing.
        cover = np.bincount(same, weights=self.hi - self.lo, minlength=cells)
        if np.any(np.abs(cover - np.pi) > 1e-6):
            return f"the intervals of cell {int(np.argmax(np.abs(cover - np.pi)))} do not " \
                   "cover its half-plane of headings"
        return None


#: From this many edges of C on, each source tests only the edges the expansion hands it.
EXPANSION_EDGES = 512


def visibility_profiles(
    cspace: CSpace,
    cells: Cells,
    progress: Callable[[int, int], None] | None = None,
) -> Profiles:
    """Compute the visibility profile of every cell.

    Parameters
    ----------
    cspace : CSpace
        The configuration space the cells were cut from.
    cells : Cells
        The cells of C's boundary.
    progress : callable, optional
        Called as ``progress(done, total)`` now and then, for a progress bar.

    Returns
    -------
    Profiles
        Sorted heading intervals and first-hit cells, float64 throughout.

    Examples
    --------
    >>> from blindloc.geometry.maps import parse_map
    >>> from blindloc.geometry.cspace import configuration_space
    >>> from blindloc.geometry.cells import discretize
    >>> c = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]"), 0.5)
    >>> p = visibility_profiles(c, discretize(c))
    >>> lo, hi, target = p.intervals(0)     # cell 0 is [0, 1] on the bottom wall
    >>> target.tolist()[:3]
    [7, 6, 5]
    """
    # On a small C testing every edge is cheaper than setting up the walk (a triangulation,
    # and loading its compiled code in a fresh process); both give the same profiles.
    few = len(cspace.edges()[0]) < EXPANSION_EDGES
    return _profiles(cspace, cells, None if few else triangulate(cspace), progress)


def _profiles(cspace: CSpace, cells: Cells, tri: Triangulation | None,
              progress: Callable[[int, int], None] | None = None) -> Profiles:
    """Profiles among the edges ``tri`` says each source may see, or among all (``None``).

    Both give the same profiles (the tests compare them); testing every edge is the slow way,
    kept as the fallback for a triangulation that failed its checks.
    """
    a, b, _ = cspace.edges()
    e = b - a
    everything = np.arange(len(a))
    phis = cells.normal_angle
    m = len(cells)
    offsets = np.zeros(m + 1, dtype=np.int64)
    los: list[NDArray[np.float64]] = []
    his: list[NDArray[np.float64]] = []
    targets: list[NDArray[np.int32]] = []
    for i in range(m):
        phi, own = float(phis[i]), int(cells.edge[i])
        near = everything if tri is None else seen_edges(tri, cells.mid[i], phi, own)
        lo, hi, tgt = _profile(cells.mid[i], phi, own, near, a, e, cells)
        los.append(lo)
        his.append(hi)
        targets.append(tgt.astype(np.int32))
        offsets[i + 1] = offsets[i] + len(lo)
        if progress is not None and (i % 64 == 63 or i == m - 1):
            progress(i + 1, m)
    out = Profiles(
        offsets=offsets,
        lo=np.concatenate(los) if los else np.empty(0),
        hi=np.concatenate(his) if his else np.empty(0),
        target=np.concatenate(targets) if targets else np.empty(0, dtype=np.int32),
        normal_angle=np.array(phis, dtype=np.float64),
    )
    for value in (out.offsets, out.lo, out.hi, out.target, out.normal_angle):
        value.setflags(write=False)
    return out


def _rel_angles(points: NDArray[np.float64], origin: NDArray[np.float64],
                phi: float) -> NDArray[np.float64]:
    """Angles of ``points`` seen from ``origin``, relative to ``phi``, wrapped to (-pi, pi]."""
    d = points - origin
    rel = np.arctan2(d[:, 1], d[:, 0]) - phi
    return np.asarray((rel + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


def _profile(
    mid: NDArray[np.float64], phi: float, own: int, near: NDArray[np.int64],
    a: NDArray[np.float64], e: NDArray[np.float64], cells: Cells,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    # Of the edges that may be seen (``near``: sorted, a superset of those some ray meets
    # first), only those that face the midpoint (it lies on their interior side) can be hit.
    rel_a = a[near] - mid
    facing = (e[near, 0] * rel_a[:, 1] - e[near, 1] * rel_a[:, 0]) < 0
    fe = near[facing & (near != own)]
    fa, fv = a[fe], e[fe]
    ta = _rel_angles(fa, mid, phi)
    tb = _rel_angles(fa + fv, mid, phi)
    theta = np.concatenate([ta, tb])
    theta = theta[np.abs(theta) < HALF_PI]
    events = np.unique(np.concatenate([[-HALF_PI, HALF_PI], theta]))
    events = events[np.concatenate([[True], np.diff(events) >= MIN_WIDTH])]
    events[-1] = HALF_PI
    wedge_edge = _first_hit(mid, phi, (events[:-1] + events[1:]) / 2, fa, fv, ta, tb)
    wedge_edge = np.where(wedge_edge >= 0, fe[np.maximum(wedge_edge, 0)], -1)
    # Cell endpoints on the wedge's own first-hit edge are the remaining breakpoints: the
    # starts of the cells of the facing edges, less each edge's first (a vertex of C).
    first, counts = cells.edge_first[fe], cells.edge_first[fe + 1] - cells.edge_first[fe]
    cuts = np.maximum(counts - 1, 0)
    c_edge = np.repeat(fe, cuts)
    c_cell = np.repeat(first + 1 - np.cumsum(cuts) + cuts, cuts) + np.arange(int(cuts.sum()))
    c_theta = _rel_angles(cells.start[c_cell], mid, phi)
    inside = np.abs(c_theta) < HALF_PI
    c_theta, c_edge = c_theta[inside], c_edge[inside]
    w = np.searchsorted(events, c_theta, side="right") - 1
    seen = wedge_edge[np.clip(w, 0, len(wedge_edge) - 1)] == c_edge
    bounds = np.unique(np.concatenate([events, c_theta[seen]]))
    lo, hi = bounds[:-1], bounds[1:]
    keep = hi - lo >= MIN_WIDTH
    lo, hi = lo[keep], hi[keep]
    centre = (lo + hi) / 2
    w = np.searchsorted(events, centre, side="right") - 1
    edge = wedge_edge[w]
    hit = edge >= 0
    lo, hi, centre, edge = lo[hit], hi[hit], centre[hit], edge[hit]
    d = np.stack([np.cos(phi + centre), np.sin(phi + centre)], axis=1)
    ea, ev = a[edge], e[edge]
    denom = d[:, 0] * ev[:, 1] - d[:, 1] * ev[:, 0]
    ra = ea - mid
    t = (ra[:, 0] * d[:, 1] - ra[:, 1] * d[:, 0]) / denom
    n = cells.edge_first[edge + 1] - cells.edge_first[edge]
    target = cells.edge_first[edge] + np.clip(np.floor(t * n).astype(np.int64), 0, n - 1)
    # Merge neighbours that reach the same cell (a vertex event behind the visible edge).
    if len(target) > 1:
        new = np.concatenate([[True], (target[1:] != target[:-1]) | (lo[1:] != hi[:-1])])
        starts = np.flatnonzero(new)
        stops = np.concatenate([starts[1:], [len(target)]]) - 1
        lo, hi, target = lo[starts], hi[stops], target[starts]
    return phi + lo, phi + hi, target


def _first_hit(origin: NDArray[np.float64], phi: float, mids: NDArray[np.float64],
               a: NDArray[np.float64], e: NDArray[np.float64], ta: NDArray[np.float64],
               tb: NDArray[np.float64]) -> NDArray[np.int64]:
    """Index into the edges ``a + t e`` of the first one each wedge's mid-ray meets, or -1.

    ``mids`` are the rays' angles and ``ta``, ``tb`` those of the edge ends, all relative to
    ``phi``. An edge can only be met by rays inside its angular span, so each edge is tested
    against those wedges alone: a ray crosses few edges, and the work stays near linear in
    the number of wedges instead of wedges times edges.
    """
    if len(a) == 0 or len(mids) == 0:
        return np.full(len(mids), -1, dtype=np.int64)
    # Seen from the origin on its interior side, an edge runs counter-clockwise from a to b.
    width = (tb - ta + np.pi) % (2 * np.pi) - np.pi
    lo = np.where(ta > HALF_PI, ta - 2 * np.pi, ta)
    hi = lo + width
    first = np.searchsorted(mids, lo, side="right")
    span = np.maximum(np.searchsorted(mids, hi, side="left") - first, 0)
    edge = np.repeat(np.arange(len(a)), span)
    wedge = np.repeat(first - np.cumsum(span) + span, span) + np.arange(int(span.sum()))
    heading = phi + mids[wedge]
    dx, dy = np.cos(heading), np.sin(heading)
    r = a[edge] - origin
    ex, ey = e[edge, 0], e[edge, 1]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s = (r[:, 0] * ey - r[:, 1] * ex) / denom
    # Any hit ahead counts, however close: the source's own wall is not among these edges.
    s = np.where((denom != 0) & (s > 0), s, np.inf)
    order = np.lexsort((s, wedge))
    wedge, edge, s = wedge[order], edge[order], s[order]
    lead = np.concatenate([[True], wedge[1:] != wedge[:-1]]) & np.isfinite(s)
    out = np.full(len(mids), -1, dtype=np.int64)
    out[wedge[lead]] = edge[lead]
    return out
