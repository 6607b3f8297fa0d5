"""The state one planning run shares across its searches and worker processes, and its replay.

Every search steps beliefs through a :class:`_Planner`: the map's cells, profiles and path
geometry, the settings, and the beam searches' score matrices. With ``jobs > 1`` each worker
process holds its own copy in :data:`_WORKER`, set once when the pool starts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import entropy, nearest_cell, peak, step, within
from blindloc.belief.interior import anywhere_belief, landing_areas
from blindloc.belief.joint import JointBelief, joint_prior, joint_step
from blindloc.geometry.cells import Cells
from blindloc.geometry.paths import Geometry
from blindloc.geometry.visibility import Profiles
from blindloc.planning.adjust import adjust_action, adjust_action_joint, wrap
from blindloc.planning.settings import Plan, Settings, Step

#: A map with at least this many cells is planned at scale: ``auto`` runs the rooms search
#: alone (greedy pair merging needs the reflex-vertex visibility graph and the beam search
#: all-pairs distances, both growing with the square of the map), and the rooms search
#: narrows its second phase (:func:`blindloc.planning.rooms.rooms_search`).
LARGE = 2000

#: A plan from anywhere tries, for its first drive, the initial heading and this many
#: evenly spaced headings.
FIRST_HEADINGS = 32


class Store(Protocol):
    """Where a planning run keeps what it derives from the map alone (the world's cache)."""

    def get(self, name: str, params: dict[str, Any]) -> dict[str, NDArray[Any]] | None:
        """Return the arrays stored as ``name`` with these parameters, or None."""

    def put(self, name: str, params: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        """Keep ``arrays`` as ``name`` with these parameters."""


#: A spin-rate bias B ~ N(0, bias_sigma^2) as three values: Gauss-Hermite nodes (in std.
#: devs.) and weights, exact for the moments of B up to the fifth.
BIAS_NODES = ((-math.sqrt(3), 1 / 6), (0.0, 2 / 3), (math.sqrt(3), 1 / 6))


@dataclass(frozen=True)
class _Belief:
    """A belief in either model: the position marginal, and the joint belief if it is one.

    With a spin-rate bias (``Settings.bias_sigma``) ``parts`` holds one joint belief per
    value of the bias (:data:`BIAS_NODES`; ``joint`` is the unbiased one), ``turned`` the
    commanded turns so far and ``heading`` the last commanded heading, radians.
    """

    p: NDArray[np.float64]
    joint: JointBelief | None
    parts: tuple[JointBelief, ...] = ()
    turned: float = 0.0
    heading: float = 0.0


class _Planner:
    """The state one planning run shares across candidates (and worker processes)."""

    def __init__(self, cells: Cells, profiles: Profiles,
                 geometry: Geometry | Callable[[], Geometry], settings: Settings,
                 store: Store | None = None, phase: Callable[[str], None] | None = None
                 ) -> None:
        self.cells = cells
        self.profiles = profiles
        # A list, so that the planner's copies (auto's wider greedy) share what it builds.
        self._geometry = [geometry]
        self.s = settings
        self.store = store
        self.phase = phase
        self.large = len(cells) >= LARGE
        #: What searches derive from the map alone, by name (shared with the copies).
        self.derived: dict[str, Any] = {}
        #: Threads for the rooms search's beam expansions (set by the caller; None: none).
        self.threads: ThreadPoolExecutor | None = None
        self.normals = cells.normal_angle
        #: Stages done before the searches' first: 1 from anywhere (the drive to a wall).
        self.k0 = 1 if settings.start == "anywhere" else 0
        #: The cell the plan must end on (the goal's), or None: whichever cell it likes.
        self.target = None if settings.goal is None else \
            nearest_cell(cells, settings.goal)[0]
        #: The beam searches' scores: name -> (matrix D, with entropy); a belief p scores
        #: ``min(p @ D)``, or its gathering cost when "with entropy"
        #: (:func:`blindloc.planning.beam._score`).
        self.scores: dict[str, tuple[NDArray[np.float64], bool]] = {}
        #: The spin-rate biases the belief is predicted over, with their weights (none: 0).
        self.biases = [(z * settings.bias_sigma, w) for z, w in BIAS_NODES] \
            if settings.bias_sigma > 0 else []
        #: When the searches must stop (``time.monotonic()``), or None: no limit.
        self.deadline: float | None = None

    def late(self) -> bool:
        """Whether the searches are out of time: each stops and returns its best so far."""
        return self.deadline is not None and time.monotonic() >= self.deadline

    @property
    def geometry(self) -> Geometry:
        """The path geometry, built on first use (a large map's rooms search never needs it)."""
        made = self._geometry[0]
        if not isinstance(made, Geometry):
            self.say("path geometry: the visibility graph of C's reflex vertices")
            made = self._geometry[0] = made()
        return made

    def say(self, text: str) -> None:
        """Report the phase the planner is in (one line, replacing the last)."""
        if self.phase is not None:
            self.phase(text)

    def for_workers(self) -> _Planner:
        """Return a copy to send to worker processes: the geometry built, no callbacks."""
        self.geometry  # noqa: B018 - built here, before the workers fork
        copy = _Planner.__new__(_Planner)
        copy.__dict__.update(self.__dict__, phase=None, store=None, derived={}, threads=None)
        return copy

    def prepare_beam(self) -> None:
        """Compute what the beam search needs: shortest paths between all cell midpoints."""
        if "gather" not in self.scores:
            d = self.geometry.distances(self.cells.mid)
            finite = d[np.isfinite(d)]
            # No path (a numerical miss between two points of one connected C): far, not inf.
            self.scores["gather"] = (
                np.where(np.isfinite(d), d, 2 * float(finite.max(initial=1.0))), True)
        if self.target is not None and "goal" not in self.scores:
            self.scores["goal"] = (self.scores["gather"][0][:, [self.target]], True)

    def entropy(self, p: NDArray[np.float64]) -> float:
        return entropy(p, self.cells, self.s.entropy)

    def adjust(self, u: float, cell: int, b: _Belief, stage: int, alpha: float) -> float:
        """AdjustAction for a drive from ``cell``, in the belief's own model.

        The joint belief knows the error of the robots on the cell (a robot whose heading was
        off stays off); the marginal formula assumes N(0, stage sigma^2) for it.
        """
        normal = float(self.normals[cell])
        if b.parts:
            # Each bias value shifts its robots' error by the bias times the turns so far.
            turned = b.turned + wrap(u - b.heading)
            errors = np.concatenate([j.errors() + bias * turned
                                     for j, (bias, _) in zip(b.parts, self.biases, strict=True)])
            weights = np.concatenate([w * j.dense()[cell]
                                      for j, (_, w) in zip(b.parts, self.biases, strict=True)])
            if weights.sum() > 1e-12:
                return adjust_action_joint(u, normal, errors, weights, self.s.sigma, alpha)
        elif b.joint is not None:
            weights = b.joint.dense()[cell]
            if weights.sum() > 1e-12:
                return adjust_action_joint(u, normal, b.joint.errors(), weights, self.s.sigma,
                                           alpha)
        return adjust_action(u, normal, stage + self.k0, self.s.sigma, alpha,
                             self.s.initial_sigma)

    def success(self, p: NDArray[np.float64]) -> float:
        """Return the plan's chance of success with belief p: the goal cell's mass, or the peak."""
        return float(p[self.target] if self.target is not None else np.max(p))

    def start(self, p0: NDArray[np.float64]) -> _Belief:
        """Return the belief before the searches' first stage, in the settings' model.

        From anywhere that is the belief after the first drive (:meth:`first`), not p0.
        """
        if self.k0:
            return self.first(self.first_heading())
        if self.s.model == "joint":
            j = joint_prior(p0, self.s.sigma, self.s.max_steps, self.s.bins_per_sigma,
                            self.s.initial_sigma)
            if self.biases:
                return _Belief(p0, j, (j,) * len(self.biases), 0.0, self.s.initial_heading)
            return _Belief(p0, j)
        return _Belief(p0, None)

    def first(self, u: float) -> _Belief:
        """Return the belief after a first drive at heading u from anywhere in C."""
        known = self.derived.get("first-belief")
        if known is not None and known[0] == u:
            return known[1]  # type: ignore[no-any-return]
        if self.biases:
            turned = wrap(u - self.s.initial_heading)
            parts = tuple(anywhere_belief(self.cells, u + bias * turned, self.s.sigma,
                                          self.s.initial_sigma, self.s.max_steps,
                                          self.s.bins_per_sigma) for bias, _ in self.biases)
            b = self._mixed(parts, turned, u)
        else:
            j = anywhere_belief(self.cells, u, self.s.sigma, self.s.initial_sigma,
                                self.s.max_steps, self.s.bins_per_sigma)
            b = _Belief(j.marginal(), j if self.s.model == "joint" else None)
        self.derived["first-belief"] = (u, b)
        return b

    def first_heading(self) -> float:
        """Return the heading of the first drive from anywhere (the one the searches use).

        The first of :meth:`first_headings` unless a caller chose another (``use_first``).
        """
        if "first" not in self.derived:
            self.derived["first"] = self.first_headings()[0]
        u: float = self.derived["first"]
        return u

    def first_headings(self) -> list[float]:
        """Return the candidate first drives from anywhere, best first.

        The initial heading and ``FIRST_HEADINGS`` evenly spaced ones, by the entropy of
        their landing belief (without heading error), least first; ties keep that order.
        """
        if "firsts" not in self.derived:
            circle = [wrap(2 * math.pi * d / FIRST_HEADINGS) for d in range(FIRST_HEADINGS)]
            tried = list(dict.fromkeys([wrap(self.s.initial_heading), *circle]))
            areas = landing_areas(self.cells, tried)
            scores = [self.entropy(a / a.sum()) for a in areas.T]
            self.derived["firsts"] = [tried[i] for i in np.argsort(scores, kind="stable")]
        found: list[float] = self.derived["firsts"]
        return found

    def use_first(self, u: float) -> None:
        """Plan from a first drive at heading u (for this planner and its copies)."""
        self.derived["first"] = u

    def replay_one(self, b: _Belief | None, u: float, k: int) -> _Belief:
        """Return the belief after the plan's stage k (counted from the plan's first).

        ``b`` is None before a first drive from anywhere.
        """
        return self.first(u) if b is None else self.advance(b, u, k - self.k0)

    def replay(self, p0: NDArray[np.float64], headings: list[float]) -> _Belief:
        """Return the belief after the searches' headings (which follow a first drive)."""
        b = self.start(p0)
        for k, u in enumerate(headings, start=1):
            b = self.advance(b, u, k)
        return b

    def paper_step(self, p: NDArray[np.float64], u: float, k: int) -> NDArray[np.float64]:
        """Return the paper model's update at the searches' stage k (the joint model's screen)."""
        return step(p, self.profiles, u, k + self.k0, self.s.sigma, self.s.initial_sigma)

    def advance(self, b: _Belief, u: float, k: int) -> _Belief:
        """Return the belief after the searches' stage k at heading u."""
        if b.parts:
            turned = b.turned + wrap(u - b.heading)
            return self._mixed(tuple(
                joint_step(j, self.profiles, u + bias * turned, k + self.k0, self.s.sigma)
                for j, (bias, _) in zip(b.parts, self.biases, strict=True)), turned, u)
        if b.joint is not None:
            j = joint_step(b.joint, self.profiles, u, k + self.k0, self.s.sigma)
            return _Belief(j.marginal(), j)
        return _Belief(self.paper_step(b.p, u, k), None)


    def _mixed(self, parts: tuple[JointBelief, ...], turned: float, heading: float) -> _Belief:
        p = sum(w * j.marginal() for j, (_, w) in zip(parts, self.biases, strict=True))
        return _Belief(np.asarray(p, dtype=np.float64), parts[len(parts) // 2], parts, turned,
                       heading)


# One module owns the worker's planner, so that the greedy and the beam searches' worker
# functions see the copy the pool's initializer set.
_WORKER: _Planner | None = None


def _init_worker(planner: _Planner) -> None:
    global _WORKER
    _WORKER = planner


def _worker() -> _Planner:
    """Return this worker process's planner (set by :func:`_init_worker`)."""
    assert _WORKER is not None
    return _WORKER


def _outcome(planner: _Planner, p0: NDArray[np.float64], headings: list[float],
             settings: Settings | None = None) -> Plan:
    """Replay the headings (the whole plan, from stage 1) to record every stage's belief.

    ``settings``: the ones to record (the searches may run with a smaller ``max_steps``).
    """
    s, cells = settings or planner.s, planner.cells
    b = planner.start(p0) if not planner.k0 else None
    steps: list[Step] = []
    prev = s.initial_heading
    for k, u in enumerate(headings, start=1):
        b = planner.replay_one(b, u, k)
        c, mass = peak(b.p)
        steps.append(Step(heading=u, turn=wrap(u - prev), entropy=planner.entropy(b.p),
                          peak=mass, cell=c))
        prev = u
    p = p0 if b is None else b.p
    c = peak(p)[0] if planner.target is None else planner.target
    # The promise is "within epsilon of the cell's midpoint": the cell, and the parts of
    # its neighbours that the disk reaches round a corner.
    mass = within(p, cells, (float(cells.mid[c, 0]), float(cells.mid[c, 1])), cells.epsilon)
    point = (float(cells.mid[c, 0]), float(cells.mid[c, 1]))
    segment = ((float(cells.start[c, 0]), float(cells.start[c, 1])),
               (float(cells.end[c, 0]), float(cells.end[c, 1])))
    return Plan(settings=s, steps=tuple(steps), belief=p, cell=c, point=point, segment=segment,
                probability=mass, entropy=planner.entropy(p), localized=mass >= 1 - s.delta,
                goal=s.goal)
