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

from blindloc.belief.cell import WINDOW
from blindloc.belief.joint import PRUNE, JointBelief, _kernel
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles

#: Where in a piece of a heading bin a drive's length is traced (3-point Gauss-Legendre on
#: [-1/2, 1/2]), and the weights.
SUBHEADINGS = (-0.3872983346207417, 0.0, 0.3872983346207417)
WEIGHTS = (5 / 18, 8 / 18, 5 / 18)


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
        d = np.asarray(distance, dtype=np.float64)
        mu = d / self.speed + self.latency
        s = self.spread(d)
        a = np.zeros_like(d) if within is None else np.asarray(within, dtype=np.float64)
        a = a / self.speed
        t = measured - mu
        r = np.full_like(d, self.resolution)
        # N(0, s^2) + Uniform(0, r) + Uniform(-a, a) in closed form, through the first and
        # second antiderivatives of the normal density. A uniform far narrower than s is
        # taken at its limit: the closed form would cancel to rounding noise.
        wide_a, wide_r = a > 1e-3 * s, r > 1e-3 * s
        out = np.empty_like(d)
        n = ~wide_a & ~wide_r
        z = t[n] / s[n]
        out[n] = np.exp(-0.5 * z * z) / (s[n] * math.sqrt(2 * math.pi))
        n = ~wide_a & wide_r
        out[n] = (ndtr(t[n] / s[n]) - ndtr((t[n] - r[n]) / s[n])) / r[n]
        n = wide_a & ~wide_r
        out[n] = (ndtr((t[n] + a[n]) / s[n]) - ndtr((t[n] - a[n]) / s[n])) / (2 * a[n])
        n = wide_a & wide_r
        sn, an, tn, rn = s[n], a[n], t[n], r[n]
        out[n] = sn / (2 * an * rn) * (_psi((tn + an) / sn) - _psi((tn - an) / sn)
                                       - _psi((tn + an - rn) / sn) + _psi((tn - an - rn) / sn))
        return np.maximum(out, 0.0)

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
    m = cells.mid[source]
    ray = np.column_stack([np.cos(heading), np.sin(heading)])
    e = cells.end[target] - cells.start[target]
    w = cells.start[target] - m
    t = (cells.end[source] - cells.start[source]) / 2
    den = ray[:, 0] * e[:, 1] - ray[:, 1] * e[:, 0]
    num = w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]
    slide = t[:, 0] * e[:, 1] - t[:, 1] * e[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = np.abs(den) > 1e-12
        dist = np.where(ok, num / den, np.hypot(*w.T))
        # The ray meets the target cell itself, so its length lies between the cell's
        # nearest and farthest points (a ray nearly along the cell's line would otherwise
        # meet the line far beyond its ends).
        far = np.maximum(np.hypot(*w.T), np.hypot(*(w + e).T))
        along = np.clip(-np.einsum("ij,ij->i", w, e) / np.maximum(np.einsum("ij,ij->i", e, e),
                                                                     1e-300), 0, 1)
        near = np.hypot(*(w + along[:, None] * e).T)
        dist = np.clip(dist, near, far)
        # Grazing a wall, the length varies by more than the cell's own length: capped.
        spread = np.where(ok, np.minimum(np.abs(slide / den), 20 * np.hypot(*t.T)), 0.0)
    return np.asarray(np.maximum(dist, 0.0)), np.asarray(spread)


def _psi(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Return an antiderivative of Phi: d/dz [z Phi(z) + phi(z)] = Phi(z)."""
    return np.asarray(z * ndtr(z) + np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi))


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


def _landing_spill(cells: Cells, source: NDArray[np.int64], target: NDArray[np.int64],
                   heading: NDArray[np.float64], distance: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the share of each ray's robots that land past the target cell's ends.

    A robot anywhere along its source cell lands along the target's line within a range
    about the midpoint's ray; the parts of that (uniform) range beyond the target cell's
    ends go to the cells before and after it along the ring.
    """
    d = np.column_stack([np.cos(heading), np.sin(heading)])
    e = cells.end[target] - cells.start[target]
    hit = cells.mid[source] + distance[:, None] * d
    tau = np.clip(np.einsum("ij,ij->i", hit - cells.start[target], e)
                  / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300), 0.0, 1.0)
    t = (cells.end[source] - cells.start[source]) / 2
    num = np.abs(t[:, 0] * d[:, 1] - t[:, 1] * d[:, 0])
    den = np.abs(e[:, 0] * d[:, 1] - e[:, 1] * d[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.where(den > 1e-12, np.minimum(num / den, 1.0), 1.0)
    half = np.where(num > 0, half, 0.0)
    safe = np.maximum(2 * half, 1e-300)
    before = np.where(half > 0, np.maximum(half - tau, 0.0) / safe, 0.0)
    after = np.where(half > 0, np.maximum(tau + half - 1.0, 0.0) / safe, 0.0)
    return before, after


def pieces(mass: NDArray[np.float64], offsets: NDArray[np.float64], width: float,
           profiles: Profiles, cells: Cells, spill: bool = True) -> Pieces:
    """Trace the drives of mass[i, b] at headings uniform over bin b.

    Bin b spans ``offsets[b] +- width / 2``. Each bin is cut where the source's profile
    intervals start and end, as the joint model cuts it; each piece goes to its interval's
    target with its share of the bin, traced at three headings of the piece (the ray's
    length varies along it). The rest of the bin (headings into the source's own wall)
    stays. With ``spill`` the robots that start away from the source's midpoint and so
    land past the target cell's ends go to the cells beside it (:func:`_landing_spill`):
    once the clock pins a drive's length to millimetres, which cell it ends on is decided
    there, not at the midpoint.
    """
    rows, cols = np.nonzero(mass)
    w = mass[rows, cols]
    phi = profiles.normal_angle[rows]
    # The bin in the source's frame: headings relative to its normal, plus pi.
    centre = np.remainder(offsets[cols] - phi + math.pi, 2 * math.pi)
    left, right = centre - width / 2, centre + width / 2
    keys = _keys(profiles)
    start = profiles.offsets[rows]
    stop = profiles.offsets[rows + 1]
    first = np.maximum(np.searchsorted(keys, rows * 8.0 + left, side="right") - 1, start)
    last = np.minimum(np.searchsorted(keys, rows * 8.0 + right, side="right") - 1, stop - 1)
    count = np.maximum(last - first + 1, 0)
    pair = np.repeat(np.arange(len(rows)), count)
    k = first[pair] + np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    base = (phi - math.pi)[pair]
    lo = np.maximum(profiles.lo[k], base + left[pair])
    hi = np.minimum(profiles.hi[k], base + right[pair])
    share = np.maximum(hi - lo, 0.0) / width
    src, tgt = rows[pair], profiles.target[k].astype(np.int64)
    parts = []
    prev, nxt = _ring_neighbours(cells)
    for x, q in zip(SUBHEADINGS, WEIGHTS, strict=True):
        u = (lo + hi) / 2 + x * (hi - lo)
        dist, within = _length(cells, src, tgt, u)
        carried = w[pair] * share * q
        if spill:
            before, after = _landing_spill(cells, src, tgt, u, dist)
            for share_out, dest in ((before, prev[tgt]), (after, nxt[tgt])):
                k = np.flatnonzero(share_out > 0)
                parts.append((src[k], dest[k], cols[pair][k], carried[k] * share_out[k],
                              dist[k], within[k]))
            carried = carried * (1 - before - after)
        parts.append((src, tgt, cols[pair], carried, dist, within))
    stays = np.maximum(1.0 - np.bincount(pair, weights=share, minlength=len(rows)), 0.0)
    zero = np.zeros(len(rows))
    parts.append((rows, rows, cols, w * stays, zero, zero))
    joined = [np.concatenate([p[f] for p in parts]) for f in range(6)]
    ints = [j.astype(np.int64, copy=False) for j in joined[:3]]
    reals = [j.astype(np.float64, copy=False) for j in joined[3:]]
    return Pieces(ints[0], ints[1], ints[2], reals[0], reals[1], reals[2])


def _drive_timed(mass: NDArray[np.float64], offsets: NDArray[np.float64], width: float,
                 profiles: Profiles, cells: Cells, measured: float, clock: DriveClock,
                 spill: bool = True) -> tuple[NDArray[np.float64], float]:
    """Drive mass[i, b] over bin b (:func:`pieces`), each ray weighted by the clock.

    Returns the mass after the drive, normalized, and the evidence: the density of the
    measured duration under the model, outliers left out (0: it could not have happened).
    """
    out = np.zeros_like(mass)
    if not mass.any():
        return out, 0.0
    p = pieces(mass, offsets, width, profiles, cells, spill)
    f = clock.density(measured, p.distance, p.within)
    np.add.at(out, (p.target, p.column),
              p.weight * ((1 - clock.outlier) * f + clock.outlier / clock.horizon))
    total = float(out.sum())
    return (out / total if total > 0 else out), float(np.dot(p.weight, f))


def diffuse(belief: JointBelief, sigma: float) -> tuple[NDArray[np.float64], int]:
    """Add N(0, sigma^2) to every robot's heading error: the mass, and its first grid bin."""
    kernel = _kernel(sigma, belief.width, belief.exact_zero)
    reach = (len(kernel) - 1) // 2
    if belief.circular:
        full = np.zeros((belief.mass.shape[0], belief.bins))
        full[:, belief.first:belief.first + belief.mass.shape[1]] = belief.mass
        spread = np.zeros_like(full)
        for d, k in zip(range(-reach, reach + 1), kernel, strict=True):
            spread += k * np.roll(full, d, axis=1)
        first = 0
    else:
        m, nb = belief.mass.shape
        lo = max(belief.first - reach, 0)
        hi = min(belief.first + nb - 1 + reach, belief.bins - 1)
        spread = np.zeros((m, hi - lo + 1))
        for d, k in zip(range(-reach, reach + 1), kernel, strict=True):
            # Mass pushed past the grid's ends stays in its end bins (the grid clamps).
            dest = np.clip(belief.first + np.arange(nb) + d, lo, hi) - lo
            # Columns that land alone are one slice; only the clamped ones share a bin.
            inside = np.flatnonzero((dest > 0) & (dest < hi - lo))
            if len(inside):
                a, z = int(inside[0]), int(inside[-1]) + 1
                spread[:, dest[a]:dest[a] + z - a] += k * belief.mass[:, a:z]
            ends = np.flatnonzero((dest == 0) | (dest == hi - lo))
            if len(ends):
                np.add.at(spread.T, dest[ends], k * belief.mass[:, ends].T)
        first = lo
    spread[spread < PRUNE] = 0.0
    return spread, first


def timed_step(belief: JointBelief, profiles: Profiles, cells: Cells, heading: float,
               sigma: float, measured: float, clock: DriveClock, spill: bool = True
               ) -> tuple[JointBelief, float]:
    """One stage of the joint model with the drive's measured duration.

    Diffuses the heading error by N(0, sigma^2), drives every (cell, error bin) at
    ``heading`` plus its error, and weights each by the duration's density at the drive's
    length. Returns the normalized belief and the evidence (the duration's density under
    the belief, per second); with zero evidence the belief is returned undriven.
    """
    if not (math.isfinite(measured) and measured >= 0):
        raise InputError(f"a drive's duration must be a number of seconds >= 0, got {measured}")
    spread, first = diffuse(belief, sigma)
    errors = (first + np.arange(spread.shape[1]) - belief.centre) * belief.width
    moved, evidence = _drive_timed(spread, np.asarray(heading + errors, dtype=np.float64),
                                   belief.width, profiles, cells, measured, clock, spill)
    if not evidence > 0:
        return belief, 0.0
    return JointBelief(mass=moved, width=belief.width, centre=belief.centre,
                       circular=belief.circular, first=first, bins=belief.bins), evidence


def timed_paper_step(p: NDArray[np.float64], profiles: Profiles, cells: Cells, heading: float,
                     stage: int, sigma: float, measured: float, clock: DriveClock,
                     initial: float = 0.0) -> tuple[NDArray[np.float64], float]:
    """One stage of the seed's model with the drive's measured duration.

    The heading is N(heading, stage sigma^2 + initial^2) afresh; it is cut into bins a
    quarter of its std. dev. wide over ``WINDOW`` std. devs. each side. Returns the
    normalized belief and the evidence; with zero evidence, ``p`` unchanged.
    """
    if not (math.isfinite(measured) and measured >= 0):
        raise InputError(f"a drive's duration must be a number of seconds >= 0, got {measured}")
    s = math.sqrt(stage * sigma**2 + initial**2)
    width = s / 4
    half = int(math.ceil(WINDOW * 4))
    centres = np.arange(-half, half + 1) * width
    share = ndtr((centres + width / 2) / s) - ndtr((centres - width / 2) / s)
    mass = np.asarray(p, dtype=np.float64)[:, None] * (share / share.sum())[None, :]
    moved, evidence = _drive_timed(mass, np.asarray(heading + centres, dtype=np.float64),
                                   width, profiles, cells, measured, clock)
    if not evidence > 0:
        return np.asarray(p, dtype=np.float64), 0.0
    return np.asarray(moved.sum(axis=1)), evidence
