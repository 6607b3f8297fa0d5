"""Compiled inner loops (numba) of a drive's rays: their lengths, the trace, the cut bins.

A drive of the clock's belief traces every (cell, heading bin) that holds mass: where its
ray goes, how far, and the share of the bin that goes there (:mod:`blindloc.belief.rays`).
Each kernel here has a slow reference in the tests (``tests/test_fast_paths.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, inline="always")
def _pair(a: int, b: int, start: NDArray[np.float64], end: NDArray[np.float64],
          mid: NDArray[np.float64]) -> tuple[float, ...]:
    # What every heading of a drive from cell a's midpoint to cell b's line shares: a's
    # midpoint, b's start and edge, a's half edge, |edge|^2, then the length's terms.
    mx, my = mid[a, 0], mid[a, 1]
    sx, sy = start[b, 0], start[b, 1]
    ex, ey = end[b, 0] - sx, end[b, 1] - sy
    wx, wy = sx - mx, sy - my
    tx, ty = (end[a, 0] - start[a, 0]) / 2, (end[a, 1] - start[a, 1]) / 2
    gap = math.hypot(wx, wy)
    edge2 = ex * ex + ey * ey
    # The ray meets the target cell itself, so its length lies between the cell's nearest
    # and farthest points (a ray nearly along the cell's line would otherwise meet the line
    # far beyond its ends).
    along = min(max(-(wx * ex + wy * ey) / max(edge2, 1e-300), 0.0), 1.0)
    near = math.hypot(wx + along * ex, wy + along * ey)
    far = max(gap, math.hypot(wx + ex, wy + ey))
    return (mx, my, sx, sy, ex, ey, tx, ty, edge2, wx * ey - wy * ex, tx * ey - ty * ex,
            near, far, gap, 20 * math.hypot(tx, ty))


@njit(cache=True, inline="always")
def _ray_length(dx: float, dy: float, g: tuple[float, ...]) -> tuple[float, float]:
    # The length along the unit vector (dx, dy) from the pair ``g`` (:func:`_pair`), and
    # how much it changes (+-) as the start slides along its source cell.
    ex, ey, num, slide, near, far, gap, cap = g[4], g[5], g[9], g[10], g[11], g[12], g[13], \
        g[14]
    den = dx * ey - dy * ex
    if abs(den) > 1e-12:
        # Grazing a wall, the length varies by more than the cell's own length: capped.
        return max(min(max(num / den, near), far), 0.0), min(abs(slide / den), cap)
    return max(min(max(gap, near), far), 0.0), 0.0


@njit(cache=True, nogil=True)
def ray_lengths(src: NDArray[np.int64], tgt: NDArray[np.int64], heading: NDArray[np.float64],
                start: NDArray[np.float64], end: NDArray[np.float64], mid: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the lengths of drives from the sources' midpoints to the targets' lines.

    With them, how much each length changes (+-) as the start moves along its source cell.
    """
    dist, within = np.empty(len(src)), np.empty(len(src))
    for p in range(len(src)):
        dist[p], within[p] = _ray_length(math.cos(heading[p]), math.sin(heading[p]),
                                         _pair(src[p], tgt[p], start, end, mid))
    return dist, within


@njit(cache=True, nogil=True)
def trace(src: NDArray[np.int64], tgt: NDArray[np.int64], col: NDArray[np.int64],
          carried: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
          start: NDArray[np.float64], end: NDArray[np.float64], mid: NDArray[np.float64],
          prev: NDArray[np.int64], nxt: NDArray[np.int64], spill: bool,
          subheadings: NDArray[np.float64], weights: NDArray[np.float64],
          stay_cell: NDArray[np.int64], stay_col: NDArray[np.int64],
          stay_weight: NDArray[np.float64]
          ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                     NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Trace the rays of blindloc.belief.rays.pieces: each piece at its sub-headings, spilled.

    Piece p goes from cell ``src[p]`` to the line of cell ``tgt[p]`` at headings ``lo[p] ..
    hi[p]`` with mass ``carried[p]`` (column ``col[p]``). Rows come in pieces' order:
    per sub-heading, the spill before each target, the spill after, then the rays; last,
    the mass ``stay_weight`` that stays on cell ``stay_cell`` (column ``stay_col``).
    """
    n = len(src)
    s = len(subheadings)
    dist = np.empty((s, n))
    within = np.empty((s, n))
    before = np.zeros((s, n))
    after = np.zeros((s, n))
    spilled = 0
    for p in range(n):
        g = _pair(src[p], tgt[p], start, end, mid)
        mx, my, sx, sy, ex, ey, tx, ty, edge2 = g[0], g[1], g[2], g[3], g[4], g[5], g[6], \
            g[7], g[8]
        for x in range(s):
            h = (lo[p] + hi[p]) / 2 + subheadings[x] * (hi[p] - lo[p])
            dx, dy = math.cos(h), math.sin(h)
            d, spread = _ray_length(dx, dy, g)
            dist[x, p], within[x, p] = d, spread
            if not spill:
                continue
            tau = ((mx + d * dx - sx) * ex + (my + d * dy - sy) * ey) / max(edge2, 1e-300)
            tau = min(max(tau, 0.0), 1.0)
            hn = abs(tx * dy - ty * dx)
            hd = abs(ex * dy - ey * dx)
            half = min(hn / hd, 1.0) if hd > 1e-12 else 1.0
            if not hn > 0:
                half = 0.0
            if half > 0:
                safe = max(2 * half, 1e-300)
                before[x, p] = max(half - tau, 0.0) / safe
                after[x, p] = max(tau + half - 1.0, 0.0) / safe
                spilled += (before[x, p] > 0) + (after[x, p] > 0)
    total = s * n + spilled + len(stay_cell)
    o_src = np.empty(total, dtype=np.int64)
    o_tgt = np.empty(total, dtype=np.int64)
    o_col = np.empty(total, dtype=np.int64)
    o_w = np.empty(total)
    o_d = np.empty(total)
    o_in = np.empty(total)
    r = 0
    for x in range(s):
        for side in range(2):
            share = before if side == 0 else after
            dest = prev if side == 0 else nxt
            for p in range(n):
                f = share[x, p]
                if f > 0:
                    o_src[r], o_tgt[r], o_col[r] = src[p], dest[tgt[p]], col[p]
                    o_w[r] = carried[p] * weights[x] * f
                    o_d[r], o_in[r] = dist[x, p], within[x, p]
                    r += 1
        for p in range(n):
            o_src[r], o_tgt[r], o_col[r] = src[p], tgt[p], col[p]
            o_w[r] = carried[p] * weights[x] * (1 - before[x, p] - after[x, p])
            o_d[r], o_in[r] = dist[x, p], within[x, p]
            r += 1
    for i in range(len(stay_cell)):
        o_src[r], o_tgt[r], o_col[r] = stay_cell[i], stay_cell[i], stay_col[i]
        o_w[r], o_d[r], o_in[r] = stay_weight[i], 0.0, 0.0
        r += 1
    return o_src, o_tgt, o_col, o_w, o_d, o_in


@njit(cache=True, nogil=True)
def cut_bins(rows: NDArray[np.int64], cols: NDArray[np.int64], w: NDArray[np.float64],
             offsets: NDArray[np.float64], width: float, keys: NDArray[np.float64],
             starts: NDArray[np.int64], lows: NDArray[np.float64], highs: NDArray[np.float64],
             targets: NDArray[np.int32], normal: NDArray[np.float64]
             ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                        NDArray[np.float64]]:
    """Cut each (cell, bin) mass where its cell's profile intervals start and end.

    Bin b spans ``offsets[b] +- width / 2``; ``keys`` sort the intervals by source, then by
    start relative to the source's normal (blindloc.belief.rays). Returns the pieces in
    entry order, then interval order: source, target, column, the mass each carries, its
    headings' bounds; and per entry the mass that stays (headings into its own wall).
    """
    n = len(rows)
    first = np.empty(n, dtype=np.int64)
    last = np.empty(n, dtype=np.int64)
    left, right = np.empty(n), np.empty(n)
    count = 0
    for i in range(n):
        c = rows[i]
        centre = (offsets[cols[i]] - normal[c] + math.pi) % (2 * math.pi)
        left[i], right[i] = centre - width / 2, centre + width / 2
        a = np.searchsorted(keys, c * 8.0 + left[i], "right") - 1
        b = np.searchsorted(keys, c * 8.0 + right[i], "right") - 1
        first[i] = max(a, starts[c])
        last[i] = min(b, starts[c + 1] - 1)
        count += max(last[i] - first[i] + 1, 0)
    src = np.empty(count, dtype=np.int64)
    tgt = np.empty(count, dtype=np.int64)
    col = np.empty(count, dtype=np.int64)
    carried, lo, hi = np.empty(count), np.empty(count), np.empty(count)
    stays = np.empty(n)
    p = 0
    for i in range(n):
        base = normal[rows[i]] - math.pi
        moved = 0.0
        for k in range(first[i], last[i] + 1):
            a, b = max(lows[k], base + left[i]), min(highs[k], base + right[i])
            share = max(b - a, 0.0) / width
            moved += share
            src[p], tgt[p], col[p] = rows[i], targets[k], cols[i]
            carried[p], lo[p], hi[p] = w[i] * share, a, b
            p += 1
        stays[i] = w[i] * max(1.0 - moved, 0.0)
    return src, tgt, col, carried, lo, hi, stays
