"""Compiled inner loops (numba) of the clock's belief and the closed loop's lookahead.

The closed loop steps many joint beliefs a stage (one per rate node) and scores 32 candidate
drives a decision, each over tens of thousands of rays; in numpy each of these loops costs a
dozen array passes. Each kernel here has a slow reference in the tests
(``tests/test_fast_paths.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, inline="always")
def _add_normal(out: NDArray[np.float64], ranked: NDArray[np.float64], mass: float,
                mean: float, var: float, cut: float) -> None:
    # mass * N(t; mean, var) at the sorted durations ``ranked``, where it is above exp(-cut)
    # of its top: found by bisection, so a row costs the durations its normal reaches.
    scale = mass / math.sqrt(2.0 * math.pi * var)
    half = 0.5 / var
    a, b = 0, len(ranked)
    if cut < math.inf:
        reach = math.sqrt(cut / half)
        a = int(np.searchsorted(ranked, mean - reach))
        b = int(np.searchsorted(ranked, mean + reach, "right"))
    for j in range(a, b):
        t = ranked[j] - mean
        z = t * t * half
        if z < cut:
            out[j] += scale * math.exp(-z)


@njit(cache=True, nogil=True)
def timed_beliefs(target: NDArray[np.int64], weight: NDArray[np.float64],
                  mean: NDArray[np.float64], var: NDArray[np.float64],
                  seconds: NDArray[np.float64], outlier: float, horizon: float,
                  cells: int, cut: float) -> NDArray[np.float64]:
    """Beliefs after each measured duration: column k sums weight * normal(seconds[k]).

    Row g adds ``weight[g] * ((1 - outlier) N(seconds; mean[g], var[g]) + outlier /
    horizon)`` to cell ``target[g]``; each column is then normalized. The normal is left
    out below exp(-cut) of its top (40 leaves out what lies far below an outlier floor).
    """
    n = len(seconds)
    # The durations in order: each row then adds to the run of them its normal reaches.
    order = np.argsort(seconds)
    ranked = seconds[order]
    sorted_post = np.zeros((cells, n))
    floor = np.zeros(cells)
    for g in range(len(target)):
        floor[target[g]] += weight[g] * outlier / horizon
        _add_normal(sorted_post[target[g]], ranked, weight[g] * (1.0 - outlier), mean[g],
                    var[g], cut)
    post = np.empty((cells, n))
    for j in range(n):
        post[:, order[j]] = sorted_post[:, j]
    for k in range(len(seconds)):
        total = 0.0
        for c in range(cells):
            post[c, k] += floor[c]
            total += post[c, k]
        if total > 0.0:
            for c in range(cells):
                post[c, k] /= total
    return post


@njit(cache=True, nogil=True)
def diffuse_rows(mass: NDArray[np.float64], first: int, lo: int, hi: int, bins: int,
                 circular: bool, kernel: NDArray[np.float64]) -> NDArray[np.float64]:
    """Convolve each row's error bins with the centred ``kernel`` (blindloc.belief.clock).

    ``mass`` holds grid bins ``first ..``. Circular: the output is the whole grid, every
    tap wrapping. Otherwise it is grid bins ``lo .. hi``, and mass pushed past them stays in
    the end bins. Each output bin receives its taps in the kernel's order, as a sum over
    shifted copies would add them, so the result does not depend on this loop's layout.
    """
    m, nb = mass.shape
    reach = (len(kernel) - 1) // 2
    out = np.zeros((m, bins if circular else hi - lo + 1))
    for i in range(m):
        # Where the row's mass lies: most cells hold none, most bins of the rest none.
        a, z = nb, -1
        for j in range(nb):
            if mass[i, j] != 0.0:
                a, z = min(a, j), j
        for d in range(2 * reach + 1):
            k = kernel[d]
            for j in range(a, z + 1):
                x = mass[i, j]
                if x == 0.0:
                    continue
                t = first + j + d - reach
                if circular:
                    t = t % bins
                else:
                    t = min(max(t, lo), hi) - lo
                out[i, t] += k * x
    return out



@njit(cache=True, inline="always")
def _ndtr(z: float) -> float:
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


@njit(cache=True, inline="always")
def _psi(z: float) -> float:
    # An antiderivative of Phi: d/dz [z Phi(z) + phi(z)] = Phi(z).
    return z * _ndtr(z) + math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)


@njit(cache=True, nogil=True)
def duration_density(measured: float, distance: NDArray[np.float64],
                     within: NDArray[np.float64], speed: float, speed_sigma: float,
                     latency: float, latency_sigma: float, resolution: float
                     ) -> NDArray[np.float64]:
    """Return the density of blindloc.belief.clock.DriveClock.density, drive by drive.

    N(0, s^2) + Uniform(0, r) + Uniform(-a, a) in closed form, through the first and second
    antiderivatives of the normal density; a uniform far narrower than s is taken at its
    limit, where the closed form would cancel to rounding noise.
    """
    out = np.empty(len(distance))
    for i in range(len(distance)):
        out[i] = _density(measured, distance[i], within[i], speed, speed_sigma, latency,
                          latency_sigma, resolution)
    return out


@njit(cache=True, inline="always")
def _density(measured: float, distance: float, within: float, speed: float,
             speed_sigma: float, latency: float, latency_sigma: float, r: float) -> float:
    tau = distance / speed
    s = math.sqrt((tau * speed_sigma) ** 2 + latency_sigma ** 2 + 1e-8)
    t = measured - (tau + latency)
    a = within / speed
    # Beyond 12 std. devs. of every start and poll the density is below 1e-31 of its top,
    # far under any outlier floor: zero, without the closed form's cancellation.
    if t - a - r > 12.0 * s or t + a < -12.0 * s:
        return 0.0
    wide_a, wide_r = a > 1e-3 * s, r > 1e-3 * s
    if not wide_a and not wide_r:
        z = t / s
        f = math.exp(-0.5 * z * z) / (s * math.sqrt(2 * math.pi))
    elif not wide_a:
        f = (_ndtr(t / s) - _ndtr((t - r) / s)) / r
    elif not wide_r:
        f = (_ndtr((t + a) / s) - _ndtr((t - a) / s)) / (2 * a)
    else:
        f = s / (2 * a * r) * (_psi((t + a) / s) - _psi((t - a) / s)
                               - _psi((t + a - r) / s) + _psi((t - a - r) / s))
    return max(f, 0.0)


@njit(cache=True, nogil=True)
def weigh_rays(at: NDArray[np.int64], target: NDArray[np.int64], column: NDArray[np.int64],
               weight: NDArray[np.float64], distance: NDArray[np.float64],
               within: NDArray[np.float64], mass: NDArray[np.float64],
               second: NDArray[np.float64], rows: NDArray[np.int64],
               target_row: NDArray[np.int64], targets: int, shift: int, measured: float,
               speed: float, speed_sigma: float, latency: float, latency_sigma: float,
               resolution: float, coef: NDArray[np.float64], split: bool
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """One robot's drive along rays traced once for several (blindloc.belief.clock).

    The rays of cell c are ``at[k, c]:at[k, c + 1]`` for each run k of rays in cell order;
    only the robot's own cells' rays are visited. Ray i carries ``weight[i]`` times the
    masses at (its cell, ``column[i] - shift``), ``m`` of ``mass`` and ``n`` of ``second``
    (no rows: none), to (``target[i]``, the same column): with the duration's density f at
    its length and ``coef = (a, b, c, d, e)`` it adds ``m (a f + b) + c n f`` to the moved
    mass, ``m`` to the untimed mass (with ``split``; otherwise it is empty), and
    ``(d m + e n) f`` to the evidence. Row r of the masses is cell ``rows[r]``; cell c is
    row ``target_row[c]`` of the results.
    """
    moved = np.zeros((targets, mass.shape[1]))
    untimed = np.zeros((targets if split else 0, mass.shape[1]))
    two = second.shape[0] > 0
    evidence = 0.0
    for r in range(len(rows)):
        for k in range(at.shape[0]):
            for i in range(at[k, rows[r]], at[k, rows[r] + 1]):
                c = column[i] - shift
                if c < 0 or c >= mass.shape[1]:
                    continue
                w = weight[i] * mass[r, c]
                w2 = weight[i] * second[r, c] if two else 0.0
                if not (w > 0 or w2 > 0):
                    continue
                f = _density(measured, distance[i], within[i], speed, speed_sigma, latency,
                             latency_sigma, resolution)
                t = target_row[target[i]]
                moved[t, c] += w * (coef[0] * f + coef[1]) + coef[2] * w2 * f
                if split:
                    untimed[t, c] += w
                evidence += (coef[3] * w + coef[4] * w2) * f
    return moved, untimed, evidence


@njit(cache=True, nogil=True)
def merge_rays(cell: NDArray[np.int64], mm: NDArray[np.int64], weight: NDArray[np.float64],
               distance: NDArray[np.float64], within: NDArray[np.float64], cells: int
               ) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                          NDArray[np.float64]]:
    """Merge rays of one cell and one length in millimetres: their cell, weight, mean lengths.

    Groups come sorted by cell, then length; a group's sums run in the rays' order.
    """
    n = len(cell)
    start = np.zeros(cells + 1, dtype=np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(cells):
        start[c + 1] += start[c]
    order = np.empty(n, dtype=np.int64)
    pos = start[:-1].copy()
    for i in range(n):
        order[pos[cell[i]]] = i
        pos[cell[i]] += 1
    g_cell = np.empty(n, dtype=np.int64)
    g_weight, g_dist, g_within = np.empty(n), np.empty(n), np.empty(n)
    g = 0
    for c in range(cells):
        block = order[start[c]:start[c + 1]]
        if len(block) == 0:
            continue
        block = block[np.argsort(mm[block], kind="mergesort")]
        i = 0
        while i < len(block):
            key = mm[block[i]]
            w = wd = wi = 0.0
            while i < len(block) and mm[block[i]] == key:
                k = block[i]
                w += weight[k]
                wd += weight[k] * distance[k]
                wi += weight[k] * within[k]
                i += 1
            g_cell[g], g_weight[g] = c, w
            g_dist[g], g_within[g] = wd / max(w, 1e-300), wi / max(w, 1e-300)
            g += 1
    return g_cell[:g], g_weight[:g], g_dist[:g], g_within[:g]


@njit(cache=True, nogil=True)
def outcome_scores(target: NDArray[np.int64], weight: NDArray[np.float64],
                   mean: NDArray[np.float64], var: NDArray[np.float64],
                   seconds: NDArray[np.float64], outlier: float, horizon: float,
                   length: NDArray[np.float64], cut: float, entropy: bool
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the peak and sum of p log(p / length) of each belief :func:`timed_beliefs` gives.

    ``target`` must be sorted: each cell's rows are summed, then left, so that a map of
    many cells costs only the cells the rows reach (the rest hold nothing).
    """
    n = len(seconds)
    order = np.argsort(seconds)
    ranked = seconds[order]
    acc, total = np.empty(n), np.zeros(n)
    top, ent = np.zeros(n), np.zeros(n)
    g = 0
    while g < len(target):
        c = target[g]
        acc[:] = 0.0
        floor = 0.0
        while g < len(target) and target[g] == c:
            floor += weight[g] * outlier / horizon
            _add_normal(acc, ranked, weight[g] * (1.0 - outlier), mean[g], var[g], cut)
            g += 1
        for j in range(n):
            x = acc[j] + floor
            total[j] += x
            top[j] = max(top[j], x)
            if entropy and x > 0.0:
                ent[j] += x * math.log(x / length[c])
    out_top, out_ent = np.zeros(n), np.zeros(n)
    for j in range(n):
        if total[j] > 0.0:
            out_top[order[j]] = top[j] / total[j]
            out_ent[order[j]] = ent[j] / total[j] - math.log(total[j]) if entropy else 0.0
    return out_top, out_ent
