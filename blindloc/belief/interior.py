"""A robot put down anywhere: the belief after its first drive, from the uniform area density.

A robot standing at a point q of C (uniformly by area) that drives at heading theta stops at
the first boundary point its ray meets. For one heading the mass that lands on a boundary
segment is the area of C whose forward ray meets that segment first: in coordinates where
the ray points up, each vertical line crosses the boundary at sorted heights, the free
intervals between them alternate with the outside, and each free interval's mass lands on the
segment at its top. Between two consecutive vertex abscissae the crossings are linear in the
abscissa, so the slab's area is its width times the interval's length at the slab's middle:
:func:`landing_areas` is exact for each heading (to rounding). The heading error is integrated
by Gauss-Legendre quadrature within each heading-error bin of the joint model
(:func:`anywhere_belief`); the quadrature, not the area, is the one approximation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.belief.cell import WINDOW
from blindloc.belief.joint import BINS_PER_SIGMA, JointBelief, joint_prior
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells

#: Gauss-Legendre nodes per heading-error bin (bins are sigma / 2 wide by default).
NODES = 3

#: The initial heading error is known to within this (radians); more is not "roughly".
MAX_INITIAL_SIGMA = 0.5


def landing_areas(cells: Cells, headings: Sequence[float] | NDArray[np.float64],
                  region: shapely.Geometry | None = None) -> NDArray[np.float64]:
    """Return, per cell and heading, the area of C whose forward ray meets the cell first.

    Parameters
    ----------
    cells : Cells
        The cells; together they are the whole boundary of C.
    headings : sequence of float
        Drive headings, radians.
    region : shapely polygon, optional
        Count only the part of C inside this convex polygon (a start box).

    Returns
    -------
    ndarray of shape (m, len(headings))
        Square metres. Each column sums to the area of C (within the region).
    """
    a, b = np.asarray(cells.start, dtype=np.float64), np.asarray(cells.end, dtype=np.float64)
    corners = np.zeros((0, 2))
    extra = np.zeros((0, 2))
    if region is not None:
        corners = np.asarray(shapely.get_coordinates(region.exterior), dtype=np.float64)
        segs = shapely.linestrings(np.stack([a, b], axis=1))
        # Where the region's sides cross the walls, the clipped intervals change slope.
        extra = np.asarray(shapely.get_coordinates(
            shapely.intersection(segs, region.exterior)), dtype=np.float64)
    out = np.zeros((len(cells), len(headings)))
    for q, theta in enumerate(headings):
        out[:, q] = _sweep(a, b, float(theta), corners, extra)
    return out


def _sweep(a: NDArray[np.float64], b: NDArray[np.float64], theta: float,
           corners: NDArray[np.float64], extra: NDArray[np.float64]) -> NDArray[np.float64]:
    """One heading of :func:`landing_areas` (``corners``: the region's ring, or empty)."""
    c, s = math.cos(theta), math.sin(theta)
    # x across the ray, y along it.
    ax, ay = a[:, 0] * -s + a[:, 1] * c, a[:, 0] * c + a[:, 1] * s
    bx, by = b[:, 0] * -s + b[:, 1] * c, b[:, 0] * c + b[:, 1] * s
    rx = corners[:, 0] * -s + corners[:, 1] * c
    ry = corners[:, 0] * c + corners[:, 1] * s
    ex = extra[:, 0] * -s + extra[:, 1] * c
    xs = np.unique(np.concatenate([ax, bx, rx, ex]))
    mids, widths = (xs[1:] + xs[:-1]) / 2, np.diff(xs)
    lo, hi = np.minimum(ax, bx), np.maximum(ax, bx)
    first, last = np.searchsorted(xs, lo), np.searchsorted(xs, hi)
    count = last - first
    seg = np.repeat(np.arange(len(a)), count)
    slab = np.repeat(first - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    t = (mids[slab] - ax[seg]) / (bx[seg] - ax[seg])
    y = ay[seg] + t * (by[seg] - ay[seg])
    order = np.lexsort((y, slab))
    seg, slab, y = seg[order], slab[order], y[order]
    # Crossings alternate in, out along each line: pair them within each slab.
    rank = np.arange(len(slab)) - np.searchsorted(slab, slab)
    top = rank % 2 == 1
    bottom = np.flatnonzero(top) - 1
    y_lo, y_hi, where = y[bottom], y[top], slab[top]
    if len(corners):
        cut_lo, cut_hi = _region_span(rx, ry, mids[where])
        y_lo, y_hi = np.maximum(y_lo, cut_lo), np.minimum(y_hi, cut_hi)
    length = np.maximum(y_hi - y_lo, 0.0)
    return np.asarray(np.bincount(seg[top], weights=length * widths[where], minlength=len(a)),
                      dtype=np.float64)


def _region_span(rx: NDArray[np.float64], ry: NDArray[np.float64], x: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lowest and highest y of a convex ring (rotated coordinates) on each vertical line x."""
    x0, x1, y0, y1 = rx[:-1], rx[1:], ry[:-1], ry[1:]
    spans = (np.minimum(x0, x1)[None, :] <= x[:, None]) & (x[:, None] <= np.maximum(x0, x1)) \
        & (x0 != x1)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        y = y0 + (x[:, None] - x0) * (y1 - y0) / (x1 - x0)
    lo = np.where(spans, y, np.inf).min(axis=1)
    hi = np.where(spans, y, -np.inf).max(axis=1)
    return lo, hi


def check_initial_sigma(value: float) -> float:
    """Return the initial heading error's std. dev. if it is one (radians), else raise."""
    if not (math.isfinite(value) and 0 <= value <= MAX_INITIAL_SIGMA):
        raise InputError(f"the initial heading sigma must be a number of radians in "
                         f"[0, {MAX_INITIAL_SIGMA:g}] ({math.degrees(MAX_INITIAL_SIGMA):.0f} "
                         f"degrees; a heading known no better is not known), got {value:g}")
    return float(value)


def anywhere_belief(cells: Cells, heading: float, sigma: float, initial: float = 0.0,
                    stages: int = 1, bins_per_sigma: float = BINS_PER_SIGMA,
                    region: shapely.Geometry | None = None) -> JointBelief:
    """Return the belief after the first drive of a robot put down anywhere in C (by area).

    Parameters
    ----------
    cells : Cells
        The cells.
    heading : float
        The first drive's commanded heading, radians.
    sigma : float
        Per-stage heading error std. dev., radians (> 0).
    initial : float
        Std. dev. of the initial heading error, radians: the error after the first turn is
        N(0, initial^2 + sigma^2).
    stages : int
        The most stages the belief will be stepped through in all (sizes the error grid as
        :func:`blindloc.belief.joint.joint_prior` does).
    bins_per_sigma : float
        Resolution of the heading error.
    region : shapely polygon, optional
        The robot starts uniformly in C inside this convex polygon instead.

    Returns
    -------
    JointBelief
        Mass over (cell, accumulated heading-error bin) after stage 1; its marginal is the
        paper model's stage-1 belief.

    Raises
    ------
    InputError
        When the region holds no part of C.
    """
    check_initial_sigma(initial)
    grid = joint_prior(np.full(len(cells), 1 / len(cells)), sigma, stages, bins_per_sigma,
                       initial=initial)
    spread = math.hypot(initial, sigma)
    w = grid.width
    g = np.arange(grid.bins)
    centre = (g - grid.centre) * w
    if grid.circular:
        used = g
    else:
        used = g[np.abs(centre) <= WINDOW * spread + w]
    x, gw = np.polynomial.legendre.leggauss(NODES)
    nodes = (centre[used][:, None] + x[None, :] * w / 2).ravel()
    weights = (_wrapped_pdf(nodes, spread) * np.tile(gw, len(used)) * w / 2)
    areas = landing_areas(cells, heading + nodes, region)
    mass = (areas * weights[None, :]).reshape(len(cells), len(used), NODES).sum(axis=2)
    total = mass.sum()
    if not total > 0:
        raise InputError("the start region holds no part of the configuration space")
    mass /= total
    if grid.circular:
        return JointBelief(mass=mass, width=w, centre=grid.centre, circular=True,
                           bins=grid.bins)
    return JointBelief(mass=mass, width=w, centre=grid.centre, circular=False,
                       first=int(used[0]), bins=grid.bins)


def _wrapped_pdf(x: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """Density of the normal N(0, s^2) wrapped onto the circle, at x in (-pi, pi] or near."""
    turns = int(math.ceil(WINDOW * s / (2 * math.pi))) + 1
    shifts = 2 * math.pi * np.arange(-turns, turns + 1)
    z = (x[:, None] + shifts[None, :]) / s
    return np.asarray(np.exp(-z * z / 2).sum(axis=1) / (s * math.sqrt(2 * math.pi)),
                      dtype=np.float64)
