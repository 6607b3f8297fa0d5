"""Funnels: how many noisy drives a robot needs to reach a place, and the rooms of a map.

One drive at heading u with a heading error of spread s moves a robot on cell i to the target
of each profile interval with the chance the error puts the heading in it, or leaves it where
it is: the paper model's one-stage transition, a sparse matrix ``T_u``. If every robot could
choose its own heading, the fewest expected stages from cell i to a goal set of cells would
solve ``V(i) = 1 + min_u sum_j T_u[i, j] V(j)`` (value iteration). The planner's rooms search
scores a belief by the expected V of its mass: unlike a straight-line distance, V knows that a
doorway seen at a grazing angle is hard to pass and that a corner seen head-on is easy.

Rooms are the places a robot's drives tend to keep it in: clusters of the chain that a random
heading drives (spectral clustering of its symmetrized flux between cells).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import ClusterError, kmeans2
from scipy.sparse import csr_matrix, diags, vstack
from scipy.sparse.linalg import ArpackNoConvergence, eigsh
from scipy.special import ndtr

from blindloc.cells import Cells
from blindloc.visibility import Profiles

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


def corner_cells(cells: Cells, turn: float = 0.2) -> NDArray[np.bool_]:
    """Cells at a convex vertex of C (a corner the robot can be driven into).

    Parameters
    ----------
    cells : Cells
        The cells.
    turn : float
        The least left turn of the boundary (radians) that counts as a corner.

    Returns
    -------
    ndarray of bool, shape (m,)
        True for the two cells that meet at each such vertex.
    """
    m = len(cells)
    d = cells.end - cells.start
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    nxt = np.arange(1, m + 1)
    for r in np.unique(cells.ring):
        idx = np.flatnonzero(cells.ring == r)
        nxt[idx[-1]] = idx[0]
    cross = d[:, 0] * d[nxt, 1] - d[:, 1] * d[nxt, 0]
    dot = np.einsum("ij,ij->i", d, d[nxt])
    left = np.arctan2(cross, dot) > turn
    out = left.copy()
    out[nxt[left]] = True
    return np.asarray(out, dtype=bool)
