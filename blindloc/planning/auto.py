"""The planner's entry points: ``plan`` runs one search, or ``auto``'s portfolio of them.

``auto`` runs the paper's greedy planner (:mod:`blindloc.planning.greedy`) and, while the best
plan so far does not localize, the beam search (:mod:`blindloc.planning.beam`), the rooms
search (:mod:`blindloc.planning.rooms`) and greedy with wider options; the plan with the
highest peak wins.
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import nearest_cell, uniform_prior
from blindloc.belief.joint import JointBelief
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.maps import Map
from blindloc.geometry.paths import Geometry
from blindloc.geometry.visibility import Profiles
from blindloc.planning.beam import BEAM_DIRECTIONS, _beam_search
from blindloc.planning.goal import to_goal
from blindloc.planning.greedy import _greedy
from blindloc.planning.reach import plan_goal
from blindloc.planning.rooms import _rooms_search, room_count
from blindloc.planning.settings import Plan, Settings, Verified
from blindloc.planning.state import Store, _init_worker, _outcome, _Planner

#: A goal farther than this (metres) from every cell is refused: the plan ends on a wall.
GOAL_REACH = 0.5

#: A plan from anywhere tries this many first drives (by :meth:`_Planner.first_headings`).
FIRST_TRIES = 4

#: Under a time limit the searches stop this many verifications' time before it: the best
#: plan's own, and the robustness report's eight simulations after it, with room to spare.
RESERVE_VERIFICATIONS = 10
#: Before the first verification is timed, they stop this share of the limit before it.
RESERVE_SHARE = 0.1

#: The extra alphas the last resort of ``--search auto`` tries for every candidate pair.
WIDER_ALPHAS = (0.02, 0.05, 0.2, 0.3, 0.5)


def auto_searches(planner: _Planner) -> list[tuple[_Planner, Callable[..., list[float]]]]:
    """Return the searches ``--search auto`` runs in turn, each with the planner it runs on.

    Greedy, the beam search, the rooms search, and greedy with ``WIDER_ALPHAS`` and
    ``BEAM_DIRECTIONS`` (unless the settings set alphas or directions). On a map of several
    rooms the rooms search comes first: the others stall at doorways (docs/results.md). On a
    large map (:data:`~blindloc.planning.state.LARGE` cells) it runs alone.
    """
    s = planner.s
    tries: list[tuple[_Planner, Callable[..., list[float]]]] = [
        (planner, _greedy), (planner, _beam_search), (planner, _rooms_search)]
    if not s.alphas and not s.directions:
        wider = copy.copy(planner)
        wider.s = replace(s, alphas=WIDER_ALPHAS, directions=BEAM_DIRECTIONS)
        tries.append((wider, _greedy))
    if planner.large:
        return [(planner, _rooms_search)]
    if room_count(planner) > 1:
        tries.insert(0, tries.pop(2))
    return tries


def plan(cells: Cells, profiles: Profiles, geometry: Geometry | Callable[[], Geometry],
         settings: Settings, prior: NDArray[np.float64] | None = None, jobs: int = 0,
         progress: Callable[[int, float, float], None] | None = None,
         store: Store | None = None, phase: Callable[[str], None] | None = None,
         verify: Callable[..., Verified] | None = None,
         endgame: tuple[CSpace, CSpace] | None = None,
         deadline: float | None = None) -> Plan:
    """Plan the headings that gather the belief into one cell (Algorithm 4, or a beam search).

    Parameters
    ----------
    cells, profiles
        The map's cells and visibility profiles.
    geometry : Geometry or callable
        The path geometry of C, or a function that builds it (called only if a search
        needs it: a large map's rooms search does not).
    settings : Settings
        Planner parameters.
    prior : ndarray of shape (m,), optional
        Initial belief; uniform over the boundary (eq. 2) by default.
    jobs : int
        Worker processes for evaluating candidates (threads in the rooms search); the plan
        does not depend on it. 0: the machine's cores on a large map
        (:data:`~blindloc.planning.state.LARGE` cells), else one process. Threads only on a
        large map.
    progress : callable, optional
        Called as ``progress(stages, entropy, peak)`` after each appended subplan (greedy) or
        each stage (beam; the values of the beam's best belief).
    store : Store, optional
        Keeps what the rooms search derives from the map alone, for the next plan.
    phase : callable, optional
        Called with one line saying what the planner is doing (the search and its phase,
        value iteration sweeps), as that changes.
    verify : callable, optional
        ``verify(headings, point)`` simulates a plan that ends at ``point``. Each plan that
        the model says localizes is checked with it, and counts as localized only if the
        simulation confirms it (:func:`holds`); when the first such plan falls short the
        same search runs once more, aiming past ``1 - delta`` by the shortfall, then
        ``auto``'s next searches. The plan returned is always verified. For a goal plan
        it is called ``verify(headings, point, distances)``.
    endgame : tuple of CSpace, optional
        The model's C and the physics' C. With them a goal is reached anywhere
        (:func:`blindloc.planning.reach.plan_goal`: corner pushes and drives the clock
        stops); without, the plan ends on the goal's nearest cell, which must lie within
        :data:`GOAL_REACH` of it.
    deadline : float, optional
        When to be done (a ``time.monotonic()`` value). The searches stop early enough for
        the best plan's verification and robustness report (:data:`RESERVE_VERIFICATIONS`)
        and return the best plan found by then, marked ``out_of_time`` if it does not
        localize. Such a plan depends on the machine's speed, not only on the settings.

    Returns
    -------
    Plan
        The headings with predicted entropy and peak after each stage.
    """
    s = settings
    p0 = uniform_prior(cells) if prior is None else np.asarray(prior, dtype=np.float64)
    if p0.shape != (len(cells),) or not np.all(p0 >= 0) or abs(p0.sum() - 1) > 1e-9:
        raise InputError(f"the prior must be {len(cells)} probabilities summing to 1")
    # The searches plan what follows the first drive from anywhere.
    planner = _Planner(cells, profiles, geometry,
                       replace(s, max_steps=s.max_steps - (s.start == "anywhere")),
                       store=store, phase=phase)
    if deadline is not None:
        planner.deadline = deadline - RESERVE_SHARE * max(deadline - time.monotonic(), 0.0)
    if jobs < 0:
        raise InputError(f"jobs must be >= 0 (0: the machine's cores), got {jobs}")
    if jobs == 0:
        # Below LARGE, shipping joint beliefs to workers costs more than the workers save.
        jobs = max(os.cpu_count() or 1, 1) if planner.large else 1
    pool: ProcessPoolExecutor | None = None

    def run(who: _Planner, search: Callable[..., list[float]]) -> list[float]:
        nonlocal pool
        if search is not _rooms_search:
            if s.search in ("beam", "auto"):
                planner.prepare_beam()
            if jobs > 1 and pool is None:
                # After the distances, so that the workers' copies have them.
                pool = ProcessPoolExecutor(jobs, initializer=_init_worker,
                                           initargs=(planner.for_workers(),))
            planner.say({_greedy: "greedy search (Algorithm 4)",
                         _beam_search: "beam search"}.get(search, "search"))
        headings = search(who, who.start(p0), pool, progress)
        if planner.target is None:
            return headings
        # Localized wherever the search likes: now carry the robot on to the goal.
        return to_goal(who, headings, who.replay(p0, headings), progress)[0]

    if s.goal is not None and endgame is not None:
        def localize(aimed: Settings) -> Plan:
            return plan(cells, profiles, geometry, aimed, prior=p0, jobs=jobs, progress=progress,
                        store=store, phase=phase, deadline=deadline)

        def belief(headings: list[float]) -> tuple[NDArray[np.float64], JointBelief | None]:
            b = planner.start(p0) if not planner.k0 else None
            for k, u in enumerate(headings, start=1):
                b = planner.replay_one(b, u, k)
            return (p0, None) if b is None else (b.p, b.joint)

        return plan_goal(cells, s, endgame, localize, belief, verify, phase)
    if s.goal is not None:
        _, gap = nearest_cell(cells, s.goal)
        if gap > GOAL_REACH:
            x, y = s.goal
            raise InputError(f"the goal {x:g},{y:g} is {gap:.2f} m from the nearest wall the "
                             f"robot's centre can touch; a plan ends against a wall, so the "
                             f"goal must lie within {GOAL_REACH:g} m of one")
    if jobs > 1 and planner.large:
        # Only where a step is long: on a small map the threads wait on the GIL.
        planner.threads = ThreadPoolExecutor(jobs)

    def judge(headings: list[float]) -> Plan:
        out = _outcome(planner, p0, headings, s)
        if verify is None or not out.localized:
            return out
        t0 = time.monotonic()
        checked = verify(headings, out.point)
        if deadline is not None and planner.deadline is not None:
            spent = time.monotonic() - t0
            planner.deadline = min(planner.deadline, deadline - RESERVE_VERIFICATIONS * spent)
        return replace(out, verified=checked, localized=holds(checked, s.delta))

    searches = auto_searches(planner) if s.search == "auto" else \
        [(planner, {"beam": _beam_search, "rooms": _rooms_search, "greedy": _greedy}[s.search])]
    # From anywhere the first drive is a free choice, and it matters (the office with a
    # rough heading: 0.95 from the least-entropy one, 0.986 from the fourth): the first
    # search runs from each of FIRST_TRIES of them before the others run from the best.
    firsts: list[float | None] = [*planner.first_headings()[:FIRST_TRIES]] if planner.k0 \
        else [None]
    queue: list[tuple[_Planner, Callable[..., list[float]], float | None]] = \
        [(searches[0][0], searches[0][1], f) for f in firsts]
    queue += [(who, search, None) for who, search in searches[1:]]
    best: Plan | None = None
    margin, retried = 0.0, False
    try:
        # Cheapest first (auto); each next search only if the best plan so far falls short.
        while queue and (best is None or not planner.late()):
            who, search, first = queue.pop(0)
            prefix: list[float] = []
            if planner.k0:
                # None: from the first drive of the best plan so far.
                pick = first if first is not None else \
                    firsts[0] if best is None else best.steps[0].heading
                assert pick is not None
                planner.use_first(pick)
                prefix = [planner.first_heading()]
            aim = who
            if margin > 0:
                # Aim past 1 - delta by what the physics fell short of the model before.
                aim = copy.copy(who)
                aim.s = replace(who.s, delta=max(s.delta - margin, s.delta / 10))
                margin = 0.0
            made = judge(prefix + run(aim, search))
            if best is None or _rank(made) > _rank(best):
                best = made
            if best.localized:
                break
            if made.verified is not None and not retried:
                # Once: the same search again, aiming past 1 - delta by enough that the
                # next plan's interval clears it; then auto's next searches, as they are.
                retried = True
                margin = made.probability - made.verified.ci95[0]
                queue.insert(0, (who, search, prefix[0] if prefix else None))
    finally:
        if pool is not None:
            pool.shutdown()
        if planner.threads is not None:
            planner.threads.shutdown()
            planner.threads = None
    assert best is not None
    if not best.localized and planner.late():
        best = replace(best, out_of_time=True)
    if verify is not None and best.verified is None:
        # Not localized: the user still learns what the physics makes of it.
        best = replace(best, verified=verify([st.heading for st in best.steps], best.point))
    return best


def holds(checked: Verified, delta: float) -> bool:
    """Whether a simulation confirms a plan: its success's whole 95% interval reaches 1 - delta.

    The whole interval, so that another seed's simulation reaches it too. How far the
    prediction is from it is the model's accuracy, reported beside it, not a reason to
    refuse a plan that holds.
    """
    return checked.ci95[0] >= 1 - delta


def _rank(p: Plan) -> tuple[bool, float, int]:
    """Order plans: localized first, then the surer (the lower of model and physics), shorter."""
    sure = p.probability if p.verified is None else min(p.probability, p.verified.success)
    return p.localized, sure, -len(p.steps)


def plan_map(world: Map, epsilon: float = 0.05, settings: Settings | None = None,
             jobs: int = 1, progress: Callable[[int, float, float], None] | None = None
             ) -> Plan:
    """Plan the localization of a robot in a map, from the map alone (for notebooks).

    Parameters
    ----------
    world : Map
        The map (see :func:`blindloc.geometry.maps.parse_map`).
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
    >>> from blindloc.geometry.maps import parse_map
    >>> room = parse_map("outer: [[0, 0], [4, 0], [4, 4], [0, 4]]", "square.yaml")
    >>> result = plan_map(room, epsilon=0.05)
    >>> len(result.steps), result.localized
    (6, True)
    """
    from blindloc.geometry.cells import discretize
    from blindloc.geometry.cspace import configuration_space
    from blindloc.geometry.paths import path_graph
    from blindloc.geometry.visibility import visibility_profiles

    cspace = configuration_space(world, epsilon)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    geometry = Geometry(cspace, path_graph(cspace))
    return plan(cells, profiles, geometry, settings or Settings(), jobs=jobs, progress=progress)
