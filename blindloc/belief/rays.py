"""Where a straight drive from a cell goes: the rays of a belief's (cell, heading bin) mass.

A drive from a cell's midpoint at a heading ends on the cell its visibility interval names,
after the ray's length to that cell's line (:func:`ray_targets`). A belief's mass in a
heading bin is cut where the source's intervals start and end, each piece traced at three
headings (:func:`pieces`); robots away from the source's midpoint land beside the ray's end
and spill onto the neighbouring cells. The clock (:mod:`~blindloc.belief.clock`) weighs each
ray by the density of a measured duration at its length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blindloc._ray_kernels import cut_bins, ray_lengths, trace
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles

#: Where in a piece of a heading bin a drive's length is traced (3-point Gauss-Legendre on
#: [-1/2, 1/2]), and the weights.
SUBHEADINGS = (-0.3872983346207417, 0.0, 0.3872983346207417)
WEIGHTS = (5 / 18, 8 / 18, 5 / 18)
_SUB, _QUAD = np.array(SUBHEADINGS), np.array(WEIGHTS)


def _keys(profiles: Profiles) -> NDArray[np.float64]:
    """One sorted key per interval: its source, then its start's offset from the normal.

    Each source's intervals lie within pi/2 of its normal, so the keys of two sources
    never interleave. Kept on the profiles: every lookahead candidate searches them.
    """
    known = profiles.__dict__.get("_drive_keys")
    if known is not None:
        return known  # type: ignore[no-any-return]
    owner = profiles.source
    keys = np.asarray(owner * 8.0 + (profiles.lo - profiles.normal_angle[owner] + math.pi))
    object.__setattr__(profiles, "_drive_keys", keys)
    return keys


def _length(cells: Cells, source: NDArray[np.int64], target: NDArray[np.int64],
            heading: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the rays' lengths from the sources' midpoints to the targets' lines.

    With them, how much each length changes (+-) as the start moves along its source cell.
    """
    return ray_lengths(np.asarray(source, dtype=np.int64), np.asarray(target, dtype=np.int64),
                       np.asarray(heading, dtype=np.float64), cells.start, cells.end, cells.mid)


def ray_targets(profiles: Profiles, cells: Cells, source: NDArray[np.int64],
                heading: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Where a drive from each source cell's midpoint at each heading stops, and how far.

    Returns
    -------
    target : ndarray of int
        The cell reached; -1 where the heading points into the source's own wall (or
        through no interval: the robot stays).
    distance : ndarray of float
        The ray's length to the target cell's line, metres; 0 where the robot stays.
    """
    src = np.asarray(source, dtype=np.int64)
    u = np.asarray(heading, dtype=np.float64)
    phi = profiles.normal_angle[src]
    rel = np.remainder(u - phi + math.pi, 2 * math.pi)
    idx = np.searchsorted(_keys(profiles), src * 8.0 + rel, side="right") - 1
    ok = (idx >= profiles.offsets[src]) & (idx < profiles.offsets[src + 1])
    idx = np.where(ok, idx, 0)
    inside = ok & (rel + phi - math.pi < profiles.hi[idx])
    target = np.where(inside, profiles.target[idx], -1).astype(np.int64)
    d = np.zeros(len(src))
    if inside.any():
        d[inside] = _length(cells, src[inside], target[inside], u[inside])[0]
    return target, d


@dataclass(frozen=True)
class Pieces:
    """Where the mass of a belief's (cell, heading bin) drives go, one row per traced ray.

    Attributes
    ----------
    source, target, column : ndarray of int
        The cell a ray starts on, the cell it reaches (the source itself: it stays), and
        the heading bin it belongs to.
    weight : ndarray of float
        The mass the ray carries.
    distance, within : ndarray of float
        The ray's length from the source's midpoint, and how much it changes (+-) as the
        start moves along the source cell, metres (both 0 for a robot that stays).
    """

    source: NDArray[np.int64]
    target: NDArray[np.int64]
    column: NDArray[np.int64]
    weight: NDArray[np.float64]
    distance: NDArray[np.float64]
    within: NDArray[np.float64]


def _ring_neighbours(cells: Cells) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Return the cell before and after each cell along its ring (kept on the cells)."""
    known = cells.__dict__.get("_ring_neighbours")
    if known is not None:
        return known  # type: ignore[no-any-return]
    idx = np.arange(len(cells))
    first = np.r_[0, np.flatnonzero(np.diff(cells.ring)) + 1]
    last = np.r_[first[1:] - 1, len(cells) - 1]
    ring_of = np.cumsum(np.r_[0, np.diff(cells.ring) != 0])
    prev = np.where(idx == first[ring_of], last[ring_of], idx - 1)
    nxt = np.where(idx == last[ring_of], first[ring_of], idx + 1)
    found = (prev.astype(np.int64), nxt.astype(np.int64))
    # Every lookahead candidate traces its drives with them: computed once per map.
    object.__setattr__(cells, "_ring_neighbours", found)
    return found


@dataclass(frozen=True)
class Entries:
    """A belief's nonzero (cell, heading bin) masses, in row-major order.

    Attributes
    ----------
    rows, cols : ndarray of int
        Each mass's cell and heading bin.
    weight : ndarray of float
        The masses.
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    weight: NDArray[np.float64]


def entries(mass: NDArray[np.float64], rows: NDArray[np.int64] | None = None) -> Entries:
    """Return the nonzero entries of a (cell, heading bin) mass.

    ``rows``: the (ascending) cells of the mass's rows, if it stores only some.
    """
    at, cols = np.nonzero(mass)
    cells = at.astype(np.int64) if rows is None else np.asarray(rows, dtype=np.int64)[at]
    return Entries(cells, cols.astype(np.int64), mass[at, cols])


def pieces(mass: NDArray[np.float64] | Entries, offsets: NDArray[np.float64], width: float,
           profiles: Profiles, cells: Cells, spill: bool = True) -> Pieces:
    """Trace the drives of mass[i, b] at headings uniform over bin b.

    ``mass`` is dense, or its :class:`Entries`. Bin b spans ``offsets[b] +- width / 2``.
    Each bin is cut where the source's profile intervals start and end, as the joint model
    cuts it; each piece goes to its interval's target with its share of the bin, traced at
    three headings of the piece (the ray's length varies along it). The rest of the bin
    (headings into the source's own wall) stays. With ``spill`` the robots that start away
    from the source's midpoint and so land past the target cell's ends go to the cells
    beside it (their landings are uniform over a range about the midpoint's ray, cut at the
    target's ends): once the clock pins a drive's length to millimetres, which cell it ends
    on is decided there, not at the midpoint. The compiled loops are
    :func:`~blindloc._clock_kernels.cut_bins` and :func:`~blindloc._clock_kernels.trace`.
    """
    e = mass if isinstance(mass, Entries) else entries(mass)
    src, tgt, col, carried, lo, hi, stays = cut_bins(
        e.rows, e.cols, np.asarray(e.weight, dtype=np.float64),
        np.asarray(offsets, dtype=np.float64), float(width), _keys(profiles),
        profiles.offsets, profiles.lo, profiles.hi, profiles.target, profiles.normal_angle)
    prev, nxt = _ring_neighbours(cells)
    return Pieces(*trace(src, tgt, col, carried, lo, hi, cells.start, cells.end, cells.mid,
                         prev, nxt, spill, _SUB, _QUAD, e.rows, e.cols, stays))
