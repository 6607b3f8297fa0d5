"""The paper's greedy planner: Algorithm 3 (CandidateSubplan) chained by Algorithm 4.

The plan is a list of absolute headings. Each candidate subplan chases the midpoint of one
likely cell with that of another along shortest paths in C (Algorithm 3), every heading
pushed away from the wall just enough that at most ``alpha`` of the mass fails to move
(Algorithm 2, in closed form); the candidate that lowers the entropy most is appended
(Algorithm 4), until the peak cell holds ``1 - delta`` or nothing helps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import nearest_cell, peak
from blindloc.planning.adjust import wrap
from blindloc.planning.state import _Belief, _Planner, _worker

#: A subplan must lower the entropy by more than this (nats) to count as progress.
MIN_GAIN = 1e-9


def candidate_subplan(planner: _Planner, i: int, j: int, p: _Belief, k: int, budget: int,
                      alpha: float) -> tuple[list[float], _Belief, float]:
    """Algorithm 3 from stage k: merge cells i and j; truncated at the lowest entropy.

    Each stage heads along the shortest path in C from i's representative (at first its
    midpoint) to j's, adjusted (Algorithm 2) for the cell under i's; both representatives
    then move with that drive.

    Parameters
    ----------
    planner : _Planner
        The planning run.
    i, j : int
        The cells to merge.
    p : _Belief
        The belief before the subplan.
    k : int
        Stages already planned.
    budget : int
        Most stages the subplan may take (besides ``Settings.subplan_steps``).
    alpha : float
        Allowed failure probability of each drive.

    Returns
    -------
    headings : list of float
        The subplan, cut after its stage of lowest entropy (empty if none lowers it).
    belief : _Belief
        The belief after the subplan.
    entropy : float
        Its entropy.
    """
    q1, q2 = planner.cells.mid[i].copy(), planner.cells.mid[j].copy()
    best_h, best_p, best_len = planner.entropy(p.p), p, 0
    plan: list[float] = []
    eps = planner.cells.epsilon
    settling = 0
    for _ in range(min(planner.s.subplan_steps, budget)):
        merged = settling > 0 or np.hypot(*(q1 - q2)) <= eps / 2
        if merged:
            # Both representatives sit together: keep pushing the same way, so that mass
            # still on its way piles into the same place (a plain heading, no chase).
            if not plan or settling >= planner.s.settle:
                break
            settling += 1
            u = plan[-1]
        else:
            leg = planner.geometry.first_leg(q1, q2)
            if leg is None:
                break
            cell, _ = nearest_cell(planner.cells, (float(q1[0]), float(q1[1])))
            u = planner.adjust(leg, cell, p, k + 1, alpha)
        plan.append(u)
        k += 1
        p = planner.advance(p, u, k)
        h = planner.entropy(p.p)
        if h < best_h:
            best_h, best_p, best_len = h, p, len(plan)
        if merged:
            continue
        q1n = planner.geometry.shoot(q1, u)
        q2n = planner.geometry.shoot(q2, u)
        if np.array_equal(q1n, q1) and np.array_equal(q2n, q2):
            break   # neither representative can move: the chase is stuck
        q1, q2 = q1n, q2n
    return plan[:best_len], best_p, best_h


def _run_candidate(args: tuple[int, int, _Belief, int, int, float]
                   ) -> tuple[list[float], _Belief, float]:
    return candidate_subplan(_worker(), *args)


def top_pairs(p: NDArray[np.float64], count: int) -> list[tuple[int, int]]:
    """Return the ``count`` ordered pairs i != j of highest P_i P_j (ties by cell index)."""
    top = np.lexsort((np.arange(len(p)), -p))[: count + 1]
    pairs = [(float(-p[i] * p[j]), int(i), int(j)) for i in top for j in top if i != j]
    pairs.sort()
    return [(i, j) for _, i, j in pairs[:count]]


def _greedy(planner: _Planner, p: _Belief, pool: ProcessPoolExecutor | None,
            progress: Callable[[int, float, float], None] | None) -> list[float]:
    """Algorithm 4: chain the candidate subplans that lower the entropy most."""
    s = planner.s
    headings: list[float] = []
    h = planner.entropy(p.p)
    alphas = tuple(dict.fromkeys((s.alpha, *s.alphas)))
    while len(headings) < s.max_steps and peak(p.p)[1] < 1 - s.delta and not planner.late():
        k = len(headings)
        budget = s.max_steps - k
        best = None
        tried: set[tuple[int, int]] = set()
        for count in dict.fromkeys((s.candidates, s.candidates * s.widen)):
            pairs = [ij for ij in top_pairs(p.p, count) if ij not in tried]
            tried.update(pairs)
            args = [(i, j, p, k, budget, a) for i, j in pairs for a in alphas]
            if pool is not None:
                results = list(pool.map(_run_candidate, args, chunksize=4))
            else:
                results = [candidate_subplan(planner, *a) for a in args]
            for d in range(s.directions if count == s.candidates else 0):
                u = wrap(2 * math.pi * d / s.directions)
                q = planner.advance(p, u, k + 1)
                results.append(([u], q, planner.entropy(q.p)))
            for sub, q, hq in results:
                score = (hq - h) / len(sub) if s.rate and sub else hq
                if sub and hq < h - MIN_GAIN and (best is None or score < best[3]):
                    best = (sub, q, hq, score)
            if best is not None:
                break
        if best is None:
            break
        headings += best[0]
        p, h = best[1], best[2]
        if progress is not None:
            progress(len(headings), h, peak(p.p)[1])
    return headings

