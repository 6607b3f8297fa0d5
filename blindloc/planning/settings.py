"""The planner's values: its settings, the stages of a plan, and the plan with its outcome."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import EntropyKind
from blindloc.belief.interior import check_initial_sigma
from blindloc.belief.joint import BINS_PER_SIGMA
from blindloc.errors import InputError
from blindloc.sim.robustness import Robustness
from blindloc.sim.simulate import Stopping

Search = Literal["greedy", "beam", "rooms", "auto"]
Model = Literal["paper", "joint"]
Start = Literal["boundary", "anywhere"]

#: The largest spin-rate bias std. dev. a plan can be made for (a fraction of each turn).
MAX_BIAS_SIGMA = 0.1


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
        The progress measure (see :func:`blindloc.belief.cell.entropy`).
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
        (see :func:`~blindloc.planning.beam.gathering_cost`); it uses ``directions``
        headings (32 when 0) and ignores the pair-subplan options. ``rooms`` (beyond the
        paper): a beam search that first gathers the mass into one room, then into one
        corner of it, scoring beliefs by the expected stages their mass needs to get there
        (:func:`~blindloc.planning.rooms.rooms_search`). ``auto``: greedy; while the best
        plan so far does not localize, then the beam search, the rooms search, and greedy
        with the extra alphas and directions of ``WIDER_ALPHAS`` (:mod:`blindloc.planning.auto`;
        unless alphas or directions are set): cheapest first, on most maps. The plan with
        the highest peak wins (ties: fewer stages).
    beam_width : int
        Beliefs kept per stage by the beam search.
    model : {"paper", "joint"}
        The belief the planner predicts with: ``paper``, the seed's update (a fresh error of
        variance k sigma^2 each stage); ``joint``, a belief over (cell, accumulated heading
        error) that follows the real physics (:mod:`blindloc.belief.joint`).
    bins_per_sigma : float
        Heading-error bins per sigma in the joint model.
    initial_sigma : float
        Std. dev. of the initial heading error, radians: the robot faces ``initial_heading``
        only to within it (stage k's error then has variance ``initial_sigma**2 + k
        sigma**2``).
    start : {"boundary", "anywhere"}
        Where the robot starts: uniformly along the boundary (the paper's eq. 2), or
        uniformly by area anywhere in C; then the plan's first stage is a drive from where
        it stands (:mod:`blindloc.belief.interior`).
    goal : tuple of float, optional
        A point (metres): the plan must end on the cell nearest to it, not on the cell the
        search likes best.
    bias_sigma : float
        Std. dev. of the robot's spin-rate bias, a fraction (joint model): every turn is
        ``1 + B`` times the commanded one, B ~ N(0, bias_sigma^2) fixed for the run. The
        planner predicts over three values of B (Gauss-Hermite), so it prefers drives that
        survive a calibration residual.
    stopping : Stopping
        How far the drives that the clock stops go (a goal's last drives): the speed error
        and the stop's spread.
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
    initial_sigma: float = 0.0
    start: Start = "boundary"
    goal: tuple[float, float] | None = None
    bias_sigma: float = 0.0
    stopping: Stopping = Stopping()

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
        check_initial_sigma(self.initial_sigma)
        if not (math.isfinite(self.bias_sigma) and 0 <= self.bias_sigma <= MAX_BIAS_SIGMA):
            raise InputError(f"the spin-rate bias sigma must lie in 0..{MAX_BIAS_SIGMA:g} "
                             f"(a fraction of each turn), got {self.bias_sigma}")
        if self.bias_sigma > 0 and self.model != "joint":
            raise InputError("planning for a spin-rate bias needs the joint model "
                             "(--model joint)")
        if self.start not in ("boundary", "anywhere"):
            raise InputError(f"start must be boundary or anywhere, got {self.start!r}")
        if self.start == "anywhere" and self.max_steps < 2:
            raise InputError("a plan from anywhere needs max_steps >= 2 (its first drive "
                             "only reaches a wall)")
        if self.goal is not None:
            if not (len(self.goal) == 2 and all(math.isfinite(v) for v in self.goal)):
                raise InputError(f"the goal must be two finite coordinates, got {self.goal}")


@dataclass(frozen=True)
class Verified:
    """A plan checked by simulating it: the physics' verdict beside the model's prediction.

    Attributes
    ----------
    trials, seed : int
        Simulated robots and the random seed.
    success : float
        Fraction that ended within epsilon of the plan's result point.
    ci95 : tuple of float
        Its Wilson 95% interval.
    """

    trials: int
    seed: int
    success: float
    ci95: tuple[float, float]


@dataclass(frozen=True)
class Step:
    """One stage of a plan: the commanded heading and the predicted belief after it.

    ``distance`` (metres), when set, is a drive the clock stops after that far (or the
    bumper, if a wall comes first); None: a drive to the bump.
    """

    heading: float
    turn: float
    entropy: float
    peak: float
    cell: int
    distance: float | None = None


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
        Whether ``probability >= 1 - delta`` (and, when verified, the simulated success).
    goal : tuple of float, optional
        The goal point the plan aims at (then ``cell`` is the cell nearest to it, whatever
        the belief's peak).
    verified : Verified, optional
        The plan's simulated success; with it, ``localized`` also needs that success to
        reach ``1 - delta``.
    robustness : Robustness, optional
        How much more heading noise and spin-rate bias the plan survives (a verified,
        localized plan).
    out_of_time : bool
        Whether the time limit stopped the searches before one localized: the plan is the
        best found by then.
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
    goal: tuple[float, float] | None = None
    verified: Verified | None = None
    robustness: Robustness | None = None
    out_of_time: bool = False
