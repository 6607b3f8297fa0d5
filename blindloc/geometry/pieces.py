"""Pieces of free space: which one a robot is in, and which are dropped (issue 14's rule).

When the robot's radius splits the free space into pieces it cannot travel between, one is
kept: the piece holding the ``region`` point, or else the largest. Without a region the
choice must be clear: a second piece of at least :data:`ABOUT_AS_LARGE` of the largest one's
area is an error naming every large piece, its area, a point in it and the ``--region`` that
picks it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from blindloc.errors import MapError

#: Without a region, a second piece of at least this fraction of the largest piece's area
#: makes the choice of piece a real one (an error); smaller pieces are pockets, dropped.
ABOUT_AS_LARGE = 1 / 3

#: A region point this close (metres) to a piece counts as in it (a point on its wall).
REGION_SLACK = 1e-6


@dataclass(frozen=True)
class Piece:
    """A piece of free space, for messages: its area (m^2) and a point inside it (metres)."""

    area: float
    point: tuple[float, float]

    def __str__(self) -> str:
        return f"area {self.area:.3g} m^2 near ({self.point[0]:.2f}, {self.point[1]:.2f})"


def _piece(g: Polygon) -> Piece:
    p = g.representative_point()
    return Piece(float(g.area), (round(float(p.x), 2), round(float(p.y), 2)))


def choose_piece(free: shapely.Geometry, region: tuple[float, float] | None, source: str,
                 r: float) -> tuple[Polygon, tuple[Piece, ...]]:
    """Return the piece of free space to keep and the pieces dropped, largest first.

    Parameters
    ----------
    free : shapely geometry
        The free space of the robot's centre (polygons; anything else is ignored).
    region : tuple of float, optional
        A point (metres) in the piece to keep.
    source : str
        The map's file, for messages.
    r : float
        The robot's radius, metres, for messages.

    Raises
    ------
    MapError
        No piece has area, ``region`` is in no piece, or no region chooses among several
        large pieces.
    """
    parts = sorted((g for g in shapely.get_parts(free) if isinstance(g, Polygon)
                    and g.area > 0), key=lambda g: -g.area)
    if not parts:
        raise MapError(source, f"a robot of radius {r:g} m leaves no area of free space")
    if region is not None:
        at = Point(region)
        near = [g.distance(at) for g in parts]
        best = int(np.argmin(near))
        if near[best] > REGION_SLACK:
            raise MapError(source, f"--region {region[0]:g},{region[1]:g} is not in the "
                                         f"free space of a robot of radius {r:g} m (the "
                                         f"nearest piece, {_piece(parts[best])}, is "
                                         f"{near[best]:.3g} m away)")
        keep = parts[best]
    else:
        large = [g for g in parts if g.area >= ABOUT_AS_LARGE * parts[0].area]
        if len(large) > 1:
            raise ambiguous(source, r, len(parts), [_piece(g) for g in large])
        keep = parts[0]
    return keep, tuple(_piece(g) for g in parts if g is not keep)


def ambiguous(source: str, r: float, count: int, large: list[Piece]) -> MapError:
    """Return the error for free space in several large pieces and no region to choose."""
    desc = "; ".join(f"#{i} {g} (--region {g.point[0]:g},{g.point[1]:g})"
                     for i, g in enumerate(large))
    return MapError(source, f"a robot of radius {r:g} m splits the free space into {count} "
                            f"pieces it cannot travel between, {len(large)} of them large: "
                            f"{desc}; choose one with --region X,Y")
