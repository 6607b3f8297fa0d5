"""One robot's closed loop: its belief over cells and rates, its next heading, and when it is lost.

:class:`Localizer` chooses each drive with :func:`~blindloc.planning.lookahead.choose_from`
over the mixture of :mod:`~blindloc.planning.rates`, and watches a robot put down afresh
before each of the last stages to tell a kidnapping from bad luck. Once sure where it is, a
robot that knows its spin rate only roughly calibrates it: its next turns add full turns
(the heading spread they leave grows with the rate's error) and drive where the duration
tells the rates apart best (:func:`~blindloc.planning.lookahead.choose_telling`), keeping it
sure of its place where a drive can (:func:`~blindloc.planning.lookahead.kept`); then it
localizes again. A calibrate's several timed full turns, done while localizing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from blindloc.belief.cell import uniform_prior
from blindloc.belief.clock import DriveClock
from blindloc.belief.joint import joint_prior
from blindloc.belief.slips import SlipBelief, slip_steps
from blindloc.geometry.cells import Cells
from blindloc.geometry.visibility import Profiles
from blindloc.planning.adjust import wrap
from blindloc.planning.lookahead import LOOKAHEAD_FLOOR, Policy, choose_from, choose_telling, kept
from blindloc.planning.rates import RatePrior, Rates

#: A peak that grew by less than this in two stages has stalled.
STALL = 1e-3

#: A drive is unexplained when the model's density of its duration is below that of a
#: duration drawn uniformly over the clock's horizon; a run of drives whose densities
#: multiply to a hundredth of the random ones' is lost (one: a normal's 4.5 sigma tail for a
#: 5 s drive).
UNEXPLAINED, LOST = 1.0, 1e-2

#: The prior chance, per stage, that the robot was moved (or the map changed): the odds a
#: belief put down afresh must reach (1000) to say so, and how many recent stages are watched.
KIDNAP, WINDOW = 1e-3, 3

#: Once localized, a robot whose spin-rate estimate is wider than SPIN_GOAL (std. dev., a
#: fraction) spends up to ``Policy.calibration`` more stages learning it: each turn adds full turns
#: until the estimate's spread times the turns so far is SPREAD radians (the heading spread
#: it then drives with), and it localizes again.
SPIN_GOAL, SPREAD = 0.003, 0.06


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
        #: Per stage since the last start: whether the model explained its duration, the
        #: duration's odds against one drawn at random over the clock's horizon, and its log
        #: evidence (outliers in) that the alternatives are judged against.
        self.explained: list[bool] = []
        self.odds: list[float] = []
        self.own: list[float] = []
        #: The stage at which its drives said it is lost (None: not lost).
        self.lost_at: int | None = None
        self.restarts = 0
        #: Beliefs of the robot put down afresh before each of the last stages.
        self.alternatives: list[_Alternative] = []
        #: Stages spent learning the spin rate once localized, and whether the next is one.
        self.calibrations, self._calibrating = 0, False
        #: The spin rate's std. dev. when :attr:`calibrating` was last decided.
        self._spin_sd = math.inf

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
        """The most probable cell and its mass, if the robot was not moved.

        Over the belief the drives have stepped, without the robots put down afresh that
        :attr:`marginal` weighs in: the lookahead scores that belief, and the kidnap watch
        judges the others by their odds (:attr:`sure`). Weighed in at their prior, those
        that the drives into a wall cannot rule out (a robot on any wall facing it stays
        too) held about 1e-3 of the mass, all the margin allows (1 - delta/10 at delta
        0.01): robots stood at 0.998 making such drives until out of stages.
        """
        p = self.rates.marginal()
        cell = int(np.argmax(p))
        return cell, float(p[cell])

    @property
    def sure(self) -> bool:
        """Whether the peak reached ``policy.localized_at`` on a belief no drive contradicted.

        Contradicted: the last drive unexplained, or a robot put down afresh before one of
        the last drives explains them better than the belief does (odds above 1, far short
        of the 1000 that say it was moved: the belief has just lost ground to "anywhere").
        """
        return self._sure_at(self.policy.localized_at)

    def _sure_at(self, level: float) -> bool:
        return (self.consistent and self.stage > 0 and bool(self.explained)
                and self.explained[-1] and self.peak[1] >= level
                and not any(a.odds > 0 for a in self.alternatives if a.drives))

    @property
    def calibrating(self) -> bool:
        """Whether the next drive spins extra full turns to learn the spin rate.

        Once sure at ``1 - delta`` (short of the stop's margin: the calibrating drives
        sharpen the belief too), while the spin rate's std. dev. is above SPIN_GOAL, for at
        most ``policy.calibration`` stages and never the last: the robot then localizes again.
        """
        return self._calibrating

    def _calibrate_next(self) -> bool:
        if (not self._sure_at(1 - self.policy.delta) or self.prior.spin == 0
                or self.calibrations >= self.policy.calibration):
            return False
        if self.stage + 2 > self.policy.max_stages:
            return False
        self._spin_sd = self.rates.estimate()[0][1]
        return self._spin_sd > SPIN_GOAL

    @property
    def localized(self) -> bool:
        """Whether sure and done learning the spin rate (see :attr:`calibrating`)."""
        return self.sure and not self.calibrating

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
        stalled = self._stalled()
        mix = self.rates.spreads(self.sigma, LOOKAHEAD_FLOOR)
        if self.calibrating:
            def keeps(u: float) -> float:
                spread, errors = mix.entries(self.turned + self.turn(u))
                return kept(spread, errors, u, mix.width, self.profiles, self.cells,
                            mix.clock, self.policy, self.rng, 1 - self.policy.delta)

            return choose_telling(lambda u: mix.by_spin(self.turned + self.turn(u)),
                                  mix.width, self.profiles, self.cells, mix.clock,
                                  self.policy, self.rng, keeps)
        return choose_from(lambda u: mix.entries(self.turned + self.turn(u)), mix.width,
                           self.profiles, self.cells, mix.clock, self.policy, self.rng,
                           identify=stalled)

    def _stalled(self) -> bool:
        """Whether the peak has stopped growing: the next drive should tell apart instead.

        The myopic score hops in a corner: a peak that grew by less than STALL in two
        stages, or, once it holds most of the mass, one that at its pace of the last two
        stages would not reach ``policy.localized_at`` in the stages left (corner pushes that each
        add a thousandth).
        """
        p = self.peaks
        if len(p) < 3:
            return False
        grown, goal = p[-1] - max(p[-3:-1]), self.policy.localized_at
        left = self.policy.max_stages - self.stage
        return grown <= STALL or (p[-1] >= 0.5 and grown / 2 * left < goal - p[-1])

    def turn(self, heading: float) -> float:
        """Return the turn to ``heading`` from the last one, radians (counter-clockwise > 0).

        The short way round; while :attr:`calibrating`, plus as many full turns either way
        as bring the turns so far nearest SPREAD over the spin rate's std. dev.
        """
        base = wrap(heading - self.facing)
        if not self.calibrating:
            return base
        # A heading spread that tells the spin rates apart yet that the quadrature's
        # nodes still resolve (they lie about 1.4 std. devs. apart).
        want = SPREAD / self._spin_sd
        t = self.turned + base
        m = min(range(-8, 9), key=lambda m: (abs(abs(t + 2 * math.pi * m) - want), abs(m)))
        return base + 2 * math.pi * m

    def update(self, heading: float, seconds: float) -> float:
        """Take the drive at ``heading`` that lasted ``seconds``; return its evidence.

        The evidence is the duration's density under the belief, per second (NaN for the
        first drive from anywhere, whose length from an unknown point says little). Drives
        the model explains far worse than random durations make the robot lost (see
        :meth:`_lost`); with ``on_lost="restart"`` it starts again from a belief along every
        wall, where the drive has just left it, keeping what it has learnt of its rates.
        """
        turn = self.turn(heading)
        self.calibrations += self.calibrating
        self.turned += turn
        self.stage += 1
        self.facing = heading
        self._calibrating = False
        fresh = self.rates.nodes[0].belief is not None
        evidence = self.rates.update(heading, self.turned, seconds)
        c = self.clock
        self.odds.append(evidence * c.horizon)
        self.own.append(0.0 if math.isnan(evidence) else
                        math.log((1 - c.outlier) * evidence + c.outlier / c.horizon))
        watched = self._drive_alternatives(heading, seconds)
        lost = self._lost(watched)
        if lost and (self.prior.spin > 0 or self.prior.speed > 0):
            # Perhaps the rates' nodes closed in on the wrong one of two modes: judge
            # again on nodes placed anew, before saying so.
            evidence = self._reconsider(watched)
            lost = self._lost(watched)
        self.explained.append(math.isnan(evidence) or self.odds[-1] >= UNEXPLAINED)
        self.alternatives = watched[-(WINDOW - 1):] if WINDOW > 1 else []
        if fresh:
            initial = math.hypot(self.initial_sigma, self.sigma * math.sqrt(self.stage))
            # One grid for every alternative, sized for the last stage's: they drive together.
            widest = math.hypot(self.initial_sigma,
                                self.sigma * math.sqrt(self.policy.max_stages))
            self.alternatives.append(_Alternative(SlipBelief(joint_prior(
                uniform_prior(self.cells), self.sigma, self.policy.max_stages,
                initial=initial, grid_initial=widest), fresh=True), 0.0, 0))
        if lost:
            if self.policy.on_lost == "restart" and self.restarts < self.policy.restarts:
                self._restart()
            else:
                self.lost_at = self.stage
        else:
            self.peaks.append(self.peak[1])
        self._calibrating = self._calibrate_next()
        return evidence

    def _lost(self, watched: list[_Alternative]) -> bool:
        """Whether the drives since the start say the robot is lost.

        Page's CUSUM of a duration drawn at random over the clock's horizon against the
        model: the log odds that a run of drives gathers for "lost", forgiven by the drives
        the model explains, reaching ``1 / LOST``. Or a robot put down afresh before one of
        the last drives explaining them ``1 / KIDNAP`` times better than the belief does.
        """
        doubt = 0.0
        for odds in self.odds:
            if not math.isnan(odds):
                doubt = max(0.0, doubt - math.log(max(odds, 1e-300)))
        return doubt > -math.log(LOST) or any(a.odds > -math.log(KIDNAP)
                                              for a in watched if a.drives)

    def _ahead(self, alt: _Alternative) -> None:
        """Set an alternative's odds: its log evidence less the belief's own, same drives."""
        alt.odds = alt.loglik - math.fsum(self.own[len(self.own) - alt.drives:])

    def _reconsider(self, watched: list[_Alternative]) -> float:
        """Judge the last drive again on rate nodes placed anew; return its evidence."""
        c = self.clock
        self.own[-1] = max(self.own[-1], self.rates.reconsider())
        if not math.isnan(self.odds[-1]):
            f = (math.exp(self.own[-1]) - c.outlier / c.horizon) / (1 - c.outlier)
            self.odds[-1] = max(f, 0.0) * c.horizon
        for alt in watched:
            self._ahead(alt)
        return self.odds[-1] / c.horizon

    def _drive_alternatives(self, heading: float, seconds: float) -> list[_Alternative]:
        """Step each robot put down afresh before one of the last drives through this one.

        One alternative per recent stage: a belief along every wall, heading known as well as
        the turns tell, stepped through the drives since, and its log evidence over them.
        """
        (b, _), (s, _) = self.rates.estimate()
        clock = replace(self.clock, speed=self.clock.speed * (1 + s)) if s else self.clock
        # They head alike: their drives are traced once for all.
        stepped = slip_steps([alt.belief for alt in self.alternatives], self.profiles,
                             self.cells, heading + b * self.turned, self.sigma, seconds,
                             [clock] * len(self.alternatives))
        for alt, out in zip(self.alternatives, stepped, strict=True):
            alt.belief = out.belief
            alt.loglik += math.log(out.likelihood) if out.likelihood > 0 else -math.inf
            alt.drives += 1
            self._ahead(alt)
        return list(self.alternatives)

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
        self.odds, self.own = [], []


@dataclass
class _Alternative:
    belief: SlipBelief
    #: log of its evidence over the drives since, less the belief's own.
    odds: float
    drives: int
    #: log of its evidence over the drives since (outliers in).
    loglik: float = 0.0
