"""Closing the loop: choose each drive from the belief that the clock has sharpened.

An open-loop plan fixes every heading before the robot moves. With the clock each drive's
duration narrows the belief, so the next heading can be chosen for the robot it now
describes (:mod:`~blindloc.planning.lookahead`). The loop stops when the peak reaches
``1 - delta``, and it knows when it is lost: a drive whose duration the model explains far
worse than a duration drawn at random (a kidnapped robot, a moved chair, a wrong map, an
error beyond the model) stops it, or starts it again (:class:`Localizer`).
:func:`simulate_online` runs that policy on simulated robots of the physics, with the errors
a real robot has: a start anywhere, an initial heading known roughly, a spin rate and a drive
speed off by a bias, a kidnapping.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock, timed_step
from blindloc.belief.joint import JointBelief, joint_prior
from blindloc.belief.track import INCONSISTENT
from blindloc.errors import InputError
from blindloc.geometry.cells import Cells
from blindloc.geometry.cspace import CSpace
from blindloc.geometry.visibility import Profiles
from blindloc.planning.adjust import wrap
from blindloc.planning.lookahead import (
    LOOKAHEAD_FLOOR,
    Policy,
    choose,
    choose_from,
    lookahead,
    outcomes,
)
from blindloc.planning.rates import RatePrior, Rates
from blindloc.sim.simulate import Simulator, wilson

__all__ = ["LOOKAHEAD_FLOOR", "Localizer", "OnlineOutcome", "Policy", "RatePrior",
           "RobotErrors", "choose", "lookahead", "outcomes", "simulate_online"]

#: A peak that grew by less than this in two stages has stalled.
STALL = 1e-3

#: A drive is unexplained when the model's density of its duration is below that of a
#: duration drawn uniformly over the clock's horizon, and lost when it is below a hundredth
#: of it (a normal's 4.5 sigma tail for a 5 s drive), or unexplained twice running.
UNEXPLAINED, LOST = 1.0, 1e-2

#: The prior chance, per stage, that the robot was moved (or the map changed): the odds a
#: belief put down afresh must reach (1000) to say so, and how many recent stages are watched.
KIDNAP, WINDOW = 1e-3, 3


class Localizer:
    """One robot's closed loop: its belief, the next heading, and whether it is lost.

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
    start : {"boundary", "anywhere"}
        Where the robot was put down: against a wall, or anywhere in the free space (its
        first drive is then straight ahead, at ``initial_heading``, to the nearest wall).
    initial_sigma : float
        Std. dev. of its initial heading error, radians.
    initial_heading : float
        The heading it faces at the start, radians.
    rates : RatePrior, optional
        What is known of its spin-rate and speed biases (default: both exactly 0); with a
        spread, it estimates them as it goes (:mod:`~blindloc.planning.rates`).
    """

    def __init__(self, cells: Cells, profiles: Profiles, sigma: float, clock: DriveClock,
                 policy: Policy, rng: np.random.Generator, first: float | None = None, *,
                 start: Literal["boundary", "anywhere"] = "boundary",
                 initial_sigma: float = 0.0, initial_heading: float = 0.0,
                 rates: RatePrior | None = None) -> None:
        self.cells, self.profiles, self.sigma = cells, profiles, sigma
        self.clock, self.policy, self.rng = clock, policy, rng
        self.initial_sigma = initial_sigma
        self.first = initial_heading if start == "anywhere" else first
        self.prior = rates or RatePrior(spin=0.0, speed=0.0)
        self.rates = Rates(cells, profiles, sigma, clock, policy.max_stages, self.prior, start,
                           initial_sigma)
        self.stage = 0
        self.facing, self.turned = initial_heading, 0.0
        self.peaks: list[float] = []
        #: Per stage since the last start: whether the model explained its duration.
        self.explained: list[bool] = []
        #: The stage at which its drives said it is lost (None: not lost).
        self.lost_at: int | None = None
        self.restarts = 0
        #: Beliefs of the robot put down afresh at each of the last stages (see _moved).
        self.alternatives: list[_Alternative] = []

    @property
    def consistent(self) -> bool:
        """False once a drive said the robot is lost (and it has not started again)."""
        return self.lost_at is None

    @property
    def marginal(self) -> NDArray[np.float64]:
        """P(cell), the chance that the robot was moved since one of the last drives in it.

        Each watched alternative (a robot put down afresh before one of the last drives)
        weighs ``KIDNAP`` times its odds against the belief; before the first drive from
        anywhere, along the walls uniformly.
        """
        p = self.rates.marginal()
        total = 1.0
        for alt in self.alternatives:
            if alt.drives:
                w = KIDNAP * math.exp(min(alt.odds, 50.0))
                p = p + w * alt.belief.marginal()
                total += w
        return np.asarray(p / total, dtype=np.float64)

    @property
    def peak(self) -> tuple[int, float]:
        """The most probable cell and its mass."""
        p = self.marginal
        cell = int(np.argmax(p))
        return cell, float(p[cell])

    @property
    def localized(self) -> bool:
        """Whether the peak reached ``1 - delta`` on a belief the last drive did not contradict."""
        return (self.consistent and self.stage > 0 and bool(self.explained)
                and self.explained[-1] and self.peak[1] >= 1 - self.policy.delta)

    @property
    def done(self) -> bool:
        """Whether to stop: localized, out of stages, or lost (with no restart left)."""
        return not self.consistent or self.stage >= self.policy.max_stages or self.localized

    def estimates(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Return the spin-rate and speed biases' posterior mean and std. dev., fractions."""
        return self.rates.estimate()

    def next_heading(self) -> float:
        """Return the heading of the next drive."""
        if self.rates.nodes[0].belief is None or (self.stage == 0 and self.first is not None):
            return float(self.first if self.first is not None else self.facing)
        # A peak that has stopped growing for two stages: the next drive should tell the
        # remaining hypotheses apart instead (the myopic score hops in a corner).
        p = self.peaks
        stalled = len(p) >= 3 and p[-1] <= max(p[-3:-1]) + STALL
        mix = self.rates.spreads(self.sigma, LOOKAHEAD_FLOOR)
        return choose_from(lambda u: mix.at(self.turned + wrap(u - self.facing)), mix.width,
                           self.profiles, self.cells, mix.clock, self.policy, self.rng,
                           identify=stalled)

    def update(self, heading: float, seconds: float) -> float:
        """Take the drive at ``heading`` that lasted ``seconds``; return its evidence.

        The evidence is the duration's density under the belief, per second (NaN for the
        first drive from anywhere, whose length from an unknown point says little). A drive
        the model explains far worse than a random duration makes the robot lost; with
        ``on_lost="restart"`` it starts again from a belief along every wall, where the
        drive has just left it, keeping what it has learnt of its rates.
        """
        self.stage += 1
        self.turned += wrap(heading - self.facing)
        self.facing = heading
        fresh = self.rates.nodes[0].belief is not None
        evidence = self.rates.update(heading, self.turned, seconds)
        if math.isnan(evidence):
            self.explained.append(True)
            self.peaks.append(self.peak[1])
            return evidence
        odds = evidence * self.clock.horizon
        explained = odds >= UNEXPLAINED
        moved = self._moved(heading, seconds, evidence, fresh)
        lost = evidence < INCONSISTENT or odds < LOST or moved or (
            not explained and bool(self.explained) and not self.explained[-1])
        self.explained.append(explained)
        if lost:
            if self.policy.on_lost == "restart" and self.restarts < self.policy.restarts:
                self._restart()
            else:
                self.lost_at = self.stage
            return evidence
        self.peaks.append(self.peak[1])
        return evidence

    def _moved(self, heading: float, seconds: float, evidence: float, fresh: bool) -> bool:
        """Whether a robot put down afresh before one of the last drives explains them better.

        One alternative per recent stage: a belief along every wall, heading known as well as
        the turns tell, stepped through the drives since; against the belief's own evidence
        over the same drives. Odds of ``1 / KIDNAP`` for any of them: the robot was moved.
        """
        (b, _), (s, _) = self.rates.estimate()
        clock = replace(self.clock, speed=self.clock.speed * (1 + s)) if s else self.clock
        c = self.clock

        def mix(f: float) -> float:
            return math.log((1 - c.outlier) * f + c.outlier / c.horizon)

        own = mix(evidence)
        kept = []
        for alt in self.alternatives:
            moved_belief, f = timed_step(alt.belief, self.profiles, self.cells,
                                         heading + b * self.turned, self.sigma, seconds, clock)
            alt.belief = moved_belief if f > 0 else alt.belief
            alt.odds += mix(f) - own
            alt.drives += 1
            kept.append(alt)
        self.alternatives = kept[-(WINDOW - 1):] if WINDOW > 1 else []
        if fresh:
            initial = math.hypot(self.initial_sigma, self.sigma * math.sqrt(self.stage))
            self.alternatives.append(_Alternative(joint_prior(
                uniform_prior(self.cells), self.sigma, self.policy.max_stages,
                initial=initial), 0.0, 0))
        return any(a.odds > -math.log(KIDNAP) for a in kept)

    def _restart(self) -> None:
        self.alternatives = []
        self.restarts += 1
        (m1, d1), (m2, d2) = self.rates.estimate()
        p = self.prior
        rates = RatePrior(spin=min(2 * d1, p.spin), speed=min(2 * d2, p.speed),
                          spin_mean=m1, speed_mean=m2, spin_nodes=p.spin_nodes,
                          speed_nodes=p.speed_nodes)
        # The heading is known again only as well as the turns since the start tell it.
        initial = math.hypot(self.initial_sigma, self.sigma * math.sqrt(self.stage))
        self.rates = Rates(self.cells, self.profiles, self.sigma, self.clock,
                           self.policy.max_stages, rates, "boundary", initial)
        self.explained, self.peaks = [True], [self.peak[1]]


@dataclass
class _Alternative:
    belief: JointBelief
    #: log of its evidence over the drives since, less the belief's own.
    odds: float
    drives: int


@dataclass(frozen=True)
class RobotErrors:
    """The errors of the simulated robots beyond the per-stage heading noise.

    Attributes
    ----------
    start : "boundary", "anywhere" or (x, y)
        Where each robot is put down: uniformly along the walls, uniformly by area, or at
        one point (metres).
    initial_heading : float
        The heading it is meant to face, radians.
    initial_sigma : float
        Std. dev. of how far off it faces, radians.
    bias : (float, float)
        Its spin-rate bias B is drawn uniformly in this range (equal ends: that bias): every
        turn is 1 + B times the commanded one.
    speed_bias : (float, float)
        Its speed bias S likewise: every drive's true speed is 1 + S times the model's.
    kidnap : int or None
        After this stage it is carried to a point on the walls at least ``kidnap_m`` away.
    kidnap_m : float
        How far, metres.
    """

    start: Literal["boundary", "anywhere"] | tuple[float, float] = "boundary"
    initial_heading: float = 0.0
    initial_sigma: float = 0.0
    bias: tuple[float, float] = (0.0, 0.0)
    speed_bias: tuple[float, float] = (0.0, 0.0)
    kidnap: int | None = None
    kidnap_m: float = 2.0

    def __post_init__(self) -> None:
        for name in ("bias", "speed_bias"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and -0.5 <= lo <= hi <= 0.5):
                raise InputError(f"the {name.replace('_', ' ')} must be a range within "
                                 f"-0.5..0.5, got {lo:g}..{hi:g}")


@dataclass(frozen=True)
class OnlineOutcome:
    """Simulated robots localized by the closed-loop policy.

    Attributes
    ----------
    stages : ndarray of int
        Stages each robot drove before its belief's peak reached ``1 - delta`` (or it
        stopped: ``max_stages``, or lost).
    localized : ndarray of bool
        Whether it said localized: the peak reached ``1 - delta`` on a belief its drives
        did not contradict.
    success : ndarray of bool
        Whether it then stood within epsilon of its peak cell's midpoint.
    trials, seed : int
        Simulated robots and the seed.
    final : ndarray of shape (trials, 2)
        Where each robot stopped, metres.
    lost : ndarray of bool
        Whether it stopped because its drives said it was lost.
    restarts : ndarray of int
        How often it started again.
    spin, speed : ndarray of shape (trials, 3)
        Its spin-rate and speed biases: the truth, the final estimate and its std. dev.
    kidnapped : ndarray of bool
        Whether it was carried away (``RobotErrors.kidnap``).
    """

    stages: NDArray[np.int64]
    localized: NDArray[np.bool_]
    success: NDArray[np.bool_]
    trials: int
    seed: int
    final: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 2)))
    lost: NDArray[np.bool_] = field(repr=False, default_factory=lambda: np.zeros(0, bool))
    restarts: NDArray[np.int64] = field(repr=False,
                                        default_factory=lambda: np.zeros(0, np.int64))
    spin: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    speed: NDArray[np.float64] = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    kidnapped: NDArray[np.bool_] = field(repr=False, default_factory=lambda: np.zeros(0, bool))

    @property
    def noticed(self) -> float:
        """Return the share of the kidnapped robots that were not fooled (NaN: none was).

        Not fooled: it said lost, or it ended where it believed (it relocalized, after a
        restart or because its belief still held the place it was carried to).
        """
        k = self.kidnapped
        if not k.any():
            return math.nan
        return float((self.lost[k] | self.success[k]).mean())

    @property
    def rate(self) -> float:
        """Fraction of robots that localized and stood where their belief said."""
        return float(self.success.mean())

    @property
    def ci95(self) -> tuple[float, float]:
        """Wilson 95% interval of :attr:`rate`."""
        return wilson(int(self.success.sum()), self.trials)

    @property
    def wrong(self) -> int:
        """Robots that said localized and stood elsewhere: sure and wrong."""
        return int((self.localized & ~self.success).sum())

    @property
    def right_ci95(self) -> tuple[float, float]:
        """Wilson 95% interval of the share of localized robots that stood where believed."""
        return wilson(int(self.success.sum()), max(int(self.localized.sum()), 1))


def simulate_online(physics: CSpace, cells: Cells, profiles: Profiles, sigma: float,
                    clock: DriveClock, policy: Policy, trials: int = 200, seed: int = 1,
                    progress: Callable[[int, int], None] | None = None,
                    log: Callable[[int, dict[str, float | int]], None] | None = None,
                    errors: RobotErrors | None = None,
                    rates: RatePrior | None = None) -> OnlineOutcome:
    """Localize simulated robots with the closed-loop policy.

    Each robot starts uniformly along the boundary of ``physics`` (or as ``errors`` says)
    facing the initial heading; at each stage it turns from its last heading to the
    policy's, 1 + B times as far, adds N(0, sigma^2) to its heading, drives to the wall,
    and its drive is timed by ``clock`` at 1 + S times the model's speed. Its belief is a
    joint belief over ``cells`` updated with the duration.

    Parameters
    ----------
    log : callable, optional
        ``log(robot, row)`` after each stage: the heading, the duration, the peak and
        its cell.
    errors : RobotErrors, optional
        The robots' errors beyond the heading noise (default: none).
    rates : RatePrior, optional
        What each robot knows of its spin-rate and speed biases (default: that both are
        0); with a spread it estimates them as it localizes.
    """
    if trials < 1 or seed < 0:
        raise InputError(f"needs trials >= 1 and a seed >= 0, got {trials} and {seed}")
    e = errors or RobotErrors()
    rng = np.random.default_rng(seed)
    sim = Simulator(physics)
    if isinstance(e.start, tuple):
        q0, edge0 = sim.locate(e.start)
        starts, edges = np.tile(q0, (trials, 1)), np.full(trials, edge0, dtype=np.int64)
        begin: Literal["boundary", "anywhere"] = "boundary" if edge0 >= 0 else "anywhere"
    elif e.start == "anywhere":
        starts, edges = sim.area_starts(trials, rng)
        begin = "anywhere"
    else:
        starts, edges = sim.uniform_starts(trials, rng)
        begin = "boundary"

    def localizer(r: int | None, first: float | None = None) -> Localizer:
        return Localizer(cells, profiles, sigma, clock, policy,
                         np.random.default_rng(seed if r is None else [seed, r]), first,
                         start=begin, initial_sigma=e.initial_sigma,
                         initial_heading=e.initial_heading, rates=rates)

    # Every robot's first choice is made from the same prior: once.
    first = localizer(None).next_heading()
    out = {"stages": np.zeros(trials, np.int64), "localized": np.zeros(trials, bool),
           "success": np.zeros(trials, bool), "final": np.zeros((trials, 2)),
           "lost": np.zeros(trials, bool), "restarts": np.zeros(trials, np.int64),
           "spin": np.zeros((trials, 3)), "speed": np.zeros((trials, 3)),
           "kidnapped": np.zeros(trials, bool)}
    for r in range(trials):
        # A stream of its own, so that drawing them leaves the robots' other draws as they
        # were without them.
        own = np.random.default_rng([seed, r, 1])
        b, s = (float(own.uniform(*rng_range)) for rng_range in (e.bias, e.speed_bias))
        timer = replace(clock, speed=clock.speed * (1 + s)) if s else clock
        q, edge = starts[r:r + 1].copy(), edges[r:r + 1].copy()
        robot = localizer(r, first)
        facing = e.initial_heading
        theta = facing + (e.initial_sigma * float(own.standard_normal())
                          if e.initial_sigma else 0.0)
        while not robot.done:
            u = robot.next_heading()
            theta += (1 + b) * wrap(u - facing) + sigma * float(rng.standard_normal())
            facing = u
            before = q.copy()
            sim.drive(q, edge, np.array([theta]))
            seconds = float(timer.sample(np.array([float(np.hypot(*(q - before)[0]))]),
                                         rng)[0])
            robot.update(u, seconds)
            # Carried away between two stages: one that has just ended its loop stays.
            if e.kidnap is not None and robot.stage == e.kidnap and not robot.done:
                q, edge = _carried(sim, q, e.kidnap_m, own)
                out["kidnapped"][r] = True
            cell, mass = robot.peak
            if log is not None:
                log(r, {"stage": robot.stage, "heading": u, "duration": seconds,
                        "peak": mass, "cell": cell})
        out["stages"][r], out["final"][r] = robot.stage, q[0]
        out["lost"][r], out["restarts"][r] = not robot.consistent, robot.restarts
        (m1, d1), (m2, d2) = robot.estimates()
        out["spin"][r], out["speed"][r] = (b, m1, d1), (s, m2, d2)
        if robot.localized:
            cell = robot.peak[0]
            out["localized"][r] = True
            out["success"][r] = float(np.hypot(*(q[0] - cells.mid[cell]))) <= \
                cells.epsilon + 1e-9
        if progress is not None:
            progress(r + 1, trials)
    return OnlineOutcome(out["stages"], out["localized"], out["success"], trials, seed,
                         out["final"], out["lost"], out["restarts"], out["spin"],
                         out["speed"], out["kidnapped"])


def _carried(sim: Simulator, q: NDArray[np.float64], metres: float,
             rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Return a point on the walls at least ``metres`` from ``q`` (else the farthest of 64)."""
    points, edges = sim.uniform_starts(64, rng)
    gap = np.hypot(*(points - q[0]).T)
    far = np.flatnonzero(gap >= metres)
    k = int(far[0]) if len(far) else int(np.argmax(gap))
    return points[k:k + 1].copy(), edges[k:k + 1].copy()
