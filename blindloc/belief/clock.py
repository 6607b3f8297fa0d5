"""The clock: how long a drive takes, and what its measured duration says about the robot.

Every drive ends with a timestamp. A drive of ``d`` metres commanded at speed ``v`` takes

    T = (d / v) (1 + eta) + L + U

seconds by the robot's clock: ``eta ~ N(0, speed_sigma^2)`` is the drive's speed error (on its
pace, the seconds per metre: a robot 3% slow takes 3% longer), ``L ~ N(latency,
latency_sigma^2)`` the start and stop latency, and ``U ~ Uniform(0, resolution)`` the wait
for the next sensor poll that sees the bumper. A drive into the robot's own wall has d = 0.
Given d the duration's density is therefore exact: a normal smoothed over one poll period
(:meth:`DriveClock.density`).

:func:`timed_step` is one stage of either belief model with a measured duration: the drive
of each (cell, heading) moves its mass to the cell the ray reaches, weighted by the density
of the measured duration at the ray's exact length from the cell's midpoint. The evidence
(the density of the duration under the belief) says how surprising the measurement was; a
zero evidence is an inconsistency (a robot carried elsewhere, a wrong map), not a belief.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from blindloc._clock_kernels import diffuse_rows, duration_density, weigh_rays
from blindloc.belief.cell import WINDOW
from blindloc.belief.joint import PRUNE, JointBelief, _kernel
from blindloc.belief.rays import Pieces, entries, pieces
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles


@dataclass(frozen=True)
class DriveClock:
    """The drive-time model.

    Attributes
    ----------
    speed : float
        Commanded drive speed, m/s.
    speed_sigma : float
        Std. dev. of a drive's speed error, a fraction of its duration.
    latency : float
        Mean start-and-stop latency of a drive, seconds.
    latency_sigma : float
        Its std. dev., seconds.
    resolution : float
        The sensor polling period, seconds (0: an exact clock).
    outlier : float
        The chance that a duration says nothing about the drive (a wheel slipped, the
        model's cell midpoint saw another wall than the robot did), spread uniformly over
        ``horizon`` seconds. It keeps a hypothesis one drive contradicts alive for the next
        to judge, so that the belief is not surer than the model deserves.
    horizon : float
        Longest drive an outlier may last, seconds.
    """

    speed: float = 0.2
    speed_sigma: float = 0.03
    latency: float = 0.1
    latency_sigma: float = 0.02
    resolution: float = 0.015
    outlier: float = 0.01
    horizon: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise InputError(f"the drive speed must be > 0 m/s, got {self.speed}")
        for name in ("speed_sigma", "latency", "latency_sigma", "resolution"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"the clock's {name.replace('_', ' ')} must be >= 0, got {value}")
        if self.speed_sigma > 0.5:
            raise InputError(f"the speed error must be at most 0.5 (50%), got {self.speed_sigma}")
        if not (0 <= self.outlier < 1 and self.horizon > 0):
            raise InputError("the outlier chance must lie in [0, 1) and its horizon be > 0 s")

    def rough(self, distance: NDArray[np.float64], within: NDArray[np.float64] | None = None
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the mean and variance of a drive's duration, seconds.

        The density's two uniforms are replaced by a normal of their mean and variance:
        the closed loop's lookahead scores its sampled durations with that normal.
        """
        d = np.asarray(distance, dtype=np.float64)
        a = np.zeros_like(d) if within is None else np.asarray(within) / self.speed
        var = self.spread(d) ** 2 + a * a / 3 + self.resolution**2 / 12
        return d / self.speed + self.latency + self.resolution / 2, np.asarray(var)

    def spread(self, distance: NDArray[np.float64]) -> NDArray[np.float64]:
        """Std. dev. of the duration before the poll's wait, seconds."""
        tau = np.asarray(distance, dtype=np.float64) / self.speed
        # A floor keeps a perfect clock's density finite; far below any poll period.
        return np.sqrt((tau * self.speed_sigma) ** 2 + self.latency_sigma**2 + 1e-8)

    def density(self, measured: float, distance: NDArray[np.float64],
                within: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """Density of a measured duration (seconds) for drives of these lengths (metres).

        ``within`` (metres, optional): each drive's length is uniform over ``distance +-
        within`` instead (the robot stands anywhere along its cell).
        """
        d = np.ascontiguousarray(distance, dtype=np.float64)
        a = np.zeros_like(d) if within is None else np.ascontiguousarray(within,
                                                                         dtype=np.float64)
        return duration_density(float(measured), d.ravel(), a.ravel(), self.speed,
                                self.speed_sigma, self.latency, self.latency_sigma,
                                self.resolution).reshape(d.shape)

    def sample(self, distance: NDArray[np.float64], rng: np.random.Generator
               ) -> NDArray[np.float64]:
        """Draw the measured duration of drives of these lengths, seconds."""
        d = np.asarray(distance, dtype=np.float64)
        n = d.shape
        out = d / self.speed * (1 + self.speed_sigma * rng.standard_normal(n))
        # A latency is never negative: a robot cannot stop before it started.
        out += np.maximum(self.latency + self.latency_sigma * rng.standard_normal(n), 0.0)
        if self.resolution > 0:
            out += self.resolution * rng.random(n)
        return np.asarray(out)



def _drive_timed(mass: NDArray[np.float64], rows: NDArray[np.int64] | None,
                 offsets: NDArray[np.float64], width: float, profiles: Profiles, cells: Cells,
                 measured: float, clock: DriveClock, spill: bool = True
                 ) -> tuple[NDArray[np.float64], NDArray[np.int64], float]:
    """Drive mass[i, b] over bin b (:func:`pieces`), each ray weighted by the clock.

    ``rows``: the cells of the mass's rows (None: every cell's). Returns the mass after the
    drive, normalized, over the cells it reaches (the second value, ascending), and the
    evidence: the density of the measured duration under the model, outliers left out
    (0: it could not have happened).
    """
    if not mass.any():
        return np.zeros((0, mass.shape[1])), np.zeros(0, dtype=np.int64), 0.0
    p = pieces(entries(mass, rows), offsets, width, profiles, cells, spill)
    f = clock.density(measured, p.distance, p.within)
    reached, row_of = _reached(p.target, len(cells))
    out = _scatter((len(reached), mass.shape[1]), row_of[p.target], p.column,
                   p.weight * ((1 - clock.outlier) * f + clock.outlier / clock.horizon))
    total = float(out.sum())
    return (out / total if total > 0 else out), reached, float(np.dot(p.weight, f))


def _reached(target: NDArray[np.int64], cells: int) -> tuple[NDArray[np.int64],
                                                             NDArray[np.int64]]:
    """Return the cells among ``target``, ascending, and each cell's row among them (-1)."""
    seen = np.zeros(cells, dtype=bool)
    seen[target] = True
    reached = np.flatnonzero(seen).astype(np.int64)
    return reached, _row_of(reached, cells)


def _row_of(rows: NDArray[np.int64], cells: int) -> NDArray[np.int64]:
    """Each cell's index among ``rows`` (-1: not among them)."""
    out = np.full(cells, -1, dtype=np.int64)
    out[rows] = np.arange(len(rows))
    return out


def _scatter(shape: tuple[int, ...], rows: NDArray[np.int64], cols: NDArray[np.int64],
             values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return zeros of ``shape`` with each value added at its (row, column), in order."""
    flat = np.bincount(rows * shape[1] + cols, weights=values, minlength=shape[0] * shape[1])
    return np.asarray(flat.reshape(shape), dtype=np.float64)


def diffuse(belief: JointBelief, sigma: float) -> tuple[NDArray[np.float64], int]:
    """Add N(0, sigma^2) to every robot's heading error: the mass, and its first grid bin."""
    kernel = _kernel(sigma, belief.width, belief.exact_zero)
    reach = (len(kernel) - 1) // 2
    nb = belief.mass.shape[1]
    if belief.circular:
        lo, hi = 0, belief.bins - 1
    else:
        # Mass pushed past the grid's ends stays in its end bins (the grid clamps).
        lo = max(belief.first - reach, 0)
        hi = min(belief.first + nb - 1 + reach, belief.bins - 1)
    spread = diffuse_rows(np.ascontiguousarray(belief.mass, dtype=np.float64), belief.first,
                          lo, hi, belief.bins, belief.circular, kernel)
    spread[spread < PRUNE] = 0.0
    return spread, lo


def _stepped(belief: JointBelief, mass: NDArray[np.float64], first: int,
             rows: NDArray[np.int64]) -> JointBelief:
    """Return the belief after a drive: the new mass of cells ``rows`` from bin ``first``.

    On the old belief's grid, not exact; the rows that hold nothing are left out.
    """
    held = mass.any(axis=1)
    if not held.all():
        mass, rows = mass[held], rows[held]
    return JointBelief(mass=mass, width=belief.width, centre=belief.centre,
                       circular=belief.circular, first=first, bins=belief.bins, rows=rows,
                       cells=belief.cells)


def _check(measured: float) -> None:
    if not (math.isfinite(measured) and measured >= 0):
        raise InputError(f"a drive's duration must be a number of seconds >= 0, got {measured}")


def timed_step(belief: JointBelief, profiles: Profiles, cells: Cells, heading: float,
               sigma: float, measured: float, clock: DriveClock, spill: bool = True
               ) -> tuple[JointBelief, float]:
    """One stage of the joint model with the drive's measured duration.

    Diffuses the heading error by N(0, sigma^2), drives every (cell, error bin) at
    ``heading`` plus its error, and weights each by the duration's density at the drive's
    length. Returns the normalized belief and the evidence (the duration's density under
    the belief, per second); with zero evidence the belief is returned undriven.
    """
    _check(measured)
    spread, first = diffuse(belief, sigma)
    errors = (first + np.arange(spread.shape[1]) - belief.centre) * belief.width
    moved, reached, evidence = _drive_timed(
        spread, belief.rows, np.asarray(heading + errors, dtype=np.float64), belief.width,
        profiles, cells, measured, clock, spill)
    if not evidence > 0:
        return belief, 0.0
    return _stepped(belief, moved, first, reached), evidence


@dataclass(frozen=True)
class Rays:
    """One heading's drive traced once over every (cell, bin) that any of several robots holds.

    Attributes
    ----------
    pieces : Pieces
        The rays, each of unit mass: a ray's weight is its share of its (cell, bin) alone.
    reached : ndarray of int
        The cells the rays reach, ascending.
    target_row : ndarray of int
        Each cell's row among ``reached`` (-1: none).
    at : ndarray of int
        The rays of cell c are ``pieces``' rows ``at[k, c]:at[k, c + 1]``, for each run k
        of rays in cell order.
    lo : int
        The grid bin of the rays' first column.
    spreads : dict
        Each robot's diffused mass and its first bin, by its belief's ``id``.
    """

    pieces: Pieces
    reached: NDArray[np.int64]
    target_row: NDArray[np.int64]
    at: NDArray[np.int64]
    lo: int
    spreads: dict[int, tuple[NDArray[np.float64], int]]

    def weigh(self, belief: JointBelief, measured: float, clock: DriveClock
              ) -> tuple[NDArray[np.float64], float]:
        """Drive ``belief``'s diffused mass along the rays, timed by ``clock``.

        Returns its mass after the drive over :attr:`reached` (not normalized, the outlier
        floor in) and the evidence.
        """
        m, first = self.spreads[id(belief)]
        o = clock.outlier
        moved, _, evidence = self.kernel(m, np.zeros((0, 0)), belief.rows, first, measured,
                                         clock, (1 - o, o / clock.horizon, 0.0, 1.0, 0.0))
        return moved, evidence

    def kernel(self, mass: NDArray[np.float64], second: NDArray[np.float64],
               rows: NDArray[np.int64] | None, first: int, measured: float, clock: DriveClock,
               coef: tuple[float, float, float, float, float], split: bool = False
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
        """Run :func:`~blindloc._clock_kernels.weigh_rays` on masses over the rays' grid.

        The masses hold the cells ``rows`` (None: every cell) from grid bin ``first``.
        """
        own = np.arange(len(self.target_row), dtype=np.int64) if rows is None else rows
        p = self.pieces
        return weigh_rays(self.at, p.target, p.column, p.weight, p.distance, p.within, mass,
                          second, own, self.target_row, len(self.reached),
                          first - self.lo, float(measured), clock.speed, clock.speed_sigma,
                          clock.latency, clock.latency_sigma, clock.resolution,
                          np.asarray(coef, dtype=np.float64), split)

    def belief(self, belief: JointBelief, moved: NDArray[np.float64]) -> JointBelief:
        """Return the belief whose mass over :attr:`reached` is ``moved``, normalized."""
        return _stepped(belief, moved / moved.sum(), self.spreads[id(belief)][1], self.reached)


def trace_rays(beliefs: list[JointBelief], profiles: Profiles, cells: Cells, heading: float,
               sigma: float, spill: bool = True,
               spread: dict[int, tuple[NDArray[np.float64], int]] | None = None) -> Rays:
    """Diffuse each belief by N(0, sigma^2) and trace the drive at ``heading`` once for all.

    The beliefs must share one grid (width, centre, bins). ``spread`` keeps their diffused
    masses (by the belief's ``id``) for the next call of the same stage: robots that hold
    one belief and head apart.
    """
    ref = beliefs[0]
    known = {} if spread is None else spread
    spread_of: dict[int, tuple[NDArray[np.float64], int]] = {}
    for b in beliefs:
        if id(b) not in spread_of:
            if id(b) not in known:
                known[id(b)] = diffuse(b, sigma)
            spread_of[id(b)] = known[id(b)]
    lo = min(first for _, first in spread_of.values())
    hi = max(first + m.shape[1] for m, first in spread_of.values())
    held = {id(b): b for b in beliefs}
    n = len(cells)
    rows, row_of = _reached(np.concatenate([np.arange(n) if b.rows is None else b.rows
                                            for b in held.values()]), n)
    union = np.zeros((len(rows), hi - lo))
    for key, (m, first) in spread_of.items():
        at = slice(None) if held[key].rows is None else row_of[held[key].rows]
        union[at, first - lo:first - lo + m.shape[1]] += m
    errors = (lo + np.arange(hi - lo) - ref.centre) * ref.width
    # Unit mass wherever any robot has some: each ray's weight is then its share alone.
    p = pieces(entries((union > 0).astype(np.float64), rows),
               np.asarray(heading + errors, dtype=np.float64), ref.width, profiles, cells, spill)
    reached, target_row = _reached(p.target, n)
    return Rays(p, reached, target_row, _runs(p.source, n), lo, spread_of)


def _runs(source: NDArray[np.int64], n: int) -> NDArray[np.int64]:
    """Where each cell's rays lie in each run of ``source`` sorted by cell, shape (runs, n + 1).

    The tracer writes the drives' rays in cell order, then those of the robots that stay.
    """
    ends = np.concatenate([[0], np.flatnonzero(np.diff(source) < 0) + 1, [len(source)]])
    cells = np.arange(n + 1)
    return np.asarray([a + np.searchsorted(source[a:b], cells) for a, b in
                       zip(ends[:-1], ends[1:], strict=True)], dtype=np.int64).reshape(-1, n + 1)


def same_grid(beliefs: list[JointBelief]) -> bool:
    """Whether the beliefs share one heading-error grid (their drives can be traced once)."""
    ref = beliefs[0]
    return all((b.width, b.centre, b.circular, b.bins) == (ref.width, ref.centre,
                                                           ref.circular, ref.bins)
               for b in beliefs)


def timed_steps(beliefs: list[JointBelief], profiles: Profiles, cells: Cells, heading: float,
                sigma: float, measured: float, clocks: list[DriveClock], spill: bool = True,
                spread: dict[int, tuple[NDArray[np.float64], int]] | None = None
                ) -> list[tuple[JointBelief, float]]:
    """:func:`timed_step` for robots that drive at one heading, each timed by its own clock.

    Robots that differ only in their speed (the speed nodes of one spin rate) share their
    drives' geometry: it is traced once (:func:`trace_rays`), over every (cell, error bin)
    that any of them holds mass in, and each robot's mass is then weighted by its own clock.
    The result is :func:`timed_step`'s for each, up to the order of floating-point sums.
    Robots that hold one and the same belief (the same object) are diffused once, and those
    that also share a clock are stepped once. ``spread``: as for :func:`trace_rays`.
    """
    if len(beliefs) != len(clocks):
        raise InputError("timed_steps needs one clock per belief")
    if len(beliefs) <= 1 or not same_grid(beliefs):
        return [timed_step(b, profiles, cells, heading, sigma, measured, c, spill)
                for b, c in zip(beliefs, clocks, strict=True)]
    _check(measured)
    rays = trace_rays(beliefs, profiles, cells, heading, sigma, spill, spread)
    out: list[tuple[JointBelief, float]] = []
    done: dict[tuple[int, DriveClock], tuple[JointBelief, float]] = {}
    for belief, clock in zip(beliefs, clocks, strict=True):
        if (id(belief), clock) not in done:
            moved, evidence = rays.weigh(belief, measured, clock)
            done[id(belief), clock] = ((rays.belief(belief, moved), evidence) if evidence > 0
                                       else (belief, 0.0))
        out.append(done[id(belief), clock])
    return out


def timed_paper_step(p: NDArray[np.float64], profiles: Profiles, cells: Cells, heading: float,
                     stage: int, sigma: float, measured: float, clock: DriveClock,
                     initial: float = 0.0) -> tuple[NDArray[np.float64], float]:
    """One stage of the seed's model with the drive's measured duration.

    The heading is N(heading, stage sigma^2 + initial^2) afresh; it is cut into bins a
    quarter of its std. dev. wide over ``WINDOW`` std. devs. each side. Returns the
    normalized belief and the evidence; with zero evidence, ``p`` unchanged.
    """
    _check(measured)
    s = math.sqrt(stage * sigma**2 + initial**2)
    width = s / 4
    half = int(math.ceil(WINDOW * 4))
    centres = np.arange(-half, half + 1) * width
    share = ndtr((centres + width / 2) / s) - ndtr((centres - width / 2) / s)
    mass = np.asarray(p, dtype=np.float64)[:, None] * (share / share.sum())[None, :]
    moved, reached, evidence = _drive_timed(
        mass, None, np.asarray(heading + centres, dtype=np.float64), width, profiles, cells,
        measured, clock)
    if not evidence > 0:
        return np.asarray(p, dtype=np.float64), 0.0
    out = np.zeros(len(cells))
    out[reached] = moved.sum(axis=1)
    return out, evidence
