"""A uniform grid over C's edges for first-hit ray queries: the simulator's drives.

Each grid cell lists the edges that pass within ``2 * slack`` of it. A drive walks the cells
its ray crosses, in order (Amanatides and Woo's traversal), and tests their edges with the
brute-force kernel's own arithmetic (:func:`blindloc._kernels.crossing`), so it finds the same
edge and the same point, bit for bit.

Why it may stop early: an edge is tested only if it is listed in a cell the ray has crossed,
and an edge listed there can be hit far beyond that cell. The walk stops once the nearest hit
so far lies ``slack`` short of where the ray leaves the cells crossed so far: any edge not yet
tested lies at least ``2 * slack`` outside them, so it is met, if at all, further on.

That argument holds for the exact geometry. The computed distance to an edge at angle theta
to the ray is off by about 1e-16 * size / theta, which the slack (1e-7 of the map's size)
covers for theta above ``PARALLEL`` radians. Edges within ``PARALLEL`` of the ray's direction
are therefore always tested, found by binary search in a list of edges sorted by direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from blindloc._kernels import crossing, departs

#: Edges within this angle (radians) of a ray's direction, either way, are always tested.
PARALLEL = 2e-6

#: The slack, as a fraction of the map's size (its extent plus its largest coordinate).
SLACK = 1e-7

#: Grid cells per edge of C, about (the cell side is rounded to a power of two).
CELLS_PER_EDGE = 4.0

#: Most grid cells (bounds the grid's memory on a sparse map).
MAX_CELLS = 1 << 22


@dataclass(frozen=True)
class EdgeGrid:
    """Which edges of C pass near each cell of a square grid, and the edges by direction.

    Attributes
    ----------
    origin : tuple of float
        The grid's lower left corner, metres (a multiple of ``cell``).
    cell : float
        Side of a grid cell, metres (a power of two).
    nx, ny : int
        Cells across and up; cell ``(ix, iy)`` is number ``iy * nx + ix``.
    start, items : ndarray
        The edges listed in cell ``k`` are ``items[start[k]:start[k + 1]]``.
    angle, order : ndarray
        Every edge's direction modulo pi in [0, pi), sorted, and the edges in that order.
    slack : float
        Metres: how far short of the crossed cells a hit must lie to end the walk.
    """

    origin: tuple[float, float]
    cell: float
    nx: int
    ny: int
    start: NDArray[np.int64]
    items: NDArray[np.int32]
    angle: NDArray[np.float64]
    order: NDArray[np.int64]
    slack: float


def edge_grid(a: NDArray[np.float64], e: NDArray[np.float64],
              cell: float | None = None) -> EdgeGrid:
    """Index the edges ``a[j] + t e[j]`` (0 <= t <= 1) by grid cell and by direction.

    Parameters
    ----------
    a, e : ndarray of shape (E, 2)
        Each edge's start and its vector to the end, metres.
    cell : float, optional
        Side of a grid cell, metres. By default the power of two nearest to a side giving
        ``CELLS_PER_EDGE`` cells per edge over the edges' bounding box.

    Returns
    -------
    EdgeGrid
        The grid, covering every edge with ``2 * slack`` to spare.
    """
    ends = np.concatenate([a, a + e])
    lo, hi = ends.min(axis=0), ends.max(axis=0)
    size = float(np.max(hi - lo)) + float(np.abs(ends).max())
    slack = SLACK * max(size, 1e-300)
    lo, hi = lo - 4 * slack, hi + 4 * slack
    span = hi - lo
    if cell is None:
        target = math.sqrt(float(span[0] * span[1]) / (CELLS_PER_EDGE * max(len(a), 1)))
        cell = 2.0 ** round(math.log2(max(target, 1e-300)))
    while math.prod(int(s // cell) + 2 for s in span) > MAX_CELLS:
        cell *= 2.0
    origin = np.floor(lo / cell) * cell
    nx, ny = (int(v) + 1 for v in np.floor((hi - origin) / cell))
    start, items = _fill(np.ascontiguousarray(a), np.ascontiguousarray(e), float(origin[0]),
                         float(origin[1]), cell, nx, ny, 2 * slack)
    angle = np.arctan2(e[:, 1], e[:, 0])
    angle = np.where(angle < 0, angle + math.pi, angle)
    angle = np.where(angle >= math.pi, angle - math.pi, angle)
    order = np.argsort(angle, kind="stable").astype(np.int64)
    return EdgeGrid((float(origin[0]), float(origin[1])), float(cell), nx, ny, start, items,
                    np.ascontiguousarray(angle[order]), order, slack)


@njit(cache=True)
def _fill(a: NDArray[np.float64], e: NDArray[np.float64], ox: float, oy: float, cell: float,
          nx: int, ny: int, pad: float) -> tuple[NDArray[np.int64], NDArray[np.int32]]:
    """List each edge in every cell that, grown by ``pad``, the edge's segment meets."""
    count = np.zeros(nx * ny + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int32)
    for sweep in range(2):
        if sweep == 1:
            # The counts become each cell's offset; they then advance as edges go in.
            total = 0
            for k in range(nx * ny + 1):
                total, count[k] = total + count[k], total
            items = np.empty(total, dtype=np.int32)
        for j in range(len(a)):
            ax, ay, ex, ey = a[j, 0], a[j, 1], e[j, 0], e[j, 1]
            x0, x1 = min(ax, ax + ex) - pad, max(ax, ax + ex) + pad
            y0, y1 = min(ay, ay + ey) - pad, max(ay, ay + ey) + pad
            i0 = max(int(math.floor((x0 - ox) / cell)), 0)
            i1 = min(int(math.floor((x1 - ox) / cell)), nx - 1)
            k0 = max(int(math.floor((y0 - oy) / cell)), 0)
            k1 = min(int(math.floor((y1 - oy) / cell)), ny - 1)
            for iy in range(k0, k1 + 1):
                for ix in range(i0, i1 + 1):
                    # The grown cell misses the segment's line when all four of its corners
                    # lie strictly on one side (the bounding boxes overlap by construction).
                    cx0, cx1 = ox + ix * cell - pad - ax, ox + (ix + 1) * cell + pad - ax
                    cy0, cy1 = oy + iy * cell - pad - ay, oy + (iy + 1) * cell + pad - ay
                    f00, f10 = ex * cy0 - ey * cx0, ex * cy0 - ey * cx1
                    f01, f11 = ex * cy1 - ey * cx0, ex * cy1 - ey * cx1
                    if min(f00, f10, f01, f11) > 0.0 or max(f00, f10, f01, f11) < 0.0:
                        continue
                    k = iy * nx + ix
                    if sweep == 0:
                        count[k] += 1
                    else:
                        items[count[k]] = j
                        count[k] += 1
    # After the fill each offset sits where the next cell starts: shift them back.
    for k in range(nx * ny, 0, -1):
        count[k] = count[k - 1]
    count[0] = 0
    return count, items


@njit(cache=True, inline="always")
def _nearer(s: float, j: int, best: float, hit: int) -> bool:
    # The brute-force kernel keeps the first of equally near edges: the lowest index.
    return s < best or (s == best and j < hit)


@njit(cache=True)
def drive_indexed(q: NDArray[np.float64], edge: NDArray[np.int64],
                  heading: NDArray[np.float64], a: NDArray[np.float64],
                  e: NDArray[np.float64], prev: NDArray[np.int64], nxt: NDArray[np.int64],
                  tol: float, ox: float, oy: float, cell: float, nx: int, ny: int,
                  start: NDArray[np.int64], items: NDArray[np.int32],
                  angle: NDArray[np.float64], order: NDArray[np.int64],
                  slack: float) -> NDArray[np.bool_]:
    """:func:`blindloc._kernels.drive` through an :class:`EdgeGrid`: the same result."""
    n, m = len(q), len(a)
    moved = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        dx, dy = math.cos(heading[i]), math.sin(heading[i])
        qx, qy = q[i, 0], q[i, 1]
        c = edge[i]
        free, corner = departs(dx, dy, qx, qy, c, a, e, prev, nxt, tol)
        if not free:
            continue
        best, hit = math.inf, -1
        # The edges (nearly) parallel to the ray, whose computed hits the slack cannot vouch
        # for; the window may wrap around 0 = pi.
        rho = math.atan2(dy, dx)
        rho = rho + math.pi if rho < 0.0 else rho
        rho = rho - math.pi if rho >= math.pi else rho
        for w0, w1 in ((rho - PARALLEL, rho + PARALLEL),
                       (rho - PARALLEL + math.pi, rho + PARALLEL + math.pi),
                       (rho - PARALLEL - math.pi, rho + PARALLEL - math.pi)):
            for p in range(np.searchsorted(angle, w0), np.searchsorted(angle, w1, side="right")):
                j = order[p]
                if j != c and j != corner:
                    s = crossing(dx, dy, qx, qy, j, a, e)
                    if _nearer(s, j, best, hit):
                        best, hit = s, j
        fx, fy = (qx - ox) / cell, (qy - oy) / cell
        if not (0.0 <= fx < nx and 0.0 <= fy < ny):
            # Outside the grid (never so in a simulation): every edge.
            for j in range(m):
                if j != c and j != corner:
                    s = crossing(dx, dy, qx, qy, j, a, e)
                    if _nearer(s, j, best, hit):
                        best, hit = s, j
        else:
            ix, iy = min(int(fx), nx - 1), min(int(fy), ny - 1)
            sx = 1 if dx > 0.0 else -1
            sy = 1 if dy > 0.0 else -1
            # Where the ray leaves the cell across x and across y, each computed afresh from
            # the grid line (no running sums, whose rounding would add up).
            tx = (ox + (ix + (sx > 0)) * cell - qx) / dx if dx != 0.0 else math.inf
            ty = (oy + (iy + (sy > 0)) * cell - qy) / dy if dy != 0.0 else math.inf
            while True:
                k = iy * nx + ix
                for p in range(start[k], start[k + 1]):
                    j = items[p]
                    if j != c and j != corner:
                        s = crossing(dx, dy, qx, qy, j, a, e)
                        if _nearer(s, j, best, hit):
                            best, hit = s, j
                if best <= min(tx, ty) - slack:
                    break
                if tx <= ty:
                    ix += sx
                    if ix < 0 or ix >= nx:
                        break
                    tx = (ox + (ix + (sx > 0)) * cell - qx) / dx
                else:
                    iy += sy
                    if iy < 0 or iy >= ny:
                        break
                    ty = (oy + (iy + (sy > 0)) * cell - qy) / dy
        if hit >= 0:
            q[i, 0], q[i, 1] = qx + best * dx, qy + best * dy
            edge[i] = hit
            moved[i] = True
    return moved
