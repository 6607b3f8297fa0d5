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
    parts : list of (weight, mass, first bin, spin bias, rows)
        Each node's weighted mass over (cell, heading-error bin from ``first``), of the
        cells ``rows`` (None: every cell).
    width : float
        The bins' width, radians.
    centre : int
        The bin of error 0.
    cells : int
        How many cells.
    clock : DriveClock
        The clock at the speed's posterior mean, its error widened by the speed's spread.
    """

    parts: list[tuple[float, NDArray[np.float64], int, float, NDArray[np.int64] | None]]
    width: float
    centre: int
    cells: int
    clock: DriveClock

    def at(self, turned: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return the mass for a drive after ``turned`` turns in all, and its bins' errors.

        Each node's mass is shifted by its spin bias times the turns (to the nearest bin).
        """
        mass, lo = _stack([(m, f + int(round(b * turned / self.width)), r)
                           for _, m, f, b, r in self.parts], self.cells)
        errors = (lo + np.arange(mass.shape[1]) - self.centre) * self.width
        return mass, np.asarray(errors, dtype=np.float64)

    def entries(self, turned: float) -> tuple[Entries, NDArray[np.float64]]:
        """:meth:`at`'s mass as its nonzero entries, and its bins' errors.

        The same entries, in the same order, their masses added in the same order; where
        the nodes hold little mass it skips the dense array.
        """
        shifts = [f + int(round(b * turned / self.width)) for _, _, f, b, _ in self.parts]
        lo = min(shifts)
        span = max(f + m.shape[1] for (_, m, _, _, _), f in zip(self.parts, shifts,
                                                                  strict=True)) - lo
        errors = np.asarray((lo + np.arange(span) - self.centre) * self.width, dtype=np.float64)
        held = sum(len(e.weight) for e in self._entries)
        if held * 8 > self.cells * span:
            mass, errors = self.at(turned)
            return entries(mass), errors
        return _added(self._entries, [f - lo for f in shifts], span), errors

    @cached_property
    def _entries(self) -> list[Entries]:
        return [entries(m, r) for _, m, _, _, r in self.parts]

    @cached_property
    def _spins(self) -> list[tuple[float, float, Entries, int, int]]:
        """Per spin node: weight, bias, its speed nodes' masses added, first bin and span."""
        groups: dict[float, list[int]] = {}
        for k, (_, _, _, b, _) in enumerate(self.parts):
            groups.setdefault(b, []).append(k)
        out = []
        for b, ks in groups.items():
            lo = min(self.parts[k][2] for k in ks)
            span = max(self.parts[k][2] + self.parts[k][1].shape[1] for k in ks) - lo
            added = _added([self._entries[k] for k in ks], [self.parts[k][2] - lo for k in ks],
                           span)
            out.append((sum(self.parts[k][0] for k in ks), b, added, lo, span))
        return out

    def by_spin(self, turned: float) -> list[tuple[float, float, Entries, NDArray[np.float64]]]:
        """Return each spin node's mass for a drive after ``turned`` turns, and its bins' errors.

        A list of (weight, spin bias, mass as its nonzero entries, errors), the speed nodes
        of one spin node added.
        """
        out = []
        for w, b, held, lo, span in self._spins:
            shift = int(round(b * turned / self.width))
            errors = (lo + shift + np.arange(span) - self.centre) * self.width
            out.append((w, b, held, np.asarray(errors, dtype=np.float64)))
        return out


def _added(parts: list[Entries], shifts: list[int], span: int) -> Entries:
    """Add entries whose bins are shifted by ``shifts`` into one of ``span`` bins, row-major.

    Each (cell, bin)'s masses are added in the parts' order.
    """
    keys = np.concatenate([e.rows * span + e.cols + f for e, f in zip(parts, shifts,
                                                                      strict=True)])
    found, inverse = np.unique(keys, return_inverse=True)
    weight = np.bincount(inverse, weights=np.concatenate([e.weight for e in parts]))
    return Entries(found // span, found % span, np.asarray(weight, dtype=np.float64))


def _stack(rows: list[tuple[NDArray[np.float64], int, NDArray[np.int64] | None]], cells: int
           ) -> tuple[NDArray[np.float64], int]:
    """Add masses whose first heading bins are given; return the sum and its first bin.

    Each mass holds the rows of the cells given with it (None: every cell's); the sum is
    over every cell.
    """
    lo = min(f for _, f, _ in rows)
    hi = max(f + m.shape[1] for m, f, _ in rows)
    mass = np.zeros((cells, hi - lo))
    for m, f, r in rows:
        at = slice(None) if r is None else r
        mass[at, f - lo:f - lo + m.shape[1]] += m
    return mass, lo
