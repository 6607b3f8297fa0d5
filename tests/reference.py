"""Slow, obviously-correct references the fast paths are tested against.

Nothing here shares code with blindloc's visibility or belief modules: visibility comes from
shapely containment tests, probabilities from the wrapped normal integrated per visible piece.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.special import ndtr

from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.visibility import Profiles


def visible_pieces(cspace: CSpace, cells: Cells, i: int, prepared: shapely.Geometry | None = None
                   ) -> dict[int, list[tuple[NDArray[np.float64], NDArray[np.float64]]]]:
    """V_i with, per visible cell, the maximal visible pieces ``(p1, p2)`` of that cell.

    On each cell, visibility from m_i can change only where a line from m_i through a vertex
    of C crosses it; between two such parameters one containment test decides.
    """
    poly = prepared if prepared is not None else cspace.polygon()
    m = cells.mid[i]
    verts = cspace.vertices
    scale = float(np.abs(verts).max()) + 1.0
    out: dict[int, list[tuple[NDArray[np.float64], NDArray[np.float64]]]] = {}
    tests: list[tuple[int, float, float]] = []
    segs = []
    for j in range(len(cells)):
        if j == i:
            continue
        s, e = cells.start[j], cells.end[j]
        d = e - s
        ts = [0.0, 1.0]
        for v in verts:
            r = v - m
            den = r[0] * d[1] - r[1] * d[0]
            if abs(den) < 1e-15:
                continue
            w = s - m
            t = (w[0] * r[1] - w[1] * r[0]) / den  # s + t d on the line m + lam r
            lam = (w[0] * d[1] - w[1] * d[0]) / den
            if 0 < t < 1 and lam > 0:
                ts.append(float(t))
        ts = sorted(set(ts))
        for a, b in zip(ts[:-1], ts[1:], strict=True):
            if b - a < 1e-13:
                continue
            q = s + d * (a + b) / 2
            # The open segment m -> q must run through the interior of C.
            # Shrunk by a nanometre-scale margin, larger than the coordinates' rounding.
            f = max(1e-9, 1e-13 * scale / max(float(np.hypot(*(q - m))), 1e-300))
            segs.append(shapely.LineString([m + (q - m) * f, q - (q - m) * f]))
            tests.append((j, a, b))
    if not segs:
        return out
    ok = shapely.contains_properly(poly, np.array(segs, dtype=object))
    for (j, a, b), good in zip(tests, ok, strict=True):
        if not good:
            continue
        s, d = cells.start[j], cells.end[j] - cells.start[j]
        pieces = out.setdefault(j, [])
        if pieces and np.allclose(pieces[-1][1], s + d * a, atol=1e-12, rtol=0):
            pieces[-1] = (pieces[-1][0], s + d * b)
        else:
            pieces.append((s + d * a, s + d * b))
    return out


def wrapped_normal_mass(a: float, width: float, u: float, s: float) -> float:
    """Probability that u + N(0, s^2), taken modulo 2 pi, lies in the arc [a, a + width]."""
    lo = (a - u + np.pi) % (2 * np.pi) - np.pi
    turns = int(np.ceil(10 * s / (2 * np.pi))) + 2
    n = np.arange(-turns, turns + 1) * 2 * np.pi
    return float(np.sum(ndtr((lo + width + n) / s) - ndtr((lo + n) / s)))


def literal_matrix(cspace: CSpace, cells: Cells, u: float, k: int, sigma: float,
                   pieces: list[dict[int, list[tuple[NDArray[np.float64], NDArray[np.float64]]]]]
                   | None = None) -> NDArray[np.float64]:
    """Algorithm 1 as printed: R[l, i] = integral of p_k over the angles m_i sees s_l under."""
    mcount = len(cells)
    s = sigma * np.sqrt(k)
    r = np.zeros((mcount, mcount))
    poly = cspace.polygon()
    shapely.prepare(poly)
    for i in range(mcount):
        vis = pieces[i] if pieces is not None else visible_pieces(cspace, cells, i, poly)
        m = cells.mid[i]
        for j, parts in vis.items():
            for p1, p2 in parts:
                t1 = np.arctan2(*(p1 - m)[::-1])
                t2 = np.arctan2(*(p2 - m)[::-1])
                width = (t2 - t1 + np.pi) % (2 * np.pi) - np.pi
                a = t1 if width > 0 else t2
                r[j, i] += wrapped_normal_mass(float(a), abs(float(width)), u, s)
        r[i, i] = 1.0 - r[:, i].sum()
    return r


def all_pieces(cspace: CSpace, cells: Cells
               ) -> list[dict[int, list[tuple[NDArray[np.float64], NDArray[np.float64]]]]]:
    """visible_pieces for every cell (reuse across several headings)."""
    poly = cspace.polygon()
    shapely.prepare(poly)
    return [visible_pieces(cspace, cells, i, poly) for i in range(len(cells))]


def literal_step(cspace: CSpace, cells: Cells, belief: NDArray[np.float64], u: float, k: int,
                 sigma: float, pieces: list[dict[int, list[tuple[NDArray[np.float64],
                                                                 NDArray[np.float64]]]]]
                 | None = None) -> NDArray[np.float64]:
    """P_{k+1} = R_{u,k} P_k with the literal matrix."""
    return literal_matrix(cspace, cells, u, k, sigma, pieces) @ belief


def brute_force_hits(cspace: CSpace, cells: Cells, i: int,
                     headings: NDArray[np.float64]) -> NDArray[np.int64]:
    """Cell each ray from m_i first meets (i itself when it points into the wall), by shapely."""
    m = cells.mid[i]
    poly = cspace.polygon()
    boundary = poly.boundary
    reach = 4 * float(np.hypot(*(np.ptp(cspace.vertices, axis=0))))
    ends = m + reach * np.stack([np.cos(headings), np.sin(headings)], axis=1)
    rays = shapely.linestrings(np.stack([np.broadcast_to(m, ends.shape), ends], axis=1))
    hits = shapely.intersection(rays, boundary)
    inward = np.cos(headings - cells.normal_angle[i]) > 0
    segs = shapely.linestrings(np.stack([cells.start, cells.end], axis=1))
    tree = shapely.STRtree(segs)
    out = np.full(len(headings), i, dtype=np.int64)
    for n, (hit, ok) in enumerate(zip(hits, inward, strict=True)):
        if not ok:
            continue
        pts = shapely.get_coordinates(hit)
        d = np.hypot(*(pts - m).T)
        far = d > 1e-12 * reach
        if not far.any():
            continue
        q = pts[far][np.argmin(d[far])]
        out[n] = int(tree.query_nearest(shapely.Point(q))[0])
    return out


def particle_joint(profiles: Profiles, prior: NDArray[np.float64], headings: list[float],
                   sigma: float, n: int, seed: int,
                   biases: tuple[tuple[float, float], ...] = ()) -> NDArray[np.float64]:
    """The cell model with one accumulated error, by particles: the joint belief's reference.

    Each particle stands on a cell midpoint (the model's approximation), carries its own
    error E_k = r_1 + ... + r_k and moves to the target of the profile interval its heading
    falls in, or stays. With ``biases`` ((bias, weight), ...) each particle also draws a
    spin-rate bias B and heads B times the turns so far further round (each turn the
    shorter way from the previous heading, the first from 0). Returns the fraction of
    particles on each cell at the end.
    """
    rng = np.random.default_rng(seed)
    cell = rng.choice(len(prior), size=n, p=prior)
    error = np.zeros(n)
    bias = np.zeros(n)
    if biases:
        bias = rng.choice([b for b, _ in biases], size=n, p=[w for _, w in biases])
    turned, prev = 0.0, 0.0
    for u in headings:
        turned += math.remainder(u - prev, 2 * math.pi)
        prev = u
        error += rng.normal(0.0, sigma, n)
        for t in range(n):
            lo, hi, tgt = profiles.intervals(int(cell[t]))
            phi = profiles.normal_angle[cell[t]]
            rel = math.remainder(u + error[t] + bias[t] * turned - phi, 2 * math.pi)
            hit = np.flatnonzero((lo - phi <= rel) & (rel < hi - phi))
            if len(hit):
                cell[t] = tgt[hit[0]]
    return np.bincount(cell, minlength=len(prior)) / n


def _integrated_cdf(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """An antiderivative of Phi: d/dt [t Phi(t) + phi(t)] = Phi(t)."""
    return np.asarray(t * ndtr(t) + np.exp(-t * t / 2) / math.sqrt(2 * math.pi))


def literal_joint_step(mass: NDArray[np.float64], width: float, centre: int, circular: bool,
                       exact_zero: bool, profiles: Profiles, heading: float,
                       sigma: float) -> NDArray[np.float64]:
    """One joint-model stage on the whole error grid, from the model's definition.

    ``mass`` is (cells, grid bins), bin g centred on ``(g - centre) * width``. Diffusion: the
    chance of going from bin g (mass uniform on it, or exactly on its centre before the first
    stage) to bin h is integrated in closed form; past the ends of a span that does not wrap
    the mass stays in the end bin. Drive: for every (cell, bin), the part of the bin's heading
    range ``heading + e +- width / 2`` that each profile interval covers (modulo 2 pi) moves
    to that interval's target; the rest stays. No truncation, no pruning.
    """
    m, nb = mass.shape
    centres = (np.arange(nb) - centre) * width
    lo_edge, hi_edge = centres - width / 2, centres + width / 2
    # Transition from bin g to bin h, for every shift that lands on the grid or beyond.
    shifts = np.arange(-nb - 2 * int(8 * sigma / width) - 2, nb + 2 * int(8 * sigma / width) + 3)
    spread = np.zeros_like(mass)
    for g in range(nb):
        column = mass[:, g]
        if not column.any():
            continue
        h_lo = centres[g] + shifts * width - width / 2
        h_hi = h_lo + width
        if exact_zero:
            p = ndtr((h_hi - centres[g]) / sigma) - ndtr((h_lo - centres[g]) / sigma)
        else:
            a, b = lo_edge[g], hi_edge[g]
            p = sigma / width * ((_integrated_cdf((h_hi - a) / sigma)
                                  - _integrated_cdf((h_hi - b) / sigma))
                                 - (_integrated_cdf((h_lo - a) / sigma)
                                    - _integrated_cdf((h_lo - b) / sigma)))
        dest = g + shifts
        dest = dest % nb if circular else np.clip(dest, 0, nb - 1)
        for h, q in zip(dest, p, strict=True):
            spread[:, h] += column * q
    out = np.zeros_like(mass)
    for i in range(m):
        lo, hi, tgt = profiles.intervals(i)
        for g in range(nb):
            x = spread[i, g]
            if x == 0:
                continue
            a = heading + centres[g] - width / 2
            b = a + width
            left = x
            for interval_lo, interval_hi, t in zip(lo, hi, tgt, strict=True):
                covered = sum(max(0.0, min(b, interval_hi + s) - max(a, interval_lo + s))
                              for s in (-4 * math.pi, -2 * math.pi, 0.0, 2 * math.pi,
                                        4 * math.pi))
                out[t, g] += x * covered / width
                left -= x * covered / width
            out[i, g] += left
    return out


def disk_contact(q: NDArray[np.float64], heading: float, walls: NDArray[np.float64],
                 rho: float) -> float:
    """How far a disk of radius ``rho`` centred at ``q`` drives along ``heading`` (metres).

    Exact: the first point of the ray at distance ``rho`` from a wall segment, over the two
    circles round the segment's ends and its two offset lines. ``walls`` holds the
    segments of W as an array of shape (S, 2, 2); ``q`` is at least ``rho`` from all of them.
    """
    d = np.array([math.cos(heading), math.sin(heading)])
    a, b = walls[:, 0], walls[:, 1]
    best = math.inf
    for p in (a, b):
        w = q - p
        wd = w @ d
        disc = wd * wd - (w * w).sum(axis=1) + rho * rho
        t = -wd - np.sqrt(np.maximum(disc, 0.0))
        ok = (disc >= 0) & (t >= 0)
        if ok.any():
            best = min(best, float(t[ok].min()))
    e = b - a
    length = np.hypot(e[:, 0], e[:, 1])
    e = e / length[:, None]
    n = np.column_stack([-e[:, 1], e[:, 0]])
    s0 = np.einsum("ij,ij->i", q - a, n)
    dn = n @ d
    side = np.where(s0 > 0, rho, -rho)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (side - s0) / dn
    foot = np.einsum("ij,ij->i", q + t[:, None] * d - a, e)
    ok = (np.sign(dn) == -np.sign(s0)) & (t >= 0) & (foot >= 0) & (foot <= length)
    if ok.any():
        best = min(best, float(t[ok].min()))
    return best
