"""Cells: the boundary of C cut into pieces no longer than 2*epsilon (paper, Section II-B)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from blindloc.errors import InputError
from blindloc.geometry.cspace import CSpace


@dataclass(frozen=True)
class Cells:
    """The discretization S of the boundary of C.

    Cells are numbered ring by ring, edge by edge, in ring order; every array is read-only.

    Attributes
    ----------
    start, end : ndarray of shape (m, 2)
        Cell endpoints in metres, in edge direction (interior of C on the left).
    mid : ndarray of shape (m, 2)
        Midpoints: where a robot "on" the cell is taken to stand.
    length : ndarray of shape (m,)
        Cell lengths, metres.
    edge : ndarray of shape (m,)
        Index of the edge of C each cell lies on (in :meth:`CSpace.edges` order).
    ring : ndarray of shape (m,)
        Index of the ring of C each cell lies on (0 = outer).
    normal : ndarray of shape (m, 2)
        Unit inward normal (into the free space).
    edge_first : ndarray of shape (E + 1,)
        Cells of edge ``e`` are ``edge_first[e]:edge_first[e + 1]``.
    epsilon : float
        Cells are at most ``2 * epsilon`` long.
    """

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    mid: NDArray[np.float64]
    length: NDArray[np.float64]
    edge: NDArray[np.int64]
    ring: NDArray[np.int64]
    normal: NDArray[np.float64]
    edge_first: NDArray[np.int64]
    epsilon: float

    def __len__(self) -> int:
        """Return the number of cells m."""
        return len(self.length)

    @property
    def normal_angle(self) -> NDArray[np.float64]:
        """Heading of each inward normal, radians in (-pi, pi], shape (m,)."""
        return np.arctan2(self.normal[:, 1], self.normal[:, 0])

    @property
    def perimeter(self) -> float:
        """Total boundary length of C, metres."""
        return float(self.length.sum())


#: More cells than this would need quadratic memory for visibility: refuse, and say why.
MAX_CELLS = 100_000


def discretize(cspace: CSpace, max_cells: int = MAX_CELLS) -> Cells:
    """Split every edge of C into ``ceil(len / (2 epsilon))`` equal cells.

    Parameters
    ----------
    cspace : CSpace
        The configuration space; its ``epsilon`` sets the cell size.
    max_cells : int
        The most cells allowed.

    Returns
    -------
    Cells
        The cells, with endpoints, midpoints, lengths, edge and ring indices, inward normals.

    Raises
    ------
    InputError
        When more than ``max_cells`` cells would be needed.

    Examples
    --------
    >>> from blindloc.geometry.maps import parse_map
    >>> from blindloc.geometry.cspace import configuration_space
    >>> world = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]")
    >>> cells = discretize(configuration_space(world, 0.5))
    >>> len(cells), cells.perimeter
    (16, 16.0)
    """
    a, b, ring = cspace.edges()
    d = b - a
    edge_len = np.hypot(d[:, 0], d[:, 1])
    # The tolerance keeps an edge of exactly k*2*eps from gaining a cell to rounding.
    wanted = np.maximum(1, np.ceil(edge_len / (2 * cspace.epsilon) - 1e-9))
    if not wanted.sum() <= max_cells:
        raise InputError(f"epsilon {cspace.epsilon:g} m would cut the {edge_len.sum():.6g} m "
                         f"boundary into {wanted.sum():.3g} cells (at most {max_cells}); "
                         "raise --epsilon")
    counts = wanted.astype(np.int64)
    edge = np.repeat(np.arange(len(a)), counts)
    first = np.concatenate([[0], np.cumsum(counts)])
    j = np.arange(len(edge)) - first[edge]
    n = counts[edge]
    start = a[edge] + d[edge] * (j / n)[:, None]
    end = a[edge] + d[edge] * ((j + 1) / n)[:, None]
    tangent = d / edge_len[:, None]
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)[edge]
    arrays = dict(start=start, end=end, mid=(start + end) / 2, length=(edge_len / counts)[edge],
                  edge=edge, ring=ring[edge], normal=normal, edge_first=first)
    for value in arrays.values():
        value.setflags(write=False)
    return Cells(**arrays, epsilon=cspace.epsilon)  # type: ignore[arg-type]
