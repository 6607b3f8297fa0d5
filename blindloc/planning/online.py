"""Closing the loop: choose each drive from the belief that the clock has sharpened.

An open-loop plan fixes every heading before the robot moves. With the clock each drive's
duration narrows the belief, so the next heading can be chosen for the robot it now
describes: a one-step lookahead over evenly spaced headings that maximizes the chance that
the next belief's peak reaches ``1 - delta`` (plus its expected peak; or the expected peak
alone, or the least expected entropy) over the durations the drive could measure, estimated
from a fixed number of sampled outcomes. The loop stops when the peak
reaches ``1 - delta``. :func:`simulate_online` runs that policy on simulated robots of the
physics, each timed by the drive-time model.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc._kernels import timed_beliefs
from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, diffuse, pieces, timed_step
from blindloc.belief.joint import JointBelief, joint_prior
from blindloc.belief.track import INCONSISTENT
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.visibility import Profiles
from blindloc.sim.simulate import Simulator, wilson

#: Masses below this share of the largest are left out of the lookahead (not the belief).
LOOKAHEAD_FLOOR = 1e-6

#: A peak that grew by less than this in two stages has stalled.
STALL = 1e-3


@dataclass(frozen=True)
class Policy:
    """The closed-loop policy's settings.

    Attributes
    ----------
    delta : float
        Stop when the belief's peak reaches ``1 - delta``.
    max_stages : int
        Stop after this many stages whatever the peak.
    headings : int
        Evenly spaced candidate headings per stage.
    samples : int
        Sampled durations per candidate that estimate its expected score.
    score : {"reach", "peak", "entropy"}
        Maximize the chance that the next belief's peak reaches ``1 - delta`` plus its
        expected peak, maximize its expected peak alone, or minimize its expected entropy.
    """

    delta: float = 0.01
    max_stages: int = 40
    headings: int = 32
    samples: int = 64
    score: Literal["peak", "entropy", "reach"] = "reach"

    def __post_init__(self) -> None:
        if not 0 < self.delta < 1:
            raise InputError(f"delta must lie in (0, 1), got {self.delta}")
        if self.max_stages < 1 or self.headings < 1 or self.samples < 1:
            raise InputError("max stages, headings and samples must each be >= 1")
        if self.score not in ("peak", "entropy", "reach"):
            raise InputError("the lookahead score must be peak, entropy or reach, got "
                             f"{self.score!r}")


def outcomes(spread: NDArray[np.float64], errors: NDArray[np.float64], width: float,
             heading: float, profiles: Profiles, cells: Cells, clock: DriveClock,
             samples: int, rng: np.random.Generator, identify: bool = False
             ) -> NDArray[np.float64] | None:
    """Return the beliefs a drive at ``heading`` could leave, one column per duration.

    ``samples`` durations are drawn from the drive's predictive law (a ray drawn by its
    mass, its length and duration by the clock) from the diffused mass ``spread``, whose
    bins are ``errors`` (radians) wide ``width``. With ``identify`` the beliefs are over
    where the drive started instead of where it ends. None: no mass moves.
    """
    p = pieces(spread, np.asarray(heading + errors, dtype=np.float64), width, profiles, cells)
    total = p.weight.sum()
    if not total > 0:
        return None
    pick = rng.choice(len(p.weight), size=samples, p=p.weight / total)
    length = p.distance[pick] + p.within[pick] * (2 * rng.random(samples) - 1)
    seconds = clock.sample(length, rng)
    # Rays to the same cell at lengths within a millimetre say the same: merged.
    key = (p.source if identify else p.target) * 100_000 + \
        np.round(p.distance * 1000).astype(np.int64)
    groups, inverse = np.unique(key, return_inverse=True)
    weight = np.bincount(inverse, weights=p.weight).astype(np.float64)
    dist = np.bincount(inverse, weights=p.weight * p.distance) / np.maximum(weight, 1e-300)
    within = np.bincount(inverse, weights=p.weight * p.within) / np.maximum(weight, 1e-300)
    mean, var = clock.rough(dist, within)
    # Without outliers no floor hides a far tail, and a far tail may be all there is.
    return timed_beliefs(groups // 100_000, weight, mean, var, seconds, clock.outlier,
                         clock.horizon, len(cells), 40.0 if clock.outlier > 0 else math.inf)


def lookahead(belief: JointBelief, sigma: float, floor: float = LOOKAHEAD_FLOOR
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Return the belief's mass after the next stage's heading error, and its bins' errors.

    Masses below ``floor`` times the largest are dropped: they cannot change a score.
    """
    spread, first = diffuse(belief, sigma)
    top = spread.max()
    if top > 0:
        spread = np.where(spread >= floor * top, spread, 0.0)
    errors = (first + np.arange(spread.shape[1]) - belief.centre) * belief.width
    return spread, np.asarray(errors, dtype=np.float64)


def choose(belief: JointBelief, profiles: Profiles, cells: Cells, sigma: float,
           clock: DriveClock, policy: Policy, rng: np.random.Generator,
           identify: bool = False) -> float:
    """Return the heading whose drive is expected to sharpen the belief most.

    Each candidate heading is scored over the beliefs its sampled durations leave
    (:func:`outcomes`): their mean peak, their mean entropy, or the share whose peak
    reaches ``1 - delta`` plus their mean peak. With ``identify`` the beliefs scored are
    over where the drive started: the drive that best tells the hypotheses apart,
    wherever it ends. Ties go to the first candidate.
    """
    spread, errors = lookahead(belief, sigma)
    best, best_score = 0.0, -math.inf
    for c in range(policy.headings):
        u = 2 * math.pi * c / policy.headings - math.pi
        post = outcomes(spread, errors, belief.width, u, profiles, cells, clock,
                        policy.samples, rng, identify)
        if post is None:
            continue
        top = post.max(axis=0)
        if policy.score == "peak":
            score = float(top.sum())
        elif policy.score == "reach":
            # The peak alone breaks ties among drives that rarely localize, and keeps
            # the policy from gambling on one lucky duration.
            score = float((top >= 1 - policy.delta).sum() + top.sum())
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                h = np.where(post > 0, post * np.log(post / cells.length[:, None]), 0.0)
            score = float(h.sum())
        if score > best_score + 1e-12:
            best, best_score = u, score
    return best


class Localizer:
    """One robot's closed loop: its belief, and the next heading it should drive.

    Parameters
    ----------
    cells, profiles : Cells, Profiles
        The map's cells and visibility profiles.
    sigma : float
        Per-stage heading error std. dev., radians.
    clock : DriveClock
        The drive-time model.
    policy : Policy
        The policy's settings.
    rng : numpy.random.Generator
        Draws the lookahead's sampled durations.
    first : float, optional
        The first heading, if already chosen (it depends only on the prior).
    """

    def __init__(self, cells: Cells, profiles: Profiles, sigma: float, clock: DriveClock,
                 policy: Policy, rng: np.random.Generator, first: float | None = None) -> None:
        self.cells, self.profiles, self.sigma = cells, profiles, sigma
        self.clock, self.policy, self.rng = clock, policy, rng
        self.belief = joint_prior(uniform_prior(cells), sigma, policy.max_stages)
        self.stage = 0
        self.peaks: list[float] = []
        self.first = first
        #: False once a drive's duration could not have happened (the loop must stop).
        self.consistent = True

    @property
    def peak(self) -> tuple[int, float]:
        """The most probable cell and its mass."""
        p = self.belief.marginal()
        cell = int(np.argmax(p))
        return cell, float(p[cell])

    @property
    def done(self) -> bool:
        """Whether to stop: localized, out of stages, or inconsistent."""
        return (not self.consistent or self.stage >= self.policy.max_stages
                or (self.stage > 0 and self.peak[1] >= 1 - self.policy.delta))

    def next_heading(self) -> float:
        """Return the heading of the next drive."""
        if self.stage == 0 and self.first is not None:
            return self.first
        # A peak that has stopped growing for two stages: the next drive should tell the
        # remaining hypotheses apart instead (the myopic score hops in a corner).
        p = self.peaks
        stalled = len(p) >= 3 and p[-1] <= max(p[-3:-1]) + STALL
        return choose(self.belief, self.profiles, self.cells, self.sigma, self.clock,
                      self.policy, self.rng, identify=stalled)

    def update(self, heading: float, seconds: float) -> float:
        """Take the drive at ``heading`` that lasted ``seconds``; return its evidence."""
        belief, evidence = timed_step(self.belief, self.profiles, self.cells, heading,
                                      self.sigma, seconds, self.clock)
        self.stage += 1
        if evidence < INCONSISTENT:
            self.consistent = False
            return evidence
        self.belief = belief
        self.peaks.append(self.peak[1])
        return evidence


@dataclass(frozen=True)
class OnlineOutcome:
    """Simulated robots localized by the closed-loop policy.

    Attributes
    ----------
    stages : ndarray of int
        Stages each robot drove before its belief's peak reached ``1 - delta`` (or it
        stopped: ``max_stages``, or an inconsistent drive).
    localized : ndarray of bool
        Whether its peak reached ``1 - delta``.
    success : ndarray of bool
        Whether it then stood within epsilon of its peak cell's midpoint.
    trials, seed : int
        Simulated robots and the seed.
    final : ndarray of shape (trials, 2)
        Where each robot stopped, metres.
    """

    stages: NDArray[np.int64]
    localized: NDArray[np.bool_]
    success: NDArray[np.bool_]
    trials: int
    seed: int
    final: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 2)))

    @property
    def rate(self) -> float:
        """Fraction of robots that localized and stood where their belief said."""
        return float(self.success.mean())

    @property
    def ci95(self) -> tuple[float, float]:
        """Wilson 95% interval of :attr:`rate`."""
        return wilson(int(self.success.sum()), self.trials)


def simulate_online(physics: CSpace, cells: Cells, profiles: Profiles, sigma: float,
                    clock: DriveClock, policy: Policy, trials: int = 200, seed: int = 1,
                    progress: Callable[[int, int], None] | None = None,
                    log: Callable[[int, dict[str, float | int]], None] | None = None
                    ) -> OnlineOutcome:
    """Localize simulated robots with the closed-loop policy.

    Each robot starts uniformly along the boundary of ``physics`` facing heading 0; at each
    stage it adds N(0, sigma^2) to the heading error it carries, drives at the policy's
    heading plus that error to the wall, and its drive is timed by ``clock``. Its belief
    is a joint belief over ``cells`` updated with the duration.

    Parameters
    ----------
    log : callable, optional
        ``log(robot, row)`` after each stage: the heading, the duration, the peak and
        its cell.
    """
    if trials < 1 or seed < 0:
        raise InputError(f"needs trials >= 1 and a seed >= 0, got {trials} and {seed}")
    rng = np.random.default_rng(seed)
    sim = Simulator(physics)
    starts, edges = sim.uniform_starts(trials, rng)
    # Every robot's first choice is made from the same prior: once.
    first = Localizer(cells, profiles, sigma, clock, policy,
                      np.random.default_rng(seed)).next_heading()
    stages = np.zeros(trials, dtype=np.int64)
    localized = np.zeros(trials, dtype=bool)
    success = np.zeros(trials, dtype=bool)
    final = np.zeros((trials, 2))
    for r in range(trials):
        q, edge = starts[r:r + 1].copy(), edges[r:r + 1].copy()
        robot = Localizer(cells, profiles, sigma, clock, policy,
                          np.random.default_rng([seed, r]), first)
        error = 0.0
        while not robot.done:
            u = robot.next_heading()
            error += sigma * float(rng.standard_normal())
            before = q.copy()
            sim.drive(q, edge, np.array([u + error]))
            seconds = float(clock.sample(np.array([float(np.hypot(*(q - before)[0]))]),
                                         rng)[0])
            robot.update(u, seconds)
            cell, mass = robot.peak
            if log is not None:
                log(r, {"stage": robot.stage, "heading": u, "duration": seconds,
                        "peak": mass, "cell": cell})
        stages[r], final[r] = robot.stage, q[0]
        cell, mass = robot.peak
        if robot.consistent and mass >= 1 - policy.delta:
            localized[r] = True
            success[r] = float(np.hypot(*(q[0] - cells.mid[cell]))) <= cells.epsilon + 1e-9
        if progress is not None:
            progress(r + 1, trials)
    return OnlineOutcome(stages, localized, success, trials, seed, final)
