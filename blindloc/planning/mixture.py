"""The rate nodes' diffused masses, added up for each candidate drive of the lookahead.

:meth:`~blindloc.planning.rates.Rates.spreads` diffuses every node's belief once per
decision; a candidate heading after ``T`` commanded turns in all sees each spin node's mass
shifted by its bias times ``T`` (:meth:`Mixture.at`, or its nonzero entries alone,
:meth:`Mixture.entries`, which skips the dense array where the nodes hold little mass).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.clock import DriveClock
from blindloc.belief.rays import Entries, entries


@dataclass(frozen=True)
class Mixture:
    """The nodes' diffused masses, to add up for a candidate drive's turns.

    Attributes
    ----------
    parts : list of (weight, mass, first bin, spin bias)
        Each node's weighted mass over (cell, heading-error bin from ``first``).
    width : float
        The bins' width, radians.
    centre : int
        The bin of error 0.
    cells : int
        How many cells.
    clock : DriveClock
        The clock at the speed's posterior mean, its error widened by the speed's spread.
    """

    parts: list[tuple[float, NDArray[np.float64], int, float]]
    width: float
    centre: int
    cells: int
    clock: DriveClock

    def at(self, turned: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the mass for a drive after ``turned`` turns in all, and its bins' errors.

        Each node's mass is shifted by its spin bias times the turns (to the nearest bin).
        """
        mass, lo = _stack([(m, f + int(round(b * turned / self.width)))
                           for _, m, f, b in self.parts], self.cells)
        errors = (lo + np.arange(mass.shape[1]) - self.centre) * self.width
        return mass, np.asarray(errors, dtype=np.float64)

    def entries(self, turned: float) -> tuple[Entries, NDArray[np.float64]]:
        """:meth:`at`'s mass as its nonzero entries, and its bins' errors.

        The same entries, in the same order, their masses added in the same order; where
        the nodes hold little mass it skips the dense array.
        """
        shifts = [f + int(round(b * turned / self.width)) for _, _, f, b in self.parts]
        lo = min(shifts)
        span = max(f + m.shape[1] for (_, m, _, _), f in zip(self.parts, shifts,
                                                               strict=True)) - lo
        errors = np.asarray((lo + np.arange(span) - self.centre) * self.width, dtype=np.float64)
        held = sum(len(e.weight) for e in self._entries)
        if held * 8 > self.cells * span:
            mass, errors = self.at(turned)
            return entries(mass), errors
        keys = np.concatenate([e.rows * span + e.cols + (f - lo)
                               for e, f in zip(self._entries, shifts, strict=True)])
        found, inverse = np.unique(keys, return_inverse=True)
        weight = np.bincount(inverse, weights=np.concatenate([e.weight for e in self._entries]))
        return Entries(found // span, found % span, np.asarray(weight, dtype=np.float64)), errors

    @cached_property
    def _entries(self) -> list[Entries]:
        return [entries(m) for _, m, _, _ in self.parts]

    @cached_property
    def _spins(self) -> list[tuple[float, float, NDArray[np.float64], int]]:
        """Per spin node: its weight, its bias, its speed nodes' masses added, their first bin."""
        groups: dict[float, list[tuple[float, NDArray[np.float64], int]]] = {}
        for w, m, f, b in self.parts:
            groups.setdefault(b, []).append((w, m, f))
        return [(sum(w for w, _, _ in rows), b,
                 *_stack([(m, f) for _, m, f in rows], self.cells))
                for b, rows in groups.items()]

    def by_spin(self, turned: float) -> list[tuple[float, float, NDArray[np.float64],
                                                   NDArray[np.float64]]]:
        """Return each spin node's mass for a drive after ``turned`` turns, and its bins' errors.

        A list of (weight, spin bias, mass, errors), the speed nodes of one spin node added.
        """
        out = []
        for w, b, mass, lo in self._spins:
            shift = int(round(b * turned / self.width))
            errors = (lo + shift + np.arange(mass.shape[1]) - self.centre) * self.width
            out.append((w, b, mass, np.asarray(errors, dtype=np.float64)))
        return out


def _stack(rows: list[tuple[NDArray[np.float64], int]], cells: int
           ) -> tuple[NDArray[np.float64], int]:
    """Add masses whose first heading bins are given; return the sum and its first bin."""
    lo = min(f for _, f in rows)
    hi = max(f + m.shape[1] for m, f in rows)
    mass = np.zeros((cells, hi - lo))
    for m, f in rows:
        mass[:, f - lo:f - lo + m.shape[1]] += m
    return mass, lo
