"""A belief over (cell, accumulated heading error): the model the physics actually follows.

The seed's update draws stage k's heading error from N(0, k sigma^2) afresh, as if the
stages' errors were independent. A robot carries one error, E_k = E_{k-1} + r_k: one whose
heading is off stays off. Here the error is a state variable, discretized into bins of width
``w`` (a fraction of sigma). A stage first diffuses every bin by N(0, sigma^2) (mass within a
bin taken as uniform), then drives the mass of each (cell, bin) through the cell's visibility
profile at heading ``u + e_b``, split over the profile intervals by the part of the bin each
covers. The error travels with the mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from blindloc._kernels import joint_stage
from blindloc.belief.cell import WINDOW, _chain
from blindloc.errors import InputError
from blindloc.geometry.visibility import Profiles

#: Default bins per sigma; tests compare the predictions with simulation at this width.
BINS_PER_SIGMA = 2.0

#: Masses below this are dropped after each diffusion (and the rest renormalized): repeated
#: convolution widens the support linearly in k while the mass in it grows only as sqrt(k).
PRUNE = 1e-12

#: Points per bin of the midpoint rule behind the diffusion kernel (uniform mass in a bin).
_QUAD = 64


@dataclass(frozen=True)
class JointBelief:
    """Probabilities over (cell, heading-error bin).

    The bins form a fixed grid; only the window of it that can hold mass is stored, so that
    early stages (and a belief whose error is known well) cost little. A belief the clock has
    sharpened holds few cells of a large map: it stores only those rows (``rows``), and
    every step then costs the cells that hold mass, not the map's.

    Attributes
    ----------
    mass : ndarray of shape (m, n)
        ``mass[i, b]``: the chance that the robot is on cell i (with ``rows``, cell
        ``rows[i]``) with accumulated heading error in grid bin ``first + b``. Sums to 1.
    width : float
        Bin width, radians; grid bin g is centred on ``(g - centre) * width``.
    centre : int
        The grid bin centred on error 0.
    circular : bool
        Whether the grid covers the whole circle (it wraps, and is stored whole) or a span
        wide enough to hold the error for the planned number of stages.
    exact_zero : bool
        True before the first stage: the error is exactly 0, not spread over its bin.
    first : int
        The grid bin of ``mass[:, 0]``.
    bins : int
        Bins in the grid (0: the stored bins are the whole grid).
    rows : ndarray of int, optional
        The cells whose rows ``mass`` stores, ascending (None: every cell's); the other
        cells hold no mass.
    cells : int
        With ``rows``: how many cells the map has.
    """

    mass: NDArray[np.float64] = field(repr=False)
    width: float
    centre: int
    circular: bool
    exact_zero: bool = False
    first: int = 0
    bins: int = 0
    rows: NDArray[np.int64] | None = field(default=None, repr=False, compare=False)
    cells: int = 0

    def __post_init__(self) -> None:
        # Without a grid size the stored bins are the whole grid.
        if self.bins == 0:
            object.__setattr__(self, "bins", self.first + self.mass.shape[1])
        if not (0 <= self.first and self.first + self.mass.shape[1] <= self.bins):
            raise InputError(f"bins {self.first}..{self.first + self.mass.shape[1]} "
                             f"outside a grid of {self.bins}")
        if self.circular and (self.first != 0 or self.mass.shape[1] != self.bins):
            raise InputError(f"a circular grid is stored whole: bins {self.first}.."
                             f"{self.first + self.mass.shape[1]} of {self.bins}")
        if self.rows is None:
            object.__setattr__(self, "cells", self.mass.shape[0])
        elif len(self.rows) != self.mass.shape[0] or self.cells < len(self.rows):
            raise InputError(f"{self.mass.shape[0]} rows of mass for {len(self.rows)} cells "
                             f"of {self.cells}")

    def marginal(self) -> NDArray[np.float64]:
        """Return the position marginal P(cell i), shape (cells,)."""
        if self.rows is None:
            return np.asarray(self.mass.sum(axis=1), dtype=np.float64)
        out = np.zeros(self.cells)
        out[self.rows] = self.mass.sum(axis=1)
        return out

    def dense(self) -> NDArray[np.float64]:
        """Return the mass over every cell, shape (cells, stored bins)."""
        return every_row(self.mass, self.rows, self.cells)

    def errors(self) -> NDArray[np.float64]:
        """Return the centres of the stored bins, radians, shape (n,)."""
        return np.asarray((self.first + np.arange(self.mass.shape[1]) - self.centre)
                          * self.width, dtype=np.float64)


def every_row(mass: NDArray[np.float64], rows: NDArray[np.int64] | None, cells: int
              ) -> NDArray[np.float64]:
    """Return a mass that stores the rows of cells ``rows`` (None: all) over every cell."""
    if rows is None:
        return mass
    out = np.zeros((cells, mass.shape[1]))
    out[rows] = mass
    return out


def joint_prior(p: NDArray[np.float64], sigma: float, stages: int,
                bins_per_sigma: float = BINS_PER_SIGMA, initial: float = 0.0,
                grid_initial: float = 0.0) -> JointBelief:
    """Start a joint belief: position ``p``, heading error exactly 0 or N(0, initial^2).

    Parameters
    ----------
    p : ndarray of shape (m,)
        The position prior.
    sigma : float
        Per-stage heading error std. dev., radians (> 0).
    stages : int
        The most stages the belief will be stepped through: the bins span the error's
        ``WINDOW`` sigma range after that many (or the whole circle).
    bins_per_sigma : float
        Resolution of the error.
    initial : float
        Std. dev. of the initial heading error, radians (0: the heading is known exactly).
    grid_initial : float
        The grid is sized for an initial error of at least this std. dev. (radians): beliefs
        put down with different initial errors then share one grid, and a stage can drive
        them together (:func:`~blindloc.belief.clock.timed_steps`).

    Returns
    -------
    JointBelief
        The prior.
    """
    if not (math.isfinite(sigma) and sigma > 0):
        raise InputError(f"the joint model needs sigma > 0 radians, got {sigma}")
    if not (math.isfinite(bins_per_sigma) and bins_per_sigma >= 0.5):
        raise InputError(f"bins per sigma must be >= 0.5, got {bins_per_sigma}")
    if not (math.isfinite(initial) and initial >= 0):
        raise InputError(f"the initial heading sigma must be >= 0 radians, got {initial}")
    width = sigma / bins_per_sigma
    span = WINDOW * math.sqrt(max(initial, grid_initial)**2 + sigma**2 * max(stages, 1)) \
        + 2 * width
    if span >= math.pi:
        nb = max(int(math.ceil(2 * math.pi / width)), 3)
        width = 2 * math.pi / nb
        centre, circular = nb // 2, True
    else:
        half = int(math.ceil(span / width))
        nb, centre, circular = 2 * half + 1, half, False
    if initial > 0:
        # The bins the initial error can reach, each with its share of N(0, initial^2).
        reach = min(int(math.ceil(WINDOW * initial / width)) + 1, (nb - 1) // 2)
        d = np.arange(-reach, reach + 1) * width
        turns = 2 * math.pi * np.arange(-2, 3)[:, None] if circular else np.zeros((1, 1))
        share = (ndtr((d + width / 2 + turns) / initial)
                 - ndtr((d - width / 2 + turns) / initial)).sum(axis=0)
        share /= share.sum()
        if circular:
            mass = np.zeros((len(p), nb))
            mass[:, (centre + np.arange(-reach, reach + 1)) % nb] = p[:, None] * share
            first = 0
        else:
            mass, first = np.asarray(p, dtype=np.float64)[:, None] * share, centre - reach
        return JointBelief(mass=mass, width=width, centre=centre, circular=circular,
                           first=first, bins=nb)
    if circular:
        mass = np.zeros((len(p), nb))
        mass[:, centre] = p
        first = 0
    else:
        mass, first = np.array(p, dtype=np.float64)[:, None], centre
    return JointBelief(mass=mass, width=width, centre=centre, circular=circular,
                       exact_zero=True, first=first, bins=nb)


@lru_cache(maxsize=64)
def _kernel(sigma: float, width: float, exact_zero: bool) -> NDArray[np.float64]:
    """Chance of moving d bins in one stage, d = -R..R (normalized)."""
    reach = int(math.ceil(WINDOW * sigma / width)) + 1
    d = np.arange(-reach, reach + 1) * width
    if exact_zero:
        k = ndtr((d + width / 2) / sigma) - ndtr((d - width / 2) / sigma)
    else:
        x = (np.arange(_QUAD) + 0.5) / _QUAD * width - width / 2
        k = (ndtr((d[:, None] + width / 2 - x[None, :]) / sigma)
             - ndtr((d[:, None] - width / 2 - x[None, :]) / sigma)).mean(axis=1)
    out = np.asarray(k / k.sum(), dtype=np.float64)
    out.setflags(write=False)
    return out


def joint_step(belief: JointBelief, profiles: Profiles, heading: float, stage: int,
               sigma: float) -> JointBelief:
    """One stage: add N(0, sigma^2) to every robot's error, then drive at ``heading``.

    Parameters
    ----------
    belief : JointBelief
        The belief before the stage.
    profiles : Profiles
        The map's visibility profiles.
    heading : float
        Commanded absolute heading, radians.
    stage : int
        Stage index k >= 1 (only checked: the error's spread is in the belief itself).
    sigma : float
        Per-stage heading error std. dev., radians.

    Returns
    -------
    JointBelief
        The belief after the stage.
    """
    if stage < 1:
        raise InputError(f"stage index must be >= 1, got {stage}")
    if not (math.isfinite(sigma) and sigma > 0):
        raise InputError(f"the joint model needs sigma > 0 radians, got {sigma}")
    kernel = _kernel(sigma, belief.width, belief.exact_zero)
    reach = (len(kernel) - 1) // 2
    mass = belief.mass
    if belief.circular:
        lo, hi, a, b = 0, belief.bins - 1, 0, belief.bins - 1
    else:
        # The grid bins the error can reach this stage; the grid's ends clamp.
        used = np.flatnonzero(mass.any(axis=0))
        lo, hi = (int(used[0]), int(used[-1])) if len(used) else (0, 0)
        a = max(belief.first + lo - reach, 0)
        b = min(belief.first + hi + reach, belief.bins - 1)
    ch = _chain(profiles)
    moved = joint_stage(np.ascontiguousarray(mass), belief.first, lo, hi, a, b - a + 1,
                        belief.circular, kernel, PRUNE, profiles.normal_angle, float(heading),
                        (a - belief.centre) * belief.width, belief.width, ch.offsets, ch.count,
                        ch.bounds, ch.target, ch.table, ch.bin_width)
    # What stays is the bin's mass less the parts that left: rounding may leave -1e-18.
    np.maximum(moved, 0.0, out=moved)
    return JointBelief(mass=moved, width=belief.width, centre=belief.centre,
                       circular=belief.circular, first=a, bins=belief.bins)
