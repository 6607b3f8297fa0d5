"""Which edges of C a point on its boundary can see: triangular expansion over a triangulation.

C is cut into triangles whose vertices are C's own (a constrained Delaunay triangulation, so
every edge of C is a side of one triangle). From a source point, the rays of its half-plane
of headings leave its triangle through the two other sides; each side that is not an edge
of C passes the part of the angular window it spans on to the triangle behind it, and a
window stops at the first edge of C it meets. The work is the triangles the rays cross, not
every edge of C per source: on a building map that is tens of edges instead of thousands.

The windows are widened by :data:`MARGIN` radians at every side, so rounding can only add
edges, never lose one: the result is a superset of the edges the source sees, and
:mod:`blindloc.geometry.visibility` decides among those exactly as it would among all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit
from numpy.typing import NDArray

from blindloc.geometry.cspace import CSpace

#: Radians each window is widened by at every side it crosses (the angles' rounding is ~1e-15).
MARGIN = 1e-9


@dataclass(frozen=True)
class Triangulation:
    """A triangulation of C without added vertices, with the adjacency the expansion walks.

    Side ``k`` of triangle ``t`` runs from ``xy[t, k]`` to ``xy[t, (k + 1) % 3]``.

    Attributes
    ----------
    xy : ndarray of shape (n, 3, 2)
        Triangle corners, counter-clockwise, metres.
    across : ndarray of shape (n, 3)
        The triangle on the other side of each side, or -1 where the side is an edge of C.
    across_side : ndarray of shape (n, 3)
        Which side of that triangle it is (-1 on edges of C).
    edge : ndarray of shape (n, 3)
        The edge of C (in :meth:`CSpace.edges` order) each side is, or -1.
    edge_triangle, edge_side : ndarray of shape (E,)
        The triangle each edge of C is a side of, and which side.
    """

    xy: NDArray[np.float64]
    across: NDArray[np.int64]
    across_side: NDArray[np.int64]
    edge: NDArray[np.int64]
    edge_triangle: NDArray[np.int64]
    edge_side: NDArray[np.int64]


def triangulate(cspace: CSpace) -> Triangulation | None:
    """Triangulate C on its own vertices and link the triangles.

    Parameters
    ----------
    cspace : CSpace
        The configuration space.

    Returns
    -------
    Triangulation or None
        None when the triangulation is not one of C with every edge of C a side exactly once
        (then a caller falls back to testing every edge).

    Examples
    --------
    >>> from blindloc.geometry.maps import parse_map
    >>> from blindloc.geometry.cspace import configuration_space
    >>> c = configuration_space(parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]"), 0.5)
    >>> len(triangulate(c).xy)
    2
    """
    a, b, _ = cspace.edges()
    try:
        parts = shapely.get_parts(shapely.constrained_delaunay_triangles(cspace.polygon()))
    except shapely.errors.GEOSException:
        return None
    if len(parts) == 0 or np.any(shapely.get_num_coordinates(parts) != 4):
        return None
    # Adding 0.0 turns -0.0 into 0.0, so that equal corners have equal bytes as keys below.
    a, b = a + 0.0, b + 0.0
    xy = shapely.get_coordinates(parts).reshape(-1, 4, 2)[:, :3] + 0.0
    d1, d2 = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]
    area = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / 2
    xy[area < 0] = xy[area < 0][:, ::-1]
    if not math.isclose(float(np.abs(area).sum()), cspace.polygon().area, rel_tol=1e-9):
        return None
    n = len(xy)
    ends = np.stack([xy, np.roll(xy, -1, axis=1)], axis=2).reshape(n, 3, 4)
    sides: dict[bytes, int] = {}
    for key, flat in zip(map(bytes, ends.reshape(-1, 4)), range(3 * n), strict=True):
        if key in sides:
            return None
        sides[key] = flat
    edge_flat = np.array([sides.get(bytes(np.concatenate([p, q])), -1) for p, q in
                          zip(a, b, strict=True)], dtype=np.int64)
    if np.any(edge_flat < 0):
        return None
    edge = np.full(3 * n, -1, dtype=np.int64)
    edge[edge_flat] = np.arange(len(a))
    reverse = np.concatenate([ends[..., 2:], ends[..., :2]], axis=-1).reshape(-1, 4)
    across_flat = np.array([sides.get(bytes(key), -1) for key in reverse], dtype=np.int64)
    inner = edge < 0
    # Every side is an edge of C or shared with exactly one other triangle, never both.
    if np.any(across_flat[inner] < 0) or np.any(across_flat[~inner] >= 0):
        return None
    across = np.where(inner, across_flat // 3, -1).reshape(n, 3)
    across_side = np.where(inner, across_flat % 3, -1).reshape(n, 3)
    out = Triangulation(xy=xy, across=across, across_side=across_side, edge=edge.reshape(n, 3),
                        edge_triangle=edge_flat // 3, edge_side=edge_flat % 3)
    for value in vars(out).values():
        value.setflags(write=False)
    return out


def seen_edges(tri: Triangulation, origin: NDArray[np.float64], phi: float,
               own: int) -> NDArray[np.int64]:
    """Edges of C that rays from ``origin`` on edge ``own`` may meet first, sorted, no repeats.

    Parameters
    ----------
    tri : Triangulation
        The triangulation of C.
    origin : ndarray of shape (2,)
        The source point, on edge ``own`` of C.
    phi : float
        The inward normal angle of edge ``own``: the rays run within pi/2 of it.
    own : int
        The edge of C the source lies on (not in the result).

    Returns
    -------
    ndarray of int64
        A superset of the edges some ray of the half-plane meets first.
    """
    near = _expand(float(origin[0]), float(origin[1]), phi, int(tri.edge_triangle[own]),
                   int(tri.edge_side[own]), tri.xy, tri.across, tri.across_side, tri.edge,
                   MARGIN, 4 * len(tri.xy) + 64)
    if len(near) and near[0] < 0:
        # The walk ran past its step cap (windows that rounding sends round and round):
        # every edge is a superset too.
        return np.flatnonzero(np.arange(len(tri.edge_triangle)) != own)
    return near


@njit(cache=True, inline="always")
def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@njit(cache=True)
def _expand(x: float, y: float, phi: float, start: int, entry: int, xy: NDArray[np.float64],
            across: NDArray[np.int64], across_side: NDArray[np.int64],
            edge: NDArray[np.int64], margin: float, cap: int) -> NDArray[np.int64]:
    half = math.pi / 2
    own = edge[start, entry]
    found = np.empty(64, dtype=np.int64)
    count = 0
    # The windows still to follow: (triangle, side entered through, window's two ends).
    tri_stack = np.empty(64, dtype=np.int64)
    side_stack = np.empty(64, dtype=np.int64)
    ends_stack = np.empty((64, 2), dtype=np.float64)
    tri_stack[0], side_stack[0] = start, entry
    ends_stack[0, 0], ends_stack[0, 1] = -half - margin, half + margin
    depth = 1
    steps = 0
    while depth > 0:
        steps += 1
        if steps > cap:
            return np.full(1, -1, dtype=np.int64)
        depth -= 1
        t, k = tri_stack[depth], side_stack[depth]
        wl, wr = ends_stack[depth, 0], ends_stack[depth, 1]
        for j in ((k + 1) % 3, (k + 2) % 3):
            px, py = xy[t, j, 0] - x, xy[t, j, 1] - y
            qx, qy = xy[t, (j + 1) % 3, 0] - x, xy[t, (j + 1) % 3, 1] - y
            ap = _wrap(math.atan2(py, px) - phi)
            aq = _wrap(math.atan2(qy, qx) - phi)
            # The side as seen from the origin: an arc of less than pi, lo counter-clockwise
            # to hi, placed so that it can meet the window around 0.
            width = _wrap(aq - ap)
            lo = ap if width >= 0 else aq
            hi = lo + abs(width)
            if lo > half + margin:
                lo -= 2 * math.pi
                hi -= 2 * math.pi
            nl, nr = max(wl, lo - margin), min(wr, hi + margin)
            if nl >= nr:
                continue
            if edge[t, j] >= 0:
                if edge[t, j] == own:
                    continue
                if count == len(found):
                    found = np.concatenate((found, np.empty_like(found)))
                found[count] = edge[t, j]
                count += 1
                continue
            if depth == len(tri_stack):
                tri_stack = np.concatenate((tri_stack, np.empty_like(tri_stack)))
                side_stack = np.concatenate((side_stack, np.empty_like(side_stack)))
                ends_stack = np.concatenate((ends_stack, np.empty_like(ends_stack)))
            tri_stack[depth], side_stack[depth] = across[t, j], across_side[t, j]
            ends_stack[depth, 0], ends_stack[depth, 1] = nl, nr
            depth += 1
    return np.unique(found[:count])
