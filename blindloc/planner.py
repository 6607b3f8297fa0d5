"""Active localization (paper, Section IV): AdjustAction, CandidateSubplan, ActiveLocalization.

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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import ndtr, ndtri

from blindloc.belief import EntropyKind, entropy, nearest_cell, peak, step, uniform_prior
from blindloc.cells import Cells
from blindloc.errors import InputError
from blindloc.maps import Map
from blindloc.paths import Geometry
from blindloc.visibility import Profiles

#: A subplan must lower the entropy by more than this (nats) to count as progress.
MIN_GAIN = 1e-9


@dataclass(frozen=True)
class Settings:
    """Planner parameters (units: metres, radians).

    Attributes
    ----------
    sigma : float
        Per-stage heading error standard deviation.
    alpha : float
        Largest allowed chance, in (0, 1/2], that a commanded drive fails to leave its wall.
    candidates : int
        N: how many cell pairs (highest P_i P_j first) are tried per subplan.
    delta : float
        Stop once the most probable cell holds at least ``1 - delta``.
    max_steps : int
        Most stages in a plan.
    subplan_steps : int
        Most stages one candidate subplan may take (Algorithm 3's loop cap).
    initial_heading : float
        The heading the robot faces at the start.
    entropy : {"true", "paper"}
        The progress measure (see :func:`blindloc.belief.entropy`).
    alphas : tuple of float
        Further values of alpha to try for every candidate pair (beyond the paper: its
        discussion names alpha as the parameter hardest to choose). Empty: alpha alone.
    widen : int
        When no candidate among the top N pairs lowers the entropy, try the top
        ``widen * N`` pairs before giving up (1: the paper's rule).
    directions : int
        Also try, as one-stage candidates, this many evenly spaced absolute headings (0: only
        the paper's pair subplans).
    settle : int
        Beyond the paper: once the representatives have merged, repeat the last heading up
        to this many stages (mass still on its way piles into the same corner); the subplan
        is still cut at its lowest entropy.
    rate : bool
        Choose the candidate that lowers the entropy most per stage, not most in all (shorter
        plans; the paper takes the lowest entropy).
    """

    sigma: float = 0.01
    alpha: float = 0.1
    candidates: int = 10
    delta: float = 0.05
    max_steps: int = 200
    subplan_steps: int = 40
    initial_heading: float = 0.0
    entropy: EntropyKind = "true"
    alphas: tuple[float, ...] = ()
    widen: int = 1
    rate: bool = False
    directions: int = 0
    settle: int = 0

    def __post_init__(self) -> None:
        for a in (self.alpha, *self.alphas):
            if not (0 < a <= 0.5):
                raise InputError(f"alpha must lie in (0, 1/2], got {a}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise InputError(f"sigma must be a finite number > 0 to plan, got {self.sigma}")
        if not (0 < self.delta < 1):
            raise InputError(f"delta must lie in (0, 1), got {self.delta}")
        for name in ("candidates", "max_steps", "subplan_steps", "widen"):
            if getattr(self, name) < 1:
                raise InputError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("directions", "settle"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not math.isfinite(self.initial_heading):
            raise InputError(f"initial heading must be finite, got {self.initial_heading}")


@dataclass(frozen=True)
class Step:
    """One stage of a plan: the commanded heading and the predicted belief after it."""

    heading: float
    turn: float
    entropy: float
    peak: float
    cell: int


@dataclass(frozen=True)
class Plan:
    """A localization plan and its predicted outcome.

    Attributes
    ----------
    settings : Settings
        The parameters it was made with.
    steps : tuple of Step
        One per stage, in order.
    belief : ndarray of shape (m,)
        Predicted belief after the last stage.
    cell : int
        The most probable cell after the last stage.
    point : tuple of float
        That cell's midpoint, metres.
    segment : tuple of tuple of float
        That cell's endpoints, metres.
    probability : float
        Its predicted mass.
    entropy : float
        Predicted entropy after the last stage.
    localized : bool
        Whether ``probability >= 1 - delta``.
    """

    settings: Settings
    steps: tuple[Step, ...]
    belief: NDArray[np.float64] = field(repr=False)
    cell: int
    point: tuple[float, float]
    segment: tuple[tuple[float, float], tuple[float, float]]
    probability: float
    entropy: float
    localized: bool


def wrap(angle: float) -> float:
    """Return the angle wrapped to (-pi, pi]."""
    r = math.remainder(angle, 2 * math.pi)
    return math.pi if r <= -math.pi else r


def adjust_action(u: float, normal: float, stage: int, sigma: float, alpha: float) -> float:
    """Algorithm 2 in closed form: the heading nearest u that fails with probability <= alpha.

    A drive from a wall with inward normal angle ``normal`` fails when the true heading
    points into the wall; with error N(0, s^2), ``s = sigma sqrt(stage)``, the far tail is
    alpha when ``|u - normal| = pi/2 - s Phi^-1(1 - alpha)``: u is clamped to that cone.

    Parameters
    ----------
    u : float
        Desired heading, radians.
    normal : float
        Inward normal angle of the robot's cell, radians.
    stage : int
        Stage index of the drive (its error has variance ``stage * sigma**2``).
    sigma, alpha : float
        Per-stage error std. dev.; allowed failure probability.

    Returns
    -------
    float
        The adjusted heading in (-pi, pi].
    """
    s = sigma * math.sqrt(stage)
    cone = math.pi / 2 - s * float(ndtri(1 - alpha))
    if s > 0.2 and cone > 0:
        # With a wide spread the near tail counts too: solve the exact failure chance.
        def excess(c: float) -> float:
            return float(ndtr((-math.pi / 2 - c) / s) + 1 - ndtr((math.pi / 2 - c) / s)) - alpha

        cone = brentq(excess, 0.0, cone) if excess(0.0) < 0 < excess(cone) else \
            (cone if excess(cone) <= 0 else 0.0)
    d = wrap(u - normal)
    if cone <= 0:
        return wrap(normal)
    return wrap(normal + min(max(d, -cone), cone))


class _Planner:
    """The state one planning run shares across candidates (and worker processes)."""

    def __init__(self, cells: Cells, profiles: Profiles, geometry: Geometry,
                 settings: Settings) -> None:
        self.cells = cells
        self.profiles = profiles
        self.geometry = geometry
        self.s = settings
        self.normals = cells.normal_angle

    def entropy(self, p: NDArray[np.float64]) -> float:
        return entropy(p, self.cells, self.s.entropy)

    def candidate(self, i: int, j: int, p: NDArray[np.float64], k: int, budget: int,
                  alpha: float) -> tuple[list[float], NDArray[np.float64], float]:
        """Algorithm 3 from stage k: merge cells i and j; truncated at the lowest entropy."""
        q1, q2 = self.cells.mid[i].copy(), self.cells.mid[j].copy()
        best_h, best_p, best_len = self.entropy(p), p, 0
        plan: list[float] = []
        eps = self.cells.epsilon
        settling = 0
        for _ in range(min(self.s.subplan_steps, budget)):
            merged = settling > 0 or np.hypot(*(q1 - q2)) <= eps / 2
            if merged:
                # Both representatives sit together: keep pushing the same way, so that mass
                # still on its way piles into the same place (a plain heading, no chase).
                if not plan or settling >= self.s.settle:
                    break
                settling += 1
                u = plan[-1]
            else:
                leg = self.geometry.first_leg(q1, q2)
                if leg is None:
                    break
                cell, _ = nearest_cell(self.cells, (float(q1[0]), float(q1[1])))
                u = adjust_action(leg, float(self.normals[cell]), k + 1, self.s.sigma, alpha)
            plan.append(u)
            k += 1
            p = step(p, self.profiles, u, k, self.s.sigma)
            h = self.entropy(p)
            if h < best_h:
                best_h, best_p, best_len = h, p, len(plan)
            if merged:
                continue
            q1n = self.geometry.shoot(q1, u)
            q2n = self.geometry.shoot(q2, u)
            if np.array_equal(q1n, q1) and np.array_equal(q2n, q2):
                break   # neither representative can move: the chase is stuck
            q1, q2 = q1n, q2n
        return plan[:best_len], best_p, best_h


_WORKER: _Planner | None = None


def _init_worker(planner: _Planner) -> None:
    global _WORKER
    _WORKER = planner


def _run_candidate(args: tuple[int, int, NDArray[np.float64], int, int, float]
                   ) -> tuple[list[float], NDArray[np.float64], float]:
    assert _WORKER is not None
    return _WORKER.candidate(*args)


def top_pairs(p: NDArray[np.float64], count: int) -> list[tuple[int, int]]:
    """Return the ``count`` ordered pairs i != j of highest P_i P_j (ties by cell index)."""
    top = np.lexsort((np.arange(len(p)), -p))[: count + 1]
    pairs = [(float(-p[i] * p[j]), int(i), int(j)) for i in top for j in top if i != j]
    pairs.sort()
    return [(i, j) for _, i, j in pairs[:count]]


def plan(cells: Cells, profiles: Profiles, geometry: Geometry, settings: Settings,
         prior: NDArray[np.float64] | None = None, jobs: int = 1,
         progress: Callable[[int, float, float], None] | None = None) -> Plan:
    """Algorithm 4: greedily chain the candidate subplans that lower the entropy most.

    Parameters
    ----------
    cells, profiles, geometry
        The map's cells, visibility profiles and path geometry.
    settings : Settings
        Planner parameters.
    prior : ndarray of shape (m,), optional
        Initial belief; uniform over the boundary (eq. 2) by default.
    jobs : int
        Worker processes for evaluating candidates; the plan does not depend on it.
    progress : callable, optional
        Called as ``progress(stages, entropy, peak)`` after each appended subplan.

    Returns
    -------
    Plan
        The headings with predicted entropy and peak after each stage.
    """
    s = settings
    planner = _Planner(cells, profiles, geometry, s)
    p = uniform_prior(cells) if prior is None else np.asarray(prior, dtype=np.float64)
    if p.shape != (len(cells),) or not np.all(p >= 0) or abs(p.sum() - 1) > 1e-9:
        raise InputError(f"the prior must be {len(cells)} probabilities summing to 1")
    headings: list[float] = []
    steps: list[Step] = []
    h = planner.entropy(p)
    pool = ProcessPoolExecutor(jobs, initializer=_init_worker, initargs=(planner,)) \
        if jobs > 1 else None
    try:
        alphas = tuple(dict.fromkeys((s.alpha, *s.alphas)))
        while len(headings) < s.max_steps and peak(p)[1] < 1 - s.delta:
            k = len(headings)
            budget = s.max_steps - k
            best = None
            tried: set[tuple[int, int]] = set()
            for count in dict.fromkeys((s.candidates, s.candidates * s.widen)):
                pairs = [ij for ij in top_pairs(p, count) if ij not in tried]
                tried.update(pairs)
                args = [(i, j, p, k, budget, a) for i, j in pairs for a in alphas]
                if pool is not None:
                    results = list(pool.map(_run_candidate, args, chunksize=4))
                else:
                    results = [planner.candidate(*a) for a in args]
                for d in range(s.directions if count == s.candidates else 0):
                    u = wrap(2 * math.pi * d / s.directions)
                    q = step(p, profiles, u, k + 1, s.sigma)
                    results.append(([u], q, planner.entropy(q)))
                for sub, q, hq in results:
                    score = (hq - h) / len(sub) if s.rate and sub else hq
                    if sub and hq < h - MIN_GAIN and (best is None or score < best[3]):
                        best = (sub, q, hq, score)
                if best is not None:
                    break
            if best is None:
                break
            sub = best[0]
            # Re-run the chosen headings to record the belief after every stage.
            for u in sub:
                p = step(p, profiles, u, len(headings) + 1, s.sigma)
                prev = headings[-1] if headings else s.initial_heading
                headings.append(u)
                c, mass = peak(p)
                steps.append(Step(heading=u, turn=wrap(u - prev), entropy=planner.entropy(p),
                                  peak=mass, cell=c))
            h = planner.entropy(p)
            if progress is not None:
                progress(len(headings), h, peak(p)[1])
    finally:
        if pool is not None:
            pool.shutdown()
    c, mass = peak(p)
    point = (float(cells.mid[c, 0]), float(cells.mid[c, 1]))
    segment = ((float(cells.start[c, 0]), float(cells.start[c, 1])),
               (float(cells.end[c, 0]), float(cells.end[c, 1])))
    return Plan(settings=s, steps=tuple(steps), belief=p, cell=c, point=point, segment=segment,
                probability=mass, entropy=h, localized=mass >= 1 - s.delta)


def plan_map(world: Map, epsilon: float = 0.05, settings: Settings | None = None,
             jobs: int = 1, progress: Callable[[int, float, float], None] | None = None
             ) -> Plan:
    """Plan the localization of a robot in a map, from the map alone (for notebooks).

    Parameters
    ----------
    world : Map
        The map (see :func:`blindloc.maps.parse_map`).
    epsilon : float
        Cell half-length, metres.
    settings : Settings, optional
        Planner parameters; the paper's defaults when omitted.
    jobs : int
        Worker processes for the candidates.
    progress : callable, optional
        As for :func:`plan`.

    Returns
    -------
    Plan
        The plan.

    Examples
    --------
    >>> from blindloc.maps import parse_map
    >>> room = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]", "square.yaml")
    >>> result = plan_map(room, epsilon=0.05)
    >>> len(result.steps), result.localized
    (6, True)
    """
    from blindloc.cells import discretize
    from blindloc.cspace import configuration_space
    from blindloc.paths import path_graph
    from blindloc.visibility import visibility_profiles

    cspace = configuration_space(world, epsilon)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    geometry = Geometry(cspace, path_graph(cspace))
    return plan(cells, profiles, geometry, settings or Settings(), jobs=jobs, progress=progress)
