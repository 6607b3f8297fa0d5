"""The clock's outlier as a state: a belief that forgives one unexplained drive at a time.

The clock's outlier (:class:`~blindloc.belief.clock.DriveClock`) is the chance ``o`` that a
duration says nothing about its drive (a wheel slipped, the cell's midpoint saw another
wall than the robot did), uniform over ``H`` seconds. Put under every ray of every drive as
a floor, it keeps alive every (cell, bin) that the drive could reach, whatever its duration
said: after the first drive from a prior along every wall, the whole map, at about 1e-4 of
an explained entry's mass, and the floor of that floor on through every stage. Each later
drive and each lookahead traces it all.

Here the outlier is a state of a hidden Markov model instead: a drive is an outlier with
chance ``o``, unless the drive before it was one. The belief is split by that state: the
robots whose last duration was timed as modelled (``held``), and those whose last duration
was an outlier (``slipped``, where the untimed drive took them), with its share ``phi``.
A drive of density ``f`` along each ray and untimed move ``T0`` makes

    held'    ~ (1 - o) (1 - phi) T_f(held) + phi T_f(slipped)
    slipped' ~ (o / H) (1 - phi) T0(held)

and the duration's likelihood is the sum of both before normalizing. A hypothesis one drive
contradicts lives on in ``slipped`` for the next drive to judge, as under the floor; two
drives in a row that contradict it end it. Once ``held`` is sharp, so is ``slipped``: it
holds only the cells the drive could reach from it. The model is exact for itself, and the
lookahead plans on ``held``, the robots that the last drive explained.

One exception: a belief that no duration has informed yet (``fresh``: a prior along every
wall, or where a first drive from anywhere took the robot) keeps no slipped part from its
first timed drive. Forgetting that duration would leave the untimed drive of the prior, a
belief as broad as the map that every node would trace through the next stage (on Willow
Garage most of a robot's thinking); and a robot whose first duration said nothing is close
to a robot put down afresh before the next drive, which the closed loop's kidnap watch
already carries (:mod:`~blindloc.planning.localizer`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.clock import DriveClock, Rays, _check, _stepped, same_grid, trace_rays
from blindloc.belief.joint import JointBelief
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles


@dataclass(frozen=True)
class SlipBelief:
    """A joint belief split by whether the last drive's duration was an outlier.

    Attributes
    ----------
    held : JointBelief
        Where the robots are whose last duration was timed as modelled (sums to 1).
    slipped : JointBelief or None
        Where those are whose last duration was an outlier (sums to 1; None: none are).
    share : float
        The slipped robots' share of the mass.
    fresh : bool
        Whether no duration has informed it yet: its next drive keeps no slipped part.
    """

    held: JointBelief
    slipped: JointBelief | None = None
    share: float = 0.0
    fresh: bool = False

    def __post_init__(self) -> None:
        if not 0 <= self.share <= 1 or (self.slipped is None and self.share > 0):
            raise InputError(f"a slipped share must lie in 0..1 with a belief, got {self.share}")

    def parts(self) -> list[tuple[float, JointBelief]]:
        """Return each part with its share of the mass (the slipped one only if it holds any)."""
        out = [(1 - self.share, self.held)]
        if self.slipped is not None and self.share > 0:
            out.append((self.share, self.slipped))
        return out

    def marginal(self) -> NDArray[np.float64]:
        """Return the position marginal P(cell i) over both parts, shape (cells,)."""
        return np.asarray(sum(w * b.marginal() for w, b in self.parts()), dtype=np.float64)


@dataclass(frozen=True)
class Slipped:
    """A robot after a drive: its belief, the duration's density and its likelihood.

    Attributes
    ----------
    belief : SlipBelief
        The belief after the drive (before it, where nothing explains the duration).
    evidence : float
        The duration's density under the belief before, outliers left out, per second.
    likelihood : float
        Its density under the model, outliers in (the two parts' masses before normalizing).
    """

    belief: SlipBelief
    evidence: float
    likelihood: float


def slip_steps(beliefs: list[SlipBelief], profiles: Profiles, cells: Cells, heading: float,
               sigma: float, measured: float, clocks: list[DriveClock], spill: bool = True,
               spread: dict[int, tuple[NDArray[np.float64], int]] | None = None
               ) -> list[Slipped]:
    """One stage for robots that drive at one heading, each timed by its own clock.

    Every part of every belief is diffused by N(0, sigma^2) and the drive traced once over
    all of them (:func:`~blindloc.belief.clock.trace_rays`; ``spread`` as there). Robots that
    hold one belief and one clock are stepped once. A duration that neither part explains
    after an outlier leaves the robots slipped where the untimed drive took them, at the
    likelihood ``o / H``: the lost watch judges such drives, not this belief.
    """
    if len(beliefs) != len(clocks):
        raise InputError("slip_steps needs one clock per belief")
    _check(measured)
    parts = [b for s in beliefs for _, b in s.parts()]
    if not parts:
        return []
    groups = [parts] if same_grid(parts) else [[b for _, b in s.parts()] for s in beliefs]
    traced = {id(b): rays for g in groups
              for rays in [trace_rays(g, profiles, cells, heading, sigma, spill, spread)]
              for b in g}
    out: list[Slipped] = []
    done: dict[tuple[int, int, DriveClock], Slipped] = {}
    for s, clock in zip(beliefs, clocks, strict=True):
        key = (id(s.held), id(s.slipped), clock)
        if key not in done:
            done[key] = _step(s, traced[id(s.held)], measured, clock)
        out.append(done[key])
    return out


def _step(s: SlipBelief, rays: Rays, measured: float, clock: DriveClock) -> Slipped:
    out = _timed(s, rays, measured, clock)
    if s.fresh and not out.likelihood > 0:
        # Nothing explains a fresh belief's first duration: it slips, as any other does.
        return _timed(replace(s, fresh=False), rays, measured, clock)
    return out


def _timed(s: SlipBelief, rays: Rays, measured: float, clock: DriveClock) -> Slipped:
    o, floor, phi = clock.outlier, clock.outlier / clock.horizon, s.share
    held, first = rays.spreads[id(s.held)]
    rows = s.held.rows
    slipped = np.zeros((0, 0))
    if s.slipped is not None and phi > 0:
        rows, (held, slipped), first = _frame([(s.held, held, first),
                                               (s.slipped, *rays.spreads[id(s.slipped)])],
                                              len(rays.target_row))
    # One pass over the rays: the held robots timed and untimed, the slipped timed.
    timed, untimed, evidence = rays.kernel(held, slipped, rows, first, measured, clock,
                                           ((1 - o) * (1 - phi), 0.0, phi, 1 - phi, phi),
                                           split=not s.fresh)
    untimed = floor * (1 - phi) * untimed if not s.fresh else np.zeros_like(timed)
    if phi >= 1 and not evidence > 0:
        # Every robot slipped and none explains this drive either: they stay slipped.
        untimed = floor * rays.kernel(slipped, np.zeros((0, 0)), rows, first, measured, clock,
                                      (0.0, 0.0, 0.0, 0.0, 0.0), split=True)[1]
    held_mass, slipped_mass = float(timed.sum()), float(untimed.sum())
    total = held_mass + slipped_mass
    if not total > 0:
        return Slipped(s, evidence, 0.0)
    b = _belief(s.held, untimed / slipped_mass, first, rays) if slipped_mass > 0 else None
    if not held_mass > 0:
        # Every robot slipped: they are all where the untimed drive took them.
        assert b is not None
        return Slipped(SlipBelief(b, b, 1.0), evidence, total)
    return Slipped(SlipBelief(_belief(s.held, timed / held_mass, first, rays), b,
                              slipped_mass / total), evidence, total)


def _frame(parts: list[tuple[JointBelief, NDArray[np.float64], int]], cells: int
           ) -> tuple[NDArray[np.int64] | None, list[NDArray[np.float64]], int]:
    """Put diffused masses (belief, mass, first bin) on one frame of rows and bins."""
    own = [np.arange(cells) if b.rows is None else b.rows for b, _, _ in parts]
    rows: NDArray[np.int64] | None = None
    if any(b.rows is None for b, _, _ in parts):
        at, n = own, cells
    else:
        rows = np.unique(np.concatenate(own))
        at, n = [np.searchsorted(rows, r) for r in own], len(rows)
    lo = min(f for _, _, f in parts)
    hi = max(f + m.shape[1] for _, m, f in parts)
    out = []
    for (_, m, f), r in zip(parts, at, strict=True):
        frame = np.zeros((n, hi - lo))
        frame[r, f - lo:f - lo + m.shape[1]] = m
        out.append(frame)
    return rows, out, lo


def _belief(like: JointBelief, mass: NDArray[np.float64], first: int, rays: Rays
            ) -> JointBelief:
    """Return the belief of ``mass`` over the rays' reached cells on ``like``'s grid."""
    cols = np.flatnonzero(mass.any(axis=0))
    if not like.circular and len(cols):
        mass, first = mass[:, cols[0]:cols[-1] + 1], first + int(cols[0])
    return _stepped(like, mass, first, rays.reached)
