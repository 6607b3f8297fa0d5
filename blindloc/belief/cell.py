"""The belief over cells: priors, the one-stage update (Algorithm 1), entropy and peak.

A stage with commanded heading u at stage index k moves mass from source cell i to the target
of each profile interval with probability ``Phi((hi - u)/s_k) - Phi((lo - u)/s_k)``,
``s_k = sigma * sqrt(k)``; what does not move (the heading points into the robot's own wall)
stays. The heading error is a wrapped normal; the update is exact for it to ~Phi(-WINDOW).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import shapely
from numpy.typing import NDArray
from scipy.special import ndtr

from blindloc._kernels import window_step
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles

#: Intervals farther than WINDOW * s_k from the heading are skipped: Phi(-6.5) ~ 4e-11.
WINDOW = 6.5
#: From this heading spread on (radians) the wrapped normal is uniform to 1e-14.
UNIFORM = 8.0
#: Spacing of per-source keys, larger than 2 pi plus the widest query window.
_KEY = 8.0

EntropyKind = Literal["true", "paper"]


def uniform_prior(cells: Cells) -> NDArray[np.float64]:
    """Return the uniform prior over the boundary (paper, eq. 2): ``len_i / perimeter``."""
    return np.asarray(cells.length / cells.length.sum(), dtype=np.float64)


def region_prior(cells: Cells, region: shapely.Geometry) -> NDArray[np.float64]:
    """Return a prior uniform along the part of the boundary inside ``region``.

    Parameters
    ----------
    cells : Cells
        The cells.
    region : shapely geometry
        Where the robot may start (a polygon, say); cells get mass by the length inside it.

    Raises
    ------
    InputError
        When no cell meets the region.
    """
    segs = shapely.linestrings(np.stack([cells.start, cells.end], axis=1))
    inside = shapely.length(shapely.intersection(segs, region))
    total = float(inside.sum())
    if total <= 0:
        raise InputError("the start region contains no part of the configuration space boundary")
    return np.asarray(inside / total, dtype=np.float64)


def nearest_cell(cells: Cells, point: tuple[float, float]) -> tuple[int, float]:
    """Return the cell nearest to ``point`` and its distance in metres."""
    d = _segment_distance(cells, np.asarray(point, dtype=np.float64))
    i = int(np.argmin(d))
    return i, float(d[i])


def within(belief: NDArray[np.float64], cells: Cells, point: tuple[float, float],
           radius: float) -> float:
    """Return the chance that the robot ends within ``radius`` of ``point``.

    Each cell's mass is taken as spread evenly along it (the density the belief stands
    for): a cell counts by the part of it inside the disk. A plan's target cell lies inside
    the disk of epsilon around its midpoint whole; a neighbour round a corner counts in part,
    as it does in simulation.
    """
    a, d = cells.start, cells.end - cells.start
    rel = a - np.asarray(point, dtype=np.float64)
    qa = np.einsum("ij,ij->i", d, d)
    qb = 2 * np.einsum("ij,ij->i", rel, d)
    qc = np.einsum("ij,ij->i", rel, rel) - radius * radius
    disc = qb * qb - 4 * qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    t0 = np.clip((-qb - root) / (2 * qa), 0, 1)
    t1 = np.clip((-qb + root) / (2 * qa), 0, 1)
    inside = np.where(disc > 0, t1 - t0, 0.0)
    return float(np.clip(np.asarray(belief, dtype=np.float64) @ inside, 0.0, 1.0))


def point_prior(cells: Cells, point: tuple[float, float]) -> NDArray[np.float64]:
    """Return a prior with all mass on the cell nearest to ``point``."""
    p = np.zeros(len(cells))
    p[nearest_cell(cells, point)[0]] = 1.0
    return p


def _segment_distance(cells: Cells, q: NDArray[np.float64]) -> NDArray[np.float64]:
    d = cells.end - cells.start
    t = np.clip(np.einsum("ij,ij->i", q - cells.start, d) / np.einsum("ij,ij->i", d, d), 0, 1)
    return np.asarray(np.hypot(*(cells.start + t[:, None] * d - q).T), dtype=np.float64)


def step(
    belief: NDArray[np.float64],
    profiles: Profiles,
    heading: float,
    stage: int,
    sigma: float,
    initial: float = 0.0,
) -> NDArray[np.float64]:
    """Update the belief for one stage: rotate to ``heading``, drive until the bump.

    Parameters
    ----------
    belief : ndarray of shape (m,)
        P_k, probabilities over cells summing to 1.
    profiles : Profiles
        The map's visibility profiles.
    heading : float
        Commanded absolute heading u, radians.
    stage : int
        Stage index k >= 1; the heading error then has standard deviation ``sigma * sqrt(k)``.
    sigma : float
        Per-stage heading error standard deviation, radians.
    initial : float
        Std. dev. of the initial heading error, radians: stage k's error then has variance
        ``initial**2 + k * sigma**2``.

    Returns
    -------
    ndarray of shape (m,)
        P_{k+1}. Mass is conserved to rounding; the input is not modified.

    Notes
    -----
    Only the intervals of cells that carry mass and that lie within ``WINDOW * s_k`` of the
    heading are touched, so a stage costs far less than a pass over all intervals.
    """
    if stage < 1:
        raise InputError(f"stage index must be >= 1, got {stage}")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise InputError(f"sigma must be a finite number >= 0 (radians), got {sigma}")
    if not (np.isfinite(initial) and initial >= 0):
        raise InputError(f"the initial heading sigma must be >= 0 radians, got {initial}")
    s = max(float(np.sqrt(initial**2 + stage * sigma**2)), 1e-300)
    p = np.asarray(belief, dtype=np.float64)
    if WINDOW * s <= np.pi / 2:
        return _step_window(p, profiles, heading, s)
    return _step_full(p, profiles, heading, s)


def _step_full(p: NDArray[np.float64], profiles: Profiles, heading: float,
               s: float) -> NDArray[np.float64]:
    """Every interval of every source, with enough turns of the wrapped normal."""
    phi = profiles.normal_angle
    active = np.flatnonzero(p > 0)
    u = phi[active] + (heading - phi[active] + np.pi) % (2 * np.pi) - np.pi
    first, last = profiles.offsets[active], profiles.offsets[active + 1]
    count = last - first
    idx = np.repeat(first - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    if s >= UNIFORM:
        # The wrapped normal is uniform to within exp(-s^2 / 2) < 1e-14.
        w = (profiles.hi[idx] - profiles.lo[idx]) / (2 * np.pi)
    else:
        # The turns left out lie at least WINDOW * s away from every interval.
        turns = int(np.ceil(WINDOW * s / (2 * np.pi))) + 1
        src_u = np.repeat(u, count)
        w = np.zeros(len(idx))
        for shift in 2 * np.pi * np.arange(-turns, turns + 1):
            w += ndtr((profiles.hi[idx] - src_u + shift) / s) - ndtr(
                (profiles.lo[idx] - src_u + shift) / s)
    src = np.repeat(active, count)
    moved = p[src] * w
    m = len(p)
    out = p + np.bincount(profiles.target[idx], weights=moved, minlength=m)
    out -= np.bincount(src, weights=moved, minlength=m)
    return np.clip(out, 0.0, 1.0)


def _step_window(p: NDArray[np.float64], profiles: Profiles, heading: float,
                 s: float) -> NDArray[np.float64]:
    """Only the intervals within WINDOW * s of the heading, one normal CDF per breakpoint."""
    ch = _chain(profiles)
    out = window_step(p, profiles.normal_angle, float(heading), float(s), WINDOW * s,
                      ch.offsets, ch.count, ch.bounds, ch.target, ch.table, ch.bin_width)
    return np.clip(np.asarray(out, dtype=np.float64), 0.0, 1.0)


class _Chain:
    """Profiles re-laid for the windowed step: per source, one run of sorted breakpoints.

    Source i owns ``bounds[offsets[i] : offsets[i] + count[i] + 1]`` (angles relative to its
    normal); interval j of it runs between breakpoints j and j + 1 and reaches
    ``target[offsets[i] + j]``. Gaps between profile intervals become intervals that reach
    the source itself, so mass in them stays. ``table[i, q]`` is the first interval of i whose
    upper end exceeds ``-pi/2 + q * bin_width``: a window is found with two lookups.
    """

    bins = 128
    bin_width = np.pi / bins

    def __init__(self, profiles: Profiles) -> None:
        m = len(profiles)
        src = profiles.source
        lo = profiles.lo - profiles.normal_angle[src]
        hi = profiles.hi - profiles.normal_angle[src]
        gap = (src[1:] == src[:-1]) & (lo[1:] > hi[:-1])
        all_src = np.concatenate([src, src[:-1][gap]])
        all_lo = np.concatenate([lo, hi[:-1][gap]])
        all_hi = np.concatenate([hi, lo[1:][gap]])
        all_tgt = np.concatenate([profiles.target.astype(np.intp), src[:-1][gap]])
        order = np.lexsort((all_lo, all_src))
        all_src, all_lo, all_hi, all_tgt = (all_src[order], all_lo[order], all_hi[order],
                                            all_tgt[order])
        self.count = np.bincount(all_src, minlength=m)
        self.offsets = np.concatenate([[0], np.cumsum(self.count + 1)[:-1]]).astype(np.intp)
        total = int(self.count.sum()) + m
        self.bounds = np.zeros(total)
        self.target = np.full(total, m, dtype=np.intp)
        first = np.concatenate([[0], np.cumsum(self.count)[:-1]]).astype(np.intp)
        local = np.arange(len(all_src)) - first[all_src]
        slot = self.offsets[all_src] + local
        self.target[slot] = all_tgt
        self.bounds[slot + 1] = all_hi
        starts = local == 0
        self.bounds[slot[starts]] = all_lo[starts]
        edges = -np.pi / 2 + self.bin_width * np.arange(self.bins + 1)
        keys = all_src * _KEY + all_hi
        query = (np.arange(m)[:, None] * _KEY + edges[None, :]).ravel()
        found = np.searchsorted(keys, query, side="right").reshape(m, self.bins + 1)
        self.table = (found - first[:, None]).astype(np.intp)


def _chain(profiles: Profiles) -> _Chain:
    """Return the profiles' chain layout, built once and kept on the (immutable) profiles."""
    cached = profiles.__dict__.get("_chain")
    if cached is None:
        cached = _Chain(profiles)
        object.__setattr__(profiles, "_chain", cached)
    return cached  # type: ignore[no-any-return]


def entropy(belief: NDArray[np.float64], cells: Cells, kind: EntropyKind = "true") -> float:
    """Differential entropy of the density the belief induces on the boundary.

    Parameters
    ----------
    belief : ndarray of shape (m,)
        Probabilities over cells.
    cells : Cells
        The cells (their lengths).
    kind : {"true", "paper"}
        ``"true"``: ``-sum P_i log(P_i / len_i)``, the entropy of the piecewise-constant density
        (design.md). ``"paper"``: the paper's eq. (6), ``-sum len_i P_i log P_i``.

    Returns
    -------
    float
        The entropy in nats; ``0 log 0`` is taken as 0.
    """
    p = np.asarray(belief, dtype=np.float64)
    nz = p > 0
    if kind == "true":
        return float(-np.sum(p[nz] * np.log(p[nz] / cells.length[nz])))
    if kind == "paper":
        return float(-np.sum(cells.length[nz] * p[nz] * np.log(p[nz])))
    raise InputError(f"unknown entropy kind {kind!r} (valid: true, paper)")


def peak(belief: NDArray[np.float64]) -> tuple[int, float]:
    """Return the most probable cell (lowest index on ties) and its probability."""
    i = int(np.argmax(belief))
    return i, float(belief[i])
