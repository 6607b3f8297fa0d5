"""Active localization (paper, Section IV): AdjustAction, CandidateSubplan, ActiveLocalization.

The plan is a list of absolute headings. Each candidate subplan chases the midpoint of one
likely cell with that of another along shortest paths in C (Algorithm 3), every heading
pushed away from the wall just enough that at most ``alpha`` of the mass fails to move
(Algorithm 2, in closed form); the candidate that lowers the entropy most is appended
(Algorithm 4), until the peak cell holds ``1 - delta`` or nothing helps.

Beyond the paper, two beam searches over absolute headings: one scored by how far the mass is
from one meeting place (``beam``), and one that first gathers the mass into one room and then
into one corner, scored by expected numbers of noisy drives (``rooms``, :mod:`blindloc.funnels`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq
from scipy.special import ndtr, ndtri

from blindloc._kernels import wall_failure
from blindloc.belief import EntropyKind, entropy, nearest_cell, peak, step, uniform_prior
from blindloc.cells import Cells
from blindloc.errors import InputError
from blindloc.funnels import corner_cells, expected_stages, rooms, transitions
from blindloc.joint import BINS_PER_SIGMA, JointBelief, joint_prior, joint_step
from blindloc.maps import Map
from blindloc.paths import Geometry
from blindloc.visibility import Profiles

#: A subplan must lower the entropy by more than this (nats) to count as progress.
MIN_GAIN = 1e-9

#: Headings the beam search tries per stage when ``Settings.directions`` is 0.
BEAM_DIRECTIONS = 32

#: Metres of gathering cost one nat of entropy is worth in the beam search's score: enough
#: to prefer, of two beliefs gathered equally far, the one piled into fewer cells.
ENTROPY_WEIGHT = 0.05

#: The extra alphas the last resort of ``--search auto`` tries for every candidate pair.
WIDER_ALPHAS = (0.02, 0.05, 0.2, 0.3, 0.5)

#: The beam search stops after this many stages without lowering its best score.
BEAM_PATIENCE = 20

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
#: A corner counted with "stay" is reached only through headings that keep at least this
#: much of its own mass in place (then it can hold what it gathered).
STAY = 0.99

Search = Literal["greedy", "beam", "rooms", "auto"]
Model = Literal["paper", "joint"]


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
    search : {"greedy", "beam", "rooms", "auto"}
        ``greedy``: Algorithm 4. ``beam`` (beyond the paper): a beam search over absolute
        headings that keeps the ``beam_width`` beliefs of lowest gathering cost each stage
        (see :func:`gathering_cost`); it uses ``directions`` headings (32 when 0) and ignores
        the pair-subplan options. ``rooms`` (beyond the paper): a beam search that first
        gathers the mass into one room, then into one corner of it, scoring beliefs by the
        expected stages their mass needs to get there (:func:`rooms_search`). ``auto``:
        greedy; while the best plan so far does not localize, then the beam search, the
        rooms search, and greedy with the extra alphas and directions of ``WIDER_ALPHAS``
        (unless alphas or directions are set): cheapest first, on most maps. The plan with
        the highest peak wins (ties: fewer stages).
    beam_width : int
        Beliefs kept per stage by the beam search.
    model : {"paper", "joint"}
        The belief the planner predicts with: ``paper``, the seed's update (a fresh error of
        variance k sigma^2 each stage); ``joint``, a belief over (cell, accumulated heading
        error) that follows the real physics (:mod:`blindloc.joint`).
    bins_per_sigma : float
        Heading-error bins per sigma in the joint model.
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
    search: Search = "auto"
    beam_width: int = 10
    model: Model = "joint"
    bins_per_sigma: float = BINS_PER_SIGMA

    def __post_init__(self) -> None:
        for a in (self.alpha, *self.alphas):
            if not (0 < a <= 0.5):
                raise InputError(f"alpha must lie in (0, 1/2], got {a}")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise InputError(f"sigma must be a finite number > 0 to plan, got {self.sigma}")
        if not (0 < self.delta < 1):
            raise InputError(f"delta must lie in (0, 1), got {self.delta}")
        if self.model not in ("paper", "joint"):
            raise InputError(f"model must be paper or joint, got {self.model!r}")
        if not (math.isfinite(self.bins_per_sigma) and self.bins_per_sigma >= 0.5):
            raise InputError(f"bins per sigma must be >= 0.5, got {self.bins_per_sigma}")
        if self.search not in ("greedy", "beam", "rooms", "auto"):
            raise InputError(f"search must be greedy, beam, rooms or auto, got {self.search!r}")
        for name in ("candidates", "max_steps", "subplan_steps", "widen", "beam_width"):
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


@dataclass(frozen=True)
class _Belief:
    """A belief in either model: the position marginal, and the joint belief if it is one."""

    p: NDArray[np.float64]
    joint: JointBelief | None


def adjust_action_joint(u: float, normal: float, errors: NDArray[np.float64],
                        weights: NDArray[np.float64], sigma: float, alpha: float) -> float:
    """AdjustAction when the robot's accumulated error has a known distribution.

    The drive fails when ``u + e + r`` points into the wall, with e drawn from ``weights``
    over ``errors`` (the robot's error so far) and r ~ N(0, sigma^2) (this stage's turn).
    The failure chance F(d), d = u - normal, is smallest near ``d = -mean(e)``; the heading
    nearest u with F <= alpha is found by bisection on each side of that minimum.

    Parameters
    ----------
    u, normal : float
        Desired heading and the cell's inward normal angle, radians.
    errors, weights : ndarray of shape (nb,)
        Error bin centres (radians) and the mass of each (any scale).
    sigma, alpha : float
        Per-stage error std. dev.; allowed failure probability.

    Returns
    -------
    float
        The adjusted heading in (-pi, pi].
    """
    keep = weights > 0
    e, g = errors[keep], weights[keep] / weights[keep].sum()

    def fail(d: float) -> float:
        return float(wall_failure(d, e, g, sigma))

    d = wrap(u - normal)
    if fail(d) <= alpha:
        return wrap(u)
    best = -float(g @ e)
    if fail(best) > alpha:
        return wrap(normal + best)   # no heading is that safe: take the safest
    # F - alpha changes sign once between the minimum and d (F(d) > alpha >= F(best)).
    edge = brentq(lambda x: fail(x) - alpha, min(best, d), max(best, d))
    return wrap(normal + edge)


class _Planner:
    """The state one planning run shares across candidates (and worker processes)."""

    def __init__(self, cells: Cells, profiles: Profiles, geometry: Geometry,
                 settings: Settings) -> None:
        self.cells = cells
        self.profiles = profiles
        self.geometry = geometry
        self.s = settings
        self.normals = cells.normal_angle
        count = settings.directions or BEAM_DIRECTIONS
        self.headings = [wrap(2 * math.pi * d / count) for d in range(count)]
        #: The beam searches' scores: name -> (matrix D, with entropy); a belief p scores
        #: ``min(p @ D)``, or its :func:`gathering_cost` when "with entropy".
        self.scores: dict[str, tuple[NDArray[np.float64], bool]] = {}

    def prepare_beam(self) -> None:
        """Compute what the beam search needs: shortest paths between all cell midpoints."""
        if "gather" in self.scores:
            return
        d = self.geometry.distances(self.cells.mid)
        finite = d[np.isfinite(d)]
        # No path (a numerical miss between two points of one connected C): far, not inf.
        self.scores["gather"] = (np.where(np.isfinite(d), d, 2 * float(finite.max(initial=1.0))),
                                 True)

    def score(self, p: NDArray[np.float64], key: str) -> float:
        """Return a belief's score under the beam score ``key`` (lower is better)."""
        d, with_entropy = self.scores[key]
        return gathering_cost(p, d, self.entropy(p)) if with_entropy else float(np.min(p @ d))

    def entropy(self, p: NDArray[np.float64]) -> float:
        return entropy(p, self.cells, self.s.entropy)

    def adjust(self, u: float, cell: int, b: _Belief, stage: int, alpha: float) -> float:
        """AdjustAction for a drive from ``cell``, in the belief's own model.

        The joint belief knows the error of the robots on the cell (a robot whose heading was
        off stays off); the marginal formula assumes N(0, stage sigma^2) for it.
        """
        normal = float(self.normals[cell])
        if b.joint is not None:
            weights = b.joint.mass[cell]
            if weights.sum() > 1e-12:
                return adjust_action_joint(u, normal, b.joint.errors(), weights, self.s.sigma,
                                           alpha)
        return adjust_action(u, normal, stage, self.s.sigma, alpha)

    def start(self, p0: NDArray[np.float64]) -> _Belief:
        """Return the belief before the first stage, in the settings' model."""
        if self.s.model == "joint":
            return _Belief(p0, joint_prior(p0, self.s.sigma, self.s.max_steps,
                                           self.s.bins_per_sigma))
        return _Belief(p0, None)

    def advance(self, b: _Belief, u: float, k: int) -> _Belief:
        """Return the belief after stage k at heading u."""
        if b.joint is not None:
            j = joint_step(b.joint, self.profiles, u, k, self.s.sigma)
            return _Belief(j.marginal(), j)
        return _Belief(step(b.p, self.profiles, u, k, self.s.sigma), None)

    def candidate(self, i: int, j: int, p: _Belief, k: int, budget: int,
                  alpha: float) -> tuple[list[float], _Belief, float]:
        """Algorithm 3 from stage k: merge cells i and j; truncated at the lowest entropy."""
        q1, q2 = self.cells.mid[i].copy(), self.cells.mid[j].copy()
        best_h, best_p, best_len = self.entropy(p.p), p, 0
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
                u = self.adjust(leg, cell, p, k + 1, alpha)
            plan.append(u)
            k += 1
            p = self.advance(p, u, k)
            h = self.entropy(p.p)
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


def _run_candidate(args: tuple[int, int, _Belief, int, int, float]
                   ) -> tuple[list[float], _Belief, float]:
    assert _WORKER is not None
    return _WORKER.candidate(*args)


def top_pairs(p: NDArray[np.float64], count: int) -> list[tuple[int, int]]:
    """Return the ``count`` ordered pairs i != j of highest P_i P_j (ties by cell index)."""
    top = np.lexsort((np.arange(len(p)), -p))[: count + 1]
    pairs = [(float(-p[i] * p[j]), int(i), int(j)) for i in top for j in top if i != j]
    pairs.sort()
    return [(i, j) for _, i, j in pairs[:count]]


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
    out: list[tuple[float, int, _Belief | None]] = []
    for d in range(len(planner.headings)) if which is None else which:
        u = planner.headings[d]
        q = _Belief(step(p.p, planner.profiles, u, k, planner.s.sigma), None) if screen \
            else planner.advance(p, u, k)
        out.append((planner.score(q.p, key), d, None if screen else q))
    return out


def _run_expand(args: tuple[_Belief, int, tuple[int, ...] | None, str]
                ) -> list[tuple[float, int, _Belief | None]]:
    assert _WORKER is not None
    return _expand(_WORKER, *args)


#: In the joint model the beam steps, per stage, the SCREEN * beam_width headings that the
#: paper model scores best, not every heading of every beam.
SCREEN = 3


#: Two beliefs closer than this in L1 are one for the beam (keeps the beam diverse).
DISTINCT = 1e-2

#: A beam search also stops when, at the rate its best ``pick`` rose over the last
#: PROGRESS_WINDOW stages, it would still fall short of the goal PROGRESS_HORIZON stages on:
#: a score can keep creeping down while the mass it measures no longer gathers.
PROGRESS_WINDOW = 10
PROGRESS_HORIZON = 40


def _peak(p: NDArray[np.float64]) -> float:
    return float(np.max(p))


def _beam(planner: _Planner, p0: _Belief, pool: ProcessPoolExecutor | None,
          progress: Callable[[int, float, float], None] | None, key: str = "gather",
          start: tuple[float, ...] = (), width: int | None = None, stages: int | None = None,
          pick: Callable[[NDArray[np.float64]], float] = _peak, goal: float | None = None,
          patience: int = BEAM_PATIENCE, gain: float = MIN_GAIN
          ) -> tuple[tuple[float, ...], _Belief]:
    """Beam search over absolute headings, continuing the plan ``start`` (which led to p0).

    Keeps the ``width`` distinct beliefs of lowest score ``key`` each stage; stops once a
    belief reaches ``pick(p) >= goal`` (default: the peak reaches 1 - delta), after
    ``stages`` stages, after ``patience`` stages in which the best score did not improve
    by more than ``gain``, or once the best ``pick`` rises too slowly to reach the goal (see
    ``PROGRESS_HORIZON``). Returns the plan and belief of the highest ``pick`` seen. With a
    pool, the workers know only the scores prepared before they started ("gather").
    """
    s = planner.s
    width = width or s.beam_width
    goal = 1 - s.delta if goal is None else goal
    stages = s.max_steps - len(start) if stages is None else min(stages, s.max_steps - len(start))
    beams: list[tuple[float, tuple[float, ...], _Belief]] = [
        (planner.score(p0.p, key), start, p0)]
    best_pick, best = pick(p0.p), beams[0]
    best_score, since = beams[0][0], 0
    picks = [best_pick]

    def run(args: list[tuple[_Belief, int, tuple[int, ...] | None, str]]
            ) -> list[list[tuple[float, int, _Belief | None]]]:
        if pool is not None:
            return list(pool.map(_run_expand, args))
        return [_expand(planner, *a) for a in args]

    for k in range(len(start) + 1, len(start) + stages + 1):
        if best_pick >= goal:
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
                kept.append((sc, beams[bi][1] + (planner.headings[di],), q))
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
    return list(_beam(planner, p0, pool, progress)[0])


def rooms_search(planner: _Planner, p0: _Belief,
                 progress: Callable[[int, float, float], None] | None = None) -> list[float]:
    """Gather the mass into one room, then into one corner of it (beyond the paper).

    Greedy pair merging and the gathering cost both stall where the mass sits in several
    rooms: carrying it through a doorway first spreads it. This search scores a belief by
    the expected number of noisy drives its mass needs (:mod:`blindloc.funnels`), which
    knows how hard each doorway is to pass from where the mass is.

    1. Rooms are found from the map's transitions (:func:`blindloc.funnels.rooms`). With
       more than one, a beam search minimizes ``min_r E_p[V_r]``, V_r the expected stages to
       room r, until one room holds ``ROOM_FULL`` of the mass.
    2. From there a beam search minimizes ``min_c E_p[V_c]`` over the corners c of that
       room: first with V_c counted only through headings that keep a robot on c (so c can
       hold what it gathers), then through any heading, then by the gathering cost.
    Both phases run with beam widths w, 2w and 3w (w = ``beam_width``) until a plan
    localizes; the highest peak wins (ties: fewer stages).

    Parameters
    ----------
    planner : _Planner
        The planning run (its settings, headings and scores).
    p0 : _Belief
        The belief before the first stage.
    progress : callable, optional
        As for :func:`plan`.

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


def _greedy(planner: _Planner, p: _Belief, pool: ProcessPoolExecutor | None,
            progress: Callable[[int, float, float], None] | None) -> list[float]:
    """Algorithm 4: chain the candidate subplans that lower the entropy most."""
    s = planner.s
    headings: list[float] = []
    h = planner.entropy(p.p)
    alphas = tuple(dict.fromkeys((s.alpha, *s.alphas)))
    while len(headings) < s.max_steps and peak(p.p)[1] < 1 - s.delta:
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
                results = [planner.candidate(*a) for a in args]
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


def auto_searches(planner: _Planner) -> list[tuple[_Planner, Callable[..., list[float]]]]:
    """Return the searches ``--search auto`` runs in turn, each with the planner it runs on.

    Greedy, the beam search, the rooms search, and greedy with ``WIDER_ALPHAS`` and
    ``BEAM_DIRECTIONS`` (unless the settings set alphas or directions).
    """
    s = planner.s
    tries: list[tuple[_Planner, Callable[..., list[float]]]] = [
        (planner, _greedy), (planner, _beam_search), (planner, _rooms_search)]
    if not s.alphas and not s.directions:
        wider = copy.copy(planner)
        wider.s = replace(s, alphas=WIDER_ALPHAS, directions=BEAM_DIRECTIONS)
        tries.append((wider, _greedy))
    return tries


def plan(cells: Cells, profiles: Profiles, geometry: Geometry, settings: Settings,
         prior: NDArray[np.float64] | None = None, jobs: int = 1,
         progress: Callable[[int, float, float], None] | None = None) -> Plan:
    """Plan the headings that gather the belief into one cell (Algorithm 4, or a beam search).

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
        Called as ``progress(stages, entropy, peak)`` after each appended subplan (greedy) or
        each stage (beam; the values of the beam's best belief).

    Returns
    -------
    Plan
        The headings with predicted entropy and peak after each stage.
    """
    s = settings
    p0 = uniform_prior(cells) if prior is None else np.asarray(prior, dtype=np.float64)
    if p0.shape != (len(cells),) or not np.all(p0 >= 0) or abs(p0.sum() - 1) > 1e-9:
        raise InputError(f"the prior must be {len(cells)} probabilities summing to 1")
    planner = _Planner(cells, profiles, geometry, s)
    if s.search in ("beam", "auto"):
        # Before the workers start, so that their copies have the distances.
        planner.prepare_beam()
    pool = ProcessPoolExecutor(jobs, initializer=_init_worker, initargs=(planner,)) \
        if jobs > 1 else None
    try:
        def run(search: Callable[..., list[float]]) -> list[float]:
            return search(planner, planner.start(p0), pool, progress)

        if s.search == "auto":
            # Cheapest first; each next search only if the best plan so far falls short.
            first, *tries = auto_searches(planner)
            headings = run(first[1])
            best = _outcome(planner, p0, headings)
            for who, search in tries:
                if best.probability >= 1 - s.delta:
                    break
                other = search(who, who.start(p0), pool, progress)
                plan_b = _outcome(planner, p0, other)
                if (plan_b.probability, -len(other)) > (best.probability, -len(headings)):
                    headings, best = other, plan_b
        else:
            headings = run({"beam": _beam_search, "rooms": _rooms_search,
                            "greedy": _greedy}[s.search])
    finally:
        if pool is not None:
            pool.shutdown()
    return _outcome(planner, p0, headings)


def _outcome(planner: _Planner, p0: NDArray[np.float64], headings: list[float]) -> Plan:
    """Replay the headings to record the belief after every stage."""
    s, cells = planner.s, planner.cells
    b = planner.start(p0)
    steps: list[Step] = []
    prev = s.initial_heading
    for k, u in enumerate(headings, start=1):
        b = planner.advance(b, u, k)
        c, mass = peak(b.p)
        steps.append(Step(heading=u, turn=wrap(u - prev), entropy=planner.entropy(b.p),
                          peak=mass, cell=c))
        prev = u
    p = b.p
    c, mass = peak(p)
    point = (float(cells.mid[c, 0]), float(cells.mid[c, 1]))
    segment = ((float(cells.start[c, 0]), float(cells.start[c, 1])),
               (float(cells.end[c, 0]), float(cells.end[c, 1])))
    return Plan(settings=s, steps=tuple(steps), belief=p, cell=c, point=point, segment=segment,
                probability=mass, entropy=planner.entropy(p), localized=mass >= 1 - s.delta)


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
