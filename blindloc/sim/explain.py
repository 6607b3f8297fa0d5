"""Where the model and the physics part: per stage, the belief against the simulated robots.

A plan's prediction is the model's belief over the cells; its verification is robots driven
in the physics. When the two disagree, :func:`explain` says where: each stage's simulated
robots are put on the model cell nearest each (robots farther than epsilon from every cell
stand in the open: after a drive the clock stopped, or started anywhere), and the share on
each cell is set beside the model's mass there. The total variation distance (half the sum
of the differences, 0 when they agree, 1 when they share nothing) says how far they part;
the cells of largest difference say where, and their robots' places along the cell say why
when they stand at its ends or to one side: a corner's vertex gathers robots that the model
spreads evenly over the cell (issue 30), and a drive that meets a wall at a grazing angle
spreads a cell's robots over several cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from blindloc.errors import InputError
from blindloc.geometry.cells import Cells

#: A robot this close to a cell's end (metres) stands at the vertex there.
AT_END = 0.002

#: Cells named per stage.
TOP = 5

#: A point this close to a vertex (metres) stands on it: on every cell that ends there.
TIE = 1e-9


@dataclass(frozen=True)
class CellGap:
    """One cell where the model and the physics disagree.

    Attributes
    ----------
    cell : int
        Its index.
    point : tuple of float
        Its midpoint, metres.
    model, physics : float
        The model's mass on it, and the share of the simulated robots on it.
    at_ends : float
        Of its robots, the share within :data:`AT_END` of either end (robots spread evenly
        along it would give ``2 * AT_END / length``); 0 when it holds none.
    along : float
        Its robots' mean place along it, 0 at its start and 1 at its end (the model takes
        them as spread evenly: 0.5); 0.5 when it holds none.
    """

    cell: int
    point: tuple[float, float]
    model: float
    physics: float
    at_ends: float
    along: float


@dataclass(frozen=True)
class StageGap:
    """How the model and the physics part after one stage (0: before the first drive).

    Attributes
    ----------
    stage : int
        Stages driven.
    parted : float
        Total variation distance between the model's belief and the robots' shares per
        cell, the open counted as a place of its own (the model's mass there: what its
        belief does not hold on the cells): 0..1.
    chance : float
        The parting that as many robots drawn from the model's belief itself would show on
        average (``0.5 * sum sqrt(2 p (1 - p) / (pi n))`` over the cells and the open, for
        cells that hold many robots; more than that for cells that hold few): below it, the
        two agree as far as this many robots can tell.
    off_walls : float
        The share of robots farther than epsilon from every cell.
    cells : tuple of CellGap
        The cells of largest difference, largest first (at most :data:`TOP`).
    """

    stage: int
    parted: float
    chance: float
    off_walls: float
    cells: tuple[CellGap, ...]


def on_cells(cells: Cells, points: NDArray[np.float64]
             ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Put points on their nearest cells: ``(point, cell, weight)`` for each within epsilon.

    A point on a vertex that cells share (within :data:`TIE`: the physics computes its
    robots' places to rounding, not on the model's vertices) counts on each by an equal
    share, so that each point's weights sum to 1; a point farther than epsilon from every
    cell is on none.
    """
    lines = shapely.linestrings(np.stack([cells.start, cells.end], axis=1))
    tree = shapely.STRtree(lines)
    (which, nearest), gap = tree.query_nearest(shapely.points(points), return_distance=True,
                                               all_matches=False)
    near = gap <= cells.epsilon
    which, nearest = which[near], nearest[near]
    ends = np.vstack([cells.start, cells.end])
    # Points at an end of their cell: every cell with an end there shares them.
    at_end = np.minimum(np.hypot(*(points[which] - cells.start[nearest]).T),
                        np.hypot(*(points[which] - cells.end[nearest]).T)) <= TIE
    rows, cols = [which[~at_end]], [nearest[~at_end]]
    for i in which[at_end]:
        shared = np.unique(np.flatnonzero(np.hypot(*(ends - points[i]).T) <= TIE) % len(cells.mid))
        rows.append(np.full(len(shared), i))
        cols.append(shared)
    which, nearest = np.concatenate(rows), np.concatenate(cols).astype(np.int64)
    order = np.argsort(which, kind="stable")
    which, nearest = which[order], nearest[order]
    ties = np.bincount(which, minlength=len(points))
    return which, nearest, 1.0 / ties[which]


def explain(cells: Cells, beliefs: list[NDArray[np.float64]], places: NDArray[np.float64],
            top: int = TOP) -> list[StageGap]:
    """Compare the model's belief with the simulated robots, stage by stage.

    Parameters
    ----------
    cells : Cells
        The model's cells.
    beliefs : list of ndarray of shape (m,)
        The model's belief before the first stage and after each (``k + 1`` of them).
    places : ndarray of shape (n, k + 1, 2)
        The simulated robots' places at the same moments, metres.
    top : int
        Cells named per stage.

    Returns
    -------
    list of StageGap
        One per moment, in order.
    """
    n, moments, _ = places.shape
    if len(beliefs) != moments or n == 0:
        raise InputError(f"need one belief per moment and robots: {len(beliefs)} beliefs, "
                         f"{moments} moments, {n} robots")
    m = len(cells.mid)
    out = []
    for k, belief in enumerate(beliefs):
        at = places[:, k]
        which, on, weight = on_cells(cells, at)
        share = np.bincount(on, weight, minlength=m) / n
        off = max(1.0 - float(weight.sum()) / n, 0.0)
        rel, d = at[which] - cells.start[on], cells.end[on] - cells.start[on]
        ends = np.minimum(np.hypot(*rel.T), np.hypot(*(at[which] - cells.end[on]).T)) <= AT_END
        at_ends = np.bincount(on, weight * ends, minlength=m) / n
        along = np.clip(np.einsum("ij,ij->i", rel, d) / cells.length[on] ** 2, 0.0, 1.0)
        place = np.bincount(on, weight * along, minlength=m) / n
        p = np.asarray(belief, dtype=np.float64)
        diff = np.abs(p - share)
        # What the model does not hold on the walls is in the open (from anywhere, before
        # the first drive: all of it).
        opened = max(1.0 - float(p.sum()), 0.0)
        parted = 0.5 * (float(diff.sum()) + abs(opened - off))
        named = []
        for c in np.argsort(-diff, kind="stable")[:top]:
            if diff[c] <= 0:
                break
            named.append(CellGap(int(c), (float(cells.mid[c, 0]), float(cells.mid[c, 1])),
                                 float(p[c]), float(share[c]),
                                 float(at_ends[c] / share[c]) if share[c] > 0 else 0.0,
                                 float(place[c] / share[c]) if share[c] > 0 else 0.5))
        q = np.clip(np.append(p, opened), 0.0, 1.0)
        chance = 0.5 * float(np.sqrt(2 * q * (1 - q) / (np.pi * n)).sum())
        out.append(StageGap(k, parted, chance, off, tuple(named)))
    return out
