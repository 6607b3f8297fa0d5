"""The beam search over absolute headings, scored by how far the mass is from one meeting place.

Beyond the paper: each stage every kept belief is stepped at evenly spaced absolute headings,
and the ``beam_width`` distinct beliefs of lowest score are kept. Here the score is the
:func:`gathering_cost`; the rooms search runs :func:`_beam` with scores of its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import peak
from blindloc.planning.adjust import wrap
from blindloc.planning.greedy import MIN_GAIN
from blindloc.planning.settings import Settings
from blindloc.planning.state import _Belief, _Planner, _worker

#: Headings the beam search tries per stage when ``Settings.directions`` is 0.
BEAM_DIRECTIONS = 32

#: Metres of gathering cost one nat of entropy is worth in the beam search's score: enough
#: to prefer, of two beliefs gathered equally far, the one piled into fewer cells.
ENTROPY_WEIGHT = 0.05

#: The beam search stops after this many stages without lowering its best score.
BEAM_PATIENCE = 20

#: In the joint model the beam steps, per stage, the SCREEN * beam_width headings that the
#: paper model scores best, not every heading of every beam.
SCREEN = 3

#: From this many cells on, a stage's candidates are scored in one matrix product.
BATCH = 500

#: Two beliefs closer than this in L1 are one for the beam (keeps the beam diverse).
DISTINCT = 1e-2

#: A beam search also stops when, at the rate its best ``pick`` rose over the last
#: PROGRESS_WINDOW stages, it would still fall short of the goal PROGRESS_HORIZON stages on:
#: a score can keep creeping down while the mass it measures no longer gathers.
PROGRESS_WINDOW = 10
PROGRESS_HORIZON = 40


def _headings(s: Settings) -> list[float]:
    """Return the absolute headings the beam search tries each stage."""
    count = s.directions or BEAM_DIRECTIONS
    return [wrap(2 * math.pi * d / count) for d in range(count)]


def _score(planner: _Planner, p: NDArray[np.float64], key: str) -> float:
    """Return a belief's score under the beam score ``key`` (lower is better)."""
    d, with_entropy = planner.scores[key]
    return gathering_cost(p, d, planner.entropy(p)) if with_entropy else float(np.min(p @ d))


def gathering_cost(p: NDArray[np.float64], distances: NDArray[np.float64],
                   entropy_nats: float) -> float:
    """Score a belief for the beam search: how far its mass is from one meeting place.

    ``min_c sum_i p_i d(i, c)`` over cells c, with d the shortest-path length in C between
    cell midpoints (metres), plus ``ENTROPY_WEIGHT`` times the entropy. Unlike the entropy
    alone it sees progress while the mass is still spread: two lumps in far corners score
    worse than two lumps side by side.

    Parameters
    ----------
    p : ndarray of shape (m,)
        The belief.
    distances : ndarray of shape (m, m)
        Shortest-path lengths between cell midpoints (:meth:`Geometry.distances`).
    entropy_nats : float
        The belief's entropy.

    Returns
    -------
    float
        The score, metres; lower is better.
    """
    return float(np.min(p @ distances)) + ENTROPY_WEIGHT * entropy_nats


def _expand(planner: _Planner, p: _Belief, k: int, which: tuple[int, ...] | None = None,
            key: str = "gather") -> list[tuple[float, int, _Belief | None]]:
    """Score the headings ``which`` (all: None) from belief p at stage k, by score ``key``.

    With ``which`` None in the joint model only the paper model's prediction from the
    position marginal is scored (a screen; no belief is returned): the joint step costs
    tens of paper steps, and only the few best screened headings need it.
    """
    screen = which is None and p.joint is not None
    headings = _headings(planner.s)
    tried = list(range(len(headings))) if which is None else list(which)
    beliefs = [_Belief(planner.paper_step(p.p, headings[d], k), None)
               if screen else planner.advance(p, headings[d], k) for d in tried]
    if not beliefs:
        return []
    d_matrix, with_entropy = planner.scores[key]
    if len(d_matrix) >= BATCH:
        # One matrix product for all the candidates: the score matrix is read once, not once
        # per candidate (on the office's 1114 x 1114 distances, 7x faster).
        lows = (np.stack([q.p for q in beliefs]) @ d_matrix).min(axis=1)
    else:
        # A small product is quicker one by one, and single-threaded: BLAS threads that
        # wait on a core the worker processes hold stall it by milliseconds.
        lows = np.array([np.min(q.p @ d_matrix) for q in beliefs])
    return [(float(low) + (ENTROPY_WEIGHT * planner.entropy(q.p) if with_entropy else 0.0),
             d, None if screen else q) for low, d, q in zip(lows, tried, beliefs, strict=True)]


def _run_expand(args: tuple[_Belief, int, tuple[int, ...] | None, str]
                ) -> list[tuple[float, int, _Belief | None]]:
    return _expand(_worker(), *args)


def _beam(planner: _Planner, p0: _Belief, pool: ProcessPoolExecutor | None,
          progress: Callable[[int, float, float], None] | None, key: str = "gather",
          start: tuple[float, ...] = (), width: int | None = None, stages: int | None = None,
          pick: Callable[[NDArray[np.float64]], float] | None = None, goal: float | None = None,
          patience: int = BEAM_PATIENCE, gain: float = MIN_GAIN
          ) -> tuple[tuple[float, ...], _Belief]:
    """Beam search over absolute headings, continuing the plan ``start`` (which led to p0).

    Keeps the ``width`` distinct beliefs of lowest score ``key`` each stage; stops once a
    belief reaches ``pick(p) >= goal`` (default: the plan's success, the peak or the goal
    cell's mass, reaches 1 - delta), after
    ``stages`` stages, after ``patience`` stages in which the best score did not improve
    by more than ``gain``, or once the best ``pick`` rises too slowly to reach the goal (see
    ``PROGRESS_HORIZON``). Returns the plan and belief of the highest ``pick`` seen. With a
    pool, the workers know only the scores prepared before they started ("gather").
    """
    s = planner.s
    pick = pick or planner.success
    headings = _headings(s)
    width = width or s.beam_width
    goal = 1 - s.delta if goal is None else goal
    stages = s.max_steps - len(start) if stages is None else min(stages, s.max_steps - len(start))
    beams: list[tuple[float, tuple[float, ...], _Belief]] = [
        (_score(planner, p0.p, key), start, p0)]
    best_pick, best = pick(p0.p), beams[0]
    best_score, since = beams[0][0], 0
    picks = [best_pick]

    def run(args: list[tuple[_Belief, int, tuple[int, ...] | None, str]]
            ) -> list[list[tuple[float, int, _Belief | None]]]:
        if pool is not None:
            return list(pool.map(_run_expand, args))
        if planner.threads is not None:
            # Threads share the planner (a large map's beliefs are too big to send to
            # processes); the step kernels release the GIL.
            return list(planner.threads.map(lambda a: _expand(planner, *a), args))
        return [_expand(planner, *a) for a in args]

    for k in range(len(start) + 1, len(start) + stages + 1):
        if best_pick >= goal or planner.late():
            break
        expanded = run([(b[2], k, None, key) for b in beams])
        if s.model == "joint":
            screened = sorted((sc, bi, di) for bi, res in enumerate(expanded)
                              for sc, di, _ in res)[: SCREEN * width]
            chosen = [tuple(sorted(di for _, bj, di in screened if bj == bi))
                      for bi in range(len(beams))]
            expanded = run([(b[2], k, c, key) for b, c in zip(beams, chosen, strict=True)])
        ranked = sorted((sc, bi, j) for bi, res in enumerate(expanded)
                        for j, (sc, _, _) in enumerate(res))
        kept: list[tuple[float, tuple[float, ...], _Belief]] = []
        for sc, bi, j in ranked:
            _, di, q = expanded[bi][j]
            assert q is not None
            if all(np.abs(q.p - other[2].p).sum() > DISTINCT for other in kept):
                kept.append((sc, beams[bi][1] + (headings[di],), q))
                if len(kept) == width:
                    break
        beams = kept
        values = [pick(b[2].p) for b in beams]
        top = int(np.argmax(values))
        if values[top] > best_pick:
            best_pick, best = values[top], beams[top]
        if progress is not None:
            progress(k, planner.entropy(beams[top][2].p), peak(beams[top][2].p)[1])
        picks.append(best_pick)
        if len(picks) > PROGRESS_WINDOW:
            rate = (best_pick - picks[-1 - PROGRESS_WINDOW]) / PROGRESS_WINDOW
            if best_pick + rate * PROGRESS_HORIZON < goal:
                break
        if beams[0][0] < best_score - gain:
            best_score, since = beams[0][0], 0
        else:
            since += 1
            if since >= patience:
                break
    return best[1], best[2]


def _beam_search(planner: _Planner, p0: _Belief, pool: ProcessPoolExecutor | None,
                 progress: Callable[[int, float, float], None] | None) -> list[float]:
    # With a goal the meeting place is the goal's cell, not the best one.
    key = "gather" if planner.target is None else "goal"
    return list(_beam(planner, p0, pool, progress, key=key)[0])

