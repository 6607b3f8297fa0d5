"""Expected noisy drives to a place: one-stage transition matrices and value iteration on them.

One drive at heading u with a heading error of spread s moves a robot on cell i to the target
of each profile interval with the chance the error puts the heading in it, or leaves it where
it is: the paper model's one-stage transition, a sparse matrix ``T_u``. If every robot could
choose its own heading, the fewest expected stages from cell i to a goal set of cells would
solve ``V(i) = 1 + min_u sum_j T_u[i, j] V(j)`` (value iteration). The rooms search
(:mod:`blindloc.planning.rooms`) scores beliefs by the expected V of their mass.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import csr_matrix, diags, vstack
from scipy.special import ndtr

from blindloc.geometry.visibility import Profiles

#: Expected stages are capped here (a plan has at most 200 stages by default): a goal out of
#: reach is "far", not infinite, and values near the cap need not creep to convergence.
CAP = 200.0
#: Transitions below this chance are dropped from the sparse matrices; intervals farther
#: than REACH spreads from the heading get less (Phi(-7) ~ 1e-12) and are not evaluated.
NEGLIGIBLE = 1e-9
REACH = 7.0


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
                    iterations: int = 3000, keep: NDArray[np.bool_] | None = None,
                    progress: Callable[[int, float], None] | None = None
                    ) -> NDArray[np.float64]:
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
    keep : ndarray of bool, shape (m,), optional
        Solve only over these cells (the goals among them): a drive that leaves them costs
        :data:`CAP`, as do the cells outside. On a building floor a room's corners need
        only the room.
    progress : callable, optional
        Called as ``progress(sweep, change)`` after every sweep.

    Returns
    -------
    ndarray of shape (m, t)
        Expected stages, 0 on the goal, at most :data:`CAP`.
    """
    # Solved for the self-loop: a heading that mostly fails to move the robot would otherwise
    # take thousands of sweeps to converge (V = 1 + s V + ... is V = (1 + ...) / (1 - s)).
    # All headings are stacked into one (H m, m) matrix with each row scaled by its
    # 1 / (1 - s): one product per sweep. A row that cannot leave costs inf.
    full_m = matrices[0].shape[0]
    leave: NDArray[np.float64] | float = 0.0
    if keep is not None:
        idx = np.flatnonzero(keep)
        rows = [t[idx] for t in matrices]
        matrices = [r[:, idx] for r in rows]
        # What a drive carries out of the kept cells lands where the cost is CAP.
        leave = np.concatenate([np.asarray(r.sum(axis=1)).ravel()
                                - np.asarray(t.sum(axis=1)).ravel()
                                for r, t in zip(rows, matrices, strict=True)])
        goal_full, goal = goal, goal[idx]
    m = matrices[0].shape[0]
    stay = np.concatenate([t.diagonal() for t in matrices])
    moves = stay < 1.0
    factor = np.divide(1.0, 1.0 - stay, out=np.zeros_like(stay), where=moves)
    scaled = (diags(factor) @ vstack([_off_diagonal(t) for t in matrices])).tocsr()
    base = np.where(moves, factor * (1.0 + CAP * np.clip(leave, 0.0, 1.0)), np.inf)[:, None]
    block = None if allow is None else np.where(allow, 0.0, np.inf)[:, None, :]
    v = np.where(goal, 0.0, CAP)
    for sweep in range(1, iterations + 1):
        q = (base + scaled @ v).reshape(len(matrices), m, -1)
        if block is not None:
            q += block
        new = np.minimum(q.min(axis=0), CAP)
        new[goal] = 0.0
        change = float(np.abs(new - v).max())
        v = new
        if progress is not None:
            progress(sweep, change)
        if change < tol:
            break
    if keep is not None:
        out = np.where(goal_full, 0.0, CAP)
        out[idx] = v
        v = out
    assert v.shape[0] == full_m
    return np.asarray(v, dtype=np.float64)
