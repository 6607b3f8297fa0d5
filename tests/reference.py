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


def shifted_sum(mass: NDArray[np.float64], first: int, lo: int, hi: int, bins: int,
                circular: bool, kernel: NDArray[np.float64]) -> NDArray[np.float64]:
    """Diffusion as the sum of the mass's copies shifted by every tap of ``kernel``.

    Grid bins ``lo .. hi`` (all of them, wrapping, when ``circular``); a copy shifted past
    an end of a grid that does not wrap leaves its mass in the end bin.
    """
    reach = (len(kernel) - 1) // 2
    out = np.zeros((mass.shape[0], bins if circular else hi - lo + 1))
    for tap, k in enumerate(kernel):
        for j in range(mass.shape[1]):
            t = first + j + tap - reach
            t = t % bins if circular else min(max(t, lo), hi) - lo
            out[:, t] += k * mass[:, j]
    return out


def mixture_density(measured: float, distance: float, within: float, speed: float,
                    speed_sigma: float, latency: float, latency_sigma: float,
                    resolution: float) -> float:
    """The drive-time density by numerical convolution of its three parts.

    N(d / v + latency, s^2) with s^2 = (d / v speed_sigma)^2 + latency_sigma^2, plus
    Uniform(0, resolution), plus Uniform(-within / v, within / v): the normal's CDF
    averaged over the two uniforms on a fine midpoint grid.
    """
    tau = distance / speed
    s = math.sqrt((tau * speed_sigma) ** 2 + latency_sigma**2 + 1e-8)
    a = within / speed
    n = 400
    u = (np.arange(n) + 0.5) / n
    # Both uniforms' offsets, every pair: the density of the sum at t is the mean of the
    # normal's density at t less the offsets.
    offsets = (resolution * u)[:, None] + (a * (2 * u - 1))[None, :]
    z = (measured - tau - latency - offsets) / s
    return float(np.mean(np.exp(-0.5 * z * z)) / (s * math.sqrt(2 * math.pi)))


def literal_rays(mass: NDArray[np.float64], offsets: NDArray[np.float64], width: float,
                 profiles: Profiles, cells: Cells, spill: bool
                 ) -> list[tuple[int, int, int, float, float, float]]:
    """Every ray of mass[i, b], written out: (source, target, bin, weight, length, within).

    For each (cell, bin) and each of the cell's profile intervals, the part of the bin's
    headings ``offsets[b] +- width / 2`` (modulo 2 pi) the interval covers is traced at
    three Gauss-Legendre headings from the cell's midpoint to the target cell's line: the
    length, clipped to the target segment's nearest and farthest points; how much it
    changes as the start slides along the source cell (at most 20 half-lengths); and with
    ``spill`` the share of robots from along the source cell that land past either end
    of the target, which goes to the neighbour on that side. The rest of the bin stays.
    """
    nodes = [(-math.sqrt(0.6) / 2, 5 / 18), (0.0, 8 / 18), (math.sqrt(0.6) / 2, 5 / 18)]
    ring = cells.ring
    out = []

    def neighbour(c: int, step: int) -> int:
        same = np.flatnonzero(ring == ring[c])
        return int(same[(int(np.flatnonzero(same == c)[0]) + step) % len(same)])

    for i, b in zip(*np.nonzero(mass), strict=True):
        w = float(mass[i, b])
        a0, a1 = offsets[b] - width / 2, offsets[b] + width / 2
        left = 1.0
        m = cells.mid[i]
        half = (cells.end[i] - cells.start[i]) / 2
        for lo, hi, tgt in zip(*profiles.intervals(int(i)), strict=True):
            for turn in (-4 * math.pi, -2 * math.pi, 0.0, 2 * math.pi, 4 * math.pi):
                p0, p1 = max(a0, lo + turn), min(a1, hi + turn)
                if p1 <= p0:
                    continue
                share = (p1 - p0) / width
                left -= share
                s0, s1 = cells.start[tgt], cells.end[tgt]
                e = s1 - s0
                for x, q in nodes:
                    h = (p0 + p1) / 2 + x * (p1 - p0)
                    d = np.array([math.cos(h), math.sin(h)])
                    cross = d[0] * e[1] - d[1] * e[0]
                    ws = s0 - m
                    along = min(max(-float(ws @ e) / max(float(e @ e), 1e-300), 0.0), 1.0)
                    near = float(np.hypot(*(ws + along * e)))
                    far = max(float(np.hypot(*ws)), float(np.hypot(*(s1 - m))))
                    if abs(cross) > 1e-12:
                        length = (ws[0] * e[1] - ws[1] * e[0]) / cross
                        slide = min(abs((half[0] * e[1] - half[1] * e[0]) / cross),
                                    20 * float(np.hypot(*half)))
                    else:
                        length, slide = float(np.hypot(*ws)), 0.0
                    length = max(min(max(length, near), far), 0.0)
                    carried = w * share * q
                    if spill:
                        hit = m + length * d
                        tau = min(max(float((hit - s0) @ e) / max(float(e @ e), 1e-300), 0.0),
                                  1.0)
                        hn = abs(half[0] * d[1] - half[1] * d[0])
                        hd = abs(e[0] * d[1] - e[1] * d[0])
                        r = (min(hn / hd, 1.0) if hd > 1e-12 else 1.0) if hn > 0 else 0.0
                        kept = carried
                        for share_out, step in ((max(r - tau, 0.0), -1),
                                                (max(tau + r - 1, 0.0), 1)):
                            if r > 0 and share_out > 0:
                                part = carried * share_out / (2 * r)
                                out.append((int(i), neighbour(int(tgt), step), int(b), part,
                                            length, slide))
                                kept -= part
                        carried = kept
                    out.append((int(i), int(tgt), int(b), carried, length, slide))
        out.append((int(i), int(i), int(b), w * max(left, 0.0), 0.0, 0.0))
    return out


def plain_scores(spread: NDArray[np.float64], errors: NDArray[np.float64], width: float,
                 headings: int, samples: int, goal: float, profiles: Profiles, cells: Cells,
                 clock: object, rng: np.random.Generator, identify: bool = False
                 ) -> list[float | None]:
    """The closed loop's ``reach`` score of each candidate heading, by the dense formula.

    Per candidate: the drives' rays (blindloc's own tracing, which ``literal_rays`` judges),
    ``samples`` durations drawn from their predictive law as the lookahead draws them, the
    rays to one cell within a millimetre merged with ``np.unique``, every cell's posterior
    at every duration written out as a dense array and normalized, then its peak: the
    share of durations whose peak reaches ``goal`` (the stop's), plus the mean peak, times
    ``samples``. None where no mass moves.
    """
    from blindloc.belief.rays import pieces

    out: list[float | None] = []
    for c in range(headings):
        u = 2 * math.pi * c / headings - math.pi
        p = pieces(spread, u + errors, width, profiles, cells)
        total = p.weight.sum()
        if not total > 0:
            out.append(None)
            continue
        pick = rng.choice(len(p.weight), size=samples, p=p.weight / total)
        length = p.distance[pick] + p.within[pick] * (2 * rng.random(samples) - 1)
        seconds = clock.sample(length, rng)  # type: ignore[attr-defined]
        key = (p.source if identify else p.target) * 100_000 + \
            np.round(p.distance * 1000).astype(np.int64)
        groups, inverse = np.unique(key, return_inverse=True)
        weight = np.bincount(inverse, weights=p.weight)
        dist = np.bincount(inverse, weights=p.weight * p.distance) / np.maximum(weight, 1e-300)
        within = np.bincount(inverse, weights=p.weight * p.within) / np.maximum(weight, 1e-300)
        mean, var = clock.rough(dist, within)  # type: ignore[attr-defined]
        outlier, horizon = clock.outlier, clock.horizon  # type: ignore[attr-defined]
        z = (seconds[None, :] - mean[:, None]) ** 2 / (2 * var[:, None])
        normal = np.where(z < (40.0 if outlier > 0 else np.inf), np.exp(-z), 0.0) / \
            np.sqrt(2 * math.pi * var[:, None])
        post = np.zeros((len(cells), samples))
        np.add.at(post, groups // 100_000,
                  weight[:, None] * ((1 - outlier) * normal + outlier / horizon))
        total_k = post.sum(axis=0)
        post = np.where(total_k > 0, post / np.where(total_k > 0, total_k, 1.0), 0.0)
        top = post.max(axis=0)
        out.append(float((top >= goal).sum() + top.sum()))
    return out
