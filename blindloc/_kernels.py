"""Compiled inner loops (numba) for the belief update.

The windowed stage touches ~10^4 breakpoints; in numpy each costs a dozen array passes and one
normal CDF, which together are slower than one pass over all breakpoints. Here each costs a
table lookup and a short polynomial.

The normal CDF comes from a table of Phi and its density at nodes x_0 = j/64 on [-9, 9] and the
Taylor series Phi(x_0 + d) = Phi(x_0) + phi(x_0) * sum_n (-1)^(n-1) He_(n-1)(x_0) d^n / n!,
|d| <= 1/128, cut after d^6 (the rest is below 1e-17); tests compare it with scipy's ndtr.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.special import ndtr

_STEPS = 64
_LIMIT = 9.0
_NODES = np.arange(-_LIMIT, _LIMIT + 0.5 / _STEPS, 1.0 / _STEPS)
_CDF = ndtr(_NODES)
_PDF = np.exp(-_NODES**2 / 2) / math.sqrt(2 * math.pi)


@njit(cache=True, inline="always")
def _phi(x: float, cdf: NDArray[np.float64], pdf: NDArray[np.float64]) -> float:
    # Clamped, not branched, so that loops over it vectorize; Phi(-9) is 1e-19.
    x = min(max(x, -_LIMIT), _LIMIT)
    t = (x + _LIMIT) * _STEPS
    j = int(t + 0.5)
    x0 = j / _STEPS - _LIMIT
    d = x - x0
    x2 = x0 * x0
    # Hermite polynomials He_0..He_5 at x0, as the Taylor coefficients of Phi.
    s = d * (1.0 + d * (-x0 / 2.0 + d * ((x2 - 1.0) / 6.0 + d * (-(x2 - 3.0) * x0 / 24.0
             + d * ((x2 * x2 - 6.0 * x2 + 3.0) / 120.0
                    + d * (-(x2 * x2 - 10.0 * x2 + 15.0) * x0 / 720.0))))))
    return float(cdf[j] + pdf[j] * s)


@njit(cache=True)
def normal_cdf(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Phi at each x (the table-and-series evaluation the kernels use)."""
    out = np.empty_like(x)
    for i in range(len(x)):
        out[i] = _phi(x[i], _CDF, _PDF)
    return out


# Fused multiply-adds and reciprocals only: no reassociation, no assumptions about NaN or inf.
@njit(cache=True, nogil=True, fastmath={"contract", "arcp", "nsz"})
def window_step(p: NDArray[np.float64], phi: NDArray[np.float64], heading: float, s: float,
                half: float, offsets: NDArray[np.intp], count: NDArray[np.intp],
                bounds: NDArray[np.float64], target: NDArray[np.intp],
                table: NDArray[np.intp], bin_width: float) -> NDArray[np.float64]:
    """One stage over the intervals within ``half`` radians of the heading (see belief)."""
    bins = table.shape[1] - 1
    out = p.copy()
    inv = 1.0 / s
    buf = np.empty(int(count.max()) + 1 if len(count) else 1)
    for i in range(len(p)):
        mass = p[i]
        if mass <= 0.0:
            continue
        r = (heading - phi[i] + math.pi) % (2.0 * math.pi) - math.pi
        a = (r - half + math.pi / 2.0) / bin_width
        b = (r + half + math.pi / 2.0) / bin_width
        if b <= 0.0 or a >= bins:
            continue
        ja = table[i, min(max(int(math.floor(a)), 0), bins)]
        jb = min(table[i, min(max(int(math.ceil(b)), 0), bins)] + 1, count[i])
        if jb <= ja:
            continue
        o = offsets[i] + ja
        n = jb - ja
        # Independent iterations first (the CPU overlaps them), then the scatter.
        for j in range(n + 1):
            buf[j] = _phi((bounds[o + j] - r) * inv, _CDF, _PDF)
        for j in range(n):
            out[target[o + j]] += mass * (buf[j + 1] - buf[j])
        out[i] -= mass * (buf[n] - buf[0])
    return out


@njit(cache=True, inline="always")
def departs(dx: float, dy: float, qx: float, qy: float, c: int, a: NDArray[np.float64],
            e: NDArray[np.float64], prev: NDArray[np.int64], nxt: NDArray[np.int64],
            tol: float) -> tuple[bool, int]:
    """Whether a robot at ``(qx, qy)`` on edge ``c`` leaves its wall along ``(dx, dy)``.

    Also returns the other wall of the corner it stands in (-1: none). A robot inside C
    (``c = -1``) always leaves.
    """
    corner = -1
    if c < 0:
        return True, corner
    # The inward normal of an edge is its direction turned left; a heading within
    # 1e-12 of the wall counts as into it (as shapely's boundary test sees it).
    free = (dx * -e[c, 1] + dy * e[c, 0]) > 1e-12 * math.hypot(e[c, 0], e[c, 1])
    for o, first in ((nxt[c], True), (prev[c], False)):
        vx = a[c, 0] + e[c, 0] if first else a[c, 0]
        vy = a[c, 1] + e[c, 1] if first else a[c, 1]
        if abs(qx - vx) > tol or abs(qy - vy) > tol:
            continue
        other = (dx * -e[o, 1] + dy * e[o, 0]) > 1e-12 * math.hypot(e[o, 0], e[o, 1])
        corner = o
        u, w = (c, o) if first else (o, c)
        convex = e[u, 0] * e[w, 1] - e[u, 1] * e[w, 0] > 0
        free = (free and other) if convex else (free or other)
    return free, corner


@njit(cache=True, inline="always")
def crossing(dx: float, dy: float, qx: float, qy: float, j: int, a: NDArray[np.float64],
             e: NDArray[np.float64]) -> float:
    """Distance along the ray to edge ``j``; inf when parallel, behind or beside the edge."""
    ex, ey = e[j, 0], e[j, 1]
    denom = dx * ey - dy * ex
    if abs(denom) <= 1e-12 * math.hypot(ex, ey):
        return math.inf   # parallel: skipped, not hit at rounding noise
    rx, ry = a[j, 0] - qx, a[j, 1] - qy
    s = (rx * ey - ry * ex) / denom
    t = (rx * dy - ry * dx) / denom
    if 0.0 < s and -1e-12 <= t <= 1 + 1e-12:
        return float(s)
    return math.inf


@njit(cache=True)
def drive(q: NDArray[np.float64], edge: NDArray[np.int64], heading: NDArray[np.float64],
          a: NDArray[np.float64], e: NDArray[np.float64], prev: NDArray[np.int64],
          nxt: NDArray[np.int64], tol: float) -> NDArray[np.bool_]:
    """Drive every robot ``q[i]`` along ``heading[i]`` to the first edge it meets, in place.

    ``edge[i]`` is the edge the robot stands on (-1: not on the boundary). A robot whose
    heading points into its wall (into either wall at a corner it stands in) stays. Returns
    which robots moved. Every edge is tested: the reference for
    :func:`blindloc.geometry._edgegrid.drive_indexed`, which must agree bit for bit.
    """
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
        for j in range(m):
            if j == c or j == corner:
                continue   # the walls the robot stands on: it leaves them (checked above)
            s = crossing(dx, dy, qx, qy, j, a, e)
            # Strictly nearer: of equally near edges the first one wins.
            if s < best:
                best, hit = s, j
        if hit >= 0:
            q[i, 0], q[i, 1] = qx + best * dx, qy + best * dy
            edge[i] = hit
            moved[i] = True
    return moved


@njit(cache=True, nogil=True, fastmath={"contract"})
def joint_stage(mass: NDArray[np.float64], first: int, lo: int, hi: int, a: int, width_out: int,
                circular: bool, kernel: NDArray[np.float64], prune: float,
                phi: NDArray[np.float64], heading: float, error0: float, width: float,
                offsets: NDArray[np.intp], count: NDArray[np.intp],
                bounds: NDArray[np.float64], target: NDArray[np.intp], table: NDArray[np.intp],
                bin_width: float) -> NDArray[np.float64]:
    """One joint stage (see blindloc.belief.joint): diffuse each cell's error bins, then drive them.

    Input columns ``lo..hi`` of ``mass`` (grid bins ``first + c``) are convolved with the
    centred ``kernel`` into the output window of ``width_out`` grid bins from ``a`` (all of
    the grid, wrapping, when ``circular``; otherwise mass pushed past a grid end stays in its
    end bin). Masses below ``prune`` are dropped and the rest renormalized. Output bin t holds
    the error ``error0 + t * width``; its mass is uniform over a heading range of ``width``
    radians, and each profile interval of the cell gets the part of it the interval covers,
    the rest (pointing into the wall) stays.
    """
    m = mass.shape[0]
    reach = (len(kernel) - 1) // 2
    bins = table.shape[1] - 1
    inv = 1.0 / width
    out = np.zeros((m, width_out))
    buf = np.empty(width_out + 2 * reach)
    total = 0.0
    kept = 0.0
    for i in range(m):
        # Diffusion into a buffer padded by the kernel's reach, so the inner loop is plain.
        buf[:] = 0.0
        for c in range(lo, hi + 1):
            x = mass[i, c]
            if x == 0.0:
                continue
            if circular:
                # The kernel can be wider than a coarse circle: wrap every tap.
                for d in range(2 * reach + 1):
                    buf[reach + (c + d - reach) % width_out] += x * kernel[d]
            else:
                base = first + c - a
                for d in range(2 * reach + 1):
                    buf[base + d] += x * kernel[d]
        if not circular:
            # The window reaches past the grid only at its ends, where the mass stays.
            for t in range(reach):
                buf[reach] += buf[t]
                buf[width_out + reach - 1] += buf[width_out + reach + t]
        o = offsets[i]
        n = count[i]
        j = 0
        prev = math.inf
        # Bin t's heading relative to the normal, wrapped into [-pi, pi) without a modulo
        # per bin: the window spans at most the circle, so one turn back is enough.
        r0 = (heading + error0 - phi[i] + math.pi) % (2.0 * math.pi) - math.pi
        for t in range(width_out):
            x = buf[reach + t]
            total += x
            if x < prune:
                continue
            kept += x
            if n == 0:
                out[i, t] += x
                continue
            r = r0 + t * width
            if r >= math.pi:
                r -= 2.0 * math.pi
            lo_r, hi_r = r - width / 2.0, r + width / 2.0
            if hi_r <= bounds[o] or lo_r >= bounds[o + n]:
                out[i, t] += x
                continue
            if lo_r < prev:
                # First bin of the row, or the heading wrapped past pi: look the interval up.
                q = min(max(int(math.floor((lo_r + math.pi / 2.0) / bin_width)), 0), bins)
                j = min(table[i, q], n)
                while j > 0 and bounds[o + j] > lo_r:
                    j -= 1
            prev = lo_r
            # Bins rise through the profile: the interval only moves forward.
            while j < n and bounds[o + j + 1] <= lo_r:
                j += 1
            moved = 0.0
            jj = j
            while jj < n and bounds[o + jj] < hi_r:
                overlap = min(hi_r, bounds[o + jj + 1]) - max(lo_r, bounds[o + jj])
                if overlap > 0.0:
                    f = x * overlap * inv
                    out[target[o + jj], t] += f
                    moved += f
                jj += 1
            out[i, t] += x - moved
    if kept > 0.0:
        out *= total / kept
    return out


@njit(cache=True)
def wall_failure(d: float, errors: NDArray[np.float64], weights: NDArray[np.float64],
                 sigma: float) -> float:
    """Return the chance that ``d + e + r`` points into the wall.

    e is drawn from ``weights`` (summing to 1) over ``errors``, r from N(0, sigma^2); angles
    are relative to the wall's inward normal.
    """
    inv = 1.0 / sigma
    total = 0.0
    for b in range(len(errors)):
        x = d + errors[b]
        # Below -pi/2 or above pi/2 (1 - Phi(y) = Phi(-y)).
        total += weights[b] * (_phi((-math.pi / 2.0 - x) * inv, _CDF, _PDF)
                               + _phi((x - math.pi / 2.0) * inv, _CDF, _PDF))
    return total
