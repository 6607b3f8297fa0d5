"""The rooms search and its funnels: expected noisy drives to a place, and the rooms of a map.

One drive at heading u with a heading error of spread s moves a robot on cell i to the target
of each profile interval with the chance the error puts the heading in it, or leaves it where
it is: the paper model's one-stage transition, a sparse matrix ``T_u``. If every robot could
choose its own heading, the fewest expected stages from cell i to a goal set of cells would
solve ``V(i) = 1 + min_u sum_j T_u[i, j] V(j)`` (value iteration). The rooms search
scores a belief by the expected V of its mass: unlike a straight-line distance, V knows that a
doorway seen at a grazing angle is hard to pass and that a corner seen head-on is easy.

Rooms are the places a robot's drives tend to keep it in: clusters of the chain that a random
heading drives (spectral clustering of its symmetrized flux between cells).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import ClusterError, kmeans2
from scipy.sparse import csr_matrix, diags, vstack
from scipy.sparse.linalg import ArpackNoConvergence, eigsh
from scipy.special import ndtr

from blindloc.belief import peak
from blindloc.cells import Cells
from blindloc.planning.beam import _beam
from blindloc.planning.state import _Belief, _Planner
from blindloc.visibility import Profiles

#: The rooms search: headings of its transition matrices, and their heading-error spreads
#: (radians) for finding rooms and counting stages to a room, and for counting stages to a
#: corner. Wider than sigma: plans run for tens of stages, and the error grows.
ROOM_HEADINGS = 64
ROOM_SPREAD = 0.05
CORNER_SPREAD = 0.08
#: Its first phase ends once one room holds this much mass, or after ROOM_STAGES stages.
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

#: Expected stages are capped here (a plan has at most 200 stages by default): a goal out of
#: reach is "far", not infinite, and values near the cap need not creep to convergence.
CAP = 200.0
#: Transitions below this chance are dropped from the sparse matrices; intervals farther
#: than REACH spreads from the heading get less (Phi(-7) ~ 1e-12) and are not evaluated.
NEGLIGIBLE = 1e-9
REACH = 7.0
#: Up to this many cells the rooms' eigenproblem is solved densely (robust, deterministic).
DENSE = 5000


def transitions(profiles: Profiles, headings: list[float],
                spread: float) -> list[csr_matrix]:
    """Return the one-stage transition matrix of each heading, heading error N(0, spread^2).

    Parameters
    ----------
    profiles : Profiles
        The map's visibility profiles (m source cells).
    headings : list of float
        Commanded absolute headings, radians.
    spread : float
        Standard deviation of the heading error, radians (> 0).

    Returns
    -------
    list of scipy.sparse.csr_matrix, each (m, m)
        ``T[i, j]``: the chance that a drive from cell i stops on cell j; rows sum to 1 (what
        does not leave stays on the diagonal).
    """
    m = len(profiles)
    src = np.repeat(np.arange(m), np.diff(profiles.offsets))
    centre = 0.5 * (profiles.lo + profiles.hi)
    out = []
    cells = np.arange(m)
    for u in headings:
        # The heading's copy nearest each interval: intervals are at most pi wide.
        near = u + 2 * np.pi * np.round((centre - u) / (2 * np.pi))
        # Only intervals within REACH spreads of the heading can get more than NEGLIGIBLE.
        close = np.flatnonzero((profiles.lo - near < REACH * spread)
                               & (near - profiles.hi < REACH * spread))
        w = ndtr((profiles.hi[close] - near[close]) / spread) \
            - ndtr((profiles.lo[close] - near[close]) / spread)
        big = w > NEGLIGIBLE
        keep, w = close[big], w[big]
        stay = np.clip(1 - np.bincount(src[keep], w, minlength=m), 0.0, 1.0)
        # One construction: duplicate (row, column) pairs are summed.
        out.append(csr_matrix((np.concatenate([w, stay]),
                               (np.concatenate([src[keep], cells]),
                                np.concatenate([profiles.target[keep], cells]))),
                              shape=(m, m)))
    return out


def _off_diagonal(t: csr_matrix) -> csr_matrix:
    """Return ``t`` with its diagonal set to 0 (kept as explicit zeros: cheaper than removing)."""
    rows = np.repeat(np.arange(t.shape[0]), np.diff(t.indptr))
    return csr_matrix((np.where(t.indices == rows, 0.0, t.data), t.indices, t.indptr),
                      shape=t.shape)


def expected_stages(matrices: list[csr_matrix], goal: NDArray[np.bool_],
                    allow: NDArray[np.bool_] | None = None, tol: float = 1e-4,
                    iterations: int = 3000) -> NDArray[np.float64]:
    """Fewest expected stages from every cell to each goal set (value iteration).

    Parameters
    ----------
    matrices : list of csr_matrix
        One transition matrix per heading (:func:`transitions`).
    goal : ndarray of bool, shape (m, t)
        ``goal[:, g]``: the cells of goal set g (reaching any of them ends the count).
    allow : ndarray of bool, shape (H, t), optional
        Headings usable on the way to goal g (all by default).
    tol : float
        Iterations stop once no value changes by more than this.
    iterations : int
        At most this many iterations.

    Returns
    -------
    ndarray of shape (m, t)
        Expected stages, 0 on the goal, at most :data:`CAP`.
    """
    # Solved for the self-loop: a heading that mostly fails to move the robot would otherwise
    # take thousands of sweeps to converge (V = 1 + s V + ... is V = (1 + ...) / (1 - s)).
    # All headings are stacked into one (H m, m) matrix with each row scaled by its
    # 1 / (1 - s): one product per sweep. A row that cannot leave costs inf.
    m = matrices[0].shape[0]
    stay = np.concatenate([t.diagonal() for t in matrices])
    moves = stay < 1.0
    factor = np.divide(1.0, 1.0 - stay, out=np.zeros_like(stay), where=moves)
    scaled = (diags(factor) @ vstack([_off_diagonal(t) for t in matrices])).tocsr()
    base = np.where(moves, factor, np.inf)[:, None]
    block = None if allow is None else np.where(allow, 0.0, np.inf)[:, None, :]
    v = np.where(goal, 0.0, CAP)
    for _ in range(iterations):
        q = (base + scaled @ v).reshape(len(matrices), m, -1)
        if block is not None:
            q += block
        new = np.minimum(q.min(axis=0), CAP)
        new[goal] = 0.0
        done = float(np.abs(new - v).max()) < tol
        v = new
        if done:
            break
    return np.asarray(v, dtype=np.float64)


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


def rooms_search(planner: _Planner, p0: _Belief,
                 progress: Callable[[int, float, float], None] | None = None) -> list[float]:
    """Gather the mass into one room, then into one corner of it (beyond the paper).

    Greedy pair merging and the gathering cost both stall where the mass sits in several
    rooms: carrying it through a doorway first spreads it. This search scores a belief by
    the expected number of noisy drives its mass needs (:func:`expected_stages`), which
    knows how hard each doorway is to pass from where the mass is.

    1. Rooms are found from the map's transitions (:func:`rooms`). With more than one, a
       beam search minimizes ``min_r E_p[V_r]``, V_r the expected stages to room r, until
       one room holds ``ROOM_FULL`` of the mass.
    2. From there a beam search minimizes ``min_c E_p[V_c]`` over the corners c of that
       room: first with V_c counted only through headings that keep a robot on c (so c can
       hold what it gathers), then through any heading, then by the gathering cost.
    Both phases run with beam widths w, 2w and 3w (w = ``beam_width``) until a plan
    localizes; the highest peak wins (ties: fewer stages).

    Parameters
    ----------
    planner : _Planner
        The planning run (its settings and scores).
    p0 : _Belief
        The belief before the first stage.
    progress : callable, optional
        As for :func:`blindloc.planning.auto.plan`.

    Returns
    -------
    list of float
        The plan's headings.
    """
    s, cells = planner.s, planner.cells
    circle = [2 * math.pi * h / ROOM_HEADINGS for h in range(ROOM_HEADINGS)]
    moves = transitions(planner.profiles, circle, ROOM_SPREAD)
    label = rooms(cells, moves)
    count = int(label.max()) + 1
    if count > 1:
        planner.scores["room"] = (expected_stages(moves, label[:, None] == np.arange(count)),
                                  False)

    def room_mass(p: NDArray[np.float64]) -> float:
        return float(np.bincount(label, p, minlength=count).max())

    corner_moves = transitions(planner.profiles, circle, CORNER_SPREAD)
    corners = corner_cells(cells)
    best: tuple[float, int, list[float]] | None = None
    for width in (s.beam_width, 2 * s.beam_width, 3 * s.beam_width):
        start: tuple[float, ...] = ()
        b = p0
        if count > 1:
            start, b = _beam(planner, p0, None, progress, key="room", width=width,
                             stages=ROOM_STAGES, pick=room_mass, goal=ROOM_FULL,
                             patience=ROOM_PATIENCE)
        room = int(np.argmax(np.bincount(label, b.p, minlength=count)))
        targets = np.flatnonzero(corners & (label == room))
        for kind in ("stay", "any", "gather"):
            key = f"{kind}:{room}"
            if kind == "gather":
                planner.prepare_beam()
                key = "gather"
            elif len(targets) == 0:
                continue
            elif key not in planner.scores:
                goal = np.zeros((len(cells), len(targets)), dtype=bool)
                goal[targets, np.arange(len(targets))] = True
                allow = np.stack([m.diagonal()[targets] for m in corner_moves]) >= STAY \
                    if kind == "stay" else None
                planner.scores[key] = (expected_stages(corner_moves, goal, allow), False)
            # Aim past 1 - delta: the cell model's prediction is a little optimistic (robots
            # stand anywhere on a cell, not on its midpoint), so a plan that stops at the
            # first belief over the line can fall short of it in the real physics.
            headings, q = _beam(planner, b, None, progress, key=key, start=start, width=width,
                                goal=1 - s.delta / 2, patience=CORNER_PATIENCE,
                                gain=CORNER_GAIN)
            mass = peak(q.p)[1]
            if best is None or (mass, -len(headings)) > (best[0], best[1]):
                best = (mass, -len(headings), list(headings))
            if best[0] >= 1 - s.delta:
                return best[2]
    assert best is not None
    return best[2]


def _rooms_search(planner: _Planner, p0: _Belief, pool: ProcessPoolExecutor | None,
                  progress: Callable[[int, float, float], None] | None) -> list[float]:
    # The scores of the second phase depend on where the first ends: one process.
    return rooms_search(planner, p0, progress)

