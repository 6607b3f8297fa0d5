"""The rooms search: gather the mass into one room, then into one corner of it.

It scores a belief by the expected number of noisy drives its mass needs to reach a place
(:mod:`blindloc.planning.stages`): unlike a straight-line distance, that knows that a doorway
seen at a grazing angle is hard to pass and that a corner seen head-on is easy.

Rooms are the places a robot's drives tend to keep it in: clusters of the chain that a random
heading drives (spectral clustering of its symmetrized flux between cells).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import ClusterError, kmeans2
from scipy.sparse import csr_matrix, diags
from scipy.sparse.linalg import ArpackNoConvergence, eigsh

from blindloc.geometry.cells import Cells
from blindloc.planning.beam import _beam
from blindloc.planning.stages import CAP, expected_stages, transitions
from blindloc.planning.state import _Belief, _Planner

#: The rooms search: headings of its transition matrices, and their heading-error spreads
#: (radians) for finding rooms and counting stages to a room, and for counting stages to a
#: corner. Wider than sigma: plans run for tens of stages, and the error grows.
ROOM_HEADINGS = 64
ROOM_SPREAD = 0.05
CORNER_SPREAD = 0.08
#: Its first phase ends once one room holds all but ROOM_SHARE * delta of the mass (0.99 at
#: the default delta; failing that, ROOM_FULL), or after ROOM_STAGES stages.
ROOM_SHARE = 0.2
ROOM_FULL = 0.99
ROOM_STAGES = 80
#: Its patience (stages without a better score) in the first and the second phase.
ROOM_PATIENCE = 30
CORNER_PATIENCE = 40
#: In the second phase a score (expected stages) that creeps down by less than this per
#: stage is not progress: mass trickling into the corner would keep a stuck beam going.
CORNER_GAIN = 1e-3
#: Corners (:func:`corner_cells`): the least net left turn, radians, and the reach R, in
#: units of epsilon, of the neighbourhood the turn is taken across (a staircase traced from
#: one-pixel steps of up to about R is no corner).
CORNER_TURN = 0.2
CORNER_REACH = 2.0
#: A corner counted with "stay" is reached only through headings that keep at least this
#: much of its own mass in place (then it can hold what it gathered).
STAY = 0.99

#: Up to this many cells the rooms' eigenproblem is solved densely (robust, deterministic).
DENSE = 5000


def rooms(cells: Cells, matrices: list[csr_matrix], most: int = 8,
          seed: int = 0) -> NDArray[np.int64]:
    """Split the cells into rooms: the clusters that drives at random headings rarely leave.

    The flux between cells under the averaged chain, weighted by cell length, is symmetrized
    and clustered spectrally: the number of rooms is where the eigenvalues of its normalized
    matrix drop most (among the first ``most``), and k-means on the leading eigenvectors
    assigns the cells.

    Parameters
    ----------
    cells : Cells
        The cells.
    matrices : list of csr_matrix
        Transition matrices over a circle of headings (:func:`transitions`).
    most : int
        The most rooms considered.
    seed : int
        Seed of the k-means starts (the result depends on nothing else).

    Returns
    -------
    ndarray of int, shape (m,)
        Room of each cell, numbered in order of each room's first cell.
    """
    m = len(cells)
    one = np.zeros(m, dtype=np.int64)
    if m < 3 * most:
        return one
    flux = diags(cells.length) @ (sum(matrices[1:], matrices[0]) / len(matrices))
    a = (flux + flux.T) / 2
    a = (a - diags(a.diagonal())).tocsr()
    degree = np.asarray(a.sum(axis=1)).ravel()
    if np.any(degree <= 0):
        return one
    scale = diags(1 / np.sqrt(degree))
    normalized = scale @ a @ scale
    try:
        if m <= DENSE:
            vals, vecs = np.linalg.eigh(normalized.toarray())
        else:
            # A fixed start vector makes ARPACK, and so the rooms, deterministic.
            vals, vecs = eigsh(normalized, k=most + 1, which="LA", v0=np.ones(m))
    except (ArpackNoConvergence, np.linalg.LinAlgError):
        return one   # no clear rooms: the planner treats the map as one room
    order = np.argsort(-vals)[:most + 1]
    vals, vecs = vals[order], vecs[:, order]
    k = int(np.argmax(vals[:most] - vals[1:most + 1])) + 1
    if k == 1:
        return one
    y = vecs[:, :k] / np.sqrt(degree)[:, None]
    norms = np.linalg.norm(y, axis=1, keepdims=True)
    if np.any(norms <= 0):
        return one
    y /= norms
    best: tuple[float, NDArray[np.int64]] | None = None
    for r in range(10):
        try:
            centres, label = kmeans2(y, k, minit="++", rng=seed + r, missing="raise")
        except ClusterError:
            continue   # a start that left a cluster empty
        inertia = float(((y - centres[label]) ** 2).sum())
        if best is None or inertia < best[0]:
            best = (inertia, np.asarray(label, dtype=np.int64))
    if best is None:
        return one
    present, first = np.unique(best[1], return_index=True)
    rank = np.zeros(k, dtype=np.int64)
    rank[present[np.argsort(first)]] = np.arange(len(present))
    return np.asarray(rank[best[1]], dtype=np.int64)


def corner_cells(cells: Cells, turn: float = CORNER_TURN,
                 reach: float | None = None) -> NDArray[np.bool_]:
    """Cells at a corner of C: a convex vertex where the boundary turns left sharply, net.

    The net turn at a vertex v is taken across its neighbourhood, from the boundary's
    direction before it (the chord from 3R to R before v, R = ``reach``, arc lengths along
    the boundary) to its direction after it (the chord from R to 3R after v), through the
    chord from R before v to R after v (so that a dead end turns by pi, not -pi). Turns
    within R of v count with v: the step of a staircase traced from pixels cancels with the
    opposite step or the arc that rounds it off, and chords 2R long average a staircase's
    steps out, so a traced straight wall has no corner, while a room corner, or a dead end
    narrower than R, turns as much as ever. Every convex vertex within R or so of a corner
    is one of its corners too.

    Parameters
    ----------
    cells : Cells
        The cells.
    turn : float
        The least net left turn (radians) that counts as a corner.
    reach : float, optional
        R in metres: ``CORNER_REACH * cells.epsilon`` by default. On a ring shorter than
        7.5 R it shrinks to fit.

    Returns
    -------
    ndarray of bool, shape (m,)
        True for the two cells that meet at each vertex where the boundary turns left
        (however little) and its net turn exceeds ``turn``.
    """
    reach = CORNER_REACH * cells.epsilon if reach is None else reach
    d = (cells.end - cells.start) / cells.length[:, None]
    out = np.zeros(len(cells), dtype=bool)
    for r in np.unique(cells.ring):
        idx = np.flatnonzero(cells.ring == r)
        after = np.roll(idx, -1)
        # Cells on one edge meet at a turn of rounding noise: it must not count as a left turn.
        left = _turn(d[idx], d[after]) > 1e-6
        s = np.concatenate([[0.0], np.cumsum(cells.length[idx])])
        h = min(reach, s[-1] / 7.5)
        b0, b1, f0, f1 = (_along(cells, idx, s, s[1:] + k * h) for k in (-3, -1, 1, 3))
        corner = left & (_turn(b1 - b0, f0 - b1) + _turn(f0 - b1, f1 - f0) > turn)
        out[idx[corner]] = True
        out[after[corner]] = True
    return out


def _turn(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Left turn (radians, in (-pi, pi]) from each direction a to b, row by row."""
    return np.asarray(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0],
                                 np.einsum("ij,ij->i", a, b)), dtype=np.float64)


def _along(cells: Cells, idx: NDArray[np.int64], s: NDArray[np.float64],
           t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Points at arc lengths t along the ring of cells idx (cumulative lengths s), wrapping."""
    t = np.mod(t, s[-1])
    k = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(idx) - 1)
    f = (t - s[k]) / cells.length[idx[k]]
    c = idx[k]
    return np.asarray(cells.start[c] + f[:, None] * (cells.end[c] - cells.start[c]),
                      dtype=np.float64)


#: On a large map the corners' values are solved for at most this many corners of the room.
CORNER_TARGETS = 32


class _RoomData:
    """What the rooms search derives from the map alone, computed once and kept in the store.

    The transition matrices, the rooms, and the expected stages to each room and to the
    corners of a room depend on the profiles and this module's constants, never on the
    belief: a second plan on the same map (and a second beam width) reuses them.
    """

    def __init__(self, planner: _Planner) -> None:
        self.planner = planner
        self.params = {"version": 1, "headings": ROOM_HEADINGS, "room_spread": ROOM_SPREAD,
                       "corner_spread": CORNER_SPREAD, "stay": STAY, "cap": CAP,
                       "corner_turn": CORNER_TURN, "corner_reach": CORNER_REACH,
                       "large": planner.large, "targets": CORNER_TARGETS, "dense": DENSE}
        self._moves: dict[float, list[csr_matrix]] = {}
        label = self._kept("rooms", lambda: {"label": rooms(planner.cells,
                                                              self.moves(ROOM_SPREAD))})
        self.label = np.asarray(label["label"], dtype=np.int64)
        self.count = int(self.label.max()) + 1

    def moves(self, spread: float) -> list[csr_matrix]:
        """Return the transition matrices over ``ROOM_HEADINGS`` headings at this spread."""
        if spread not in self._moves:
            self.planner.say(f"rooms search: transitions at {ROOM_HEADINGS} headings")
            circle = [2 * math.pi * h / ROOM_HEADINGS for h in range(ROOM_HEADINGS)]
            self._moves[spread] = transitions(self.planner.profiles, circle, spread)
        return self._moves[spread]

    def _kept(self, name: str, compute: Callable[[], dict[str, NDArray[Any]]]
              ) -> dict[str, NDArray[Any]]:
        store = self.planner.store
        found = None if store is None else store.get(name, self.params)
        if found is None:
            found = compute()
            if store is not None:
                store.put(name, self.params, found)
        return found

    def _sweeps(self, what: str) -> Callable[[int, float], None]:
        def report(sweep: int, change: float) -> None:
            self.planner.say(f"rooms search: expected stages to {what}: sweep {sweep}, "
                             f"largest change {change:.2g}")
        return report

    def room_stages(self) -> NDArray[np.float64]:
        """Return the expected stages from every cell to each room, shape (m, rooms)."""
        def compute() -> dict[str, NDArray[Any]]:
            goal = self.label[:, None] == np.arange(self.count)
            return {"v": expected_stages(self.moves(ROOM_SPREAD), goal,
                                         progress=self._sweeps(f"{self.count} rooms"))}
        return np.asarray(self._kept("room-stages", compute)["v"], dtype=np.float64)

    def corner_stages(self, kind: str, room: int) -> NDArray[np.float64] | None:
        """Return the expected stages to each corner of ``room`` ("stay", "any"), or None."""
        def targets() -> NDArray[np.int64]:
            cells, moves = self.planner.cells, self.moves(CORNER_SPREAD)
            inside = self.label == room
            found = np.flatnonzero(corner_cells(cells) & inside)
            if self.planner.large:
                # The corners one drive fills most from a room spread evenly.
                w = np.where(inside, cells.length, 0.0)
                inflow = np.max([(t.T @ w)[found] for t in moves], axis=0) \
                    if len(found) else np.zeros(0)
                found = np.sort(found[np.argsort(-inflow, kind="stable")[:CORNER_TARGETS]])
            return found
        return self._place_stages(f"corners-{kind}-{room}", kind, room, targets)

    def goal_stages(self, kind: str, cell: int) -> NDArray[np.float64] | None:
        """Return the expected stages to the goal's ``cell`` ("stay", "any"), or None."""
        return self._place_stages(f"goal-{kind}-{cell}", kind, int(self.label[cell]),
                                  lambda: np.array([cell]))

    def _place_stages(self, name: str, kind: str, room: int,
                      targets: Callable[[], NDArray[np.int64]]) -> NDArray[np.float64] | None:
        def compute() -> dict[str, NDArray[Any]]:
            cells, moves = self.planner.cells, self.moves(CORNER_SPREAD)
            found = targets()
            keep = (self.label == room) if self.planner.large else None
            goal = np.zeros((len(cells), len(found)), dtype=bool)
            goal[found, np.arange(len(found))] = True
            allow = np.stack([t.diagonal()[found] for t in moves]) >= STAY \
                if kind == "stay" else None
            if len(found) == 0:
                return {"v": np.zeros((len(cells), 0))}
            return {"v": expected_stages(moves, goal, allow, keep=keep,
                                         progress=self._sweeps(f"{len(found)} places"))}
        v = np.asarray(self._kept(name, compute)["v"], dtype=np.float64)
        return v if v.shape[1] else None


def place_score(planner: _Planner, kind: str, key: str, gather: str,
                values: Callable[[], NDArray[np.float64] | None]) -> str | None:
    """Prepare the beam score that leads to a place; return its key (None: no such place).

    ``kind`` "gather" is the shortest-path score ``gather`` ("gather" for any meeting place,
    "goal" for the goal's cell); "stay" and "any" are expected stages, computed by
    ``values`` once and kept under ``key``.
    """
    if kind == "gather":
        planner.prepare_beam()
        return gather
    if key not in planner.scores:
        found = values()
        if found is None:
            return None
        planner.scores[key] = (found, False)
    return key


def _data(planner: _Planner) -> _RoomData:
    if "rooms" not in planner.derived:
        planner.derived["rooms"] = _RoomData(planner)
    data: _RoomData = planner.derived["rooms"]
    return data


def room_count(planner: _Planner) -> int:
    """How many rooms the rooms search finds on the planner's map (:func:`rooms`)."""
    return _data(planner).count


def rooms_search(planner: _Planner, p0: _Belief,
                 progress: Callable[[int, float, float], None] | None = None) -> list[float]:
    """Gather the mass into one room, then into one corner of it (beyond the paper).

    Greedy pair merging and the gathering cost both stall where the mass sits in several
    rooms: carrying it through a doorway first spreads it. This search scores a belief by
    the expected number of noisy drives its mass needs (:func:`expected_stages`), which
    knows how hard each doorway is to pass from where the mass is.

    1. Rooms are found from the map's transitions (:func:`rooms`). With more than one, a
       beam search minimizes ``min_r E_p[V_r]``, V_r the expected stages to room r, until
       one room holds ``1 - ROOM_SHARE delta`` of the mass (what the room does not hold,
       the corner cannot gather); if no plan from there localizes, ``ROOM_FULL``.
    2. From there a beam search minimizes ``min_c E_p[V_c]`` over the corners c of that
       room: first with V_c counted only through headings that keep a robot on c (so c can
       hold what it gathers), then through any heading, then by the gathering cost.
    Both phases run with beam widths w, 2w and 3w (w = ``beam_width``) until a plan
    localizes; the highest peak wins (ties: fewer stages). On a large map
    (:attr:`_Planner.large`) the corners' values are solved within the room, for the
    ``CORNER_TARGETS`` corners that one drive fills most, and the gathering cost is not
    tried (its all-pairs distances grow with the square of the map).

    Parameters
    ----------
    planner : _Planner
        The planning run (its settings, scores, store and phase reports).
    p0 : _Belief
        The belief before the first stage.
    progress : callable, optional
        As for :func:`blindloc.planning.auto.plan`.

    Returns
    -------
    list of float
        The plan's headings.
    """
    s = planner.s
    data = _data(planner)
    label, count = data.label, data.count
    target = planner.target
    aim = None if target is None else int(label[target])
    if count > 1:
        v = data.room_stages()
        # With a goal, phase 1 fills the goal's room, not the room nearest to the mass.
        planner.scores["room"] = (v if aim is None else v[:, [aim]], False)

    def room_mass(p: NDArray[np.float64]) -> float:
        mass = np.bincount(label, p, minlength=count)
        return float(mass.max() if aim is None else mass[aim])

    best: tuple[float, int, list[float]] | None = None
    widths = [f * s.beam_width for f in (1, 2, 3)]
    # Phase 1 fills the room to 1 - delta/5, and failing that to ROOM_FULL (the same at the
    # default delta): a fuller room can cost stages that the corner then lacks.
    fills = sorted({1 - ROOM_SHARE * s.delta, ROOM_FULL}, reverse=True)[:2 if count > 1 else 1]
    # The gathering cost needs all-pairs distances: not on a large map.
    kinds = ("stay", "any") if planner.large else ("stay", "any", "gather")
    tries = [(w, fill, kind) for fill in fills for w in widths
             for kind in (kinds if fill == fills[0] else ("stay", "any"))]
    first: dict[tuple[int, float], tuple[tuple[float, ...], _Belief]] = {}
    done: set[tuple[int, float, str]] = set()
    finishing = False
    while tries and not (best is not None and planner.late()):
        width, fill, kind = tries.pop(0)
        done.add((width, fill, kind))
        if (width, fill) not in first:
            first[width, fill] = ((), p0)
            if count > 1:
                planner.say(f"rooms search: into one of {count} rooms (beam width {width})")
                first[width, fill] = _beam(planner, p0, None, progress, key="room",
                                           width=width, stages=ROOM_STAGES, pick=room_mass,
                                           goal=fill, patience=ROOM_PATIENCE)
        start, b = first[width, fill]
        if planner.late():
            # Out of time: what the room phase gathered is the plan, not a corner's values.
            if best is None:
                best = (_peak(b.p), -len(start), list(start))
            break
        room = int(np.argmax(np.bincount(label, b.p, minlength=count))) if aim is None else aim
        if kind == "gather":
            planner.say("rooms search: gathering the mass (shortest paths)")
        key = place_score(planner, kind, f"{kind}:{room}", "gather",
                          partial(data.corner_stages, kind, room))
        if key is None:
            continue
        planner.say(f"rooms search: into a corner of room {room + 1} of {count} "
                    f"({kind}, beam width {width})")
        # Aim past 1 - delta: the cell model's prediction is a little optimistic (robots
        # stand anywhere on a cell, not on its midpoint), so a plan that stops at the
        # first belief over the line can fall short of it in the real physics. With a goal
        # this localizes in a corner of the goal's room, and to_goal carries it on.
        headings, q = _beam(planner, b, None, progress, key=key, start=start, width=width,
                            goal=1 - s.delta / 2, patience=CORNER_PATIENCE, gain=CORNER_GAIN,
                            pick=_peak)
        mass = _peak(q.p)
        if best is None or (mass, -len(headings)) > (best[0], best[1]):
            best = (mass, -len(headings), list(headings))
        if best[0] >= 1 - s.delta and not finishing:
            # The other fill at this width may localize in fewer stages or more surely.
            finishing = True
            tries = [(width, f, k) for f in fills for k in ("stay", "any")
                     if (width, f, k) not in done and f != fill]
    assert best is not None
    return best[2]


def _peak(p: NDArray[np.float64]) -> float:
    return float(np.max(p))


def _rooms_search(planner: _Planner, p0: _Belief, pool: ProcessPoolExecutor | None,
                  progress: Callable[[int, float, float], None] | None) -> list[float]:
    # The scores of the second phase depend on where the first ends: one process.
    return rooms_search(planner, p0, progress)
